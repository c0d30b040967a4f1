"""Successive convex approximation (SCA) of the relaxation, in CVXPY with Clarabel (docs/oracle.md).

Each iteration solves one second-order-cone program, built once per instance with ``cp.Parameter``
(DPP) and re-solved with new expansion points:

- energy (M6, M7): an upper bound, with Zeng's slack for the induced-power term linearised at the last
  iterate (``induced_slack``);
- rates (M14, M15): a concave lower bound, the tangent of B log2(1 + gamma sum_j c_j / u_j) in the
  squared distances u (convex in u), with the LoS probabilities, MA positions and RIS array factors
  frozen at the last iterate (``RateTangent``);
- bits (M17 with time shares): the product share * rate bounded below by a difference of squares;
- a trust region on the positions, since the frozen factors are exact only at the expansion point.

Two phases: ``feasibility`` minimises the demand shortfall (C2) until it is zero, or stops improving
(then the shortfall reached is kept as a cap); ``efficiency`` runs Dinkelbach on energy per bit (M18)
subject to the demands. A step is accepted only if the exact relaxed objective (``relaxed_score``)
improves, so the iterates' true objective is monotone.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sps

from sagin_bench.system import SystemModel

from .relaxation import ContinuousPlan, LinkState, RelaxedScore, link_state, relaxed_score, strongest_pairs

OK_STATUSES = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
log = logging.getLogger(__name__)
"""One INFO line per iteration (``logging.basicConfig(level=logging.INFO)`` to see them)."""


@dataclass(frozen=True)
class ScaOptions:
    """Stopping rules and numerics of the SCA loop."""

    max_iterations: int = 40
    """Cap on subproblems solved (accepted or not)."""
    tolerance: float = 1e-4
    """Stop when an accepted step improves the phase's objective by less than this fraction."""
    time_limit_s: float = 3600.0
    """Safety net: stop after this much wall time (status ``time_limit``); the budget is ``max_iterations``."""
    trust_m: float = 20.0
    """Initial trust radius on every coordinate of every position, metres."""
    trust_min_m: float = 0.25
    """Stop when rejected steps shrink the trust radius below this."""
    trust_max_m: float = 160.0
    """Largest trust radius."""
    solver_tolerance: float = 1e-6
    """Clarabel's gap and feasibility tolerances (its 1e-8 default stalls on these problems)."""
    solver_max_iterations: int = 50
    """Clarabel's interior-point iterations per subproblem. A solve takes 30-40; on ``swarm`` the primal
    residual stalls near 1e-6 and Clarabel's default 200 ended in a failure after a minute, where 50 end
    ``optimal_inaccurate`` with the gap closed (a step is accepted only if the exact relaxed merit improves)."""
    direct_solve_method: str = "qdldl"
    """Clarabel's linear-system solver: ``qdldl`` (single-threaded) gives the same iterates as the default on
    ``dense_gts`` and an SCA iteration 3.6x faster on the J = 16 scaling member and 4.4x on ``swarm``, where the
    default chose the multithreaded ``faer`` that competes with the runner's other worker."""
    demand_margin: float = 0.03
    """The subproblems deliver the demands raised by this fraction: room for the frozen factors' error (a
    step is accepted only if the true demands still hold) and for the rounding's losses."""
    gts_per_slot: int | None = None
    """Time shares only for the (GT, slot) pairs of ``relaxation.strongest_pairs`` at the start (these GTs
    per slot, and ``slots_per_gt`` slots per GT, by the start's rates) and those the start already uses;
    the other shares are 0. Applied only where K >= 3 ``gts_per_slot`` (on ``deep_urban`` and ``no_ris``,
    K = 18, restricting to 8 GTs per slot left 9-26x more of the demand unmet); None: every pair (the full
    relaxation). Most of a subproblem's rows are per pair, so on many GTs this is what makes an iteration
    cheap."""
    slots_per_gt: int | None = None


@dataclass(frozen=True)
class ScaIteration:
    """One SCA iteration's log line."""

    iteration: int
    phase: str
    status: str
    accepted: bool
    objective: float
    """The subproblem's optimal value (kJ, or demand fraction in the feasibility phase)."""
    energy_per_bit_j: float
    """True relaxed M18 of the iterate after this step."""
    shortfall_bits: float
    step_m: float
    """Largest coordinate change of the positions proposed, metres."""
    trust_m: float
    solve_s: float


