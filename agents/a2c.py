"""The A2C update shared by the six methods: M24 returns (or GAE), the actor and critic losses, one optimiser step.

For each UAV j, over the T slots and B copies of a rollout (the paper's losses, "Spatiotemporal RL"):

- target: Rhat_j[n], the bootstrapped spatiotemporal return of M24 (M23 rewards, gamma, alpha); with
  ``gae_lambda`` < 1 the lambda-return of the same M23 rewards (GAE, lambda = 1 is exactly M24);
- advantage: Delta_j[n] = Rhat_j[n] - V_j[n] (V as collected), normalised per UAV over the rollout's slots and
  copies when ``normalise_advantage`` (mean 0, standard deviation 1);
- actor loss: mean[-log pi_j(a_j[n] | h_j[n]) Delta_j[n]] - beta mean[sum over heads H(pi_j^head)] (the entropy is a
  bonus: the paper's "+ beta H" is written for a quantity to maximise);
- critic loss: mean[((Rhat_j[n] - V_j[n]) / sigma_j)^2], sigma_j the PopArt scale of UAV j's targets
  (``update_value_statistics``): the critic fits returns of O(1) whatever the reward's units.

The UAVs' losses are summed (each UAV's parameters get its own loss, plus its neighbours' through the
beliefs it sent, Proposition 3). Total = actor + value_coef * critic; gradients are clipped to a global
norm; one Adam step with the actor's and the critic's learning rates as two parameter groups.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from sagin_bench.env.returns import spatially_discounted_rewards

from .methods import Method
from .rollout import Rollout, replay

POPART_SIGMA_MIN = 1e-4
"""Floor of the PopArt scale (a constant target would otherwise divide by zero)."""


class NonFiniteLoss(RuntimeError):
    """A loss became NaN or infinite; the update was not applied."""


@dataclass(frozen=True)
class LossWeights:
    gamma: float
    alpha: float
    entropy_beta: float
    value_coef: float
    grad_clip: float
    gae_lambda: float = 1.0
    """lambda of the targets; 1 gives M24's bootstrapped returns."""
    normalise_advantage: bool = True
    popart_rate: float = 0.01
    """Step of the PopArt statistics' moving average (the first updates average exactly: 1, 1/2, 1/3, ...)."""
    grad_ratio: bool = False
    """Also measure the critic's and the actor's gradient norms on the shared layers (two extra backward passes)."""


@dataclass(frozen=True)
class UpdateStats:
    """Diagnostics of one update, averaged over slots, copies and UAVs."""

    loss: float
    td_error: float
    """mean |R~_j[n] + gamma V_j[n+1] - V_j[n]|, R~ the M23 reward (the one-step TD residual)."""
    advantage_error: float
    """mean (Rhat_j[n] - V_j[n])^2 (the critic loss: error of the M24 advantage estimate)."""
    entropy: float
    head_entropy: dict[str, float]
    """mean entropy of each head (``ActionSpace.head_names``)."""
    explained_variance: float
    """mean over UAVs of 1 - Var(Rhat_j - V_j) / Var(Rhat_j) over the rollout (V as collected, before the update)."""
    grad_ratio: float
    """|grad of value_coef * critic loss| / |grad of actor loss| on the shared layers (NaN when not measured)."""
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


def lambda_returns(rewards: torch.Tensor, values: torch.Tensor, bootstrap: torch.Tensor, dones: torch.Tensor,
                   gamma: float, lam: float) -> torch.Tensor:
    """GAE(lambda) targets A_j[n] + V_j[n], ``[T, J, B]`` (lambda = 1: the bootstrapped returns of M24).

    delta[n] = r[n] + gamma V[n+1] - V[n] (V[n+1] = 0 after an episode's last slot, the bootstrap after the
    rollout's), A[n] = delta[n] + gamma lambda A[n+1] (restarted at episode ends).

    Args:
        rewards: ``[T, J, B]`` M23 rewards.
        values: ``[T, J, B]`` V_j[n].
        bootstrap: ``[J, B]`` V_j(n_B).
        dones: ``[T]`` bool, True where slot n ends an episode.
    """
    out = torch.empty_like(values)
    following, running = bootstrap, torch.zeros_like(bootstrap)
    ends = dones.tolist()
    for n in range(values.shape[0] - 1, -1, -1):
        if ends[n]:
            following, running = torch.zeros_like(following), torch.zeros_like(running)
        running = rewards[n] + gamma * following - values[n] + gamma * lam * running
        out[n] = running + values[n]
        following = values[n]
    return out


