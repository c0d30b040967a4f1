"""The action heads of every method: four categorical heads and the continuous heads per UAV.

The paper's action (its eq. "action"): a horizontal move (5), a vertical move (3), an MA position (Q) and a
GT vote (K), each one categorical (softmax) head; the proposed slot duration t_j in [t_min, t_max] (M4) and
the RIS recommendation in the environment's RIS mode (M12: ``full`` M phases, ``gradient`` 2 slopes,
``aligned`` none).

- The slot duration and the ``gradient`` slopes are Beta distributions on [0, 1] mapped affinely onto their
  ranges (seconds; radians in [-pi, pi]). The concentrations are 1 + softplus(.), so every density is
  unimodal and bounded.
- The ``full`` mode's M phases are a wrapped Gaussian: a latent angle x ~ N(mu_j(h), sigma_j^2) per element,
  sent to the environment as x wrapped into [-pi, pi). The mean depends on the belief; the standard
  deviation is a per-UAV, per-element parameter in [SIGMA_MIN, SIGMA_MAX] rad. The policy gradient uses the
  latent's log-density, which is exact for the latent policy, since the wrap is a fixed map applied after
  it. Its entropy is closed-form and the same for every copy. A Beta here cost lgamma and digamma over
  B x J x M values per slot: measured, that was most of a full-mode update (docs/performance.md).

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
SIGMA_MIN, SIGMA_MAX, SIGMA_INIT = 0.01, math.pi, math.pi / 2
"""Bounds and initial value (rad) of the wrapped-Gaussian phase head's standard deviation. At pi the wrapped
Gaussian is within 1 % of uniform on the circle (circular variance 1 - exp(-sigma^2 / 2) = 0.993)."""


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
    periodic_phases: bool = False
    """True (``full`` mode): the P phases get the wrapped-Gaussian head; False: Beta heads on [-pi, pi]."""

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
    def beta_dim(self) -> int:
        """Beta-headed coordinates: 1 (slot) + P unless the phases are periodic."""
        return 1 + (0 if self.periodic_phases else self.phase_dim)

    @property
    def angle_dim(self) -> int:
        """Wrapped-Gaussian coordinates: P if the phases are periodic, else 0."""
        return self.phase_dim if self.periodic_phases else 0


@dataclass
class HeadOutput:
    """The policy pi_j(. | h_j) of every UAV in every copy."""

    logits: list[torch.Tensor]
    """Four ``[J, B, n]`` unnormalised log-probabilities (hor, ver, ma, vote)."""
    concentration1: torch.Tensor
    """``[J, B, beta_dim]`` Beta alpha of the slot (and the ``gradient`` slopes)."""
    concentration0: torch.Tensor
    """``[J, B, beta_dim]`` Beta beta."""
    angle_mean: torch.Tensor
    """``[J, B, angle_dim]`` wrapped-Gaussian means (rad, unwrapped)."""
    angle_log_std: torch.Tensor
    """``[J, 1, angle_dim]`` wrapped-Gaussian log standard deviations (log rad), the same for every copy."""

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
    """``[J, B, beta_dim]`` Beta samples in [eps, 1 - eps]: slot, then (``gradient``) the slopes."""
    angle: torch.Tensor
    """``[J, B, angle_dim]`` latent phases (rad, unwrapped) of the wrapped-Gaussian head."""

    def onehot(self, space: ActionSpace) -> torch.Tensor:
        """``[J, B, A]`` concatenated one-hot of the four discrete choices."""
        return torch.cat([F.one_hot(i, n) for i, n in zip(self.indices, space.categories, strict=True)],
                         dim=-1).to(self.unit.dtype)

    def to_env(self, space: ActionSpace) -> Actions:
        """The env's ``Actions`` ``[B, J]``: unit samples mapped onto [t_min, t_max] (M4) and [-pi, pi] (M12),
        latent phases wrapped into [-pi, pi)."""
        hor, ver, ma, vote = self.indices.transpose(1, 2)
        unit = self.unit.transpose(0, 1)
        span = space.slot_max_s - space.slot_min_s
        slot = (space.slot_min_s + span * unit[..., 0]).clamp(space.slot_min_s, space.slot_max_s)
        if space.periodic_phases:
            phase = torch.remainder(self.angle.transpose(0, 1) + math.pi, 2.0 * math.pi) - math.pi
        else:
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
        self.continuous = StackedLinear(num_uavs, hidden, 2 * space.beta_dim, gain=0.01)
        span = space.slot_max_s - space.slot_min_s
        log_scale = [math.log(span) if span > 0 else 0.0] + [math.log(2.0 * math.pi)] * (space.beta_dim - 1)
        self.register_buffer("log_scale", torch.tensor(log_scale), persistent=False)
        if space.angle_dim:
            self.angle_mean = StackedLinear(num_uavs, hidden, space.angle_dim, gain=0.01)
            share = (math.log(SIGMA_INIT) - math.log(SIGMA_MIN)) / (math.log(SIGMA_MAX) - math.log(SIGMA_MIN))
            self.angle_std_logit = nn.Parameter(torch.full((num_uavs, 1, space.angle_dim),
                                                           math.log(share / (1.0 - share))))

    def forward(self, h: torch.Tensor) -> HeadOutput:
        """``h [J, B, H]`` -> the policy."""
        logits = list(self.categorical(h).split(self.space.categories, dim=-1))
        c1, c0 = (1.0 + F.softplus(self.continuous(h))).chunk(2, dim=-1)
        if self.space.angle_dim:
            mean = self.angle_mean(h)
            lo, hi = math.log(SIGMA_MIN), math.log(SIGMA_MAX)
            log_std = lo + (hi - lo) * torch.sigmoid(self.angle_std_logit)
        else:
            mean = log_std = h.new_zeros(h.shape[0], h.shape[1], 0)
        return HeadOutput(logits, c1, c0, mean, log_std)

    @staticmethod
    @torch.no_grad()
    def sample(out: HeadOutput, greedy: bool = False) -> SampledAction:
        """Draw an action (Gumbel-max for the categorical heads), or the greedy one: argmax and the means.

        An action carries no gradient: the policy gradient flows through ``log_prob_and_entropy``."""
        if greedy:
            indices = torch.stack([lg.argmax(dim=-1) for lg in out.logits])
            unit = out.concentration1 / (out.concentration1 + out.concentration0)
            angle = out.angle_mean
        else:
            indices = torch.stack([(lg - torch.empty_like(lg).exponential_().log()).argmax(dim=-1)
                                   for lg in out.logits])
            unit = out.beta().sample()
            angle = out.angle_mean + out.angle_log_std.exp() * torch.randn_like(out.angle_mean)
        return SampledAction(indices, unit.clamp(UNIT_EPS, 1.0 - UNIT_EPS), angle)

    def log_prob_and_entropy(self, out: HeadOutput, action: SampledAction) -> tuple[torch.Tensor, torch.Tensor]:
        """``[J, B]`` log pi_j(a_j | h_j) of a taken action and the policy's entropy H(pi_j(. | h_j)).

        Both are sums over the independent heads. The Beta heads are scaled onto each range: log-density
        minus log range, entropy plus log range. The wrapped-Gaussian head uses its latent's log-density
        and entropy (0.5 log(2 pi e) + log sigma per element).
        """
        beta = out.beta()
        log_prob = (beta.log_prob(action.unit) - self.log_scale).sum(dim=-1)
        entropy = (beta.entropy() + self.log_scale).sum(dim=-1)
        if self.space.angle_dim:
            z = (action.angle - out.angle_mean) * torch.exp(-out.angle_log_std)
            log_norm = out.angle_log_std + 0.5 * math.log(2.0 * math.pi)
            log_prob = log_prob - (0.5 * z.square() + log_norm).sum(dim=-1)
            entropy = entropy + (log_norm + 0.5).sum(dim=-1)
        for lg, idx in zip(out.logits, action.indices, strict=True):
            logp = torch.log_softmax(lg, dim=-1)
            log_prob = log_prob + logp.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
            entropy = entropy - (logp.exp() * logp).sum(dim=-1)
        return log_prob, entropy
