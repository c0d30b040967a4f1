"""``cell_oracle``: the decomposed oracle for instances with several cells (M25-M27), to 128 UAVs (issue 36).

With cells, a UAV that votes in cell c adds to cell c's link only (M26, M27): once each UAV is given one cell for
the whole mission, the cells share nothing but the fleet's slot durations t[n]. So the instance splits:

1. **Assignment.** Each cell gets a quota of UAVs, proportional to its demand (at least one each, largest
   remainders), and the UAVs go to cells by a min-cost assignment of their start cells to the cells' GT
   centroids (``assign_uavs``).
2. **Cells.** Each cell becomes a one-cell sub-instance (``cell_subscenario``: its GTs, its UAVs, its RIS, the grid
   cropped around them) and the single-cell ``sca_oracle`` solves it (starts, SCA, rounding, schedule MILP).
3. **Combination.** The cells' plans are laid side by side in the full instance (``combine``), every slot at the
   longest of the cells' durations (more time only adds bits, so each cell keeps its C2), then the durations are
   re-chosen by an LP over the fixed trajectory and schedule (``durations_lp``: Dinkelbach on energy per bit, no
   GT's bits below what it had or its demand).
4. **Repair.** While a cell misses a demand and ``reassign_rounds`` allow, one UAV moves to it from the cell with
   the most bits to spare, and the two cells are solved again.

Every combined plan is scored by the strict evaluator; the best under the feasibility-first rule (C2 met, then the
smaller mean relative shortfall, then energy per bit) is returned, with its anytime curve. Budgets are the
single-cell oracle's iteration counts plus ``reassign_rounds``; wall time is only a safety net.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.optimize as so
import scipy.sparse as sps
from scipy.optimize import linear_sum_assignment

from sagin_bench.evaluate import Evaluation, evaluate, relative_shortfall
from sagin_bench.plan import Plan
from sagin_bench.results import run_key
from sagin_bench.scenario import Scenario
from sagin_bench.scenario.model import scenario_from_dict
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .oracle import ANYTIME_FORMAT, ScaOracleSolver
from .schedule import kinematic_minimum_s, slot_energy_curve_j

MARGIN_CELLS = 20
"""Grid cells kept around a cell's GTs, RIS and UAV starts when its sub-instance's grid is cropped (200 m at 10 m
cells: more than a UAV's reach beyond its GTs at the lowest level's best elevation)."""
DURATION_POINTS = 21
"""Durations per slot at which the slot energy is sampled for the duration LP (its secants are the LP's rows)."""
DINKELBACH_ROUNDS = 4
"""Price updates of the duration LP."""
DEMAND_MARGIN = 1e-6
"""Relative margin over each demand that the duration LP keeps (room for HiGHS's tolerances: C2 is exact)."""


@dataclass(frozen=True)
class CellBudget:
    """What ``cell_oracle`` may do beyond each cell's single-cell oracle budget (the runner's budget name)."""

    cell_budget: Budget
    """The single-cell oracle's budget for each cell."""
    many_cells: int
    """Instances of more cells than this solve each cell with ``many_cells_budget`` instead: the cells' solves add
    up (about 25 s a 4-UAV cell at ``quick``, 10 s at ``smoke``, on the 2-core machine under load 5)."""
    many_cells_budget: Budget
    reassign_rounds: int
    """Repairs: one UAV moved to a cell that misses a demand, the two cells solved again."""
    safety_time_s: float
    """Wall-time safety net of the whole solve: no repair starts after it (recorded as ``stopped_by_time``)."""


CELL_BUDGETS: dict[str, CellBudget] = {
    "smoke": CellBudget("smoke", 0, "smoke", reassign_rounds=0, safety_time_s=600.0),
    "quick": CellBudget("quick", 8, "smoke", reassign_rounds=2, safety_time_s=480.0),
    "full": CellBudget("full", 64, "quick", reassign_rounds=8, safety_time_s=14400.0),
}


@dataclass(frozen=True)
class CellPart:
    """One cell's sub-instance and where it sits in the full instance."""

    scenario: Scenario
    """The one-cell sub-instance."""
    uavs: np.ndarray
    """``[J_c]`` the full instance's indices of its UAVs."""
    gts: np.ndarray
    """``[K_c]`` the full instance's indices of its GTs."""
    offset_cells: tuple[int, int]
    """The sub-instance's grid origin in the full grid, cells."""


def cell_quotas(scenario: Scenario) -> np.ndarray:
    """``[C]`` UAVs per cell: J split in proportion to each cell's total demand (largest remainders), each cell at
    least one (J >= C)."""
    cells, c, j = np.asarray(scenario.gt_cells), scenario.num_cells, scenario.num_uavs
    if j < c:
        raise ValueError(f"did not start: cell_oracle gives every cell a UAV and this instance has {c} cells "
                         f"for {j} UAVs")
    demand = np.bincount(cells, weights=np.asarray(scenario.gts.demand_bits, dtype=np.float64), minlength=c)
    share = (j - c) * demand / demand.sum() if demand.sum() > 0 else np.full(c, (j - c) / c)
    quota = 1 + np.floor(share).astype(np.int64)
    order = np.argsort(-(share - np.floor(share)), kind="stable")
    quota[order[:j - int(quota.sum())]] += 1
    return quota


def gt_centroids_m(scenario: Scenario) -> np.ndarray:
    """``[C, 2]`` each cell's GT centroid, metres."""
    cells, gts = np.asarray(scenario.gt_cells), np.asarray(scenario.gts.positions_m, dtype=np.float64)
    return np.array([gts[cells == c].mean(axis=0) for c in range(scenario.num_cells)])


def assign_uavs(scenario: Scenario, quota: np.ndarray) -> np.ndarray:
    """``[J]`` each UAV's cell: the assignment of start positions to cell slots (``quota[c]`` slots at cell c's GT
    centroid) of least total horizontal distance (``scipy.optimize.linear_sum_assignment``)."""
    starts = (np.asarray(scenario.uavs.start_cells, dtype=np.float64) + 0.5) * scenario.grid.cell_m   # [J, 2]
    slots = np.repeat(np.arange(scenario.num_cells), quota)                                          # [J]
    cost = np.hypot(*(starts[:, None, :] - gt_centroids_m(scenario)[slots][None]).transpose(2, 0, 1))
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(scenario.num_uavs, dtype=np.int64)
    out[rows] = slots[cols]
    return out


def cell_subscenario(scenario: Scenario, cell: int, uavs: np.ndarray) -> CellPart:
    """Cell ``cell`` of ``scenario`` as a one-cell instance flown by the UAVs ``uavs``: its GTs and demands, its RIS
    as ``ris``, those UAVs' starts (and finals), the grid cropped to the box around them, ``MARGIN_CELLS`` wider,
    with every position shifted by the box's origin (a whole number of cells, so the RIS stays off cell centres)."""
    side = scenario.grid.cell_m
    gts = np.flatnonzero(np.asarray(scenario.gt_cells) == cell)
    u = scenario.uavs
    gt_xy = np.asarray(scenario.gts.positions_m, dtype=np.float64)[gts]
    ris = np.asarray(scenario.ris_positions_m[cell], dtype=np.float64)
    points = [np.floor(gt_xy / side), np.floor(ris[None, :2] / side), np.asarray(u.start_cells)[uavs]]
    if u.final_cells is not None:
        points.append(np.asarray(u.final_cells)[uavs])
    box = np.concatenate(points).astype(np.int64)
    size = np.array([scenario.grid.nx, scenario.grid.ny])
    lo = np.maximum(box.min(axis=0) - MARGIN_CELLS, 0)
    hi = np.minimum(box.max(axis=0) + MARGIN_CELLS, size - 1)
    shift = lo * side
    doc = scenario.to_json_dict()
    doc.pop("cells", None)
    doc["grid"].update(nx=int(hi[0] - lo[0] + 1), ny=int(hi[1] - lo[1] + 1))
    doc["gts"] = {"positions_m": (gt_xy - shift).tolist(),
                  "demand_bits": np.asarray(scenario.gts.demand_bits, dtype=np.float64)[gts].tolist()}
    doc["ris"]["position_m"] = [float(ris[0] - shift[0]), float(ris[1] - shift[1]), float(ris[2])]
    doc["uavs"].update(count=len(uavs), start_cells=(np.asarray(u.start_cells)[uavs] - lo).tolist(),
                       start_levels=np.asarray(u.start_levels)[uavs].tolist(),
                       final_cells=None if u.final_cells is None else (np.asarray(u.final_cells)[uavs] - lo).tolist())
    sub = scenario_from_dict(doc, f"cell {cell} of scenario {scenario.family} instance {scenario.instance}",
                             job_size_cap="oracles")
    return CellPart(sub, np.asarray(uavs), gts, (int(lo[0]), int(lo[1])))


def combine(scenario: Scenario, parts: list[CellPart], plans: list[Plan]) -> Plan:
    """The full instance's plan flying each cell's plan with its UAVs (cells shifted back, votes named by the full
    instance's GT indices), every slot lasting the longest of the cells' durations."""
    n, j, m = scenario.num_slots, scenario.num_uavs, scenario.num_ris_elements
    cells = np.zeros((n + 1, j, 2), dtype=np.int64)
    levels = np.zeros((n + 1, j), dtype=np.int64)
    ma = np.zeros((n, j), dtype=np.int64)
    votes = np.zeros((n, j), dtype=np.int64)
    phases = np.zeros((n, j, m), dtype=np.float64)
    for part, plan in zip(parts, plans, strict=True):
        cells[:, part.uavs] = plan.cells + np.asarray(part.offset_cells)
        levels[:, part.uavs] = plan.levels
        ma[:, part.uavs] = plan.ma
        votes[:, part.uavs] = part.gts[plan.votes]
        phases[:, part.uavs] = plan.phases
    slot_s = np.max([p.slot_s for p in plans], axis=0)
    return Plan(cells, levels, slot_s, ma, votes, phases, solver="cell_oracle")


def gt_slot_rates_bps(scenario: Scenario, ev: Evaluation) -> sps.csr_matrix:
    """``[K, N]`` the rate each GT gets in each slot when its cell schedules it in the evaluated plan (else 0), bit/s:
    GT k's bits are ``rates @ t`` for any durations t (M17; the rates depend on positions, not on t)."""
    served = ev.served_gt.reshape(scenario.num_slots, -1)
    rate = ev.served_rate_bps.reshape(served.shape)
    slot = np.broadcast_to(np.arange(served.shape[0])[:, None], served.shape)
    on = served >= 0
    return sps.csr_matrix((rate[on], (served[on], slot[on])), shape=(scenario.num_gts, scenario.num_slots))


def durations_lp(scenario: Scenario, model: SystemModel, plan: Plan, ev: Evaluation) -> np.ndarray:
    """``[N]`` slot durations for ``plan``'s fixed moves and schedule: Dinkelbach on energy per bit (M18) over
    t_kin[n] <= t[n] <= t_max (M4) with every GT's bits at least min(its demand, its bits in ``ev``), so no GT loses
    C2 or gains shortfall. The slot energy (M5-M7, convex in t) is its secant interpolant on ``DURATION_POINTS``
    durations (an overestimate: the evaluator's energy is at most the LP's)."""
    u, n = scenario.uavs, scenario.num_slots
    low = kinematic_minimum_s(model, plan)
    grid = low[:, None] + (u.slot_max_s - low[:, None]) * np.linspace(0.0, 1.0, DURATION_POINTS)[None]   # [N, G]
    energy = slot_energy_curve_j(model, plan, grid)                                                      # [N, G]
    slope = np.diff(energy, axis=1) / np.maximum(np.diff(grid, axis=1), 1e-12)                           # [N, G-1]
    intercept = energy[:, :-1] - slope * grid[:, :-1]
    rates = gt_slot_rates_bps(scenario, ev) / 1e6                                                        # Mbit/s
    floor = np.minimum(np.asarray(scenario.gts.demand_bits, dtype=np.float64) * (1 + DEMAND_MARGIN),
                       np.asarray(ev.bits_per_gt)) / 1e6
    g = slope.shape[1]
    rows = np.arange(n * g)
    slot_of = np.repeat(np.arange(n), g)
    # variables: t [N], e [N]; secants b t_n - e_n <= -a, demands -rates t <= -floor
    secants = sps.csr_matrix((np.concatenate([slope.reshape(-1), -np.ones(n * g)]),
                              (np.concatenate([rows, rows]), np.concatenate([slot_of, n + slot_of]))),
                             shape=(n * g, 2 * n))
    demand = sps.hstack([-rates, sps.csr_matrix((scenario.num_gts, n))])
    a_ub = sps.vstack([secants, demand], format="csr")
    b_ub = np.concatenate([-intercept.reshape(-1), -floor])
    bounds = [(lo, u.slot_max_s) for lo in low] + [(None, None)] * n
    total_rate = np.asarray(rates.sum(axis=0)).ravel()                                                   # [N]
    t = np.asarray(plan.slot_s, dtype=np.float64)
    for _ in range(DINKELBACH_ROUNDS):
        bits = float(total_rate @ t)
        spent = float(np.max(intercept + slope * t[:, None], axis=1).sum())
        price = spent / bits if bits > 0 else 0.0
        cost = np.concatenate([-price * total_rate, np.ones(n)])
        result = so.linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs",
                            options={"primal_feasibility_tolerance": 1e-10})
        if result.status != 0:
            break
        t = np.clip(result.x[:n], low, u.slot_max_s)
    return t


