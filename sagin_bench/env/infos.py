"""The per-agent infos of the environment: numeric and of fixed shape, so libraries can stack them.

For each UAV j, from the M21 graph of the coming slot:

- ``neighbours``: ``[J]`` bool, True at i when i is within R_comm of j (never at j itself);
- ``hop_distances``: ``[J]`` float32 hop counts d_ji, 0 at j, ``J`` (``unreachable_hops``) where no path
  exists: no path between two of J UAVs is longer than J - 1 hops, so the sentinel is finite and exceeds every
  real distance (test ``hop_distances < J`` for a path; alpha ** J is not M23's alpha ** inf = 0);
- ``slot``: the index n of the coming slot, 0..N.
"""

from __future__ import annotations

import torch


def unreachable_hops(num_uavs: int) -> float:
    """The finite sentinel for 'no path' in ``hop_distances``: J."""
    return float(num_uavs)


def graph_infos(adj: torch.Tensor, hops: torch.Tensor) -> dict[str, torch.Tensor]:
    """``neighbours`` (bool) and ``hop_distances`` (float32, inf replaced by J), both ``[..., J, J]``.

    Args:
        adj: ``[..., J, J]`` M21 adjacency.
        hops: ``[..., J, J]`` hop distances, +inf where disconnected (``graph.hop_distances``).
    """
    sentinel = unreachable_hops(adj.shape[-1])
    finite = torch.where(torch.isinf(hops), torch.full_like(hops, sentinel), hops).to(torch.float32)
    return {"neighbours": adj.to(torch.bool), "hop_distances": finite}

