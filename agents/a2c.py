"""The A2C update shared by the six methods: M24 returns, the actor and critic losses, one optimiser step.

For each UAV j, over the T slots and B copies of a rollout (the paper's losses, "Spatiotemporal RL"):

- target: Rhat_j[n], the bootstrapped spatiotemporal return of M24 (M23 rewards, gamma, alpha);
- advantage: Delta_j[n] = Rhat_j[n] - V_j(h_j[n], a_{N_j}[n]);
- actor loss: mean[-log pi_j(a_j[n] | h_j[n]) Delta_j[n]] - beta mean[H(pi_j(. | h_j[n]))] (the entropy is a
  bonus: the paper's "+ beta H" is written for a quantity to maximise);
- critic loss: mean[Delta_j[n]^2].

The UAVs' losses are summed (each UAV's parameters get its own loss, plus its neighbours' through the
beliefs it sent, Proposition 3). Total = actor + value_coef * critic; gradients are clipped to a global
norm; one Adam step with the actor's and the critic's learning rates as two parameter groups.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from sagin_bench.env.returns import spatially_discounted_rewards, spatiotemporal_returns

from .methods import Method
from .rollout import Rollout, replay


class NonFiniteLoss(RuntimeError):
    """A loss became NaN or infinite; the update was not applied."""


@dataclass(frozen=True)
class LossWeights:
    gamma: float
    alpha: float
    entropy_beta: float
    value_coef: float
    grad_clip: float


@dataclass(frozen=True)
class UpdateStats:
    """Diagnostics of one update, averaged over slots, copies and UAVs."""

    loss: float
    td_error: float
    """mean |R~_j[n] + gamma V_j[n+1] - V_j[n]|, R~ the M23 reward (the one-step TD residual)."""
    advantage_error: float
    """mean (Rhat_j[n] - V_j[n])^2 (the critic loss: error of the M24 advantage estimate)."""
    entropy: float
    grad_norm: float
    spatial_reward: float
    """mean M23 reward sum_i alpha^(d_ji) R_i (scaled): the per-slot reward the returns discount."""
    mean_degree: float
    """mean |N_j[n]| of the rollout's M21 graphs (how clustered the fleet flies)."""


def optimiser(policy: Method, lr_actor: float, lr_critic: float) -> torch.optim.Adam:
    """Adam with two groups: encoders, LSTM and actor heads at ``lr_actor``; the critic head at ``lr_critic``."""
    critic = list(policy.critic.parameters())
    ids = {id(p) for p in critic}
    actor = [p for p in policy.parameters() if id(p) not in ids]
    return torch.optim.Adam([{"params": actor, "lr": lr_actor}, {"params": critic, "lr": lr_critic}])


def consensus_weights(adj: torch.Tensor) -> torch.Tensor:
    """``[J, J]`` row-stochastic weights: C[j, i] = mean over the rollout's slots and copies of 1[i in V_j] / |V_j|.

    Args:
        adj: ``[T, B, J, J]`` boolean M21 graphs.
    """
    eye = torch.eye(adj.shape[-1], dtype=torch.bool, device=adj.device)
    closed = (adj | eye).to(torch.float32)
    return (closed / closed.sum(dim=-1, keepdim=True)).mean(dim=(0, 1))


def a2c_update(policy: Method, optim: torch.optim.Optimizer, rollout: Rollout, w: LossWeights,
               timings: dict[str, float] | None = None) -> UpdateStats:
    """Replay ``rollout`` with gradients, take one optimiser step, then the method's ``after_update`` hook.

    ``timings``, when given, gets the seconds of the phases added under ``forward``, ``backward`` and
    ``optimiser`` (the throughput benchmark's profile).

    Raises:
        NonFiniteLoss: the loss is NaN or infinite (parameters are left unchanged).
    """
    marks = [time.perf_counter()]
    rep = replay(policy, rollout)                                                       # [T, J, B]
    t, b = rollout.rewards.shape[:2]
    dones = rollout.dones.unsqueeze(-1).expand(t, b)
    returns = spatiotemporal_returns(rollout.rewards, rollout.hops, rollout.bootstrap, w.gamma, w.alpha,
                                     dones).transpose(1, 2)                             # M24 [T, J, B]
    advantage = returns - rep.value
    actor_loss = -(rep.log_prob * advantage.detach()).mean(dim=(0, 2)).sum()
    entropy = rep.entropy.mean(dim=(0, 2)).sum()
    critic_loss = advantage.square().mean(dim=(0, 2)).sum()
    loss = actor_loss - w.entropy_beta * entropy + w.value_coef * critic_loss
    if not torch.isfinite(loss):
        raise NonFiniteLoss(f"loss is {float(loss.detach())} (actor {float(actor_loss.detach())}, "
                            f"critic {float(critic_loss.detach())})")
    marks.append(time.perf_counter())
    optim.zero_grad(set_to_none=True)
    loss.backward()
    marks.append(time.perf_counter())
    grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), w.grad_clip)
    optim.step()
    policy.after_update(consensus_weights(rollout.adj))
    marks.append(time.perf_counter())
    if timings is not None:
        for phase, begin, end in zip(("forward", "backward", "optimiser"), marks, marks[1:], strict=False):
            timings[phase] = timings.get(phase, 0.0) + end - begin
    with torch.no_grad():
        reward = spatially_discounted_rewards(rollout.rewards, rollout.hops, w.alpha).transpose(1, 2)   # M23
        value = rep.value.detach()
        following = torch.cat((value[1:], rollout.bootstrap.transpose(0, 1).unsqueeze(0)))
        following = torch.where(rollout.dones.view(t, 1, 1), torch.zeros_like(following), following)
        td = reward + w.gamma * following - value
    j = policy.num_uavs
    return UpdateStats(loss=float(loss.detach()), td_error=float(td.abs().mean()),
                       advantage_error=float(critic_loss.detach()) / j, entropy=float(entropy.detach()) / j,
                       grad_norm=float(grad_norm), spatial_reward=float(reward.mean()),
                       mean_degree=float(rollout.adj.sum(dim=-1, dtype=torch.float32).mean()))
