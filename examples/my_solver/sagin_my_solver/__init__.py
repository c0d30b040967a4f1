"""``split_hover``: an example of a solver package for sagin_bench, written against the public plan format only.

Each GT k is given to UAV k mod J; every UAV flies one cell per slot (x first, then y) to the cell above its first
GT and hovers there at its start level. In slot n every UAV votes for GT n mod K (round-robin TDMA, M16), uses MA
position 0 and recommends zero RIS phases; each slot lasts the least duration that keeps a one-cell move within
the horizontal speed limit (M4, C3, C6). The plan is valid on every shipped family (no family requires a final
cell); it is deliberately plain, a starting point, not a contender.

A solver is any object with ``name`` (equal to its entry-point name), ``information`` (``"centralised"`` or
``"decentralised"``), optionally ``family`` (``"model-based"``, ``"marl"`` or ``"heuristic"``: the leaderboard
compares the best of each) and ``seeded = False`` when it ignores the seed, and
``solve(scenario, seed, budget) -> SolveResult``. The runner scores the returned plan with the strict evaluator;
the solver never scores itself. The plan's arrays (``sagin_bench.plan.Plan``, docs/formats.md), with N slots, J
UAVs, M RIS elements:

==========  =================  ==================================================================
``cells``   ``[N+1, J, 2]``    int64 grid cells (i_x, i_y); row 0 is the scenario's start
``levels``  ``[N+1, J]``       int64 height levels; row 0 is the start
``slot_s``  ``[N]``            float64 slot durations t[n], seconds, in [t_min, t_max]
``ma``      ``[N, J]``         int64 movable-antenna position, 0..Q-1
``votes``   ``[N, J]``         int64 GT each UAV votes for, 0..K-1
``phases``  ``[N, J, M]``      float64 RIS phase recommendations, radians in [-pi, pi)
==========  =================  ==================================================================

Slot n (1..N) moves the fleet from row n-1 to row n of ``cells`` and ``levels``, by at most one cell and one
level; its other decisions are row n-1 of ``slot_s``, ``ma``, ``votes`` and ``phases``.
"""

from __future__ import annotations

import time

import numpy as np

from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, SolveInfo, SolveResult


def _target_cells(scenario: Scenario) -> np.ndarray:
    """``[J, 2]`` the grid cell above each UAV's first GT (GT j mod K), clamped onto the grid."""
    g = scenario.grid
    gts = np.asarray(scenario.gts.positions_m, dtype=np.float64)[:, :2]                # [K, 2] metres
    first = gts[np.arange(scenario.num_uavs) % scenario.num_gts]                       # [J, 2]
    cells = np.rint(first / g.cell_m).astype(np.int64)
    return np.clip(cells, 0, [g.nx - 1, g.ny - 1])


class SplitHoverSolver:
    """Fly each UAV over its first GT, hover, serve every GT in turn (see the module docstring)."""

    name = "split_hover"
    information = "centralised"       # it reads every GT's position
    family = "heuristic"
    seeded = False                    # the plan does not depend on the seed: the runner runs one seed

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        start = time.perf_counter()
        n, j, k = scenario.num_slots, scenario.num_uavs, scenario.num_gts
        u, g = scenario.uavs, scenario.grid
        target = _target_cells(scenario)
        cells = np.empty((n + 1, j, 2), dtype=np.int64)
        cells[0] = np.asarray(u.start_cells, dtype=np.int64)
        for i in range(n):                                   # one cell per slot: along x until aligned, then y
            step = np.zeros((j, 2), dtype=np.int64)
            gap = target - cells[i]
            along_x = gap[:, 0] != 0
            step[along_x, 0] = np.sign(gap[along_x, 0])
            step[~along_x, 1] = np.sign(gap[~along_x, 1])
            cells[i + 1] = cells[i] + step
        levels = np.tile(np.asarray(u.start_levels, dtype=np.int64), (n + 1, 1))        # [N+1, J]: no climbing
        one_cell_s = g.cell_m / u.vmax_h_mps                                            # M4: t >= distance / vmax
        slot_s = np.full(n, min(max(u.slot_min_s, one_cell_s), u.slot_max_s), dtype=np.float64)
        votes = np.tile((np.arange(n) % k)[:, None], (1, j)).astype(np.int64)         # [N, J] round robin
        plan = Plan(cells=cells, levels=levels, slot_s=slot_s, ma=np.zeros((n, j), dtype=np.int64), votes=votes,
                    phases=np.zeros((n, j, scenario.num_ris_elements), dtype=np.float64), solver=self.name)
        return SolveResult(plan, SolveInfo(notes=f"UAVs over GTs j mod {k}, round-robin votes",
                                           wall_time_s=time.perf_counter() - start))
