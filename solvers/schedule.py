"""The exact schedule step: with a rounded plan's trajectory fixed, a MILP chooses each slot's GT and duration.

With the cells and levels fixed, GT k's rate in slot n, r_k[n], is known (M8..M15 at the slot-end
positions, with the best MA and the fleet's common co-phased profile toward k, as the rounding plays it),
and so is every UAV's move; the energy of slot n is a convex function E_n(t) of its duration (M5..M7:
the perspective t P(d / t) of the convex power curve, plus the climb energy). The MILP, per Dinkelbach
price lambda (J/Mbit):

    min  sum_n e_n - lambda sum_{k,n} r_k[n] y_k[n]  +  W sum_k sigma_k / sum_k D_k
    s.t. sum_k x_k[n] = 1,   t_kin[n] x_k[n] <= y_k[n] <= t_max x_k[n],   t[n] = sum_k y_k[n],   x binary,
         e_n >= the secants of E_n on a grid of durations (its piecewise-linear interpolant),
         t_kin[n] <= t[n] <= t_max,   sum_n r_k[n] y_k[n] + sigma_k >= (1 + margin) D_k,   sigma >= 0,

where t_kin[n] is the kinematic minimum (M4) and y_k[n] the time GT k gets (all of t[n] for the scheduled
GT). HiGHS's relative gap is taken against the greedy plan's energy (a constant 1 is added to the
scaled objective, whose Dinkelbach value is near 0). W makes the relative shortfall come first.
Candidates x_k[n] are restricted to each slot's best-rate GTs, each GT's best-rate slots and the greedy
schedule's choice. Each schedule is played through the environment (``ReplayPolicy``), which measures
what the evaluator will score; the greedy schedule is kept unless a MILP schedule is better under the
feasibility-first rule (SciPy's HiGHS takes no incumbent, so this is the warm start). lambda is then the
played plan's energy per bit.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.optimize as so
import scipy.sparse as sps
import torch

from sagin_bench.env import Actions, BatchedEnv
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.physics.kinematics import step_toward
from sagin_bench.physics.scheduling import scheduled_gt
from sagin_bench.plan import Plan
from sagin_bench.results import run_key
from sagin_bench.scenario import Scenario
from sagin_bench.system import SystemModel

from .heuristics import PolicySolver
from .relaxation import continuous_from_plan, link_state, strongest_pairs

SHORTFALL_WEIGHT = 1e3
"""W: the weight of the relative shortfall against the Dinkelbach objective scaled by the greedy plan's energy."""


@dataclass(frozen=True)
class ScheduleOptions:
    """Deterministic caps of the schedule MILP (no wall time, except the safety net ``time_limit_s``)."""

    dinkelbach_rounds: int = 3
    """MILPs solved at most (each with the last played plan's energy per bit as price)."""
    tolerance: float = 1e-3
    """Stop when the played energy per bit changes by less than this fraction."""
    node_limit: int = 2000
    """HiGHS branch-and-bound nodes per MILP."""
    mip_rel_gap: float = 1e-3
    """HiGHS relative MIP gap."""
    time_limit_s: float = 300.0
    """Safety net per MILP, seconds (a hit is reported in the status)."""
    demand_margin: float = 1e-4
    """Demands raised by this fraction in the MILP: room for the evaluator's exact C2 test."""
    gts_per_slot: int = 8
    """Candidate GTs per slot (those of the best rates)."""
    slots_per_gt: int = 12
    """Candidate slots per GT (those of its best rates)."""
    energy_points: int = 12
    """Durations at which each slot's energy is interpolated."""
    fix_integral_lp: bool = True
    """Solve the LP relaxation first and fix the x it already makes 0/1 (exact in the other slots only: the
    MILP is then a restriction, much faster; the plan is still played and ranked against the greedy one)."""


