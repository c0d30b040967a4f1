"""The oracles' starting plans: ``tour``, ``patrol`` and a visiting-order start (a TSP over the GT sites).

``VisitingOrderStart`` orders all GT sites by one open travelling-salesman path (nearest neighbour, then
2-opt to a local optimum, as Zeng et al. initialise their SCA), cuts the path into J runs of consecutive
GTs, gives each UAV the run whose nearer end is closest to its start (an assignment, Hungarian method),
and plays it like ``tour``: each UAV visits its GTs in path order and stays until each demand is met.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from sagin_bench.env import BatchedEnv

from .heuristics import PatrolSolver, TourSolver, gt_cells


def visiting_order(points: np.ndarray) -> list[int]:
    """An open path through ``[K, 2]`` points: nearest neighbour from point 0, then 2-opt until no move
    shortens it (deterministic)."""
    k = len(points)
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    order, left = [0], set(range(1, k))
    while left:
        here = order[-1]
        nxt = min(left, key=lambda i: (dist[here, i], i))
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for a in range(k - 2):
            for b in range(a + 2, k):
                # reverse order[a+1 .. b]: edges (a, a+1) and (b, b+1) become (a, b) and (a+1, b+1)
                after = dist[order[b], order[b + 1]] if b + 1 < k else 0.0
                new_after = dist[order[a + 1], order[b + 1]] if b + 1 < k else 0.0
                delta = dist[order[a], order[b]] + new_after - dist[order[a], order[a + 1]] - after
                if delta < -1e-9:
                    order[a + 1:b + 1] = order[a + 1:b + 1][::-1]
                    improved = True
    return order


def split_among_uavs(order: list[int], points: np.ndarray, starts: np.ndarray) -> list[list[int]]:
    """Cut ``order`` into ``len(starts)`` runs of near-equal length and give each UAV (``[J, 2]`` start positions)
    one run, entered from its nearer end, by least total entry distance; a UAV without a run gets the GT
    nearest to it (J > K)."""
    j, k = len(starts), len(order)
    runs = [list(r) for r in np.array_split(np.asarray(order), min(j, k))]
    entry = np.array([[min(np.linalg.norm(points[r[0]] - s), np.linalg.norm(points[r[-1]] - s)) for r in runs]
                      for s in starts])                                                  # [J, R]
    rows, cols = linear_sum_assignment(entry)
    tours: list[list[int]] = [[] for _ in range(j)]
    for uav, run in zip(rows, cols, strict=True):
        r = runs[run]
        near_last = np.linalg.norm(points[r[-1]] - starts[uav]) < np.linalg.norm(points[r[0]] - starts[uav])
        tours[uav] = [int(i) for i in (r[::-1] if near_last else r)]
    for uav in range(j):
        if not tours[uav]:
            tours[uav] = [int(np.linalg.norm(points - starts[uav], axis=1).argmin())]
    return tours


class VisitingOrderStart(TourSolver):
    """``tour`` with the TSP path's runs instead of k-means clusters (not a registered solver)."""

    name = "visiting_order"
    description = "one TSP path over the GT sites, cut into one run per UAV"

    def begin(self, env: BatchedEnv, rng: np.random.Generator) -> None:
        points = np.asarray(env.scenario.gts.positions_m, dtype=np.float64)
        starts = env.positions_m()[0, :, :2].numpy()
        self.tours = split_among_uavs(visiting_order(points), points, starts)
        self.cells = gt_cells(env.model)


STARTS = (TourSolver, PatrolSolver, VisitingOrderStart)
"""The oracles' starts, each optimised in turn (all move: a hovering start is a stationary point of the SCA)."""
