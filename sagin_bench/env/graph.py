"""M21: the UAVs' communication graph and its hop distances, batched over leading dimensions."""

from __future__ import annotations

import torch


def adjacency(positions_m: torch.Tensor, comm_radius_m: float) -> torch.Tensor:
    """M21: i and j are neighbours when ||q_i - q_j|| <= R_comm (3-D, metres); no self-loops.

    Args:
        positions_m: ``[..., J, 3]`` UAV centres at the start of the slot, q[n-1], metres.
        comm_radius_m: R_comm, metres.

    Returns:
        ``[..., J, J]`` boolean adjacency, symmetric, False on the diagonal.
    """
    diff = positions_m.unsqueeze(-2) - positions_m.unsqueeze(-3)
    dist = torch.linalg.vector_norm(diff, dim=-1)
    eye = torch.eye(positions_m.shape[-2], dtype=torch.bool, device=positions_m.device)
    return (dist <= comm_radius_m) & ~eye


def hop_distances(adj: torch.Tensor) -> torch.Tensor:
    """M21: hop distance d_ji between every pair, +inf where no path exists, 0 on the diagonal.

    Breadth-first search for all sources at once: after h rounds of a boolean matrix product the
    reachable set is every node within h hops, so h runs over path lengths (at most J - 1), not nodes.

    Args:
        adj: ``[..., J, J]`` boolean adjacency (symmetric).

    Returns:
        ``[..., J, J]`` float32 hop distances.
    """
    j = adj.shape[-1]
    eye = torch.eye(j, dtype=torch.bool, device=adj.device)
    reached = eye.expand_as(adj).clone()
    hops = torch.full(adj.shape, float("inf"), device=adj.device)
    hops.masked_fill_(reached, 0.0)
    step = adj.to(torch.float32)
    for h in range(1, j):
        grown = reached | (torch.matmul(reached.to(torch.float32), step) > 0)
        new = grown & ~reached
        if not bool(new.any()):
            break
        hops.masked_fill_(new, float(h))
        reached = grown
    return hops
