"""The exact schedule step: with a rounded plan's trajectory fixed, MILPs choose each slot's GT and duration.

With the cells and levels fixed, GT k's rate in slot n, r_k[n], is known (M8..M15 at the slot-end
positions, with the best MA and the fleet's common co-phased profile toward k, as the rounding plays it),
and so is every UAV's move; the energy of slot n is a convex function E_n(t) of its duration (M5..M7:
the perspective t P(d / t) of the convex power curve, plus the climb energy). Feasibility comes first:

**Stage 1 (the worst GT's share).** Over every (GT, slot) pair, with every slot at t_max (more time only adds
bits),

    max z  s.t.  sum_k x_k[n] = 1,   sum_n r_k[n] t_max x_k[n] >= z (1 + margin) D_k,   x binary,

warm-started from the greedy schedule improved by a local search of moves and swaps (``raise_worst_share``),
whose search also polishes HiGHS's answer (its node cap leaves it short). z >= 1 proves that this trajectory
can meet every demand (C2) and the stage-1 schedule is such a plan; z < 1 at HiGHS's proven optimum would prove
it cannot (under a node cap it is only the best found).

**Stage 2 (energy per bit).** Per Dinkelbach price lambda (J/Mbit), warm-started from the last C2-feasible
schedule (stage 1's first):

    min  sum_n e_n - lambda sum_{k,n} r_k[n] y_k[n]  +  W sum_k sigma_k / (K D_k)
    s.t. sum_k x_k[n] = 1,   t_kin[n] x_k[n] <= y_k[n] <= t_max x_k[n],   t[n] = sum_k y_k[n],   x binary,
         e_n >= the secants of E_n on a grid of durations (its piecewise-linear interpolant),
         t_kin[n] <= t[n] <= t_max,   sum_n r_k[n] y_k[n] + sigma_k >= (1 + margin) D_k,   sigma >= 0,

where t_kin[n] is the kinematic minimum (M4) and y_k[n] the time GT k gets (all of t[n] for the scheduled
GT). When stage 1 reached every demand, sigma = 0: every demand is a hard constraint. Otherwise the penalty
W sigma_k / (K D_k) is the ranking's mean relative shortfall (``results.run_key``), weighted to come first.
HiGHS's relative gap is taken against the greedy plan's energy (a constant 1 is added to the scaled objective,
whose Dinkelbach value is near 0).

Speed-ups, dropped whenever they lose C2: stage 2 first restricts x_k[n] to each slot's best-rate GTs, each GT's
best-rate slots and the warm start's and the greedy schedule's pairs, and (``fix_integral_lp``) fixes the x the LP
relaxation already makes 0/1. First in every slot, branching only where the LP is fractional; that schedule is kept
if its objective is within the MIP gap of the LP's bound (``lp-completed``: no MILP could gain more than the gap);
HiGHS gives up on it once its dual bound rules that out. Else only in the slots where the LP keeps the warm
schedule's GT (so the warm schedule stays feasible and HiGHS returns it or better); if that MILP finds no schedule,
or its schedule misses a demand, the round is solved again over every pair without fixing. Each schedule is played
through the environment (``ReplayPolicy``), which measures what the evaluator will score; the best played plan under
the ranking's key (``Played.rank``: C2 met, then the mean relative shortfall, then energy per bit), the greedy one
included, is kept. lambda is then the played plan's energy per bit."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import highspy
import numpy as np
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
"""W: the weight of the mean relative shortfall against the Dinkelbach objective scaled by the greedy plan's
energy."""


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
    gts_per_slot: int | None = 8
    """Stage 2's candidate GTs per slot (those of the best rates; None: every pair, no restriction)."""
    slots_per_gt: int | None = 12
    """Stage 2's candidate slots per GT (those of its best rates)."""
    energy_points: int = 12
    """Durations at which each slot's energy is interpolated."""
    fix_integral_lp: bool = True
    """Solve stage 2's LP relaxation first and fix the x it already makes 0/1 (exact in the other slots only: the
    MILP is then a restriction, much faster; dropped in a round where it loses C2)."""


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
    """``greedy`` (no MILP schedule was better), ``share`` (stage 1's schedule), ``milp`` (a stage-2 schedule),
    ``lp-completed`` (a stage-2 schedule certified within the MIP gap by the LP relaxation),
    each followed by `` (time_limit)`` when the safety net was hit."""
    milps: int
    """MILPs solved (LP relaxations not counted)."""
    worst_share: float
    """Stage 1's optimum z: the largest worst share of (1 + margin) D_k any schedule on this trajectory reaches
    (nan when stage 1 found no schedule); >= 1 proves C2 reachable on it."""


