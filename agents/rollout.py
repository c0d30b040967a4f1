"""Playing a method in the batched environment: collection of a rollout, its recomputation with gradients,
and the greedy episode that becomes a plan.

Collection runs without gradients and stores what the update needs; the update replays the same slots
once with gradients (one recurrent pass per slot, shared by actor and critic), so the acting and the
training beliefs are the same (the reference implementation's double pass is not repeated). BPTT spans the
rollout; the carry is detached between rollouts and zeroed at every episode start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from sagin_bench.env import BatchedEnv
from sagin_bench.env.graph import hop_distances
from sagin_bench.plan import Plan

from .heads import ActionSpace, SampledAction
from .lagrangian import BONUS_CREDITS, DemandMultipliers, PacedMultipliers, credit_voters
from .methods import Carry, Method
from .tokens import policy_observation


def action_space(env: BatchedEnv, mask_votes: bool = False, slot_choices: int = 4,
                 gt_heads: bool = False, size_free: bool = False) -> ActionSpace:
    """The action space of ``env``'s scenario in its RIS mode (vote masking, GT-scored heads and size-free policies
    need the extended observation)."""
    sc = env.scenario
    extended = env.options.observation == "extended"
    if size_free and not (extended and gt_heads):
        raise ValueError("a size-free policy needs the extended observation and GT-scored heads")
    return ActionSpace(num_ma=sc.num_ma_positions, num_gts=sc.num_gts, phase_dim=env.phase_dim,
                       slot_min_s=sc.uavs.slot_min_s, slot_max_s=sc.uavs.slot_max_s,
                       periodic_phases=env.options.ris_mode == "full", slot_choices=slot_choices,
                       mask_votes=mask_votes and extended, gt_heads=gt_heads and extended,
                       grid_span=(max(sc.grid.nx - 1, 1), max(sc.grid.ny - 1, 1)) if gt_heads and extended else (1, 1),
                       size_free=size_free)


@dataclass
class Rollout:
    """T slots of B copies (J UAVs) played by one method."""

    obs: torch.Tensor
    """``[T, B, J, D]`` observations S[n]."""
    adj: torch.Tensor
    """``[T, B, J, J]`` M21 graph of each slot (messages and the critic's neighbours)."""
    hops: torch.Tensor
    """``[T, B, J, J]`` its hop distances (M23, M24)."""
    indices: torch.Tensor
    """``[T, 5, J, B]`` discrete actions taken."""
    unit: torch.Tensor
    """``[T, J, B, beta_dim]`` Beta-headed actions taken, in the heads' unit coordinates."""
    angle: torch.Tensor
    """``[T, J, B, angle_dim]`` wrapped-Gaussian latent phases taken (rad, unwrapped)."""
    rewards: torch.Tensor
    """``[T, B, J]`` local rewards R'_j[n] trained on: M22 (scaled) plus the C2 multipliers' demand term."""
    dones: torch.Tensor
    """``[T]`` bool, True where slot t is an episode's last (all copies run in lockstep)."""
    starts: torch.Tensor
    """``[T]`` bool, True where slot t is an episode's first (the carry is zeroed before it)."""
    carry: Carry
    """The carry before slot 0."""
    values: torch.Tensor
    """``[T, J, B]`` V_j[n] as collected (the replay recomputes the same numbers with gradients)."""
    bootstrap: torch.Tensor
    """``[J, B]`` V_j(n_B) after the rollout (M24)."""


@dataclass(frozen=True)
class EpisodeStats:
    """One finished episode of the training copies (means over copies)."""

    mean_reward: float
    """mean local M22 reward (scaled) over slots, copies and UAVs."""
    lagrangian: float
    """per-UAV Lagrangian: sum over slots of the mean M22 reward minus sum_k lambda_k (1 - min(b_k, D_k) / D_k)."""
    c2_satisfied_fraction: float
    """share of (copy, GT) pairs whose demand was met."""
    violation: torch.Tensor
    """``[K]`` the dual step's mean clip(1 - b_k / D_k, -1, 1) (paced multipliers: the mean shortfall)."""
    multipliers: torch.Tensor
    """The multipliers at the episode's end (``[K]``, ``[1]`` or, paced, ``[B, K]``; empty without)."""


@dataclass
class Replay:
    """The rollout recomputed with gradients."""

    log_prob: torch.Tensor
    """``[T, J, B]``."""
    entropy: torch.Tensor
    """``[T, heads, J, B]`` each head's entropy (``ActionSpace.head_names``)."""
    value: torch.Tensor
    """``[T, J, B]``."""


def _advance(policy: Method, obs: torch.Tensor, adj: torch.Tensor, carry: Carry,
             action: SampledAction | None,
             greedy: bool | torch.Tensor = False) -> tuple[SampledAction, Carry, torch.Tensor]:
    """One slot: belief update, action (given, or drawn), value; returns the action, new carry and ``[J, B]`` value."""
    out, h, c = policy.step(obs, adj, carry)
    if action is None:
        action = policy.actor.sample(out, greedy)
    onehot = action.onehot(policy.space)
    return action, Carry(h, c, out.fingerprint(), onehot), policy.value(h, adj, onehot, obs)


def demand_bits(env: BatchedEnv) -> torch.Tensor:
    """``[K]`` the demands D_k (bits, float64) of the instance ``env`` plays."""
    return torch.as_tensor(env.scenario.gts.demand_bits, dtype=torch.float64)


class Collector:
    """Keeps B copies of the environment and the method's carry running across rollouts.

    Args:
        env: the batched environment (``record=False`` for training).
        policy: the method.
        multipliers: the C2 multipliers (None: train on M22 alone).
        next_env: builds the environment of the next episode from its index (fresh training instances); None
            plays ``env`` again.
        credit: who is paid the multipliers' demand term (``lagrangian.BONUS_CREDITS``).
    """

    def __init__(self, env: BatchedEnv, policy: Method,
                 multipliers: DemandMultipliers | PacedMultipliers | None = None,
                 next_env: Callable[[int], BatchedEnv] | None = None, credit: str = "fleet") -> None:
        if credit not in BONUS_CREDITS:
            raise ValueError(f"Collector: credit must be one of {', '.join(BONUS_CREDITS)} (got {credit!r})")
        self.env, self.policy, self.multipliers, self.next_env = env, policy, multipliers, next_env
        self.credit = credit
        self.paced = multipliers if isinstance(multipliers, PacedMultipliers) else None
        self.space = policy.space
        self._start_episode()
        self.episode_index = 0
        """Episodes started so far minus one (the current episode's index)."""
        self.episode_reward = torch.zeros((), dtype=torch.float64)
        """Sum over the current episode's slots of the mean local M22 reward (over copies and UAVs)."""
        self.finished: list[EpisodeStats] = []
        """The episodes finished since the last ``collect``."""

    def _start_episode(self) -> None:
        """Reset the copies, the carry and (paced) the multipliers: a new episode of ``self.env``'s instance."""
        env = self.env
        raw = env.reset()
        self.adj = env.graph()[0]
        if self.paced is not None:
            self.paced.start(demand_bits(env).to(env.device), env.num_envs, env.scenario.num_slots)
        self.obs = self._observe(raw)
        self.carry = self.policy.initial_carry(env.num_envs, env.device, env.num_uavs)

    def _observe(self, raw: torch.Tensor) -> torch.Tensor:
        """The policy's observation of the environment's ``raw`` one (``agents.tokens``)."""
        features = self.paced.features() if self.paced is not None else None
        return policy_observation(self.env, raw, self.policy.layout, features)

    def _finish_episode(self) -> None:
        env, m = self.env, self.multipliers
        bits = env.bits_per_gt
        demand = demand_bits(env).to(bits.device)
        met = (bits >= demand).to(torch.float64).mean()
        penalty = float(m.penalty(bits).mean()) if m else 0.0
        if m is None:
            violation = torch.zeros(demand.numel(), dtype=torch.float64)
        else:
            violation = m.violation(bits) if self.paced is not None else m.update(bits)
        lam = m.values.clone() if m else torch.zeros(0, dtype=torch.float64)
        self.finished.append(EpisodeStats(float(self.episode_reward) / env.scenario.num_slots,
                                          float(self.episode_reward) - penalty, float(met), violation, lam))
        self.episode_reward.zero_()
        self.episode_index += 1
        if self.next_env is not None:
            self.switch_to(self.next_env(self.episode_index))

    def switch_to(self, env: BatchedEnv) -> None:
        """Play ``env`` (another instance's copies) from its next episode on; the multipliers follow its demands."""
        self.env = env
        if self.multipliers is not None and self.paced is None:     # paced ones restart with each episode
            self.multipliers.set_demand(demand_bits(env))

    @torch.no_grad()
    def collect(self, steps: int) -> Rollout:
        """Play ``steps`` slots (resetting every copy when the episode ends) and bootstrap the last value."""
        env, policy, m = self.env, self.policy, self.multipliers
        b, j = env.num_envs, env.num_uavs
        obs = torch.empty(steps, *self.obs.shape, dtype=self.obs.dtype, device=env.device)
        adj = torch.empty(steps, b, j, j, dtype=torch.bool, device=env.device)
        indices = torch.empty(steps, 5, j, b, dtype=torch.int64, device=env.device)
        unit = torch.empty(steps, j, b, self.space.beta_dim, dtype=self.obs.dtype, device=env.device)
        angle = torch.empty(steps, j, b, self.space.angle_dim, dtype=self.obs.dtype, device=env.device)
        rewards = torch.empty(steps, b, j, dtype=self.obs.dtype, device=env.device)
        values = torch.empty(steps, j, b, dtype=self.obs.dtype, device=env.device)
        dones = torch.zeros(steps, dtype=torch.bool)
        starts = torch.zeros(steps, dtype=torch.bool)
        carry0 = self.carry                               # zeroed already where slot 0 starts an episode
        self.finished = []
        for t in range(steps):
            starts[t] = env.slot_index == 0
            obs[t], adj[t] = self.obs, self.adj
            action, self.carry, values[t] = _advance(policy, self.obs, self.adj, self.carry, None)
            before = env.bits_per_gt.clone() if m else None
            result = env.step(action.to_env(self.space))
            indices[t], unit[t], angle[t] = action.indices, action.unit, action.angle
            rewards[t] = result.reward
            if m and self.credit == "voters":
                rewards[t] += credit_voters(m.gain(before, env.bits_per_gt), action.indices[3].T).to(rewards.dtype)
            elif m:
                rewards[t] += m.bonus(before, env.bits_per_gt).to(rewards.dtype).unsqueeze(-1)
            if self.paced is not None:
                self.paced.after_slot(env.slot_index, env.bits_per_gt)
            self.obs, self.adj = self._observe(result.obs), result.adjacency
            self.episode_reward += result.reward.mean().cpu()
            if result.done:
                dones[t] = True
                self._finish_episode()
                self._start_episode()
                env = self.env
        _, _, bootstrap = _advance(policy, self.obs, self.adj, self.carry, None)
        if bootstrap.shape != values.shape[1:]:     # a mix's member of another size starts after the last slot,
            bootstrap = torch.zeros_like(values[0])  # which ends an episode: its bootstrap is never read
        return Rollout(obs, adj, hop_distances(adj), indices, unit, angle, rewards, dones.to(env.device),
                       starts.to(env.device), carry0, values, bootstrap)


def replay(policy: Method, rollout: Rollout) -> Replay:
    """Recompute the rollout's beliefs, log-probabilities, entropies and values with gradients.

    Neighbour beliefs enter each slot's input undetached, so a UAV's loss reaches the weights of every
    UAV whose messages reached it within the rollout (Proposition 3); fingerprints stay detached.
    """
    carry = rollout.carry
    log_probs, entropies, values = [], [], []
    starts = rollout.starts.tolist()
    for t, (obs, adj, idx, unit, angle) in enumerate(zip(rollout.obs.unbind(), rollout.adj.unbind(),
                                                         rollout.indices.unbind(), rollout.unit.unbind(),
                                                         rollout.angle.unbind(), strict=True)):
        if starts[t] and t > 0:
            carry = policy.initial_carry(obs.shape[0], obs.device, obs.shape[1])
        out, h, c = policy.step(obs, adj, carry)
        action = SampledAction(idx, unit, angle)
        log_prob, entropy = policy.actor.log_prob_and_entropy(out, action)
        onehot = action.onehot(policy.space)
        values.append(policy.value(h, adj, onehot, obs))
        carry = Carry(h, c, out.fingerprint(), onehot)
        log_probs.append(log_prob)
        entropies.append(entropy)
    return Replay(torch.stack(log_probs), torch.stack(entropies), torch.stack(values))


def start_playing(policy: Method, env: BatchedEnv) -> tuple[PacedMultipliers | None,
                                                           Callable[[torch.Tensor], torch.Tensor],
                                                           torch.Tensor, torch.Tensor, Carry]:
    """Reset ``env`` for ``policy`` to play an episode: the paced multipliers (started; None unless ``policy.dual``),
    the map of the environment's observations to the policy's, the first observation, the M21 graph and the zero
    carry."""
    paced = PacedMultipliers(*policy.dual) if policy.dual else None
    raw = env.reset()
    if paced is not None:
        paced.start(demand_bits(env).to(env.device), env.num_envs, env.scenario.num_slots)

    def observe(raw: torch.Tensor) -> torch.Tensor:
        return policy_observation(env, raw, policy.layout, paced.features() if paced is not None else None)

    return paced, observe, observe(raw), env.graph()[0], policy.initial_carry(env.num_envs, env.device, env.num_uavs)


@torch.no_grad()
def play_copies(policy: Method, env: BatchedEnv, greedy: bool | torch.Tensor = True) -> tuple[list[Plan],
                                                                                             torch.Tensor]:
    """Play one whole episode in every copy of ``env`` (``record=True``): greedily (argmax and the Beta / Gaussian
    means), drawn from the policy with torch's global generator (seed it first), or a ``[B]`` bool mask of the
    copies played greedily (the rest drawn).

    Execution is decentralised: each UAV's action depends only on its own observation and the messages
    of its M21 neighbours; a state-augmented policy (``policy.dual``) reads the GTs' paced multipliers, whose dual
    dynamics run here as in training (``PacedMultipliers``).

    Returns:
        The recorded plan of each copy and ``[B]`` each copy's mean local reward (over slots and UAVs, float64).
    """
    space = policy.space
    paced, observe, obs, adj, carry = start_playing(policy, env)
    total = torch.zeros(env.num_envs, dtype=torch.float64)
    while not env.done:
        action, carry, _ = _advance(policy, obs, adj, carry, None, greedy=greedy)
        result = env.step(action.to_env(space))
        if paced is not None:
            paced.after_slot(env.slot_index, env.bits_per_gt)
        total += result.reward.mean(dim=-1).double().cpu()
        obs, adj = observe(result.obs), result.adjacency
    return [env.recorded_plan(b) for b in range(env.num_envs)], total / env.scenario.num_slots


def play_episode(policy: Method, env: BatchedEnv, greedy: bool = True) -> tuple[Plan, float]:
    """``play_copies`` for copy 0 of ``env`` (every copy plays alike): its recorded plan and mean local reward."""
    plans, rewards = play_copies(policy, env, greedy)
    return plans[0], float(rewards[0])
