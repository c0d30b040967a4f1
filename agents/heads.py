"""The action heads of every method: four categorical heads and a bounded continuous head per UAV.

The paper's action (its eq. "action"): a horizontal move (5), a vertical move (3), an MA position (Q) and a
GT vote (K), each one categorical (softmax) head; the proposed slot duration t_j in [t_min, t_max] (M4) and
the RIS recommendation in the environment's RIS mode (M12: ``full`` M phases, ``gradient`` 2 slopes,
``aligned`` none), each a Beta distribution on [0, 1] mapped affinely onto its range (radians in [-pi, pi]).
The Beta's concentrations are 1 + softplus(.), so every density is unimodal and bounded.

Shapes are UAV-major: ``[J, B, ...]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Beta

from sagin_bench.env import Actions

from .layers import StackedLinear

UNIT_EPS = 1e-6
"""Beta samples are kept in [eps, 1 - eps] so their log-density stays finite in float32."""


@dataclass(frozen=True)
class ActionSpace:
    """Sizes and bounds of one scenario's action in one RIS mode."""

    num_ma: int
    """Q, MA positions (M8)."""
    num_gts: int
    """K, GT votes (M16)."""
    phase_dim: int
    """P: M (``full``), 2 (``gradient``) or 0 (``aligned``)."""
    slot_min_s: float
    slot_max_s: float

    @property
    def categories(self) -> tuple[int, int, int, int]:
        """Sizes of the four categorical heads: horizontal move, vertical move, MA, vote."""
        return (5, 3, self.num_ma, self.num_gts)

    @property
    def onehot_dim(self) -> int:
        """Length of the concatenated one-hot discrete action (the critic's neighbour-action input)."""
        return sum(self.categories)

    @property
    def fingerprint_dim(self) -> int:
        """Length of a policy fingerprint: the four heads' probabilities and the slot head's mean."""
        return self.onehot_dim + 1

    @property
    def continuous_dim(self) -> int:
        """1 (slot) + P (RIS recommendation)."""
        return 1 + self.phase_dim


@dataclass
class HeadOutput:
    """The policy pi_j(. | h_j) of every UAV in every copy."""

    logits: list[torch.Tensor]
    """Four ``[J, B, n]`` unnormalised log-probabilities (hor, ver, ma, vote)."""
    concentration1: torch.Tensor
    """``[J, B, 1 + P]`` Beta alpha of the slot and the RIS recommendation."""
    concentration0: torch.Tensor
    """``[J, B, 1 + P]`` Beta beta."""

    def beta(self) -> Beta:
        return Beta(self.concentration1, self.concentration0, validate_args=False)

    def fingerprint(self) -> torch.Tensor:
        """``[J, B, F]`` the policy vector a UAV sends next slot (no gradient: a copy of this slot's policy)."""
        probs = [torch.softmax(lg, dim=-1) for lg in self.logits]
        slot_mean = self.concentration1[..., :1] / (self.concentration1[..., :1] + self.concentration0[..., :1])
        return torch.cat((*probs, slot_mean), dim=-1).detach()


@dataclass
class SampledAction:
    """One slot's action of every UAV in every copy, in the heads' own coordinates."""

    indices: torch.Tensor
    """``[4, J, B]`` int64 categorical choices (hor, ver, ma, vote)."""
    unit: torch.Tensor
    """``[J, B, 1 + P]`` Beta samples in [eps, 1 - eps]: slot, then RIS recommendation."""

    def onehot(self, space: ActionSpace) -> torch.Tensor:
        """``[J, B, A]`` concatenated one-hot of the four discrete choices."""
        return torch.cat([F.one_hot(i, n) for i, n in zip(self.indices, space.categories, strict=True)],
                         dim=-1).to(self.unit.dtype)

    def to_env(self, space: ActionSpace) -> Actions:
        """The env's ``Actions`` ``[B, J]``: unit samples mapped onto [t_min, t_max] (M4) and [-pi, pi] (M12)."""
        hor, ver, ma, vote = self.indices.transpose(1, 2)
        unit = self.unit.transpose(0, 1)
        span = space.slot_max_s - space.slot_min_s
        slot = (space.slot_min_s + span * unit[..., 0]).clamp(space.slot_min_s, space.slot_max_s)
        phase = (2.0 * math.pi * unit[..., 1:] - math.pi).clamp(-math.pi, math.pi)
        return Actions(hor=hor, ver=ver, ma=ma, vote=vote, slot=slot, phase=phase)


class PolicyHeads(nn.Module):
    """Per-UAV actor heads over the belief h_j.

    Args:
        num_uavs: J.
        hidden: H, the belief width.
        space: the action space.
    """

    def __init__(self, num_uavs: int, hidden: int, space: ActionSpace) -> None:
        super().__init__()
        self.space = space
        self.categorical = StackedLinear(num_uavs, hidden, space.onehot_dim, gain=0.01)
        self.continuous = StackedLinear(num_uavs, hidden, 2 * space.continuous_dim, gain=0.01)
        span = space.slot_max_s - space.slot_min_s
        log_scale = [math.log(span) if span > 0 else 0.0] + [math.log(2.0 * math.pi)] * space.phase_dim
        self.register_buffer("log_scale", torch.tensor(log_scale), persistent=False)

    def forward(self, h: torch.Tensor) -> HeadOutput:
        """``h [J, B, H]`` -> the policy."""
        logits = list(self.categorical(h).split(self.space.categories, dim=-1))
        c1, c0 = (1.0 + F.softplus(self.continuous(h))).chunk(2, dim=-1)
        return HeadOutput(logits, c1, c0)

    @staticmethod
    def sample(out: HeadOutput, greedy: bool = False) -> SampledAction:
        """Draw an action (Gumbel-max for the categorical heads), or the greedy one: argmax and the Beta mean."""
        if greedy:
            indices = torch.stack([lg.argmax(dim=-1) for lg in out.logits])
            unit = out.concentration1 / (out.concentration1 + out.concentration0)
        else:
            indices = torch.stack([(lg - torch.empty_like(lg).exponential_().log()).argmax(dim=-1)
                                   for lg in out.logits])
            unit = out.beta().sample()
        return SampledAction(indices, unit.clamp(UNIT_EPS, 1.0 - UNIT_EPS))

    def log_prob_and_entropy(self, out: HeadOutput, action: SampledAction) -> tuple[torch.Tensor, torch.Tensor]:
        """``[J, B]`` log pi_j(a_j | h_j) of a taken action and the policy's entropy H(pi_j(. | h_j)).

        Both are sums over the independent heads; the continuous heads' are those of the Beta scaled onto
        each range (log-density - log range, entropy + log range).
        """
        beta = out.beta()
        log_prob = (beta.log_prob(action.unit) - self.log_scale).sum(dim=-1)
        entropy = (beta.entropy() + self.log_scale).sum(dim=-1)
        for lg, idx in zip(out.logits, action.indices, strict=True):
            logp = torch.log_softmax(lg, dim=-1)
            log_prob = log_prob + logp.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
            entropy = entropy - (logp.exp() * logp).sum(dim=-1)
        return log_prob, entropy
