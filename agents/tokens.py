"""The policy's observation: the environment's, with the C2 multipliers as GT features, as a vector or as GT tokens.

Two layouts, ``[B, J, D]`` each (the environment's layout, UAV j's row its own):

- ``vector`` (the size-specific policies): the extended observation (``BatchedEnv.observe``), followed, when the
  policy is state-augmented (``PacedMultipliers``), by the K multiplier features log1p(lambda_k);
- ``tokens`` (the size-free policies): the LOCAL_OBS local entries (own cell, level, slot index), then one token
  of ``TOKEN_FEATURES`` entries per GT, GT-major: D = LOCAL_OBS + K * TOKEN_FEATURES, so a policy reads K from D
  and no weight has a length K or J.

A GT token (``TOKEN_NAMES``): the GT's offset from the UAV as a fraction of the area (2), the same offset in cells
squashed by tanh (2), its length (1), the GT's remaining-demand fraction (1), its multiplier feature log1p(lambda_k)
(1, 0 without multipliers), whether its demand is met (1), and its cell c(k) / (C - 1) (M25; 0 with one cell).
Every entry is something the GT broadcasts or the UAV knows of itself, as in the extended observation.

The size-free policy's format (what issue 36's scaling study trains and plays at every size):

| part | content |
| --- | --- |
| input per UAV | ``tokens`` layout above, LOCAL_OBS + K x TOKEN_FEATURES entries, any K |
| messages | neighbour mean of the token observation, of h[n-1] and of the fingerprint (moves, MA, slot: no vote) |
| weights | all ``[1, ...]`` (shared by every UAV), the critic head and its PopArt statistics included |
| vote | one score per GT token (``heads.PolicyHeads``), masked where the GT is met |
| fixed sizes | Q (MA positions), the slot head's S durations on [t_min, t_max], RIS mode aligned or gradient |

Its policy file (``checkpoint.POLICY_FORMAT``) has ``size_free`` True and ``dual`` [eta, T0, lambda_0] of the
paced multipliers (empty without); ``num_uavs``, ``num_gts``, ``obs_dim`` and ``grid_span`` are the training
instance's and are not checked on play. Its ``meta`` holds family, instance, ris_mode, observation, alpha, seed,
env_steps, train_instances, constraint and size_free. ``agents.solver`` plays it on any instance with the same Q,
slot bounds and RIS mode.
"""

from __future__ import annotations

import torch

from sagin_bench.env import BatchedEnv
from sagin_bench.env.core import LOCAL_OBS

TOKEN_NAMES = ("offset_x", "offset_y", "cells_x", "cells_y", "distance", "remaining", "multiplier", "met", "cell")
TOKEN_FEATURES = len(TOKEN_NAMES)


def _gt_parts(env: BatchedEnv, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``obs [B, J, D]`` extended -> the offsets ``[B, J, K, 2]`` (area fractions) and remaining ``[B, J, K]``."""
    k = env.scenario.num_gts
    if env.options.observation != "extended":
        raise ValueError("GT features need the environment's extended observation")
    offset = obs[..., LOCAL_OBS:LOCAL_OBS + 2 * k].unflatten(-1, (k, 2))
    return offset, obs[..., LOCAL_OBS + 2 * k:LOCAL_OBS + 3 * k]


def policy_observation(env: BatchedEnv, obs: torch.Tensor, layout: str,
                       multiplier_features: torch.Tensor | None) -> torch.Tensor:
    """The policy's ``[B, J, D']`` observation in ``layout`` from the environment's ``obs [B, J, D]``.

    Args:
        env: the environment that produced ``obs`` (its grid and GT cells).
        obs: its observation.
        layout: ``vector`` or ``tokens``.
        multiplier_features: ``[B, K]`` log1p(lambda_k) of every copy, or None (no state-augmented multipliers).
    """
    if layout == "vector":
        if multiplier_features is None:
            return obs
        b, j = obs.shape[:2]
        return torch.cat((obs, multiplier_features.to(obs.dtype).unsqueeze(1).expand(b, j, -1)), dim=-1)
    offset, remaining = _gt_parts(env, obs)
    b, j, k = remaining.shape
    g = env.scenario.grid
    span = obs.new_tensor([max(g.nx - 1, 1), max(g.ny - 1, 1)])
    lam = (obs.new_zeros(b, j, k) if multiplier_features is None
           else multiplier_features.to(obs.dtype).unsqueeze(1).expand(b, j, k))
    cells = env.model.num_cells
    cell = (env.model.gt_cells.to(obs.dtype) / (cells - 1) if cells > 1 else obs.new_zeros(k)).expand(b, j, k)
    tokens = torch.cat((offset, torch.tanh(offset * span), offset.norm(dim=-1, keepdim=True), remaining.unsqueeze(-1),
                        lam.unsqueeze(-1), (remaining <= 0).to(obs.dtype).unsqueeze(-1), cell.unsqueeze(-1)), dim=-1)
    return torch.cat((obs[..., :LOCAL_OBS], tokens.flatten(-2)), dim=-1)


def split_tokens(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A ``tokens`` observation ``[..., LOCAL_OBS + K * TOKEN_FEATURES]`` -> local ``[..., LOCAL_OBS]`` and the GT
    tokens ``[..., K, TOKEN_FEATURES]``."""
    tokens = obs[..., LOCAL_OBS:]
    if tokens.shape[-1] % TOKEN_FEATURES:
        raise ValueError(f"a token observation has {LOCAL_OBS} + K x {TOKEN_FEATURES} entries, got {obs.shape[-1]}")
    return obs[..., :LOCAL_OBS], tokens.unflatten(-1, (tokens.shape[-1] // TOKEN_FEATURES, TOKEN_FEATURES))


def token_dim(num_gts: int) -> int:
    """D of a ``tokens`` observation with K GTs."""
    return LOCAL_OBS + num_gts * TOKEN_FEATURES
