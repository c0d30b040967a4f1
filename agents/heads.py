"""The action heads of every method: four categorical heads and the continuous heads per UAV.

The paper's action (its eq. "action"): a horizontal move (5), a vertical move (3), an MA position (Q), a
GT vote (K) and the proposed slot duration t_j (M4), each one categorical (softmax) head, and the RIS
recommendation in the environment's RIS mode (M12: ``full`` M phases, ``gradient`` 2 slopes, ``aligned`` none).

- The slot duration is a categorical over ``slot_choices`` durations evenly spaced on [t_min, t_max], t_min
  included: proposing t_min gives the kinematic least duration of the chosen moves (M4 raises the fleet's mean
  proposal to it), which a Beta head on [t_min, t_max] reaches only in its tail (the committed Beta heads of
  issue 5 never left their mean, 2 s on ``paper``).
- The vote head can mask GTs whose demand is already met (``mask_votes``, extended observation only): their
  logits get ``MASKED_LOGIT`` unless every GT is met.
- GT-scored heads (``gt_heads``, extended observation only): the vote logit of GT k is one small network of the
  GT's own entries of the observation (offset, distance, remaining demand) and of the belief, with the same
  weights for every k, so the vote is equivariant to the order of the GTs and carries over to instances whose
  GTs lie elsewhere (the family policies are trained on fresh instances); the move heads add a linear map of
  the offset toward the GT the vote points at (its probabilities' mean, detached). Without them the vote is a
  linear map of the belief to K fixed indices, and "the nearest GT with unmet demand" (with random moves 11 %
  lower energy per bit than a random vote on ``paper``) has to be learnt for every index.
- Size-free heads (``size_free``, ``agents.tokens``): the vote is GT-scored from each GT's token, the other
  categorical heads do not depend on K, and fingerprints leave the vote out, so one set of weights plays any K.
- The ``gradient`` slopes are Beta distributions on [0, 1] mapped affinely onto [-pi, pi]. The concentrations are
  1 + softplus(.), so every density is unimodal and bounded.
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
from sagin_bench.env.core import LOCAL_OBS

from .layers import StackedLinear
from .tokens import TOKEN_FEATURES, TOKEN_NAMES, split_tokens

UNIT_EPS = 1e-6
"""Beta samples are kept in [eps, 1 - eps] so their log-density stays finite in float32."""
MASKED_LOGIT = -1e9
"""Logit of a masked vote: probability exactly 0 in float32, log-probability finite (entropy terms stay 0, not NaN)."""
GT_FEATURES = 6
"""Per-GT inputs of the GT-scored vote: normalised offset (2), its length, the offset in cells squashed by tanh (2)
and the remaining-demand fraction."""
GT_WIDTH = 16
"""Hidden width of the GT-scored vote network."""
TOWARD_FEATURES = 3
"""Inputs of the move heads' toward-the-vote term: the squashed cell offset (2) and the normalised distance."""
SIGMA_MIN, SIGMA_MAX, SIGMA_INIT = 0.01, math.pi, math.pi / 2
"""Bounds and initial value (rad) of the wrapped-Gaussian phase head's standard deviation. At pi the wrapped
Gaussian is within 1 % of uniform on the circle (circular variance 1 - exp(-sigma^2 / 2) = 0.993)."""