@dataclass(frozen=True)
class Played:
    """A plan played through the environment and what the environment measured (the evaluator gives the score)."""

    plan: Plan
    bits_per_gt: np.ndarray
    """``[K]`` bits delivered (M17)."""
    energy_j: float
    """Total energy (M7)."""
    demand_bits: np.ndarray
    """``[K]`` D_k."""

    @property
    def energy_per_bit_j(self) -> float:
        """M18, inf when nothing is delivered."""
        total = float(self.bits_per_gt.sum())
        return self.energy_j / total if total > 0 else float("inf")

    @property
    def c2_met(self) -> bool:
        """Every GT's demand met (C2, the evaluator's exact test)."""
        return bool((self.bits_per_gt >= self.demand_bits).all())

    def rank(self) -> tuple[float, float, float]:
        """The tables' feasibility-first key of this plan (``results.run_key``; smaller is better)."""
        return run_key(self.bits_per_gt, self.demand_bits, self.energy_per_bit_j)


def play(scenario: Scenario, policy: PolicySolver, solver: str) -> Played:
    """Play ``policy`` through the environment and label its plan with ``solver``."""
    env = policy.play(scenario, 0)
    plan = dataclasses.replace(env.recorded_plan(), solver=solver)
    return Played(plan, env.bits_per_gt[0].numpy().copy(), float(env.energy_per_uav_j[0].sum()),
                  np.asarray(scenario.gts.demand_bits, dtype=np.float64))


class ReplayPolicy(PolicySolver):
    """Plays a fixed trajectory (``cells`` ``[N+1, J, 2]``, ``levels`` ``[N+1, J]``) with a given schedule
    (``gts`` ``[N]``) and slot durations (``slot_s`` ``[N]``); MA and RIS as every heuristic (not registered)."""

    name = "replay"

    def __init__(self, cells: np.ndarray, levels: np.ndarray, gts: np.ndarray, slot_s: np.ndarray) -> None:
        self.cells, self.levels = torch.as_tensor(cells), torch.as_tensor(levels)
        self.gts, self.slot_s = np.asarray(gts), np.asarray(slot_s, dtype=np.float64)

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        n, j = env.slot_index, env.num_uavs
        hor, ver = step_toward(env.cells[0], env.levels[0], self.cells[n + 1], self.levels[n + 1])
        slot = torch.full((j,), float(self.slot_s[n]), dtype=torch.float64)
        return self._actions(env, hor, ver, torch.full((j,), int(self.gts[n])), slot)


def slot_energy_curve_j(model: SystemModel, plan: Plan, durations_s: np.ndarray) -> np.ndarray:
    """``[N, G]`` the fleet's energy in slot n if it lasted ``durations_s[n, g]`` seconds (M5..M7), J."""
    positions = model.positions_m(torch.as_tensor(plan.cells), torch.as_tensor(plan.levels)).numpy()
    move = np.diff(positions, axis=0)                                                   # [N, J, 3]
    h = np.linalg.norm(move[..., :2], axis=-1)[:, None, :]                              # [N, 1, J]
    v = np.abs(move[..., 2])[:, None, :]
    t = durations_s[..., None]                                                          # [N, G, 1]
    power = propulsion_power_w(torch.as_tensor(h / t), torch.as_tensor(v / t), model.rotor).numpy()
    return (t * power).sum(axis=-1)


def kinematic_minimum_s(model: SystemModel, plan: Plan) -> np.ndarray:
    """``[N]`` the least slot duration that keeps every move within C3, C4 and C6 (M4)."""
    u = model.scenario.uavs
    positions = model.positions_m(torch.as_tensor(plan.cells), torch.as_tensor(plan.levels)).numpy()
    move = np.diff(positions, axis=0)
    h = np.linalg.norm(move[..., :2], axis=-1).max(axis=1) / u.vmax_h_mps
    v = np.abs(move[..., 2]).max(axis=1) / u.vmax_v_mps
    return np.maximum(np.maximum(h, v), u.slot_min_s)


@dataclass(frozen=True)
class Scheduled:
    """The schedule step's answer: the best played plan and how it was reached."""

    played: Played
    status: str
    """``greedy`` (no MILP schedule was better), ``milp`` or ``milp (time_limit)`` (the safety net was hit)."""
    milps: int
    """MILPs solved."""


