"""M8: the movable antenna (MA) on each UAV, a set of Q discrete offsets from the UAV centre."""

from __future__ import annotations

import numpy as np
import torch


def ma_offsets_grid_m(points_per_side: int, spacing_m: float) -> np.ndarray:
    """M8 default layout: a square grid of offsets {-D, 0, +D}^2 (for 3 points per side), spacing D.

    Indexed row-major, x fastest: q = points_per_side * iy + ix, starting from (-D, -D) for 3 per side.
    One point per side gives the fixed antenna at the centre.

    Args:
        points_per_side: number of positions along each axis (Q = points_per_side^2), >= 1.
        spacing_m: spacing D between neighbouring positions, metres.

    Returns:
        ``[Q, 2]`` offsets (dx, dy) in metres.
    """
    half = (points_per_side - 1) / 2.0
    axis = (np.arange(points_per_side) - half) * spacing_m
    iy, ix = np.meshgrid(np.arange(points_per_side), np.arange(points_per_side), indexing="ij")
    return np.stack([axis[ix.ravel()], axis[iy.ravel()]], axis=-1)


def antenna_positions_m(centres_m: torch.Tensor, offsets_m: torch.Tensor, ma_index: torch.Tensor) -> torch.Tensor:
    """M8: antenna position a_j = q_j + (dx_q, dy_q, 0) for the chosen MA position q.

    Args:
        centres_m: ``[..., 3]`` UAV centres, metres.
        offsets_m: ``[Q, 2]`` MA offsets, metres.
        ma_index: ``[...]`` integer MA position per UAV, in 0..Q-1.

    Returns:
        ``[..., 3]`` antenna positions, metres.
    """
    dxy = offsets_m[ma_index]
    return torch.cat([centres_m[..., :2] + dxy, centres_m[..., 2:]], dim=-1)