def mask_met_votes(vote: torch.Tensor, remaining: torch.Tensor) -> torch.Tensor:
    """``vote [..., K]`` logits with ``MASKED_LOGIT`` for every GT whose remaining-demand fraction ``remaining
    [..., K]`` is 0, unless every GT's is (then nothing is masked: some GT must be voted for)."""
    met = remaining <= 0.0
    return vote.masked_fill(met & ~met.all(dim=-1, keepdim=True), MASKED_LOGIT)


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
    slot_choices: int = 4
    """S, durations of the slot head, evenly spaced on [t_min, t_max] with both ends."""
    mask_votes: bool = False
    """Mask votes for GTs whose demand is met (needs the extended observation's remaining-demand fractions)."""
    gt_heads: bool = False
    """GT-scored vote and toward-the-vote move terms (needs the extended observation's GT entries)."""
    grid_span: tuple[int, int] = (1, 1)
    """(n_x - 1, n_y - 1): the extended observation's offsets times these are offsets in cells."""
    size_free: bool = False
    """The policy reads GT tokens (``agents.tokens``) and plays any K and J: the vote is GT-scored from the tokens,
    and messages and the critic's neighbour actions leave the vote out (its length is K)."""

    @property
    def categories(self) -> tuple[int, int, int, int, int]:
        """Sizes of the five categorical heads: horizontal move, vertical move, MA, vote, slot duration."""
        return (5, 3, self.num_ma, self.num_gts, self.slot_choices)

    @property
    def head_names(self) -> tuple[str, ...]:
        """Names of the heads whose entropies ``log_prob_and_entropy`` returns, in its order."""
        return ("move_h", "move_v", "ma", "vote", "slot") + (("ris",) if self.phase_dim else ())

    def slot_durations_s(self) -> torch.Tensor:
        """``[S]`` the slot head's durations, seconds."""
        return torch.linspace(self.slot_min_s, self.slot_max_s, self.slot_choices, dtype=torch.float64)

    @property
    def message_heads(self) -> tuple[int, ...]:
        """The categorical heads (indices into ``categories``) in one-hot actions and fingerprints: all five, or
        without the vote (index 3) when ``size_free``."""
        return (0, 1, 2, 4) if self.size_free else (0, 1, 2, 3, 4)

    @property
    def onehot_dim(self) -> int:
        """Length of the concatenated one-hot discrete action (the critic's neighbour-action input)."""
        return sum(self.categories[i] for i in self.message_heads)

    @property
    def fingerprint_dim(self) -> int:
        """Length of a policy fingerprint: the ``message_heads``' probabilities."""
        return self.onehot_dim

    @property
    def beta_dim(self) -> int:
        """Beta-headed coordinates: the P ``gradient`` slopes (0 if the phases are periodic or absent)."""
        return 0 if self.periodic_phases else self.phase_dim

    @property
    def angle_dim(self) -> int:
        """Wrapped-Gaussian coordinates: P if the phases are periodic, else 0."""
        return self.phase_dim if self.periodic_phases else 0


@dataclass
class HeadOutput:
    """The policy pi_j(. | h_j) of every UAV in every copy."""

    logits: list[torch.Tensor]
    """Five ``[J, B, n]`` unnormalised log-probabilities (hor, ver, ma, vote, slot)."""
    concentration1: torch.Tensor
    """``[J, B, beta_dim]`` Beta alpha of the ``gradient`` slopes."""
    concentration0: torch.Tensor
    """``[J, B, beta_dim]`` Beta beta."""
    angle_mean: torch.Tensor
    """``[J, B, angle_dim]`` wrapped-Gaussian means (rad, unwrapped)."""
    angle_log_std: torch.Tensor
    """``[J, 1, angle_dim]`` wrapped-Gaussian log standard deviations (log rad), the same for every copy."""
    message_heads: tuple[int, ...] = (0, 1, 2, 3, 4)
    """The heads whose probabilities make the fingerprint (``ActionSpace.message_heads``)."""

    def beta(self) -> Beta:
        return Beta(self.concentration1, self.concentration0, validate_args=False)

    def fingerprint(self) -> torch.Tensor:
        """``[J, B, F]`` the policy vector a UAV sends next slot (no gradient: a copy of this slot's policy)."""
        return torch.cat([torch.softmax(self.logits[i], dim=-1) for i in self.message_heads], dim=-1).detach()