def schedule_milp(scenario: Scenario, model: SystemModel, greedy: Played, options: ScheduleOptions,
                  solver: str) -> Scheduled:
    """Re-schedule ``greedy``'s trajectory by the MILP of the module docstring; the best played plan wins."""
    plan = greedy.plan
    u = scenario.uavs
    k, n = scenario.num_gts, plan.num_slots
    rates = link_state(model, continuous_from_plan(model, plan).positions_m[1:]).rates_bps.T / 1e6   # [K, N] Mbit/s
    greedy_gts = scheduled_gt(torch.as_tensor(plan.votes), k).numpy()
    candidates = strongest_pairs(rates, options.gts_per_slot, options.slots_per_gt)
    candidates[greedy_gts, np.arange(n)] = True
    kk, nn = np.nonzero(candidates)
    t_lo = np.minimum(kinematic_minimum_s(model, plan), u.slot_max_s)
    grid = t_lo[:, None] + (u.slot_max_s - t_lo)[:, None] * np.linspace(0.0, 1.0, options.energy_points)[None]
    energy = slot_energy_curve_j(model, plan, grid)                                     # [N, G]
    best, milps, stopped_by_time = greedy, 0, False
    price = greedy.energy_per_bit_j * 1e6 if np.isfinite(greedy.energy_per_bit_j) else 0.0   # J/Mbit
    began = time.perf_counter()
    for _ in range(options.dinkelbach_rounds):
        left = options.time_limit_s - (time.perf_counter() - began)
        if left <= 0:
            stopped_by_time = True
            break
        choice = _solve(rates, kk, nn, grid, energy, greedy, price, options, left)
        milps += 1
        if choice is None:
            break
        gts, slot_s, hit_time = choice
        stopped_by_time = stopped_by_time or hit_time
        played = play(scenario, ReplayPolicy(plan.cells, plan.levels, gts, slot_s), solver)
        if played.rank() < best.rank():
            best = played
        new_price = played.energy_per_bit_j * 1e6
        if not played.c2_met or abs(new_price - price) <= options.tolerance * price:
            break                               # C2 missed (a new price would not help), or Dinkelbach converged
        price = new_price
    status = ("greedy" if best is greedy else "milp") + (" (time_limit)" if stopped_by_time else "")
    return Scheduled(best, status, milps)


