"""One slot's decisions (``Actions``) and the three action formats of the environment, shared by every wrapper.

Libraries differ in what an action may be: PettingZoo loops take a ``Dict`` per agent, BenchMARL and most
PPO/SAC code one continuous tensor, discrete-action code one vector of categoricals. ``ActionLayout`` maps
each format onto the core's ``Actions`` (and back), so the physics and the recorded plan are the same
whatever the format:

``dict`` (default)
    ``hor`` Discrete(5), ``ver`` Discrete(3), ``ma`` Discrete(Q), ``vote`` Discrete(K), ``slot`` Box(t_min, t_max,
    (1,)) and, unless the RIS mode is ``aligned`` (P = 0), ``phase`` Box(-pi, pi, (P,)).
``box``
    one float vector of 4 + 1 + P entries: ``hor, ver, ma, vote`` each in [0, 1] (entry x selects
    ``min(floor(x n), n - 1)`` of its n choices), then the slot duration in [t_min, t_max] s, then the P phases or
    slopes in [-pi, pi] rad.
``multidiscrete``
    one integer vector of the same 4 + 1 + P entries: the four choices as they are, then the slot duration
    and each phase or slope binned into ``bins`` evenly spaced values from its low to its high bound inclusive.

It imports nothing of the environment: the core (``BatchedEnv``) decodes flat actions through it, and the
wrappers build their spaces from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch

ActionFormat = Literal["dict", "box", "multidiscrete"]
ACTION_FORMATS: tuple[str, ...] = ("dict", "box", "multidiscrete")
DISCRETE_KEYS: tuple[str, ...] = ("hor", "ver", "ma", "vote")
DEFAULT_BINS = 9
"""Values per continuous entry in the ``multidiscrete`` format (odd, so the middle of each range is one)."""



class ActionError(ValueError):
    """An action of the wrong shape, dtype or range; the message names the agent and the key."""


@dataclass(frozen=True)
class Actions:
    """One slot's decisions of every UAV in every copy (B copies, J UAVs)."""

    hor: torch.Tensor
    """``[B, J]`` int64 horizontal move, index into ``HOR_MOVES`` (north, south, east, west, hover)."""
    ver: torch.Tensor
    """``[B, J]`` int64 vertical move, index into ``VER_MOVES`` (ascend, descend, stay)."""
    ma: torch.Tensor
    """``[B, J]`` int64 MA position, 0..Q-1."""
    vote: torch.Tensor
    """``[B, J]`` int64 GT vote, 0..K-1."""
    slot: torch.Tensor
    """``[B, J]`` float proposed slot duration, seconds, in [t_min, t_max]."""
    phase: torch.Tensor
    """``[B, J, P]`` float RIS recommendation, radians in [-pi, pi]: P = M phases (``full``), 2 slopes
    (``gradient``), 0 (``aligned``)."""