@dataclass
class SampledAction:
    """One slot's action of every UAV in every copy, in the heads' own coordinates."""

    indices: torch.Tensor
    """``[5, J, B]`` int64 categorical choices (hor, ver, ma, vote, slot)."""
    unit: torch.Tensor
    """``[J, B, beta_dim]`` Beta samples in [eps, 1 - eps] (the ``gradient`` slopes)."""
    angle: torch.Tensor
    """``[J, B, angle_dim]`` latent phases (rad, unwrapped) of the wrapped-Gaussian head."""

    def onehot(self, space: ActionSpace) -> torch.Tensor:
        """``[J, B, A]`` concatenated one-hot of the five discrete choices."""
        return torch.cat([F.one_hot(self.indices[i], space.categories[i]) for i in space.message_heads],
                         dim=-1).to(self.unit.dtype)

    def to_env(self, space: ActionSpace) -> Actions:
        """The env's ``Actions`` ``[B, J]``: the slot choice as its duration in [t_min, t_max] (M4), unit samples
        mapped onto [-pi, pi] (M12), latent phases wrapped into [-pi, pi)."""
        hor, ver, ma, vote, slot_choice = self.indices.transpose(1, 2)
        durations = space.slot_durations_s().to(self.unit.dtype).to(self.unit.device)
        slot = durations[slot_choice].clamp(space.slot_min_s, space.slot_max_s)
        if space.periodic_phases:
            phase = torch.remainder(self.angle.transpose(0, 1) + math.pi, 2.0 * math.pi) - math.pi
        else:
            phase = (2.0 * math.pi * self.unit.transpose(0, 1) - math.pi).clamp(-math.pi, math.pi)
        return Actions(hor=hor, ver=ver, ma=ma, vote=vote, slot=slot, phase=phase)