@dataclass
class ScaResult:
    """The SCA's final iterate, its exact relaxed score and the log."""

    plan: ContinuousPlan
    score: RelaxedScore
    status: str
    """``converged``, ``max_iterations``, ``time_limit``, ``trust_region`` (no improving step left) or
    ``demands_unmet`` (converged, but the relaxation could not meet every demand)."""
    links: LinkState
    """``link_state`` of the final iterate (kept so callers need not recompute it)."""
    log: list[ScaIteration] = field(default_factory=list)


def induced_slack(horizontal_m: np.ndarray, slot_s: np.ndarray, v0_mps: float) -> np.ndarray:
    """Zeng's slack for M6's induced term: Z = t (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2), V = h / t.

    It satisfies t^4 / Z^2 = Z^2 + h^2 / v0^2, and P1 Z is the slot's induced energy. Shapes broadcast.
    """
    v2 = (horizontal_m / slot_s) ** 2 / v0_mps**2
    inner = 1.0 / (np.sqrt(1.0 + v2 * v2 / 4.0) + v2 / 2.0)   # = sqrt(1 + x^2/4) - x/2 without cancellation
    return slot_s * np.sqrt(inner)


def surrogate_induced_slack(move_m: np.ndarray, slot_s: np.ndarray, expansion_move_m: np.ndarray,
                            expansion_slack: np.ndarray, v0_mps: float) -> np.ndarray:
    """The least Z with t^4 / Z^2 <= Z_l^2 + 2 Z_l (Z - Z_l) + (2 dq_l . dq - |dq_l|^2) / v0^2 (the SCA's
    constraint), by bisection; >= ``induced_slack`` everywhere, equal at the expansion point.

    Args:
        move_m: ``[..., 2]`` horizontal move dq; ``expansion_move_m`` the same at the expansion point.
        slot_s: ``[...]`` t; ``expansion_slack``: ``[...]`` Z_l.
    """
    lin = (2.0 * (expansion_move_m * move_m).sum(-1) - (expansion_move_m**2).sum(-1)) / v0_mps**2
    lo = np.full_like(slot_s, 1e-9)
    hi = np.full_like(slot_s, 1e6)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        ok = slot_s**4 / mid**2 <= expansion_slack**2 + 2.0 * expansion_slack * (mid - expansion_slack) + lin
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    return hi