@dataclass(frozen=True)
class Scored:
    """A combined plan, the strict evaluator's score of it, and when it was found."""

    label: str
    plan: Plan
    evaluation: Evaluation
    demand_bits: np.ndarray
    elapsed_s: float

    @property
    def c2_met(self) -> bool:
        """Every demand met (C2)."""
        return self.evaluation.c2_feasible

    @property
    def energy_per_bit_j(self) -> float:
        """M18, inf when nothing is delivered."""
        value = self.evaluation.energy_per_bit_j
        return math.inf if value is None else value

    def rank(self) -> tuple[float, float, float]:
        """The tables' feasibility-first key (``results.run_key``; smaller is better)."""
        return run_key(np.asarray(self.evaluation.bits_per_gt), self.demand_bits, self.energy_per_bit_j)

    def anytime_point(self) -> list[float | int | None]:
        """``[elapsed_s, c2_met, relative shortfall, energy per bit J/bit]``, a point of ``ANYTIME_FORMAT``."""
        shortfall = relative_shortfall(self.evaluation.bits_per_gt, self.demand_bits)
        epb = self.energy_per_bit_j
        return [round(self.elapsed_s, 3), int(self.c2_met), round(shortfall, 6), epb if math.isfinite(epb) else None]


def cell_needs(scenario: Scenario, scored: Scored) -> np.ndarray:
    """``[C]`` each cell's least ratio of delivered bits to demand over its GTs (inf for a cell without demand):
    below 1 the cell misses C2, and the largest is the cell with the most to spare."""
    ratio = np.where(scored.demand_bits > 0, np.asarray(scored.evaluation.bits_per_gt)
                     / np.where(scored.demand_bits > 0, scored.demand_bits, 1.0), np.inf)
    out = np.full(scenario.num_cells, np.inf)
    np.minimum.at(out, np.asarray(scenario.gt_cells), ratio)
    return out