class PolicyHeads(nn.Module):
    """Per-UAV actor heads over the belief h_j.

    Args:
        num_uavs: J.
        hidden: H, the belief width.
        space: the action space.
        shared: one set of head weights for every UAV (the wrapped-Gaussian widths stay per UAV).
    """

    def __init__(self, num_uavs: int, hidden: int, space: ActionSpace, shared: bool = False) -> None:
        super().__init__()
        self.space = space
        if space.size_free and not (shared and space.gt_heads and not space.angle_dim):
            raise ValueError("a size-free policy needs shared weights, GT-scored heads and no full-mode phases")
        self.categorical = StackedLinear(num_uavs, hidden, space.onehot_dim, gain=0.01, shared=shared)
        if space.gt_heads:
            self.gt_features = StackedLinear(num_uavs, TOKEN_FEATURES if space.size_free else GT_FEATURES, GT_WIDTH,
                                             shared=shared)
            self.gt_context = StackedLinear(num_uavs, hidden, GT_WIDTH, shared=shared)
            self.gt_score = StackedLinear(num_uavs, GT_WIDTH, 1, gain=0.01, shared=shared)
            self.toward = StackedLinear(num_uavs, TOWARD_FEATURES, 5 + 3, gain=0.01, shared=shared)
        self.register_buffer("grid_span", torch.tensor(space.grid_span, dtype=torch.float32), persistent=False)
        if space.beta_dim:
            self.continuous = StackedLinear(num_uavs, hidden, 2 * space.beta_dim, gain=0.01, shared=shared)
        self.register_buffer("log_scale", torch.full((space.beta_dim,), math.log(2.0 * math.pi)), persistent=False)
        if space.angle_dim:
            self.angle_mean = StackedLinear(num_uavs, hidden, space.angle_dim, gain=0.01, shared=shared)
            share = (math.log(SIGMA_INIT) - math.log(SIGMA_MIN)) / (math.log(SIGMA_MAX) - math.log(SIGMA_MIN))
            self.angle_std_logit = nn.Parameter(torch.full((num_uavs, 1, space.angle_dim),
                                                           math.log(share / (1.0 - share))))

    def forward(self, h: torch.Tensor, obs: torch.Tensor | None = None) -> HeadOutput:
        """``h [J, B, H]`` and the extended observation ``obs [J, B, D]`` (its GT entries; needed only for
        ``mask_votes`` and ``gt_heads``) -> the policy."""
        if self.space.size_free:
            return self._size_free(h, obs)
        logits = list(self.categorical(h).split(self.space.categories, dim=-1))
        if not (self.space.mask_votes or self.space.gt_heads):
            return self._output(h, logits)
        if obs is None:
            raise ValueError("vote masking and GT-scored heads need the extended observation")
        k = self.space.num_gts
        offset = obs[..., LOCAL_OBS:LOCAL_OBS + 2 * k].unflatten(-1, (k, 2))        # [J, B, K, 2] of the area
        remaining = obs[..., LOCAL_OBS + 2 * k:LOCAL_OBS + 3 * k]                     # [J, B, K]
        if self.space.gt_heads:
            logits[3] = self._gt_votes(h, offset, remaining)
        if self.space.mask_votes:
            logits[3] = mask_met_votes(logits[3], remaining)
        if self.space.gt_heads:
            target = (torch.softmax(logits[3], dim=-1).detach().unsqueeze(-1) * offset).sum(dim=-2)   # [J, B, 2]
            toward = self.toward(torch.cat((torch.tanh(target * self.grid_span),
                                            target.norm(dim=-1, keepdim=True)), dim=-1))
            logits[0] = logits[0] + toward[..., :5]
            logits[1] = logits[1] + toward[..., 5:]
        return self._output(h, logits)

    def _size_free(self, h: torch.Tensor, obs: torch.Tensor | None) -> HeadOutput:
        """The policy of a size-free space from the GT tokens of ``obs [J, B, LOCAL_OBS + K T]`` (any K)."""
        if obs is None:
            raise ValueError("a size-free policy needs its token observation")
        _, tokens = split_tokens(obs)                                                 # [J, B, K, T]
        j, b, k, _ = tokens.shape
        sizes = [self.space.categories[i] for i in self.space.message_heads]
        hor, ver, ma, slot = self.categorical(h).split(sizes, dim=-1)
        hidden = self.gt_features(tokens.reshape(j, b * k, TOKEN_FEATURES)).view(j, b, k, GT_WIDTH)
        hidden = torch.relu(hidden + self.gt_context(h).unsqueeze(2))
        vote = self.gt_score(hidden.view(j, b * k, GT_WIDTH)).view(j, b, k)
        if self.space.mask_votes:
            vote = mask_met_votes(vote, tokens[..., TOKEN_NAMES.index("remaining")])
        p = torch.softmax(vote, dim=-1).detach().unsqueeze(-1)
        toward = self.toward(torch.cat(((p * tokens[..., 2:4]).sum(dim=-2),
                                        (p * tokens[..., 0:2]).sum(dim=-2).norm(dim=-1, keepdim=True)), dim=-1))
        out = self._output(h, [hor + toward[..., :5], ver + toward[..., 5:], ma, vote, slot])
        out.message_heads = self.space.message_heads
        return out

    def _output(self, h: torch.Tensor, logits: list[torch.Tensor]) -> HeadOutput:
        """The policy from the categorical logits and the continuous heads of ``h``."""
        if self.space.beta_dim:
            c1, c0 = (1.0 + F.softplus(self.continuous(h))).chunk(2, dim=-1)
        else:
            c1 = c0 = h.new_ones(h.shape[0], h.shape[1], 0)
        if self.space.angle_dim:
            mean = self.angle_mean(h)
            lo, hi = math.log(SIGMA_MIN), math.log(SIGMA_MAX)
            log_std = lo + (hi - lo) * torch.sigmoid(self.angle_std_logit)
        else:
            mean = log_std = h.new_zeros(h.shape[0], h.shape[1], 0)
        return HeadOutput(logits, c1, c0, mean, log_std)

    def _gt_votes(self, h: torch.Tensor, offset: torch.Tensor, remaining: torch.Tensor) -> torch.Tensor:
        """``[J, B, K]`` vote logits, each GT's from its own entries and the belief (weights shared over GTs)."""
        j, b, k = remaining.shape
        features = torch.cat((offset, offset.norm(dim=-1, keepdim=True), torch.tanh(offset * self.grid_span),
                              remaining.unsqueeze(-1)), dim=-1)                       # [J, B, K, GT_FEATURES]
        hidden = self.gt_features(features.reshape(j, b * k, GT_FEATURES)).view(j, b, k, GT_WIDTH)
        hidden = torch.relu(hidden + self.gt_context(h).unsqueeze(2))
        return self.gt_score(hidden.view(j, b * k, GT_WIDTH)).view(j, b, k)

    @staticmethod
    @torch.no_grad()
    def sample(out: HeadOutput, greedy: bool | torch.Tensor = False) -> SampledAction:
        """Draw an action (Gumbel-max for the categorical heads), or the greedy one: argmax and the means.

        ``greedy`` is True (every copy greedy), False (every copy drawn) or a ``[B]`` bool mask of the copies played
        greedily; the drawn copies of a mask consume the generator exactly as with ``greedy=False``.
        An action carries no gradient: the policy gradient flows through ``log_prob_and_entropy``."""
        if isinstance(greedy, torch.Tensor):
            argmax, drawn = PolicyHeads.sample(out, True), PolicyHeads.sample(out, False)
            mask = greedy.to(device=drawn.indices.device, dtype=torch.bool)
            return SampledAction(torch.where(mask.view(1, 1, -1), argmax.indices, drawn.indices),
                                 torch.where(mask.view(1, -1, 1), argmax.unit, drawn.unit),
                                 torch.where(mask.view(1, -1, 1), argmax.angle, drawn.angle))
        if greedy:
            indices = torch.stack([lg.argmax(dim=-1) for lg in out.logits])
            unit = out.concentration1 / (out.concentration1 + out.concentration0)
            angle = out.angle_mean
        else:
            indices = torch.stack([(lg - torch.empty_like(lg).exponential_().log()).argmax(dim=-1)
                                   for lg in out.logits])
            unit = out.beta().sample() if out.concentration1.shape[-1] else out.concentration1
            angle = out.angle_mean + out.angle_log_std.exp() * torch.randn_like(out.angle_mean)
        return SampledAction(indices, unit.clamp(UNIT_EPS, 1.0 - UNIT_EPS), angle)

    def log_prob_and_entropy(self, out: HeadOutput, action: SampledAction) -> tuple[torch.Tensor, torch.Tensor]:
        """``[J, B]`` log pi_j(a_j | h_j) of a taken action and ``[heads, J, B]`` each head's entropy
        (``space.head_names``; the policy's entropy H(pi_j(. | h_j)) is their sum).

        The log-probability is the sum over the independent heads. The Beta heads are scaled onto [-pi, pi]:
        log-density minus log range, entropy plus log range. The wrapped-Gaussian head uses its latent's
        log-density and entropy (0.5 log(2 pi e) + log sigma per element).
        """
        log_prob = torch.zeros_like(out.logits[0][..., 0])
        entropies = []
        for lg, idx in zip(out.logits, action.indices, strict=True):
            logp = torch.log_softmax(lg, dim=-1)
            log_prob = log_prob + logp.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
            entropies.append(-(logp.exp() * logp).sum(dim=-1))
        if self.space.beta_dim:
            beta = out.beta()
            log_prob = log_prob + (beta.log_prob(action.unit) - self.log_scale).sum(dim=-1)
            entropies.append((beta.entropy() + self.log_scale).sum(dim=-1))
        if self.space.angle_dim:
            z = (action.angle - out.angle_mean) * torch.exp(-out.angle_log_std)
            log_norm = out.angle_log_std + 0.5 * math.log(2.0 * math.pi)
            log_prob = log_prob - (0.5 * z.square() + log_norm).sum(dim=-1)
            entropies.append((log_norm + 0.5).sum(dim=-1).expand_as(log_prob))
        return log_prob, torch.stack(entropies)
