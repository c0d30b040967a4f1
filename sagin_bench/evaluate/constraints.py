"""The constraints C3..C7 and M20 checked on a plan, reported one by one (never repaired).

C1 and C8 (votes and MA indices in range) cannot be scored at all when broken, so the plan reader
refuses such plans (``sagin_bench.plan.check_plan_fits``); C2 is a score (M19), not a violation.
Slot numbers are the model's n: slot n moves the fleet from position index n-1 to n, and a
position violation at index n is reported as slot n (0 is the start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plan import Plan
from ..scenario import Scenario

REL_TOL = 1e-9
"""Relative tolerance on the speed (C3, C4) and duration (C6) limits, for floating-point rounding only."""


@dataclass(frozen=True)
class Violation:
    """One broken constraint: its code, the UAV, the slot n (1..N; 0 = start) and the amount (SI, see docs)."""

    constraint: str
    uav: int
    slot: int
    amount: float

    def to_json_dict(self) -> dict[str, object]:
        """The formats.md object."""
        return {"constraint": self.constraint, "uav": self.uav, "slot": self.slot, "amount": self.amount}


def _collect(code: str, excess: np.ndarray, slot_offset: int, broken: np.ndarray | None = None) -> list[Violation]:
    """Violations where ``broken [slots, J]`` (default: ``excess > 0``); row i is reported as slot i + slot_offset."""
    rows, uavs = np.nonzero(excess > 0 if broken is None else broken)
    return [Violation(code, int(j), int(i) + slot_offset, float(excess[i, j])) for i, j in zip(rows, uavs, strict=True)]


def check_constraints(scenario: Scenario, plan: Plan, v_h_mps: np.ndarray, v_v_mps: np.ndarray) -> list[Violation]:
    """All violations of C3..C7 and the required final position, sorted by slot, UAV, constraint.

    Args:
        scenario: the instance.
        plan: a plan that fits it (``check_plan_fits`` passed).
        v_h_mps, v_v_mps: ``[N, J]`` speeds from M5.

    Amounts: C3/C4 m/s above the limit; C5 metres (beyond the grid or level range, or beyond a
    one-cell / one-level step); C6 seconds outside [t_min, t_max] (reported for UAV 0, as the slot
    duration is the fleet's); C7 radians outside [-pi, pi), the largest over the UAV's M phases;
    ``final`` horizontal metres from the required final cell.
    """
    g, u = scenario.grid, scenario.uavs
    out: list[Violation] = []
    out += _collect("C3", np.where(v_h_mps > u.vmax_h_mps * (1 + REL_TOL), v_h_mps - u.vmax_h_mps, 0.0), 1)
    out += _collect("C4", np.where(v_v_mps > u.vmax_v_mps * (1 + REL_TOL), v_v_mps - u.vmax_v_mps, 0.0), 1)

    cells, levels = plan.cells, plan.levels
    below = (g.level_min - levels) * g.level_m
    above = (levels - g.level_max) * g.level_m
    out += _collect("C5", np.maximum(np.maximum(below, above), 0.0)[1:], 1)
    size = np.array([g.nx, g.ny])
    off_grid = np.maximum(np.maximum(-cells, cells - (size - 1)), 0).max(axis=-1) * g.cell_m
    out += _collect("C5", off_grid[1:].astype(np.float64), 1)
    step_cells = np.abs(np.diff(cells, axis=0)).sum(axis=-1)
    out += _collect("C5", np.maximum(step_cells - 1, 0) * g.cell_m, 1)
    step_levels = np.abs(np.diff(levels, axis=0))
    out += _collect("C5", np.maximum(step_levels - 1, 0) * g.level_m, 1)

    t = plan.slot_s
    short = np.where(t < u.slot_min_s * (1 - REL_TOL), u.slot_min_s - t, 0.0)
    long = np.where(t > u.slot_max_s * (1 + REL_TOL), t - u.slot_max_s, 0.0)
    out += _collect("C6", np.maximum(short, long)[:, None], 1)

    ph = plan.phases
    excess = np.maximum(np.maximum(-math.pi - ph, ph - math.pi), 0.0).max(axis=-1)
    out += _collect("C7", excess, 1, broken=((ph < -math.pi) | (ph >= math.pi)).any(axis=-1))  # +pi itself is out

    if u.final_required and u.final_cells is not None:
        miss = np.linalg.norm((cells[-1] - np.asarray(u.final_cells)) * g.cell_m, axis=-1)
        out += _collect("final", miss[None, :], scenario.num_slots)
    return sorted(out, key=lambda v: (v.slot, v.uav, v.constraint))
