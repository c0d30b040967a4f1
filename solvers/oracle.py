"""The model-based family as solvers: ``sca_oracle`` (CVXPY + Clarabel) and ``nlp_oracle`` (CasADi + IPOPT).

Both optimise the same relaxation (``relaxation``) from the best heuristic plan, round the continuous
answer to a discrete plan (``rounding``), and hand that plan to the runner, which scores it with the
evaluator like every other solver. The relaxed objective travels in ``SolveInfo.extra`` under
``relaxed_*`` names: it is what the relaxation reached, not what the plan achieves.

Rounding loses bits (whole slots instead of shares, cells instead of points). When the rounded plan
misses a demand, the optimiser runs again from its last point with that GT's target raised by 1.5 times
the rounding's shortfall, up to ``rounds`` times; the best rounded plan (least shortfall, then least
energy per bit, as the environment measured them) is returned.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .heuristics import NearestGtSolver, PatrolSolver, TourSolver
from .nlp import solve_nlp
from .relaxation import ContinuousPlan, RelaxedScore, continuous_from_plan, link_state, relaxed_score
from .rounding import Rounded, round_plan
from .sca import ScaOptions, solve_sca

STARTS = (PatrolSolver, TourSolver, NearestGtSolver)
"""Heuristics whose plans are tried as the first point; the best in the relaxation is used (they all move,
which matters: a hovering start is a stationary point of the SCA, see docs/oracle.md)."""


@dataclass(frozen=True)
class OracleBudget:
    """How long an oracle may run."""

    first_iterations: int
    """Iterations of the first optimisation."""
    repair_iterations: int
    """Iterations of each re-optimisation after a rounding that missed a demand."""
    rounds: int
    """Roundings at most (the first included)."""
    time_limit_s: float
    tolerance: float


ORACLE_BUDGETS: dict[str, OracleBudget] = {
    "smoke": OracleBudget(first_iterations=1, repair_iterations=1, rounds=1, time_limit_s=30.0, tolerance=1e-3),
    "quick": OracleBudget(first_iterations=12, repair_iterations=5, rounds=3, time_limit_s=100.0, tolerance=1e-4),
    "full": OracleBudget(first_iterations=100, repair_iterations=20, rounds=6, time_limit_s=900.0, tolerance=1e-5),
}


@dataclass(frozen=True)
class Optimised:
    """What one optimiser run returns to the driver."""

    plan: ContinuousPlan
    score: RelaxedScore
    status: str
    iterations: int


def best_start(model: SystemModel, scenario: Scenario) -> tuple[str, ContinuousPlan]:
    """The heuristic plan (of ``STARTS``) with the least shortfall, then energy per bit, as the environment
    measured them while playing it (for a discrete plan that is the relaxation's own score)."""
    best: tuple[tuple[float, float], str, ContinuousPlan] | None = None
    demands = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
    for solver in STARTS:
        env = solver().play(scenario, 0)
        bits = env.bits_per_gt[0].numpy()
        key = (float(np.maximum(demands - bits, 0.0).sum()), float(env.energy_per_uav_j[0].sum()) / bits.sum())
        if best is None or key < best[0]:
            best = (key, solver.name, continuous_from_plan(model, env.recorded_plan()))
    assert best is not None
    return best[1], best[2]


def _no_worse_than(result: Optimised, model: SystemModel, point: ContinuousPlan, demands: np.ndarray) -> Optimised:
    """``result``, or ``point`` again if the optimiser stopped somewhere worse (IPOPT's iterates are not monotone:
    at an iteration cap it may stop above its start); "worse" is a larger shortfall of the true ``demands`` (beyond
    1e-6 of them; not of the optimiser's raised targets), then a larger energy per bit, in the exact relaxation."""
    before = relaxed_score(model, point)
    tolerance = 1e-6 * float(demands.sum())         # the SCA's own feasibility tolerance on the shortfall

    def key(score: RelaxedScore) -> tuple[float, float]:
        return max(float(np.maximum(demands - score.bits, 0.0).sum()) - tolerance, 0.0), score.energy_per_bit_j

    if key(result.score) <= key(before):
        return result
    return Optimised(point, before, f"{result.status} (worse than its start: kept the start)", result.iterations)


class OracleSolver(ABC):
    """Start, optimise, round, repair: the shared driver of the two oracles."""

    name = "oracle"
    information: Information = "centralised"
    family = "model-based"
    seeded = False
    """Deterministic: the runner runs one seed."""

    @abstractmethod
    def optimise(self, model: SystemModel, start: ContinuousPlan, target_bits: np.ndarray, iterations: int,
                 time_limit_s: float, tolerance: float) -> Optimised:
        """Optimise the relaxation from ``start`` so that GT k gets ``target_bits[k]``."""

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        began = time.perf_counter()
        limits = ORACLE_BUDGETS[budget]
        model = SystemModel.build(scenario)
        start_name, point = best_start(model, scenario)
        demands = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
        target = demands * (1.0 + ScaOptions().demand_margin)
        best: tuple[tuple[float, float], Rounded, Optimised] | None = None
        iterations, statuses, rounds = 0, [], 0
        for rounds in range(1, limits.rounds + 1):  # noqa: B007 - the count is reported
            left = limits.time_limit_s - (time.perf_counter() - began)
            budget_iterations = limits.first_iterations if rounds == 1 else limits.repair_iterations
            result = self.optimise(model, point, target, budget_iterations, max(left, 0.0), limits.tolerance)
            result = _no_worse_than(result, model, point, demands)
            iterations += result.iterations
            statuses.append(result.status)
            links = link_state(model, result.plan.positions_m[1:])
            rounded = round_plan(scenario, result.plan, result.plan.shares_s * links.rates_bps.T, self.name)
            short = np.maximum(demands - rounded.bits_per_gt, 0.0)
            key = (float(short.sum()), rounded.energy_per_bit_j)
            if best is None or key < best[0]:
                best = (key, rounded, result)
            point = result.plan
            if short.sum() <= 0 or time.perf_counter() - began > limits.time_limit_s:
                break
            target = target + 1.5 * short
        assert best is not None
        _, rounded, result = best
        relaxed = result.score
        extra: dict[str, float | int | str] = {
            "relaxed_energy_per_bit_j": relaxed.energy_per_bit_j,
            "relaxed_energy_per_useful_bit_j": relaxed.energy_per_useful_bit_j,
            "relaxed_energy_j": relaxed.energy_j,
            "relaxed_shortfall_bits": float(relaxed.shortfall_bits.sum()),
            "start": start_name, "rounds": rounds}
        notes = (f"{self.name}: from {start_name}'s plan; optimiser {' / '.join(statuses)}; "
                 f"{rounds} rounding(s); relaxed objective in solver_relaxed_* (not an achieved score)")
        return SolveResult(rounded.plan, SolveInfo(status=statuses[0], wall_time_s=time.perf_counter() - began,
                                                   iterations=iterations, notes=notes, extra=extra))


class ScaOracleSolver(OracleSolver):
    """SCA of the relaxation in CVXPY with Clarabel (``sca``)."""

    name = "sca_oracle"

    def optimise(self, model: SystemModel, start: ContinuousPlan, target_bits: np.ndarray, iterations: int,
                 time_limit_s: float, tolerance: float) -> Optimised:
        options = ScaOptions(max_iterations=iterations, time_limit_s=time_limit_s, tolerance=tolerance)
        result = solve_sca(model, start, options, target_bits)
        return Optimised(result.plan, result.score, result.status, len(result.log))


class NlpOracleSolver(OracleSolver):
    """The relaxation as one smooth NLP in CasADi, solved by IPOPT (``nlp``); IPOPT iterations per round are
    thirty times the SCA's subproblem count."""

    name = "nlp_oracle"

    def optimise(self, model: SystemModel, start: ContinuousPlan, target_bits: np.ndarray, iterations: int,
                 time_limit_s: float, tolerance: float) -> Optimised:
        result = solve_nlp(model, start, target_bits, 30 * iterations, time_limit_s, min(tolerance, 1e-6))
        return Optimised(result.plan, result.score, result.status, result.iterations)
