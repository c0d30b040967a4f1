"""Playing a method in the batched environment: collection of a rollout, its recomputation with gradients,
and the greedy episode that becomes a plan.

Collection runs without gradients and stores what the update needs; the update replays the same slots
once with gradients (one recurrent pass per slot, shared by actor and critic), so the acting and the
training beliefs are the same (the reference implementation's double pass is not repeated). BPTT spans the
rollout; the carry is detached between rollouts and zeroed at every episode start.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sagin_bench.env import BatchedEnv
from sagin_bench.env.graph import hop_distances
from sagin_bench.plan import Plan

from .heads import ActionSpace, SampledAction
from .methods import Carry, Method


def action_space(env: BatchedEnv) -> ActionSpace:
    """The action space of ``env``'s scenario in its RIS mode."""
    sc = env.scenario
    return ActionSpace(num_ma=sc.num_ma_positions, num_gts=sc.num_gts, phase_dim=env.phase_dim,
                       slot_min_s=sc.uavs.slot_min_s, slot_max_s=sc.uavs.slot_max_s,
                       periodic_phases=env.options.ris_mode == "full")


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
    """``[T, 4, J, B]`` discrete actions taken."""
    unit: torch.Tensor
    """``[T, J, B, beta_dim]`` Beta-headed actions taken, in the heads' unit coordinates."""
    angle: torch.Tensor
    """``[T, J, B, angle_dim]`` wrapped-Gaussian latent phases taken (rad, unwrapped)."""
    rewards: torch.Tensor
    """``[T, B, J]`` local rewards R_j[n] (M22, scaled)."""
    dones: torch.Tensor
    """``[T]`` bool, True where slot t is an episode's last (all copies run in lockstep)."""
    starts: torch.Tensor
    """``[T]`` bool, True where slot t is an episode's first (the carry is zeroed before it)."""
    carry: Carry
    """The carry before slot 0."""
    bootstrap: torch.Tensor
    """``[B, J]`` V_j(n_B) after the rollout (M24)."""


@dataclass
class Replay:
    """The rollout recomputed with gradients: ``[T, J, B]`` each."""

    log_prob: torch.Tensor
    entropy: torch.Tensor
    value: torch.Tensor


def _advance(policy: Method, obs: torch.Tensor, adj: torch.Tensor, carry: Carry,
             action: SampledAction | None, greedy: bool = False) -> tuple[SampledAction, Carry, torch.Tensor]:
    """One slot: belief update, action (given, or drawn), value; returns the action, new carry and ``[J, B]`` value."""
    out, h, c = policy.step(obs, adj, carry)
    if action is None:
        action = policy.actor.sample(out, greedy)
    onehot = action.onehot(policy.space)
    return action, Carry(h, c, out.fingerprint(), onehot), policy.value(h, adj, onehot)


class Collector:
    """Keeps B copies of the environment and the method's carry running across rollouts.

    Args:
        env: the batched environment (``record=False`` for training).
        policy: the method.
    """

    def __init__(self, env: BatchedEnv, policy: Method) -> None:
        self.env, self.policy = env, policy
        self.space = action_space(env)
        self.obs = env.reset()
        self.adj = env.graph()[0]
        self.carry = policy.initial_carry(env.num_envs, env.device)
        self.episode_reward = torch.zeros((), dtype=torch.float64)
        """Sum over the current episode's slots of the mean local reward (over copies and UAVs)."""
        self.finished: list[float] = []
        """Mean local reward (over slots, copies and UAVs) of each episode finished since the last ``collect``."""

    @torch.no_grad()
    def collect(self, steps: int) -> Rollout:
        """Play ``steps`` slots (resetting every copy when the episode ends) and bootstrap the last value."""
        env, policy = self.env, self.policy
        b, j = env.num_envs, env.num_uavs
        obs = torch.empty(steps, *self.obs.shape, dtype=self.obs.dtype, device=env.device)
        adj = torch.empty(steps, b, j, j, dtype=torch.bool, device=env.device)
        indices = torch.empty(steps, 4, j, b, dtype=torch.int64, device=env.device)
        unit = torch.empty(steps, j, b, self.space.beta_dim, dtype=self.obs.dtype, device=env.device)
        angle = torch.empty(steps, j, b, self.space.angle_dim, dtype=self.obs.dtype, device=env.device)
        rewards = torch.empty(steps, b, j, dtype=self.obs.dtype, device=env.device)
        dones = torch.zeros(steps, dtype=torch.bool)
        starts = torch.zeros(steps, dtype=torch.bool)
        carry0 = self.carry                               # zeroed already where slot 0 starts an episode
        self.finished = []
        for t in range(steps):
            starts[t] = env.slot_index == 0
            obs[t], adj[t] = self.obs, self.adj
            action, self.carry, _ = _advance(policy, self.obs, self.adj, self.carry, None)
            result = env.step(action.to_env(self.space))
            indices[t], unit[t], angle[t], rewards[t] = action.indices, action.unit, action.angle, result.reward
            self.obs, self.adj = result.obs, result.adjacency
            self.episode_reward += result.reward.mean().cpu()
            if result.done:
                dones[t] = True
                self.finished.append(float(self.episode_reward) / env.scenario.num_slots)
                self.episode_reward.zero_()
                self.obs = env.reset()
                self.adj = env.graph()[0]
                self.carry = policy.initial_carry(b, env.device)
        _, _, bootstrap = _advance(policy, self.obs, self.adj, self.carry, None)
        return Rollout(obs, adj, hop_distances(adj), indices, unit, angle, rewards, dones.to(env.device),
                       starts.to(env.device), carry0, bootstrap.transpose(0, 1))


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
            carry = policy.initial_carry(obs.shape[0], obs.device)
        out, h, c = policy.step(obs, adj, carry)
        action = SampledAction(idx, unit, angle)
        log_prob, entropy = policy.actor.log_prob_and_entropy(out, action)
        onehot = action.onehot(policy.space)
        values.append(policy.value(h, adj, onehot))
        carry = Carry(h, c, out.fingerprint(), onehot)
        log_probs.append(log_prob)
        entropies.append(entropy)
    return Replay(torch.stack(log_probs), torch.stack(entropies), torch.stack(values))


@torch.no_grad()
def greedy_episode(policy: Method, env: BatchedEnv) -> tuple[Plan, float]:
    """Play one whole episode greedily (argmax and the heads' means) in copy 0 of ``env`` (``record=True``).

    Execution is decentralised: each UAV's action depends only on its own observation and the messages
    of its M21 neighbours.

    Returns:
        The recorded plan of copy 0 and the episode's mean local reward (over slots and UAVs).
    """
    space = action_space(env)
    obs = env.reset()
    adj = env.graph()[0]
    carry = policy.initial_carry(env.num_envs, env.device)
    total = 0.0
    while not env.done:
        action, carry, _ = _advance(policy, obs, adj, carry, None, greedy=True)
        result = env.step(action.to_env(space))
        total += float(result.reward[0].mean())
        obs, adj = result.obs, result.adjacency
    return env.recorded_plan(0), total / env.scenario.num_slots