@dataclass(frozen=True)
class _Instance:
    """What every MILP of one trajectory shares: rates, duration grid, slot energies and demands."""

    rates: np.ndarray
    """``[K, N]`` Mbit/s."""
    grid: np.ndarray
    """``[N, G]`` durations from t_kin[n] to t_max, seconds."""
    energy: np.ndarray
    """``[N, G]`` the fleet's slot energy at those durations, J."""
    demand_mbit: np.ndarray
    """``[K]`` (1 + margin) D_k, Mbit."""
    energy_scale_j: float
    """The greedy plan's energy, J (the objective's scale)."""

    @property
    def t_max(self) -> float:
        return float(self.grid[0, -1])


def schedule_milp(scenario: Scenario, model: SystemModel, greedy: Played, options: ScheduleOptions,
                  solver: str) -> Scheduled:
    """Re-schedule ``greedy``'s trajectory by the two stages of the module docstring; the best played plan wins."""
    plan = greedy.plan
    u = scenario.uavs
    k, n = scenario.num_gts, plan.num_slots
    rates = link_state(model, continuous_from_plan(model, plan).positions_m[1:]).rates_bps.T / 1e6   # [K, N] Mbit/s
    t_lo = np.minimum(kinematic_minimum_s(model, plan), u.slot_max_s)
    grid = t_lo[:, None] + (u.slot_max_s - t_lo)[:, None] * np.linspace(0.0, 1.0, options.energy_points)[None]
    inst = _Instance(rates, grid, slot_energy_curve_j(model, plan, grid),
                     greedy.demand_bits / 1e6 * (1 + options.demand_margin), max(greedy.energy_j, 1e-9))
    greedy_gts = scheduled_gt(torch.as_tensor(plan.votes), k).numpy()
    deadline = time.perf_counter() + options.time_limit_s

    def replay(gts: np.ndarray, slot_s: np.ndarray) -> Played:
        return play(scenario, ReplayPolicy(plan.cells, plan.levels, gts, slot_s), solver)

    best, best_label, milps = greedy, "greedy", 0
    share_gts, worst_share, hit_time = _max_worst_share(inst, greedy_gts, options, deadline)     # stage 1
    milps += 1
    warm: tuple[np.ndarray, np.ndarray] | None = None
    if share_gts is not None:
        share_slots = np.full(n, inst.t_max)
        share = replay(share_gts, share_slots)
        if share.rank() < best.rank():
            best, best_label = share, "share"
        if worst_share >= 1.0 and share.c2_met:
            warm = (share_gts, share_slots)
    hard = warm is not None
    restricted = strongest_pairs(rates, options.gts_per_slot, options.slots_per_gt)
    restricted[greedy_gts, np.arange(n)] = True
    if share_gts is not None:
        restricted[share_gts, np.arange(n)] = True
    may_restrict = not restricted.all() or options.fix_integral_lp
    price = best.energy_per_bit_j * 1e6 if np.isfinite(best.energy_per_bit_j) else 0.0     # J/Mbit
    for _ in range(options.dinkelbach_rounds):                                             # stage 2
        played = None
        for speed_ups in ((True, False) if may_restrict else (False,)):
            if time.perf_counter() >= deadline:
                hit_time = True
                break
            pairs = restricted | (_pairs_of(warm[0], k) if warm is not None else False) if speed_ups else None
            choice = _solve(inst, pairs, price, hard, warm, options, speed_ups and options.fix_integral_lp,
                            deadline - time.perf_counter())
            milps += 1
            if choice is None:
                continue                        # no schedule found: drop the speed-ups
            gts, slot_s, hit, how = choice
            hit_time = hit_time or hit
            played = replay(gts, slot_s)
            if played.rank() < best.rank():
                best, best_label = played, how
            if played.c2_met or not hard:
                break                           # else the speed-ups lost C2: the round again over every pair
        if played is None:
            break
        new_price = played.energy_per_bit_j * 1e6
        if not (played.c2_met or not hard) or abs(new_price - price) <= options.tolerance * price:
            break                               # C2 lost even over every pair, or Dinkelbach converged
        if played.c2_met:
            warm = (gts, slot_s)
        price = new_price
    return Scheduled(best, best_label + (" (time_limit)" if hit_time else ""), milps, worst_share)