@torch.no_grad()
def update_value_statistics(policy: Method, targets: torch.Tensor, rate: float) -> None:
    """PopArt (van Hasselt et al. 2016): move each UAV's target mean mu_j and second moment toward the batch's,
    then rescale the critic head so every V_j is unchanged (W <- W sigma / sigma', b <- (sigma b + mu - mu') / sigma').

    The k-th call (k = ``policy.value_updates`` + 1) uses the step max(rate, 1 / k): the first calls average exactly.

    Args:
        targets: ``[T, J, B]`` this rollout's targets.
    """
    step = max(rate, 1.0 / (float(policy.value_updates) + 1.0))
    mean, std = policy.value_mean, policy.value_std                          # [J, 1], or [1, 1] for all UAVs
    over = (0, 2) if mean.shape[0] > 1 else (0, 1, 2)
    second = std.square() + mean.square()
    new_mean = (1 - step) * mean + step * targets.mean(dim=over).reshape(-1, 1)
    new_second = (1 - step) * second + step * targets.square().mean(dim=over).reshape(-1, 1)
    new_std = (new_second - new_mean.square()).clamp_min(POPART_SIGMA_MIN ** 2).sqrt()
    head = policy.critic
    head.weight.mul_((std / new_std).unsqueeze(-1))
    head.bias.copy_((std.unsqueeze(-1) * head.bias + (mean - new_mean).unsqueeze(-1)) / new_std.unsqueeze(-1))
    policy.value_mean.copy_(new_mean)
    policy.value_std.copy_(new_std)
    policy.value_updates += 1


def _shared_parameters(policy: Method) -> list[torch.nn.Parameter]:
    """Parameters that actor and critic share (encoders and LSTM)."""
    own = {id(p) for p in (*policy.actor.parameters(), *policy.critic.parameters())}
    return [p for p in policy.parameters() if id(p) not in own]


def _grad_norm(loss: torch.Tensor, params: list[torch.nn.Parameter]) -> float:
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return float(torch.sqrt(sum((g.square().sum() for g in grads if g is not None), torch.zeros(()))))


def explained_variance(targets: torch.Tensor, values: torch.Tensor) -> float:
    """Mean over UAVs of 1 - Var(targets - values) / Var(targets) (``[T, J, B]`` each; UAVs with constant targets
    are left out)."""
    var = targets.var(dim=(0, 2))
    resid = (targets - values).var(dim=(0, 2))
    keep = var > 0
    return float((1.0 - resid[keep] / var[keep]).mean()) if bool(keep.any()) else float("nan")


def a2c_update(policy: Method, optim: torch.optim.Optimizer, rollout: Rollout, w: LossWeights,
               timings: dict[str, float] | None = None) -> UpdateStats:
    """Replay ``rollout`` with gradients, take one optimiser step, then the method's ``after_update`` hook.

    ``timings``, when given, gets the seconds of the phases added under ``forward``, ``backward`` and
    ``optimiser`` (the throughput benchmark's profile).

    Raises:
        NonFiniteLoss: the loss is NaN or infinite (parameters are left unchanged).
    """
    marks = [time.perf_counter()]
    t = rollout.rewards.shape[0]
    reward = spatially_discounted_rewards(rollout.rewards, rollout.hops, w.alpha).transpose(1, 2)   # M23 [T, J, B]
    targets = lambda_returns(reward, rollout.values, rollout.bootstrap, rollout.dones, w.gamma, w.gae_lambda)
    advantage = targets - rollout.values
    ev = explained_variance(targets, rollout.values)
    if w.normalise_advantage:
        advantage = (advantage - advantage.mean(dim=(0, 2), keepdim=True)) / (
            advantage.std(dim=(0, 2), keepdim=True) + 1e-8)
    update_value_statistics(policy, targets, w.popart_rate)
    rep = replay(policy, rollout)                                                       # [T, J, B]
    actor_loss = -(rep.log_prob * advantage).mean(dim=(0, 2)).sum()
    head_entropy = rep.entropy.mean(dim=(0, 3))                                         # [heads, J]
    entropy = head_entropy.sum()
    critic_loss = ((targets - rep.value) / policy.value_std).square().mean(dim=(0, 2)).sum()
    loss = actor_loss - w.entropy_beta * entropy + w.value_coef * critic_loss
    if not torch.isfinite(loss):
        raise NonFiniteLoss(f"loss is {float(loss.detach())} (actor {float(actor_loss.detach())}, "
                            f"critic {float(critic_loss.detach())})")
    ratio = float("nan")
    if w.grad_ratio:
        shared = _shared_parameters(policy)
        ratio = _grad_norm(w.value_coef * critic_loss, shared) / max(
            _grad_norm(actor_loss - w.entropy_beta * entropy, shared), 1e-30)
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
        value = rollout.values
        following = torch.cat((value[1:], rollout.bootstrap.unsqueeze(0)))
        following = torch.where(rollout.dones.view(t, 1, 1), torch.zeros_like(following), following)
        td = reward + w.gamma * following - value
    j = rollout.values.shape[1]
    heads = head_entropy.detach().mean(dim=1).tolist()
    return UpdateStats(loss=float(loss.detach()), td_error=float(td.abs().mean()),
                       advantage_error=float((targets - value).square().mean()), entropy=float(entropy.detach()) / j,
                       head_entropy=dict(zip(policy.space.head_names, heads, strict=True)), explained_variance=ev,
                       grad_ratio=ratio, grad_norm=float(grad_norm), spatial_reward=float(reward.mean()),
                       mean_degree=float(rollout.adj.sum(dim=-1, dtype=torch.float32).mean()))