def reassign_one(scenario: Scenario, owner: np.ndarray, scored: Scored) -> tuple[np.ndarray, list[int]] | None:
    """One repair move: the UAV of the cell with the most to spare (``cell_needs``, more than one UAV) nearest to the
    neediest cell's GT centroid moves to that cell. Returns the new owners and the two cells changed, or None when
    every cell meets its demands or no cell can give a UAV."""
    need = cell_needs(scenario, scored)
    counts = np.bincount(owner, minlength=scenario.num_cells)
    needy = int(need.argmin())
    donors = np.flatnonzero((counts > 1) & (need > 1.0))
    if need[needy] >= 1.0 or len(donors) == 0:
        return None
    donor = int(donors[need[donors].argmax()])
    starts = (np.asarray(scenario.uavs.start_cells, dtype=np.float64) + 0.5) * scenario.grid.cell_m
    theirs = np.flatnonzero(owner == donor)
    far = np.hypot(*(starts[theirs] - gt_centroids_m(scenario)[needy]).T)
    moved = owner.copy()
    moved[theirs[int(far.argmin())]] = needy
    return moved, [donor, needy]


class CellOracleSolver:
    """The decomposed oracle (module docstring): one ``sca_oracle`` per cell, combined, durations re-chosen by an
    LP, repaired by moving UAVs between cells."""

    name = "cell_oracle"
    family = "model-based"
    min_cells = 2
    """Run by default only on families of several cells: on one cell it is ``sca_oracle`` on a cropped instance."""
    information: Information = "centralised"
    seeded = False
    """Deterministic: the runner runs one seed."""
    queue_priority = 1

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """Solve ``scenario`` (any number of cells; one cell is one ``sca_oracle`` solve of the cropped instance)."""
        began = time.perf_counter()
        limits = CELL_BUDGETS[budget]
        model = SystemModel.build(scenario)
        demand = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
        single = ScaOracleSolver()
        per_cell = limits.cell_budget if scenario.num_cells <= limits.many_cells else limits.many_cells_budget
        solved: dict[tuple[int, tuple[int, ...]], tuple[CellPart, Plan]] = {}

        def cell_plan(cell: int, uavs: np.ndarray) -> tuple[CellPart, Plan]:
            key = (cell, tuple(uavs.tolist()))
            if key not in solved:
                part = cell_subscenario(scenario, cell, uavs)
                solved[key] = (part, single.solve(part.scenario, seed, per_cell).plan)
            return solved[key]

        def scored(label: str, plan: Plan) -> Scored:
            return Scored(label, plan, evaluate(scenario, plan, self.name, model), demand,
                          time.perf_counter() - began)

        def attempt(owner: np.ndarray, label: str) -> list[Scored]:
            pieces = [cell_plan(c, np.flatnonzero(owner == c)) for c in range(scenario.num_cells)]
            plan = combine(scenario, [p for p, _ in pieces], [q for _, q in pieces])
            longest = scored(f"{label}/longest", plan)
            timed = Plan(plan.cells, plan.levels, durations_lp(scenario, model, plan, longest.evaluation), plan.ma,
                         plan.votes, plan.phases, solver=self.name)
            return [longest, scored(f"{label}/durations", timed)]

        owner = assign_uavs(scenario, cell_quotas(scenario))
        candidates = attempt(owner, "assigned")
        best = min(candidates, key=Scored.rank)
        repairs, stopped = 0, False
        for round_ in range(limits.reassign_rounds):
            move = reassign_one(scenario, owner, best)
            if move is None:
                break
            if time.perf_counter() - began > limits.safety_time_s:
                stopped = True                      # a repair was due and the safety net kept it from starting
                break
            repairs += 1
            tried = attempt(move[0], f"repair{round_ + 1}")
            candidates += tried
            challenger = min(tried, key=Scored.rank)
            if challenger.rank() < best.rank():
                best, owner = challenger, move[0]
        wall_s = time.perf_counter() - began
        points = sorted((c.anytime_point() for c in candidates), key=lambda p: p[0])
        extra: dict[str, float | int | str] = {
            "anytime": json.dumps({"format": ANYTIME_FORMAT, "total_s": round(wall_s, 3), "points": points},
                                  separators=(",", ":")),
            "cells": scenario.num_cells, "cell_budget": per_cell, "cell_solves": len(solved), "repairs": repairs,
            "uavs_per_cell": ",".join(map(str, np.bincount(owner, minlength=scenario.num_cells))),
            "stopped_by_time": int(stopped), "start": best.label}
        status = (f"best of {len(candidates)} combined plans: {best.label}, C2 {'met' if best.c2_met else 'missed'}"
                  + ("; stopped by the wall-time safety net" if stopped else ""))
        notes = (f"{self.name}: {scenario.num_cells} cells solved by sca_oracle each ({len(solved)} cell solves, "
                 f"{repairs} repairs); " + "; ".join(f"{c.label}: C2 {'met' if c.c2_met else 'missed'}, "
                                                      f"{c.energy_per_bit_j * 1e6:.2f} uJ/bit" for c in candidates))
        return SolveResult(best.plan, SolveInfo(status=status, wall_time_s=wall_s, iterations=len(solved),
                                                notes=notes, extra=extra))
