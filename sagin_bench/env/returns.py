"""M23 spatially discounted rewards and M24 bootstrapped spatiotemporal returns."""

from __future__ import annotations

import torch


def spatial_weights(hops: torch.Tensor, alpha: float) -> torch.Tensor:
    """alpha^(d_ji) with alpha^inf = 0 for alpha < 1 and every weight 1 for alpha = 1 (M23).

    Args:
        hops: ``[..., J, J]`` hop distances (M21), +inf where disconnected.
        alpha: spatial discount in [0, 1].

    Returns:
        ``[..., J, J]`` weights w[j, i] = alpha^(d_ji).
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    if alpha == 1.0:
        return torch.ones_like(hops)
    return torch.pow(torch.tensor(alpha, dtype=hops.dtype, device=hops.device), hops)


def spatially_discounted_rewards(rewards: torch.Tensor, hops: torch.Tensor, alpha: float) -> torch.Tensor:
    """M23: sum_i alpha^(d_ji) R_i for every UAV j.

    Args:
        rewards: ``[..., J]`` local rewards R_i (M22).
        hops: ``[..., J, J]`` hop distances of the same slot.
        alpha: spatial discount in [0, 1].

    Returns:
        ``[..., J]`` discounted rewards.
    """
    weights = spatial_weights(hops, alpha).to(rewards.dtype)
    return torch.matmul(weights, rewards.unsqueeze(-1)).squeeze(-1)


def spatiotemporal_returns(rewards: torch.Tensor, hops: torch.Tensor, bootstrap: torch.Tensor, gamma: float,
                           alpha: float, dones: torch.Tensor | None = None) -> torch.Tensor:
    """M24: Rhat_j[n] = sum_{m=n}^{n_B-1} gamma^(m-n) sum_i alpha^(d_ji[m]) R_i[m] + gamma^(n_B-n) V_j(n_B).

    A rollout of T slots ending at n_B is bootstrapped with V_j(n_B); where ``dones[m]`` marks the last
    slot of an episode, the return restarts there (no bootstrap across episodes).

    Args:
        rewards: ``[T, ..., J]`` local rewards R_i[m].
        hops: ``[T, ..., J, J]`` hop distances d_ji[m] of each slot.
        bootstrap: ``[..., J]`` value estimates V_j(n_B) after the rollout.
        gamma: temporal discount in [0, 1].
        alpha: spatial discount in [0, 1].
        dones: optional ``[T, ...]`` boolean, True where slot m ends its episode.

    Returns:
        ``[T, ..., J]`` returns.
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    discounted = spatially_discounted_rewards(rewards, hops, alpha)
    out = torch.empty_like(discounted)
    running = bootstrap.to(discounted.dtype)
    for m in range(rewards.shape[0] - 1, -1, -1):
        if dones is not None:
            running = torch.where(dones[m].unsqueeze(-1), torch.zeros_like(running), running)
        running = discounted[m] + gamma * running
        out[m] = running
    return out
