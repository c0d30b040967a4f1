"""MAPPO-Lagrangian's environment: ``SaginTorchRLEnv`` with the paced per-GT multipliers of the in-house trainer.

``PacedC2`` is a TorchRL transform that runs ``agents.lagrangian.PacedMultipliers`` (one lambda_k per GT and env
copy, back to lambda_0 at every reset, the dual step every T0 slots) beside the environment, in training and in
play alike, exactly as ``agents.rollout.Collector`` and ``play_copies`` do for the in-house policies:

| key | change |
| --- | --- |
| ``("agents", "observation")`` | ``[B, J, D + K]``: the extended observation, then log1p(lambda_k) per GT |
| ``"state"`` | ``[B, J (D + K)]``: the augmented observations in UAV order |
| ``("agents", "reward")`` | plus the slot's demand term (``PacedMultipliers.bonus``), every UAV alike |

The observation is the ``vector`` layout of ``agents.tokens.policy_observation``; the demand term is
sum_k lambda_k (min(b_k[n], D_k) - min(b_k[n-1], D_k)) / D_k.

The bonus uses the multipliers in force during the slot; the dual step then closes the slot, and the observation
returned for the next slot carries the updated multipliers (the Collector's order).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform, TransformedEnv

from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv

from .lagrangian import PACED_MAX, PacedMultipliers
from .rollout import demand_bits
from .tokens import policy_observation

DualRule = tuple[float, int, float]
"""(eta, T0, lambda_0) of ``PacedMultipliers``: the dual step per window, slots per window, initial multiplier."""


class PacedC2(Transform):
    """The paced multipliers' features in the observation and their demand term in the reward (module docstring).

    Args:
        dual: the multipliers' (eta, T0, lambda_0).
    """

    def __init__(self, dual: DualRule) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.multipliers = PacedMultipliers(*dual)
        self._bits = torch.zeros(0, dtype=torch.float64)
        """``[B, K]`` bits each GT had received before the coming slot."""

    @property
    def _core(self) -> Any:
        return self.parent.base_env.core

    def _augment(self, td: TensorDictBase) -> TensorDictBase:
        core = self._core
        obs = policy_observation(core, td.get((GROUP, "observation")), "vector", self.multipliers.features())
        td.set((GROUP, "observation"), obs)
        td.set("state", obs.reshape(obs.shape[0], -1))
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        core = self._core
        self.multipliers.start(demand_bits(core).to(core.device), core.num_envs, core.scenario.num_slots)
        self._bits = core.bits_per_gt.clone()
        return self._augment(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        core = self._core
        bits = core.bits_per_gt
        reward = next_tensordict.get((GROUP, "reward"))
        bonus = self.multipliers.bonus(self._bits, bits).to(reward.dtype)
        next_tensordict.set((GROUP, "reward"), reward + bonus[:, None, None])
        self.multipliers.after_slot(core.slot_index, bits)
        self._bits = bits.clone()
        return self._augment(next_tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        leaf = observation_spec[GROUP, "observation"]
        b, j, d = leaf.shape
        k = self.parent.base_env.scenario.num_gts
        low = torch.cat((leaf.space.low, leaf.space.low.new_zeros(b, j, k)), dim=-1)
        high = torch.cat((leaf.space.high, leaf.space.high.new_full((b, j, k), float(torch.log1p(
            torch.tensor(PACED_MAX))))), dim=-1)
        observation_spec[GROUP, "observation"] = Bounded(low, high, (b, j, d + k), leaf.device, leaf.dtype)
        observation_spec["state"] = Bounded(low.reshape(b, -1), high.reshape(b, -1), (b, j * (d + k)), leaf.device,
                                            leaf.dtype)
        return observation_spec


def make_env(scenario: Any, instance: int, num_envs: int, record: bool, env_kwargs: dict[str, Any],
             dual: DualRule | None) -> SaginTorchRLEnv | TransformedEnv:
    """The ``SaginTorchRLEnv`` of ``scenario`` (a family name or a ``Scenario``) with ``env_kwargs``, wrapped in
    ``PacedC2`` when ``dual`` is given (a MAPPO-Lagrangian policy). Attributes of the base env (``core``,
    ``scenario``, ``layout``, ``recorded_plan``, ...) read through the wrapper."""
    env = SaginTorchRLEnv(scenario, instance, num_envs=num_envs, record=record, **env_kwargs)
    return env if dual is None else TransformedEnv(env, PacedC2(dual))


def observation_size(env: Any) -> int:
    """D of the ``("agents", "observation")`` the policy reads (D + K with ``PacedC2``)."""
    return int(env.observation_spec[GROUP, "observation"].shape[-1])