@dataclass(frozen=True)
class RateTangent:
    """The concave lower bound of every (GT, slot) rate at an expansion point (M14, M15).

    With P_LoS, the MA offsets and the array factors frozen, g_k = sum_j (c_j / u_j + e_j / v_j) with u, v the
    squared antenna-GT and antenna-RIS distances; r = B log2(1 + gamma g) is convex in (u, v), so its
    tangent is a global under-estimator, and u, v are convex in the position, so the bound is concave there.
    All arrays ``[N, K, J]`` unless stated; distances in metres, rates in bit/s.
    """

    rate_bps: np.ndarray
    """``[N, K]`` rate at the expansion point."""
    direct: np.ndarray
    """c_j = P_LoS xi, frozen."""
    cascade: np.ndarray
    """e_j = (1 - P_LoS) |h|^2 v, frozen."""
    bandwidth_hz: float
    """B: the rate is B log2(1 + gamma g)."""
    gamma: float
    """P / (B N0)."""
    slope_u: np.ndarray
    """-dr/du >= 0, bit/s per m^2."""
    slope_v: np.ndarray
    """-dr/dv >= 0."""
    u: np.ndarray
    v: np.ndarray
    gt_target_m: np.ndarray
    """``[N, K, J, 3]`` w_k minus the UAV's MA offset: u = |q - target|^2 for the UAV centre q."""
    ris_target_m: np.ndarray
    """``[N, K, J, 3]`` the RIS reference element minus the MA offset."""

    @classmethod
    def at(cls, model: SystemModel, centres_m: np.ndarray, links: LinkState) -> RateTangent:
        """The tangent at the centres ``[N, J, 3]`` whose ``link_state`` is ``links``."""
        sc = model.scenario
        radio = sc.radio
        gamma = sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
        u, v = links.distance_m**2, links.ris_distance_m**2
        direct = links.p_los * radio.xi                                                  # gain = direct / u
        cascade = (1.0 - links.p_los) * links.cascaded_power * v                         # gain = cascade / v
        gain = (direct / u + cascade / v).sum(-1, keepdims=True)
        scale = radio.bandwidth_hz / math.log(2.0) * gamma / (1.0 + gamma * gain)
        offset = links.antenna_m - centres_m[:, None]
        gt = model.gt_m.numpy()[None, :, None, :]
        ris = np.asarray(model.ris.position_m)
        return cls(links.rates_bps, direct, cascade, radio.bandwidth_hz, gamma, scale * direct / u**2,
                   scale * cascade / v**2, u, v, gt - offset, ris - offset)

    def frozen_rate_bps(self, centres_m: np.ndarray) -> np.ndarray:
        """``[N, K]`` the rate with P_LoS, MA offsets and array factors frozen, at centres ``[N, J, 3]``: the
        convex function whose tangent ``lower_bound_bps`` is (M14, M15 with frozen factors)."""
        q = centres_m[:, None]
        u = ((q - self.gt_target_m) ** 2).sum(-1)
        v = ((q - self.ris_target_m) ** 2).sum(-1)
        return self.bandwidth_hz * np.log2(1.0 + self.gamma * (self.direct / u + self.cascade / v).sum(-1))

    def lower_bound_bps(self, centres_m: np.ndarray) -> np.ndarray:
        """``[N, K]`` the bound at other centres ``[N, J, 3]``."""
        q = centres_m[:, None]
        du = ((q - self.gt_target_m) ** 2).sum(-1) - self.u
        dv = ((q - self.ris_target_m) ** 2).sum(-1) - self.v
        return self.rate_bps - (self.slope_u * du + self.slope_v * dv).sum(-1)


def _rotated_soc(x: cp.Expression, y: cp.Expression, z: cp.Expression) -> cp.Constraint:
    """x^2 <= y z with y, z >= 0, elementwise over equal-shaped expressions, as one vectorised cone."""
    x, y, z = cp.vec(x, order="C"), cp.vec(y, order="C"), cp.vec(z, order="C")
    return cp.SOC(y + z, cp.vstack([2 * x, y - z]), axis=0)


