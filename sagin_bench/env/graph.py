"""M21: the UAVs' communication graph, batched over leading dimensions."""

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
    dist = torch.cdist(positions_m, positions_m)
    eye = torch.eye(positions_m.shape[-2], dtype=torch.bool, device=positions_m.device)
    return (dist <= comm_radius_m) & ~eye
