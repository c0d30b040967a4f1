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
    dist = torch.cdist(positions_m, positions_m, compute_mode="donot_use_mm_for_euclid_dist")   # exact
    eye = torch.eye(positions_m.shape[-2], dtype=torch.bool, device=positions_m.device)
    return (dist <= comm_radius_m) & ~eye


def hop_distances(adj: torch.Tensor) -> torch.Tensor:
    """M21: hop distance d_ji between every pair, +inf where no path exists, 0 on the diagonal.

    Floyd-Warshall: after relaxing through intermediate nodes 0..k every entry is the shortest path
    that uses only those nodes. Each of the J relaxations is one batched min-plus update over all
    copies and pairs; the loop runs over the recursion's intermediate node, never per copy or pair.

    Args:
        adj: ``[..., J, J]`` boolean adjacency (symmetric).

    Returns:
        ``[..., J, J]`` float32 hop distances.
    """
    j = adj.shape[-1]
    eye = torch.eye(j, dtype=torch.bool, device=adj.device)
    hops = torch.full(adj.shape, float("inf"), device=adj.device)
    hops.masked_fill_(adj, 1.0)
    hops.masked_fill_(eye, 0.0)
    hops = hops.movedim((-2, -1), (0, 1)).contiguous()    # [J, J, ...]: the copies are the fast axis
    for k in range(j):
        torch.minimum(hops, hops[:, k:k + 1] + hops[k:k + 1, :], out=hops)   # row and column k stay fixed
    return hops.movedim((0, 1), (-2, -1)).contiguous()