class ScaSubproblem:
    """The convex subproblem of one instance, built once (DPP); ``solve`` sets the parameters and solves.

    Units inside: lengths in ``length_m`` (half the grid's larger side) about the grid centre, seconds,
    kJ, Mbit, Mbit/s, so every number the solver sees is O(1e-3 .. 1e3).
    """

    def __init__(self, model: SystemModel, start: ContinuousPlan, share_scale: float, options: ScaOptions,
                 pairs: np.ndarray) -> None:
        """``pairs``: ``[K, N]`` the (GT, slot) pairs that may get a time share."""
        sc = model.scenario
        g, fleet, rotor = sc.grid, sc.uavs, model.rotor
        n, j, k = start.slot_s.shape[0], sc.num_uavs, sc.num_gts
        self.model, self.options, self.shape = model, options, (n, j, k)
        self.length_m = 0.5 * max(g.nx - 1, g.ny - 1) * g.cell_m
        self.origin_m = np.array([0.5 * (g.nx - 1) * g.cell_m, 0.5 * (g.ny - 1) * g.cell_m, 0.0])
        ell = self.length_m
        self.start_m = start.positions_m[0]
        start_scaled = (self.start_m - self.origin_m) / ell                                # [J, 3]

        self.pos = [cp.Variable((n, j), name=f"pos_{a}") for a in "xyz"]
        t = self.t = cp.Variable(n, name="slot")
        hor, upper, parasite = cp.Variable((n, j), nonneg=True), cp.Variable((n, j), nonneg=True), \
            cp.Variable((n, j), nonneg=True)
        induced, induced_aux, climb = cp.Variable((n, j), nonneg=True), cp.Variable((n, j), nonneg=True), \
            cp.Variable((n, j), nonneg=True)
        sq, tangent = cp.Variable((n, j), nonneg=True), cp.Variable((n, j), nonneg=True)
        self.pair_gt, self.pair_slot = np.nonzero(pairs)                                  # [P] each, (k, n) order
        m = len(self.pair_gt)
        self.tau = cp.Variable(m, nonneg=True, name="shares")
        rho, bits = cp.Variable(m), cp.Variable(m)
        self.shortfall = cp.Variable(k, nonneg=True)

        moves = [p - cp.vstack([start_scaled[None, :, a], p[:-1]]) for a, p in enumerate(self.pos)]
        tt = cp.reshape(t, (n, 1), order="C") @ np.ones((1, j))                            # t[n] per UAV
        step_cells = g.cell_m / ell
        lo = np.array([0.0, 0.0, g.level_min * g.level_m]) - self.origin_m
        hi = np.array([(g.nx - 1) * g.cell_m, (g.ny - 1) * g.cell_m, g.level_max * g.level_m]) - self.origin_m

        # parameters: the expansion point
        self.centre = [cp.Parameter((n, j)) for _ in range(3)]
        self.trust = cp.Parameter(nonneg=True)
        self.move_l = [cp.Parameter((n, j)) for _ in range(2)]
        self.slack_l = cp.Parameter((n, j), nonneg=True)
        self.slack_const = cp.Parameter((n, j))
        self.coef_sq = cp.Parameter(m * j, nonpos=True)
        self.coef_pos = [cp.Parameter(m * j) for _ in range(3)]
        self.rate_const = cp.Parameter(m)
        self.sum_l = cp.Parameter(m, nonneg=True)
        self.sum_l_sq = cp.Parameter(m, nonneg=True)
        self.price = cp.Parameter(nonneg=True)
        self.shortfall_cap = cp.Parameter(k, nonneg=True)

        # rate rows: pair p <- sum_j coef[(p, j)] * value[(n_p, j)]
        ones = lambda rows, cols, shape: sps.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=shape)  # noqa: E731
        repeat = ones(np.arange(m * j), (self.pair_slot[:, None] * j + np.arange(j)).reshape(-1), (m * j, n * j))
        collapse = sps.kron(sps.identity(m), np.ones((1, j)), format="csr")
        per_slot = ones(self.pair_slot, np.arange(m), (n, m))                              # slot <- its pairs
        per_gt = ones(self.pair_gt, np.arange(m), (k, m))                                  # GT <- its pairs
        flat = lambda e: cp.vec(e, order="C")  # noqa: E731 - local shorthand
        rate_lb = self.rate_const + collapse @ (cp.multiply(self.coef_sq, repeat @ flat(sq)) + sum(
            cp.multiply(c, repeat @ flat(p)) for c, p in zip(self.coef_pos, self.pos, strict=True)))
        v0 = rotor.v0_mps
        tangent_rhs = (self.slack_const + 2 * cp.multiply(self.slack_l, induced)
                       + (2 * ell**2 / v0**2) * (cp.multiply(self.move_l[0], moves[0])
                                                 + cp.multiply(self.move_l[1], moves[1])))
        self.c_share = share_scale                 # sqrt(Mbit/s per s): makes c tau and rho / c comparable
        s = self.c_share * self.tau + rho / self.c_share
        d = self.c_share * self.tau - rho / self.c_share
        self.target = cp.Parameter(k, nonneg=True)                                          # Mbit to deliver
        constraints = [
            t >= fleet.slot_min_s, t <= fleet.slot_max_s,
            *[p >= lo[a] / ell for a, p in enumerate(self.pos)], *[p <= hi[a] / ell for a, p in enumerate(self.pos)],
            *[cp.abs(p - c) <= self.trust for p, c in zip(self.pos, self.centre, strict=True)],
            cp.abs(moves[0]) + cp.abs(moves[1]) <= step_cells,                              # one cell (L1)
            cp.SOC(flat(hor), cp.vstack([flat(moves[0]), flat(moves[1])]), axis=0),         # hor >= |dq|
            hor <= fleet.vmax_h_mps * tt / ell,                                              # C3
            cp.abs(moves[2]) <= climb, climb <= g.level_m / ell, climb <= fleet.vmax_v_mps * tt / ell,  # C4, one level
            _rotated_soc(hor, tt, upper),                                                    # upper >= hor^2 / t
            _rotated_soc(upper, hor, parasite),                                              # parasite >= hor^3 / t^2
            _rotated_soc(tt, induced, induced_aux),                                          # aux >= t^2 / Z
            tangent <= tangent_rhs,                                                          # parameters: linear rows
            _rotated_soc(induced_aux, tangent, np.ones((n, j))),                            # aux^2 <= tangent
            cp.SOC(flat(sq) + 1, cp.vstack([2 * flat(p) for p in self.pos] + [flat(sq) - 1]), axis=0),
            per_slot @ self.tau <= t,
            rho <= rate_lb,
            bits <= (2 * cp.multiply(self.sum_l, s) - self.sum_l_sq) / 4 - cp.square(d) / 4,
            per_gt @ bits + self.shortfall >= self.target,
        ]
        energy_kj = (rotor.P0_w * (j * cp.sum(t) + 3 * ell**2 / rotor.U_tip_mps**2 * cp.sum(upper))
                     + rotor.P1_w * cp.sum(induced)
                     + 0.5 * rotor.d0 * rotor.rho_kg_m3 * rotor.s * rotor.G_m2 * ell**3 * cp.sum(parasite)
                     + rotor.P2_w_per_mps * ell * cp.sum(climb)) / 1e3
        self.energy_kj, self.bits = energy_kj, bits
        total_demand = float(np.sum(sc.gts.demand_bits)) / 1e6 or 1.0
        self.feasibility = cp.Problem(cp.Minimize(cp.sum(self.shortfall) / total_demand + 1e-6 * energy_kj),
                                      constraints)
        self.efficiency = cp.Problem(cp.Minimize(energy_kj - self.price * cp.sum(bits)),
                                     [*constraints, self.shortfall <= self.shortfall_cap])
        for problem in (self.feasibility, self.efficiency):
            assert problem.is_dcp(dpp=True), "the SCA subproblem must pass CVXPY's DCP (and DPP) rules"

    def set_point(self, plan: ContinuousPlan, tangent: RateTangent, trust_m: float) -> None:
        """Expand every bound at ``plan`` (its ``tangent``) with the given trust radius."""
        n, j, k = self.shape
        ell, model = self.length_m, self.model
        scaled = (plan.positions_m - self.origin_m) / ell                                  # [N+1, J, 3]
        for a in range(3):
            self.centre[a].value = scaled[1:, :, a]
        self.trust.value = trust_m / ell
        move = np.diff(plan.positions_m, axis=0)
        for a in range(2):
            self.move_l[a].value = move[..., a] / ell
        slack = induced_slack(np.linalg.norm(move[..., :2], axis=-1), plan.slot_s[:, None], model.rotor.v0_mps)
        self.slack_l.value = slack
        self.slack_const.value = -slack**2 - (move[..., :2] ** 2).sum(-1) / model.rotor.v0_mps**2
        # rate tangent in the scaled coordinates: u = ell^2 (sq - 2 q.w~ + |w~|^2), w~ = (target - origin) / ell
        su = tangent.slope_u * ell**2 / 1e6                                                 # [N, K, J]
        sv = tangent.slope_v * ell**2 / 1e6
        wt = (tangent.gt_target_m - self.origin_m) / ell
        rt = (tangent.ris_target_m - self.origin_m) / ell
        kk, nn = self.pair_gt, self.pair_slot
        per_pair = lambda a: a[nn, kk].reshape(-1)  # noqa: E731 - [N, K, J] -> (p, j), or [N, K] -> p
        self.coef_sq.value = per_pair(-(su + sv))
        for a in range(3):
            self.coef_pos[a].value = per_pair(2 * (su * wt[..., a] + sv * rt[..., a]))
        const = tangent.rate_bps / 1e6 - (su * ((wt**2).sum(-1) - tangent.u / ell**2)
                                          + sv * ((rt**2).sum(-1) - tangent.v / ell**2)).sum(-1)   # [N, K]
        self.rate_const.value = per_pair(const)
        sums = self.c_share * plan.shares_s[kk, nn] + per_pair(tangent.rate_bps / 1e6) / self.c_share
        self.sum_l.value = sums
        self.sum_l_sq.value = sums**2

    def solve(self, phase: str, price_kj_per_mbit: float, target_bits: np.ndarray,
              shortfall_cap_bits: np.ndarray) -> tuple[str, float]:
        """Solve the phase's problem at the current point; returns (CVXPY status, optimal value)."""
        self.target.value = target_bits / 1e6
        self.price.value = max(price_kj_per_mbit, 0.0)
        self.shortfall_cap.value = np.maximum(shortfall_cap_bits, 0.0) / 1e6
        problem = self.feasibility if phase == "feasibility" else self.efficiency
        tol = self.options.solver_tolerance
        try:
            with warnings.catch_warnings():
                # CVXPY warns "Solution may be inaccurate" with the status optimal_inaccurate, which is returned;
                # the caller keeps a step only if the exact score improves, so the warning is noise on stderr
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                problem.solve(solver=cp.CLARABEL, ignore_dpp=True, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol,
                              max_iter=self.options.solver_max_iterations,
                              direct_solve_method=self.options.direct_solve_method)
        except cp.SolverError as exc:
            return f"solver_error: {exc}".splitlines()[0], math.nan
        return problem.status, float(problem.value) if problem.value is not None else math.nan

    def candidate(self) -> ContinuousPlan:
        """The subproblem's solution as a continuous plan (shares clipped into the slot)."""
        ell = self.length_m
        pos = np.stack([p.value for p in self.pos], axis=-1) * ell + self.origin_m          # [N, J, 3]
        t = np.asarray(self.t.value, dtype=np.float64)
        tau = np.zeros((self.shape[2], self.shape[0]))
        tau[self.pair_gt, self.pair_slot] = np.maximum(np.asarray(self.tau.value, dtype=np.float64), 0.0)
        over = tau.sum(axis=0) / t
        tau = tau / np.maximum(over, 1.0)
        return ContinuousPlan(np.concatenate([self.start_m[None], pos]), t, tau)