def _pairs_of(gts: np.ndarray, k: int) -> np.ndarray:
    """``[K, N]`` the pairs a schedule ``gts`` ``[N]`` uses."""
    pairs = np.zeros((k, len(gts)), dtype=bool)
    pairs[gts, np.arange(len(gts))] = True
    return pairs


def _max_worst_share(inst: _Instance, greedy_gts: np.ndarray, options: ScheduleOptions,
                     deadline: float) -> tuple[np.ndarray | None, float, bool]:
    """Stage 1 over every (GT, slot) pair: the schedule ``[N]`` of the largest worst share z found, z, and whether
    the safety net stopped HiGHS. The greedy schedule is first improved by local search (``raise_worst_share``),
    HiGHS starts from that, and its answer is improved by the same search (HiGHS's node cap leaves it short on
    instances of 18 GTs and 80 slots; the search's moves and swaps close it in milliseconds)."""
    demanding = np.nonzero(inst.demand_mbit > 0)[0]            # a GT without demand never limits z
    if len(demanding) == 0:
        return greedy_gts, float("inf"), False
    gain = inst.rates[demanding] * inst.t_max / inst.demand_mbit[demanding, None]       # [K', N] share of D_k
    k, n = gain.shape
    # the greedy schedule on the demanding GTs (a slot given to another GT goes to the first demanding one)
    position = np.searchsorted(demanding, greedy_gts)
    greedy_sub = np.where(demanding[np.minimum(position, k - 1)] == greedy_gts, position, 0)
    start, reached = raise_worst_share(gain, greedy_sub)
    if reached >= 1.0:                                         # every demand reached: C2 proven on this trajectory
        return demanding[start], reached, False
    nv = k * n + 1                                             # x [K', N] (k-major), z
    iz = k * n
    cols = np.arange(k * n)
    one_gt = sps.csr_matrix((np.ones(k * n), (cols % n, cols)), shape=(n, nv))
    share = sps.csr_matrix((np.concatenate([gain.reshape(-1), -np.ones(k)]),
                            (np.concatenate([cols // n, np.arange(k)]), np.concatenate([cols, np.full(k, iz)]))),
                           shape=(k, nv))
    cost = np.zeros(nv)
    cost[iz] = -1.0
    initial = np.zeros(nv)
    initial[start * n + np.arange(n)] = 1.0
    initial[iz] = _worst_share(gain, start)
    x, hit = _highs(cost, sps.vstack([one_gt, share], format="csr"), np.concatenate([np.ones(n), np.zeros(k)]),
                    np.concatenate([np.ones(n), np.full(k, np.inf)]), np.zeros(nv), np.r_[np.ones(k * n), np.inf],
                    np.r_[np.ones(k * n), 0.0], options, deadline - time.perf_counter(), initial)
    found = start if x is None else x[:iz].reshape(k, n).argmax(axis=0)
    gts, worst = raise_worst_share(gain, found)
    if _worst_share(gain, start) > worst:
        gts, worst = start, _worst_share(gain, start)
    return demanding[gts], worst, hit


def _worst_share(gain: np.ndarray, gts: np.ndarray) -> float:
    """min_k sum_{n: gts[n] = k} gain[k, n] (``gain`` ``[K, N]``, ``gts`` ``[N]``)."""
    return float(np.bincount(gts, gain[gts, np.arange(len(gts))], minlength=gain.shape[0]).min())


def _min_except(share: np.ndarray, a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray:
    """min of ``share`` ``[K]`` over the GTs other than ``a`` and ``b`` (broadcast arrays of indices)."""
    out = np.full(np.broadcast(np.asarray(a), np.asarray(b)).shape, np.inf)
    for index in np.argsort(share, kind="stable")[:3][::-1]:       # the smallest share not excluded wins
        out = np.where((np.asarray(a) != index) & (np.asarray(b) != index), share[index], out)
    return out


def raise_worst_share(gain: np.ndarray, gts: np.ndarray, target: float = np.inf,
                      max_steps: int = 100_000) -> tuple[np.ndarray, float]:
    """Local search on the worst share min_k sum_{n: gts[n] = k} gain[k, n]: at each step the best of every move
    of one slot to the worst GT and every swap of one of its slots with another GT's, while that raises the
    worst share and it is below ``target``. Returns the schedule ``[N]`` and its worst share (``gain`` ``[K, N]``,
    any units, -inf where a pair is not allowed; ``gts`` ``[N]``)."""
    k, n = gain.shape
    gts = np.asarray(gts, dtype=np.int64).copy()
    slots = np.arange(n)
    share = np.bincount(gts, gain[gts, slots], minlength=k).astype(np.float64)
    for _ in range(max_steps):
        worst = int(np.argmin(share))
        current = share[worst]
        if current >= target:
            break
        donor = gts
        move = np.minimum(np.minimum(_min_except(share, worst, donor), share[worst] + gain[worst]),
                          share[donor] - gain[donor, slots])                                    # [N]
        move[donor == worst] = -np.inf
        mine, theirs = np.nonzero(gts == worst)[0], np.nonzero(gts != worst)[0]
        best_swap, swap = -np.inf, (0, 0)
        if len(mine) and len(theirs):
            other = gts[theirs][:, None]                                                         # [A, 1]
            to_worst = share[worst] + gain[worst, theirs][:, None] - gain[worst, mine][None]      # [A, B]
            to_other = share[other] - gain[other, theirs[:, None]] + gain[other, mine[None]]      # [A, B]
            value = np.minimum(np.minimum(_min_except(share, worst, other), to_worst), to_other)
            i, j = np.unravel_index(np.argmax(value), value.shape)
            best_swap, swap = float(value[i, j]), (int(theirs[i]), int(mine[j]))
        m = int(np.argmax(move))
        if max(move[m], best_swap) <= current + 1e-12 * abs(current):
            break
        if move[m] >= best_swap:
            share[gts[m]] -= gain[gts[m], m]
            share[worst] += gain[worst, m]
            gts[m] = worst
        else:
            a, b = swap
            other_gt = gts[a]
            share[other_gt] += gain[other_gt, b] - gain[other_gt, a]
            share[worst] += gain[worst, a] - gain[worst, b]
            gts[a], gts[b] = worst, other_gt
    return gts, float(share.min())


def _solve(inst: _Instance, pairs: np.ndarray | None, price: float, hard: bool,
           warm: tuple[np.ndarray, np.ndarray] | None, options: ScheduleOptions, fix_integral_lp: bool,
           time_limit_s: float) -> tuple[np.ndarray, np.ndarray, bool, str] | None:
    """One stage-2 MILP at Dinkelbach price ``price`` (J/Mbit) over the ``pairs`` ``[K, N]`` (None: all): the
    schedule ``[N]`` and durations ``[N]``, whether HiGHS stopped on the safety net, and how the schedule was found
    (``milp``, or ``lp-completed`` where the MILP over the LP relaxation's fractional slots alone is within
    ``options.mip_rel_gap`` of the LP's bound, ``_certified_completion``), or None when no solution was found.
    ``hard``: every demand a constraint (sigma = 0); ``warm``: a schedule and durations to start from."""
    rates, grid, energy = inst.rates, inst.grid, inst.energy
    k, n = rates.shape
    kk, nn = np.nonzero(pairs if pairs is not None else np.ones((k, n), dtype=bool))
    c, g = len(kk), grid.shape[1]
    t_max = inst.t_max
    ix, iy, it, ie, isg, one = 0, c, 2 * c, 2 * c + n, 2 * c + 2 * n, 2 * c + 2 * n + k
    nv = one + 1
    r = rates[kk, nn]
    cost = np.zeros(nv)
    cost[iy:iy + c] = -price * r / inst.energy_scale_j
    cost[ie:ie + n] = 1.0 / inst.energy_scale_j
    cost[isg:one] = SHORTFALL_WEIGHT / (k * np.maximum(inst.demand_mbit, 1e-12))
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
        inst.demand_mbit, np.full(k, np.inf))                                                  # demands
    slope = np.diff(energy, axis=1) / np.maximum(np.diff(grid, axis=1), 1e-12)                 # [N, G-1] secants
    intercept = energy[:, :-1] - slope * grid[:, :-1]
    line_rows = np.arange(n * (g - 1))
    line_slot = np.repeat(slots, g - 1)
    add(np.concatenate([np.ones(n * (g - 1)), -slope.reshape(-1)]), np.concatenate([line_rows, line_rows]),
        np.concatenate([ie + line_slot, it + line_slot]), n * (g - 1), intercept.reshape(-1),
        np.full(n * (g - 1), np.inf))                                                          # e >= secant
    lower = np.concatenate([np.zeros(2 * c), grid[:, 0], np.full(n, -np.inf), np.zeros(k), [1.0]])
    upper = np.concatenate([np.ones(c), np.full(c, t_max), np.full(n, t_max), np.full(n, np.inf),
                            np.zeros(k) if hard else np.full(k, np.inf), [1.0]])
    matrix = sps.vstack(rows, format="csr")
    row_lo, row_hi = np.concatenate(lo), np.concatenate(hi)
    initial = None if warm is None else _warm_point(inst, kk, nn, intercept, slope, r, warm[0], warm[1], nv)
    if fix_integral_lp:
        # the LP relaxation couples the slots only through the K demand rows, so at a vertex most slots'
        # x are already 0/1: fix those, and branch on the others
        relaxed, _ = _highs(cost, matrix, row_lo, row_hi, lower, upper, None, options, time_limit_s, None)
        if relaxed is not None:
            certified = _certified_completion(cost, matrix, row_lo, row_hi, lower, upper, nn, relaxed[ix:ix + c],
                                              float(cost @ relaxed), options, time_limit_s)
            if certified is not None:
                return (_largest_per_slot(kk, nn, certified[ix:ix + c], n),
                        np.clip(certified[it:it + n], grid[:, 0], t_max), False, "lp-completed")
        if relaxed is not None and hard:
            # a warm start near the LP's vertex: its per-slot largest x, repaired by the worst-share search over
            # the candidate pairs until every demand is reached (every slot at t_max)
            repaired = _repair_toward(inst, kk, nn, relaxed[ix:ix + c])
            if repaired is not None:
                initial = _warm_point(inst, kk, nn, intercept, slope, r, repaired, np.full(n, t_max), nv)
        if relaxed is not None:
            x_lp = relaxed[ix:ix + c]
            # free the fractional slots and those where the LP leaves the warm schedule (so it stays feasible)
            leaves_warm = (np.round(x_lp) == 1) & (initial[ix:ix + c] == 0) if initial is not None else False
            lower[ix:ix + c], upper[ix:ix + c] = _fixed_where_integral(nn, x_lp, leaves_warm)
    integrality = np.zeros(nv)
    integrality[ix:ix + c] = 1
    x_all, hit = _highs(cost, matrix, row_lo, row_hi, lower, upper, integrality, options, time_limit_s, initial)
    if x_all is None:
        return None
    gts_out = _largest_per_slot(kk, nn, x_all[ix:ix + c], n)      # x is 0/1 up to 1e-6
    slot_s = np.clip(x_all[it:it + n], grid[:, 0], t_max)
    return gts_out, slot_s, hit, "milp"


def _largest_per_slot(kk: np.ndarray, nn: np.ndarray, x: np.ndarray, n: int) -> np.ndarray:
    """``[N]`` per slot, the candidate pair's GT of largest ``x`` ``[C]`` (pairs ``kk``, ``nn``)."""
    order = np.lexsort((-x, nn))
    first = order[np.r_[True, nn[order][1:] != nn[order][:-1]]]
    gts = np.zeros(n, dtype=np.int64)
    gts[nn[first]] = kk[first]
    return gts


def _certified_completion(cost: np.ndarray, matrix: sps.csr_matrix, row_lo: np.ndarray, row_hi: np.ndarray,
                          lower: np.ndarray, upper: np.ndarray, nn: np.ndarray, x_lp: np.ndarray, lp_bound: float,
                          options: ScheduleOptions, time_limit_s: float) -> np.ndarray | None:
    """Stage 2's MILP with every slot whose LP x (``x_lp`` ``[C]``, the first C variables, pairs' slots ``nn``) is
    already 0/1 fixed to it, branching only in the slots the LP leaves fractional: its solution if its objective is
    within ``options.mip_rel_gap`` of ``lp_bound``, the LP relaxation's optimum over the same pairs (so within the
    gap HiGHS is asked to close of the unrestricted MILP's optimum); else None.

    The relaxation couples the slots only through the K demand rows, so its vertex leaves few slots fractional
    (30 of 100 on ``dense_gts`` 0): this MILP is small, where the one that also frees every slot the warm
    schedule differs in took seconds at its root."""
    c = len(nn)
    fixed_lower, fixed_upper = lower.copy(), upper.copy()
    fixed_lower[:c], fixed_upper[:c] = _fixed_where_integral(nn, x_lp, False)
    integrality = np.zeros(len(cost))
    integrality[:c] = 1
    gap = options.mip_rel_gap
    # the test below (v - b <= gap |v|) needs v <= b / (1 - gap) for b >= 0, v <= b / (1 + gap) for b < 0: HiGHS
    # gives up once its dual bound is above that (no_ris 101: after 0.0x s instead of 0.5-6.7 s)
    cutoff = (lp_bound / (1.0 - gap) if lp_bound >= 0 else lp_bound / (1.0 + gap)) + 1e-9
    x, _ = _highs(cost, matrix, row_lo, row_hi, fixed_lower, fixed_upper, integrality, options, time_limit_s, None,
                  give_up_above=cutoff)
    if x is None:
        return None
    value = float(cost @ x)
    return x if value - lp_bound <= gap * max(abs(value), 1e-12) else None


def _fixed_where_integral(nn: np.ndarray, x_lp: np.ndarray, also_free: np.ndarray | bool) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """Bounds ``[C]`` on the pairs' x: each slot (``nn``) where the LP's ``x_lp`` is fractional, or where a pair
    is marked in ``also_free``, is free in [0, 1]; every other x is fixed to its rounded LP value."""
    free = np.isin(nn, nn[(np.abs(x_lp - np.round(x_lp)) > 1e-6) | also_free])
    return np.where(free, 0.0, np.round(x_lp)), np.where(free, 1.0, np.round(x_lp))


def _warm_point(inst: _Instance, kk: np.ndarray, nn: np.ndarray, intercept: np.ndarray, slope: np.ndarray,
                r: np.ndarray, gts: np.ndarray, slot_s: np.ndarray, nv: int) -> np.ndarray | None:
    """Stage 2's variables for the schedule ``gts`` ``[N]`` and durations ``slot_s`` ``[N]`` (None when it uses
    a pair that is not a candidate)."""
    k, n = inst.rates.shape
    c = len(kk)
    ix, iy, it, ie, isg = 0, c, 2 * c, 2 * c + n, 2 * c + 2 * n
    chosen = kk == gts[nn]
    if chosen.sum() != n:
        return None
    point = np.zeros(nv)
    point[ix:ix + c] = chosen
    point[iy:iy + c] = chosen * slot_s[nn]
    point[it:it + n] = slot_s
    point[ie:ie + n] = (intercept + slope * slot_s[:, None]).max(axis=1)
    point[isg:isg + k] = np.maximum(inst.demand_mbit - np.bincount(kk, r * point[iy:iy + c], k), 0.0)
    point[-1] = 1.0
    return point


def _repair_toward(inst: _Instance, kk: np.ndarray, nn: np.ndarray, x_lp: np.ndarray) -> np.ndarray | None:
    """The schedule ``[N]`` of the largest LP x per slot over the candidate pairs, changed by ``raise_worst_share``
    (candidate pairs only, every slot at t_max) until every demand is reached; None if it is not reached."""
    k, n = inst.rates.shape
    demanding = inst.demand_mbit > 0
    gain = np.full((k, n), -np.inf)
    gain[kk, nn] = inst.rates[kk, nn] * inst.t_max / np.where(demanding, inst.demand_mbit, 1.0)[kk]
    gain[~demanding] = np.where(np.isfinite(gain[~demanding]), 1e30, -np.inf)       # never the worst
    gts, worst = raise_worst_share(gain, _largest_per_slot(kk, nn, x_lp, n), target=1.0)
    return gts if worst >= 1.0 else None


def _highs(cost: np.ndarray, matrix: sps.csr_matrix, row_lo: np.ndarray, row_hi: np.ndarray, lower: np.ndarray,
           upper: np.ndarray, integrality: np.ndarray | None, options: ScheduleOptions, time_limit_s: float,
           initial: np.ndarray | None, give_up_above: float = np.inf) -> tuple[np.ndarray | None, bool]:
    """min cost x s.t. row_lo <= matrix x <= row_hi, lower <= x <= upper (x_i integer where ``integrality`` is 1;
    None: the LP relaxation) by HiGHS, from the feasible point ``initial`` if given: (x or None when no solution
    was found, whether the time limit stopped it). A MILP is interrupted once its dual bound exceeds
    ``give_up_above`` (every solution it could still return is above it; the search until then is unchanged)."""
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    # one thread: the same schedules (no_ris 101: both schedule steps bit for bit) at 7-10 % less CPU, and no worker
    # threads competing with the runner's other job
    h.setOptionValue("threads", 1)
    h.setOptionValue("time_limit", max(float(time_limit_s), 1e-3))
    h.setOptionValue("presolve", "on")
    if integrality is not None:
        h.setOptionValue("mip_max_nodes", int(options.node_limit))
        h.setOptionValue("mip_rel_gap", float(options.mip_rel_gap))
    a = matrix.tocsc()
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = a.shape[1], a.shape[0]
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = cost, lower, upper
    lp.row_lower_, lp.row_upper_ = row_lo, row_hi
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = a.indptr, a.indices, a.data
    if integrality is not None:
        lp.integrality_ = [highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
                           for i in integrality]
    h.passModel(lp)
    if initial is not None:
        solution = highspy.HighsSolution()
        solution.col_value = list(initial)
        solution.value_valid = True
        h.setSolution(solution)
    if integrality is not None and np.isfinite(give_up_above):
        def interrupt(event: highspy.highs.HighsCallbackEvent) -> None:
            if event.data_out.mip_dual_bound > give_up_above:
                event.interrupt()
        h.cbMipInterrupt += interrupt
    h.run()
    status = h.getModelStatus()
    hit = status == highspy.HighsModelStatus.kTimeLimit
    if h.getInfo().primal_solution_status != 2:          # 2: a feasible solution
        return None, hit
    return np.asarray(h.getSolution().col_value), hit
