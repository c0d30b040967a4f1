"""Grid kinematics of the discrete model: M1 grid, M2 height levels, M3 moves, M4 slot duration, M5 speeds.

All functions are batched over arbitrary leading dimensions ``...`` (environments, slots, UAVs)
and take torch tensors. Cells and levels are integer tensors; positions are metres.
"""

from __future__ import annotations

import torch

from .geometry import norm

HOR_MOVES: tuple[str, ...] = ("north", "south", "east", "west", "hover")
"""Horizontal action names (M3), in action-index order."""
HOR_DELTAS_CELLS: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (1, 0), (-1, 0), (0, 0))
"""Cell step (d_ix, d_iy) of each horizontal action; north is +y, east is +x."""
VER_MOVES: tuple[str, ...] = ("ascend", "descend", "stay")
"""Vertical action names (M3), in action-index order."""
VER_DELTAS_LEVELS: tuple[int, ...] = (1, -1, 0)
"""Level step of each vertical action."""


def uav_positions_m(cells: torch.Tensor, levels: torch.Tensor, cell_m: float, level_m: float,
                    dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """M1 + M2: UAV centre positions from grid cells and height levels.

    q = (i_x * l_s, i_y * l_s, h * h_s).

    Args:
        cells: ``[..., 2]`` integer cell indices (i_x, i_y), 0-based.
        levels: ``[...]`` integer height levels h.
        cell_m: cell side l_s, metres.
        level_m: height per level h_s, metres.
        dtype: floating dtype of the result.

    Returns:
        ``[..., 3]`` positions (x, y, H) in metres.
    """
    xy = cells.to(dtype) * cell_m
    z = levels.to(dtype).unsqueeze(-1) * level_m
    return torch.cat([xy, z], dim=-1)


def apply_moves(cells: torch.Tensor, levels: torch.Tensor, hor: torch.Tensor, ver: torch.Tensor,
                nx: int, ny: int, level_min: int, level_max: int) -> tuple[torch.Tensor, torch.Tensor]:
    """M3: apply one horizontal and one vertical move; a move leaving the grid or level range becomes hover / stay.

    Args:
        cells: ``[..., 2]`` integer cells before the move.
        levels: ``[...]`` integer levels before the move.
        hor: ``[...]`` horizontal action indices into ``HOR_MOVES`` (0..4).
        ver: ``[...]`` vertical action indices into ``VER_MOVES`` (0..2).
        nx, ny: grid size in cells; valid cells are 0..nx-1 by 0..ny-1.
        level_min, level_max: inclusive level range (C5).

    Returns:
        ``(cells, levels)`` after the move, same shapes and dtypes as the inputs.
    """
    hor_table = torch.tensor(HOR_DELTAS_CELLS, dtype=cells.dtype, device=cells.device)
    ver_table = torch.tensor(VER_DELTAS_LEVELS, dtype=levels.dtype, device=levels.device)
    moved = cells + hor_table[hor]
    on_grid = ((moved[..., 0] >= 0) & (moved[..., 0] < nx) & (moved[..., 1] >= 0) & (moved[..., 1] < ny))
    new_cells = torch.where(on_grid.unsqueeze(-1), moved, cells)
    raised = levels + ver_table[ver]
    in_range = (raised >= level_min) & (raised <= level_max)
    new_levels = torch.where(in_range, raised, levels)
    return new_cells, new_levels


def least_slot_duration_s(step_h_m: torch.Tensor, step_v_m: torch.Tensor, vmax_h_mps: float,
                          vmax_v_mps: float) -> torch.Tensor:
    """M4 (kinematic part): the least slot duration that keeps every UAV within C3 and C4.

    t_least = max_j max(step_h_j / V_max^h, step_v_j / V_max^v).

    Args:
        step_h_m: ``[..., J]`` horizontal distance each UAV moves in the slot, metres.
        step_v_m: ``[..., J]`` vertical distance each UAV moves in the slot, metres.
        vmax_h_mps, vmax_v_mps: speed limits V_max^h, V_max^v, m/s.

    Returns:
        ``[...]`` seconds.
    """
    per_uav = torch.maximum(step_h_m / vmax_h_mps, step_v_m / vmax_v_mps)
    return per_uav.amax(dim=-1)


def fleet_slot_duration_s(proposals_s: torch.Tensor, step_h_m: torch.Tensor, step_v_m: torch.Tensor,
                          vmax_h_mps: float, vmax_v_mps: float) -> torch.Tensor:
    """M4: the fleet's slot duration, the mean of the UAVs' proposals raised to the kinematic least duration.

    t[n] = max( (1/J) sum_j t_j[n], t_least[n] ).

    Args:
        proposals_s: ``[..., J]`` proposed durations t_j[n] in [t_min, t_max], seconds.
        step_h_m, step_v_m: ``[..., J]`` horizontal / vertical move lengths in the slot, metres.
        vmax_h_mps, vmax_v_mps: speed limits, m/s.

    Returns:
        ``[...]`` slot duration t[n], seconds.
    """
    least = least_slot_duration_s(step_h_m, step_v_m, vmax_h_mps, vmax_v_mps)
    return torch.maximum(proposals_s.mean(dim=-1), least)


def step_lengths_m(prev_m: torch.Tensor, next_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Horizontal and vertical distance moved in a slot, ``[...]`` metres each (the numerators of M5).

    Args:
        prev_m: ``[..., 3]`` positions at the start of the slot, metres.
        next_m: ``[..., 3]`` positions at the end of the slot, metres.
    """
    delta = next_m - prev_m
    return norm(delta[..., :2]), delta[..., 2].abs()


def speeds_mps(prev_m: torch.Tensor, next_m: torch.Tensor,
               slot_s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """M5: horizontal and vertical speeds over one slot.

    v_h = ||(x, y)[n] - (x, y)[n-1]|| / t[n],  v_v = |H[n] - H[n-1]| / t[n].

    Args:
        prev_m: ``[..., 3]`` positions at the start of the slot, metres.
        next_m: ``[..., 3]`` positions at the end of the slot, metres.
        slot_s: slot duration t[n] in seconds, broadcastable to ``[...]``.

    Returns:
        ``(v_h, v_v)``, each ``[...]`` in m/s.
    """
    step_h, step_v = step_lengths_m(prev_m, next_m)
    return step_h / slot_s, step_v / slot_s


def step_toward(cells: torch.Tensor, levels: torch.Tensor, target_cells: torch.Tensor,
                target_levels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """M3 actions that bring each UAV one cell (along the axis with the larger gap) and one level closer.

    Args:
        cells, target_cells: ``[J, 2]`` integer cells.
        levels, target_levels: ``[J]`` integer levels.

    Returns:
        ``(hor, ver)`` action indices ``[J]`` (north 0, south 1, east 2, west 3, hover 4; ascend 0,
        descend 1, stay 2).
    """
    gap = target_cells - cells
    use_x = gap[:, 0].abs() >= gap[:, 1].abs()
    hor = torch.where(use_x, torch.where(gap[:, 0] > 0, 2, 3), torch.where(gap[:, 1] > 0, 0, 1))
    hor = torch.where((gap == 0).all(dim=-1), HOR_MOVES.index("hover"), hor)
    rise = target_levels - levels
    ver = torch.where(rise > 0, 0, torch.where(rise < 0, 1, VER_MOVES.index("stay")))
    return hor, ver


def nearest_cells(points_m: torch.Tensor, nx: int, ny: int, cell_m: float) -> torch.Tensor:
    """The grid cell nearest to each point, clamped onto the grid (M1).

    Args:
        points_m: ``[..., 2]`` horizontal positions, metres.
        nx, ny: grid size in cells.
        cell_m: cell side l_s, metres.

    Returns:
        ``[..., 2]`` int64 cells.
    """
    cells = torch.round(points_m / cell_m).long()
    return torch.stack([cells[..., 0].clamp(0, nx - 1), cells[..., 1].clamp(0, ny - 1)], dim=-1)