def _solve(rates: np.ndarray, kk: np.ndarray, nn: np.ndarray, grid: np.ndarray, energy: np.ndarray, greedy: Played,
           price: float, options: ScheduleOptions, time_limit_s: float) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """One MILP at Dinkelbach price ``price`` (J/Mbit); the schedule ``[N]`` and durations ``[N]``, and whether
    HiGHS stopped on the safety net, or None when it found no solution."""
    k, n = rates.shape
    c, g = len(kk), grid.shape[1]
    t_max = float(grid[0, -1])
    ix, iy, it, ie, isg, one = 0, c, 2 * c, 2 * c + n, 2 * c + 2 * n, 2 * c + 2 * n + k
    nv = one + 1
    r = rates[kk, nn]
    scale = max(greedy.energy_j, 1e-9)
    total_demand = float(greedy.demand_bits.sum()) / 1e6 or 1.0
    cost = np.zeros(nv)
    cost[iy:iy + c] = -price * r / scale
    cost[ie:ie + n] = 1.0 / scale
    cost[isg:one] = SHORTFALL_WEIGHT / total_demand
    cost[one] = 1.0         # a constant 1 (the variable is fixed): the Dinkelbach value is near 0, so HiGHS's
    #                         relative gap is taken against 1, i.e. against the greedy plan's energy
    cols = np.arange(c)
    rows: list[sps.csr_matrix] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []

    def add(data: np.ndarray, r_idx: np.ndarray, c_idx: np.ndarray, count: int, lower: np.ndarray,
            upper: np.ndarray) -> None:
        rows.append(sps.csr_matrix((data, (r_idx, c_idx)), shape=(count, nv)))
        lo.append(lower)
        hi.append(upper)

    add(np.ones(c), nn, ix + cols, n, np.ones(n), np.ones(n))                                  # one GT per slot
    add(np.concatenate([np.ones(c), -t_max * np.ones(c)]), np.concatenate([cols, cols]),
        np.concatenate([iy + cols, ix + cols]), c, np.full(c, -np.inf), np.zeros(c))           # y <= t_max x
    add(np.concatenate([np.ones(c), -grid[nn, 0]]), np.concatenate([cols, cols]),
        np.concatenate([iy + cols, ix + cols]), c, np.zeros(c), np.full(c, np.inf))            # y >= t_kin x
    slots = np.arange(n)
    add(np.concatenate([np.ones(c), -np.ones(n)]), np.concatenate([nn, slots]),
        np.concatenate([iy + cols, it + slots]), n, np.zeros(n), np.zeros(n))                  # t = sum y
    gts = np.arange(k)
    add(np.concatenate([r, np.ones(k)]), np.concatenate([kk, gts]), np.concatenate([iy + cols, isg + gts]), k,
        greedy.demand_bits / 1e6 * (1 + options.demand_margin), np.full(k, np.inf))           # demands
    slope = np.diff(energy, axis=1) / np.maximum(np.diff(grid, axis=1), 1e-12)                 # [N, G-1] secants
    intercept = energy[:, :-1] - slope * grid[:, :-1]
    line_rows = np.arange(n * (g - 1))
    line_slot = np.repeat(slots, g - 1)
    add(np.concatenate([np.ones(n * (g - 1)), -slope.reshape(-1)]), np.concatenate([line_rows, line_rows]),
        np.concatenate([ie + line_slot, it + line_slot]), n * (g - 1), intercept.reshape(-1),
        np.full(n * (g - 1), np.inf))                                                          # e >= secant
    lower = np.concatenate([np.zeros(2 * c), grid[:, 0], np.full(n, -np.inf), np.zeros(k), [1.0]])
    upper = np.concatenate([np.ones(c), np.full(c, t_max), np.full(n, t_max), np.full(n, np.inf), np.full(k, np.inf),
                            [1.0]])
    matrix = so.LinearConstraint(sps.vstack(rows, format="csr"), np.concatenate(lo), np.concatenate(hi))
    if options.fix_integral_lp:
        # the LP relaxation couples the slots only through the K demand rows, so at a vertex most slots'
        # x are already 0/1: fix those, and branch on the others
        relaxed = so.milp(cost, constraints=matrix, bounds=so.Bounds(lower, upper),
                          options={"time_limit": time_limit_s, "presolve": True})
        if relaxed.x is not None:
            x_lp = relaxed.x[ix:ix + c]
            fractional_slots = np.unique(nn[np.abs(x_lp - np.round(x_lp)) > 1e-6])
            fixed = ~np.isin(nn, fractional_slots)
            lower[ix:ix + c] = np.where(fixed, np.round(x_lp), 0.0)
            upper[ix:ix + c] = np.where(fixed, np.round(x_lp), 1.0)
    integrality = np.zeros(nv)
    integrality[ix:ix + c] = 1
    result = so.milp(cost, constraints=matrix, integrality=integrality, bounds=so.Bounds(lower, upper),
                     options={"node_limit": options.node_limit, "mip_rel_gap": options.mip_rel_gap,
                              "time_limit": time_limit_s, "presolve": True})
    if result.x is None:
        return None
    x = result.x[ix:ix + c]
    order = np.lexsort((-x, nn))                # per slot, the candidate of largest x (x is 0/1 up to 1e-6)
    first = order[np.r_[True, nn[order][1:] != nn[order][:-1]]]
    gts_out = np.zeros(n, dtype=np.int64)
    gts_out[nn[first]] = kk[first]
    slot_s = np.clip(result.x[it:it + n], grid[:, 0], t_max)
    return gts_out, slot_s, "time limit" in str(result.message).lower()