class ScaRun:
    """The SCA from one start (feasible for the relaxation, e.g. a heuristic's plan), advanced a number of
    iterations at a time (``advance``), so a caller can screen several starts for a few iterations and go on
    with the best; ``result`` is the last accepted iterate.

    Args:
        model: the instance (float64).
        start: the first expansion point.
        options: stopping rules.
        target_bits: ``[K]`` bits the subproblems must deliver; default the demands raised by
            ``options.demand_margin``.
        start_links: ``link_state`` of ``start``, if the caller has it.
    """

    def __init__(self, model: SystemModel, start: ContinuousPlan, options: ScaOptions | None = None,
                 target_bits: np.ndarray | None = None, start_links: LinkState | None = None) -> None:
        self.model, self.options = model, options or ScaOptions()
        self.began = time.perf_counter()
        self.plan = start
        self.links = start_links if start_links is not None else link_state(model, start.positions_m[1:])
        share_scale = math.sqrt(float(np.median(self.links.rates_bps.max(axis=1))) / 1e6
                                / float(start.slot_s.mean()))
        per_slot = self.options.gts_per_slot
        restrict = per_slot is not None and model.scenario.num_gts >= 3 * per_slot
        pairs = strongest_pairs(self.links.rates_bps.T, per_slot if restrict else None, self.options.slots_per_gt)
        self.sub = ScaSubproblem(model, start, share_scale, self.options, pairs | (start.shares_s > 0))
        self.score = relaxed_score(model, start, self.links)
        demand = self.score.demand_bits
        self.target = demand * (1.0 + self.options.demand_margin) if target_bits is None else target_bits
        self.feasible_tol = 1e-6 * (float(demand.sum()) or 1.0)
        self.phase = "feasibility" if _unmet(self.score, self.target).sum() > self.feasible_tol else "efficiency"
        self.cap = np.zeros_like(demand)          # shortfall a step may leave, against the true demands
        self.sub_cap = np.zeros_like(demand)      # the same inside the subproblems, against the targets
        self.trust = self.options.trust_m
        self.status: str | None = None
        """None while the run may go on; then its final status (see ``ScaResult.status``)."""
        self.history: list[ScaIteration] = []
        self.tangent = RateTangent.at(model, start.positions_m[1:], self.links)   # recomputed on acceptance

    @property
    def done(self) -> bool:
        """Whether the run has stopped (converged, no step left, or a cap reached)."""
        return self.status is not None

    def advance(self, iterations: int) -> ScaRun:
        """Solve up to ``iterations`` more subproblems (fewer if the run stops or ``options.max_iterations``
        subproblems have been solved in all)."""
        for _ in range(iterations):
            if self.done:
                break
            if len(self.history) >= self.options.max_iterations:
                self.status = "max_iterations"
            elif time.perf_counter() - self.began > self.options.time_limit_s:
                self.status = "time_limit"
            else:
                self._iterate()
        return self

    def result(self) -> ScaResult:
        """The last accepted iterate, its exact relaxed score, the status and the log."""
        status = self.status or "max_iterations"
        if self.score.shortfall_bits.sum() > self.feasible_tol and status in ("converged", "trust_region"):
            status = "demands_unmet"
        return ScaResult(self.plan, self.score, status, self.links, list(self.history))

    def _iterate(self) -> None:
        """One subproblem: solve it, accept the step if the exact relaxed merit improves, adapt the trust
        radius and the phase, and set ``status`` if the run has converged."""
        model, options, score = self.model, self.options, self.score
        self.sub.set_point(self.plan, self.tangent, self.trust)
        tic = time.perf_counter()
        solve_status, value = self.sub.solve(self.phase, score.energy_per_bit_j * 1e3, self.target, self.sub_cap)
        solve_s = time.perf_counter() - tic
        accepted, improvement, step = False, 0.0, math.nan
        if solve_status in OK_STATUSES:
            cand = self.sub.candidate()
            step = float(np.abs(cand.positions_m - self.plan.positions_m).max())
            cand_links = link_state(model, cand.positions_m[1:])
            cand_score = relaxed_score(model, cand, cand_links)
            old, new = _merit(self.phase, score, self.target), _merit(self.phase, cand_score, self.target)
            within_cap = bool((cand_score.shortfall_bits <= self.cap + self.feasible_tol).all())
            if new < old and (self.phase == "feasibility" or within_cap):
                accepted, improvement = True, (old - new) / max(abs(old), 1e-300)
                self.plan, self.links, self.score = cand, cand_links, cand_score
                self.tangent = RateTangent.at(model, cand.positions_m[1:], cand_links)
        self.history.append(ScaIteration(len(self.history) + 1, self.phase, solve_status, accepted, value,
                                         self.score.energy_per_bit_j, float(self.score.shortfall_bits.sum()), step,
                                         self.trust, solve_s))
        log.info("SCA %3d %-11s %-17s %-8s objective %.6g  EPB %.6g J/bit  shortfall %.4g bit  step %.3g m  "
                 "trust %.3g m  %.2f s", len(self.history), self.phase, solve_status,
                 "accepted" if accepted else "rejected", value, self.score.energy_per_bit_j,
                 self.score.shortfall_bits.sum(), step, self.trust, solve_s)
        if accepted:
            self.trust = min(2.0 * self.trust, options.trust_max_m)
            if self.phase == "feasibility" and _unmet(self.score, self.target).sum() <= self.feasible_tol:
                self.phase = "efficiency"
                return
            if improvement >= options.tolerance:
                return
        else:
            self.trust *= 0.5
            if self.trust >= options.trust_min_m:
                return
        # converged (small accepted step) or no improving step inside the smallest trust region
        if self.phase == "feasibility":
            self.phase, self.cap = "efficiency", self.score.shortfall_bits.copy()
            self.sub_cap = _unmet(self.score, self.target)
            self.trust = options.trust_m
            return
        self.status = "converged" if accepted else "trust_region"


def solve_sca(model: SystemModel, start: ContinuousPlan, options: ScaOptions | None = None,
              target_bits: np.ndarray | None = None, start_links: LinkState | None = None) -> ScaResult:
    """Run the SCA from ``start`` until it stops (``ScaRun``'s arguments) and return the last accepted iterate."""
    run = ScaRun(model, start, options, target_bits, start_links)
    return run.advance(run.options.max_iterations).result()


def _unmet(score: RelaxedScore, target_bits: np.ndarray) -> np.ndarray:
    """``[K]`` bits short of the (margin-raised) targets."""
    return np.maximum(target_bits - score.bits, 0.0)


def _merit(phase: str, score: RelaxedScore, target_bits: np.ndarray) -> float:
    """What a phase minimises, in the exact relaxed model: the shortfall, or energy per bit."""
    return float(_unmet(score, target_bits).sum()) if phase == "feasibility" else score.energy_per_bit_j