@dataclass(frozen=True)
class ActionLayout:
    """One UAV's action in one format, and its conversion to and from the core's ``Actions``.

    Args (fields):
        format: ``dict``, ``box`` or ``multidiscrete``.
        choices: number of choices of ``hor``, ``ver``, ``ma``, ``vote`` (5, 3, Q, K).
        slot_range_s: (t_min, t_max), seconds.
        phase_dim: P (M phases in ``full``, 2 slopes in ``gradient``, 0 in ``aligned``).
        bins: values per continuous entry in the ``multidiscrete`` format (>= 2).
    """

    format: ActionFormat
    choices: tuple[int, int, int, int]
    slot_range_s: tuple[float, float]
    phase_dim: int
    bins: int = DEFAULT_BINS

    def __post_init__(self) -> None:
        if self.format not in ACTION_FORMATS:
            raise ValueError(f"action_format must be one of {ACTION_FORMATS}, got {self.format!r}")
        if self.bins < 2:
            raise ValueError(f"action_bins must be >= 2, got {self.bins}")

    # ---- sizes ------------------------------------------------------------------------------------

    @property
    def width(self) -> int:
        """A, the entries of one UAV's flat action (``box`` and ``multidiscrete``): 4 + 1 + P."""
        return len(DISCRETE_KEYS) + 1 + self.phase_dim

    @property
    def entry_names(self) -> list[str]:
        """The flat action's entries, named as in error messages: hor, ver, ma, vote, slot, phase[0..P-1]."""
        return [*DISCRETE_KEYS, "slot", *(f"phase[{i}]" for i in range(self.phase_dim))]

    def continuous_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``[1 + P]`` float64 lower and upper bounds of the slot duration and the phases (float32 spaces round
        them to the nearest float32, as the core's range check does for float32 actions)."""
        low = np.array([self.slot_range_s[0], *[-math.pi] * self.phase_dim], dtype=np.float64)
        high = np.array([self.slot_range_s[1], *[math.pi] * self.phase_dim], dtype=np.float64)
        return low, high

    def flat_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``[A]`` float64 bounds of the ``box`` format (choices in [0, 1])."""
        low, high = self.continuous_bounds()
        return np.concatenate([np.zeros(4), low]), np.concatenate([np.ones(4), high])

    def nvec(self) -> np.ndarray:
        """``[A]`` choices per entry of the ``multidiscrete`` format."""
        return np.array([*self.choices, *[self.bins] * (1 + self.phase_dim)], dtype=np.int64)

    def gym_space(self) -> gym.Space:
        """One agent's gymnasium action space in this format."""
        if self.format == "box":
            low, high = self.flat_bounds()
            return gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        if self.format == "multidiscrete":
            return gym.spaces.MultiDiscrete(self.nvec())
        low, high = self.continuous_bounds()
        spaces: dict[str, gym.Space] = {key: gym.spaces.Discrete(n) for key, n in zip(DISCRETE_KEYS, self.choices,
                                                                                        strict=True)}
        low, high = low.astype(np.float32), high.astype(np.float32)
        spaces["slot"] = gym.spaces.Box(low[:1], high[:1], dtype=np.float32)
        if self.phase_dim:
            spaces["phase"] = gym.spaces.Box(low[1:], high[1:], dtype=np.float32)
        return gym.spaces.Dict(spaces)

    @property
    def dict_keys(self) -> tuple[str, ...]:
        """The keys of the ``dict`` format (no ``phase`` when P = 0)."""
        return (*DISCRETE_KEYS, "slot", *(("phase",) if self.phase_dim else ()))

    # ---- conversions ------------------------------------------------------------------------------

    def decode(self, flat: torch.Tensor, dtype: torch.dtype = torch.float32) -> Actions:
        """``[B, J, A]`` flat actions (``box``: float, ``multidiscrete``: int64) as ``Actions``; continuous
        entries come out in ``dtype``. Raises ``ActionError`` naming the first entry of the wrong kind or range."""
        if self.format == "dict":
            raise ValueError("the dict format has no flat action; build Actions from its keys")
        if flat.dim() != 3 or flat.shape[-1] != self.width:
            raise ActionError(f"action: shape {tuple(flat.shape)}, expected [B, J, {self.width}]")
        if self.format == "box":
            if not flat.is_floating_point():
                raise ActionError(f"action: dtype {flat.dtype}, expected a float dtype (box format)")
            # the choices are checked here; the slot and phase entries by BatchedEnv.validate (one pass each)
            self._check(flat[..., :4], flat.new_zeros(4), flat.new_ones(4))
            n = torch.as_tensor(self.choices, device=flat.device)
            index = torch.minimum((flat[..., :4] * n).long(), n - 1)      # floor: entries are >= 0
            continuous = flat[..., 4:].to(dtype)
        else:
            if flat.dtype != torch.int64:
                raise ActionError(f"action: dtype {flat.dtype}, expected torch.int64 (multidiscrete format)")
            nvec = torch.as_tensor(self.nvec(), device=flat.device)
            self._check(flat, torch.zeros_like(nvec), nvec - 1)
            index = flat[..., :4]
            low, high = (torch.as_tensor(b, device=flat.device, dtype=torch.float64) for b in self.continuous_bounds())
            t = flat[..., 4:].double() / (self.bins - 1)
            continuous = (low * (1 - t) + high * t).to(dtype)           # exactly low at bin 0, high at the last
        hor, ver, ma, vote = index.unbind(-1)
        return Actions(hor=hor, ver=ver, ma=ma, vote=vote, slot=continuous[..., 0], phase=continuous[..., 1:])

    def encode(self, actions: Actions) -> torch.Tensor:
        """``Actions`` as ``[B, J, A]`` flat actions; ``decode(encode(a))`` gives back ``a`` exactly wherever ``a``
        is representable (``box``: always; ``multidiscrete``: continuous values on the bins' grid)."""
        index = torch.stack([getattr(actions, key) for key in DISCRETE_KEYS], dim=-1)
        continuous = torch.cat([actions.slot.unsqueeze(-1), actions.phase], dim=-1)
        if self.format == "box":
            n = torch.as_tensor(self.choices, device=index.device, dtype=continuous.dtype)
            return torch.cat([(index.to(continuous.dtype) + 0.5) / n, continuous], dim=-1)
        if self.format == "multidiscrete":
            low, high = (torch.as_tensor(b, device=index.device, dtype=torch.float64) for b in self.continuous_bounds())
            binned = torch.round((continuous.double() - low) / (high - low) * (self.bins - 1)).long()
            return torch.cat([index, binned.clamp(0, self.bins - 1)], dim=-1)
        raise ValueError("the dict format has no flat action")

    def _check(self, flat: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> None:
        bad = ~((flat >= low) & (flat <= high))                                 # NaN is outside
        if bool(bad.any()):
            b, j, i = (int(v) for v in torch.nonzero(bad)[0])
            raise ActionError(f"uav_{j}: {self.entry_names[i]}: {flat[b, j, i].item()!r} outside "
                              f"[{low[i].item():.6g}, {high[i].item():.6g}] (copy {b})")
