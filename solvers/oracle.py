"""The model-based family as solvers: ``sca_oracle`` (CVXPY + Clarabel) and ``nlp_oracle`` (CasADi + IPOPT).

Per start (``starts.STARTS``: tour, patrol, a TSP visiting order), the SCA optimises the relaxation
(``relaxation``) for a fixed number of iterations; its answer's moves are rounded through the environment
(``rounding``), and the exact schedule step (``schedule``) re-chooses each slot's GT and duration on that
trajectory by a MILP. ``nlp_oracle`` then runs IPOPT, for a capped number of iterations, from the best
SCA answer, and rounds and schedules that too. Every candidate (the starts' own plans included) has been
played through the environment; the best under the feasibility-first rule (C2 met, then the smaller
relative shortfall, then energy per bit) is returned, and the runner scores it with the evaluator.

Budgets are iteration counts and tolerances, so a solve does not depend on the machine's load; one
wall-time cap per solve is kept as a safety net, and a solve that hits it says so (status and
``extra["stopped_by_time"]``). The relaxed objective travels in ``SolveInfo.extra`` under ``relaxed_*``:
a local optimum of a restricted model (docs/oracle.md), neither a bound nor a score.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .nlp import solve_nlp
from .relaxation import ContinuousPlan, LinkState, RelaxedScore, continuous_from_plan, link_state, relaxed_score
from .rounding import round_plan
from .sca import ScaOptions, solve_sca
from .schedule import Played, ScheduleOptions, play, schedule_milp
from .starts import STARTS


@dataclass(frozen=True)
class OracleBudget:
    """What an oracle may do: counts and tolerances only, plus the safety net."""

    sca_iterations: int
    """SCA subproblems per start."""
    nlp_iterations: int
    """IPOPT iterations from the SCA's answer (``nlp_oracle``)."""
    tolerance: float
    """The SCA's stopping tolerance (relative improvement of an accepted step)."""
    schedule: ScheduleOptions = field(default_factory=ScheduleOptions)
    safety_time_s: float = 3600.0
    """Wall-time safety net for the whole solve; a hit is recorded, never expected."""


ORACLE_BUDGETS: dict[str, OracleBudget] = {
    "smoke": OracleBudget(sca_iterations=1, nlp_iterations=10, tolerance=1e-3,
                          schedule=ScheduleOptions(dinkelbach_rounds=1, node_limit=1, mip_rel_gap=1e-2)),
    "quick": OracleBudget(sca_iterations=5, nlp_iterations=300, tolerance=1e-3,
                          schedule=ScheduleOptions(dinkelbach_rounds=2, node_limit=50, mip_rel_gap=2e-3)),
    "full": OracleBudget(sca_iterations=40, nlp_iterations=300, tolerance=1e-4, safety_time_s=14400.0,
                         schedule=ScheduleOptions(dinkelbach_rounds=6, node_limit=2000, mip_rel_gap=1e-4)),
}


@dataclass(frozen=True)
class Candidate:
    """One rounded, scheduled and played plan, with the continuous point it came from."""

    label: str
    """Which start and optimiser, e.g. ``patrol/sca``."""
    played: Played
    relaxed: RelaxedScore
    """The relaxation's exact score at the continuous point."""
    point: ContinuousPlan
    status: str
    """The optimiser's and the schedule step's statuses."""
    iterations: int


class OracleSolver:
    """Starts, SCA, rounding, schedule MILP (and IPOPT for ``nlp_oracle``): the shared driver of the two oracles."""

    name = "sca_oracle"
    family = "model-based"
    information: Information = "centralised"
    family = "model-based"
    seeded = False
    """Deterministic: the runner runs one seed."""
    polish_with_nlp = False

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        began = time.perf_counter()
        limits = ORACLE_BUDGETS[budget]
        model = SystemModel.build(scenario)
        demands = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
        target = demands * (1.0 + ScaOptions().demand_margin)

        def left_s() -> float:
            return limits.safety_time_s - (time.perf_counter() - began)

        candidates: list[Candidate] = []
        optimised: list[Candidate] = []
        for start_cls in STARTS:
            start_played = play(scenario, start_cls(), self.name)
            start = continuous_from_plan(model, start_played.plan)
            start_links = link_state(model, start.positions_m[1:])
            candidates.append(Candidate(start_cls.name, start_played, relaxed_score(model, start, start_links), start,
                                        "start", 0))
            options = ScaOptions(max_iterations=limits.sca_iterations, tolerance=limits.tolerance,
                                 time_limit_s=max(left_s(), 0.0))
            result = solve_sca(model, start, options, target, start_links)
            found = self._finish(scenario, model, f"{start_cls.name}/sca", result.plan, result.score, result.status,
                                 len(result.log), limits, left_s(), result.links)
            candidates.append(found)
            optimised.append(found)
        if self.polish_with_nlp:
            best_sca = min(optimised, key=lambda c: c.played.rank())
            result = solve_nlp(model, best_sca.point, target, limits.nlp_iterations, max(left_s(), 1.0),
                               min(limits.tolerance, 1e-6))
            candidates.append(self._finish(scenario, model, f"{best_sca.label}/nlp", result.plan, result.score,
                                           result.status, result.iterations, limits, left_s(), None))
        best = min(candidates, key=lambda c: c.played.rank())
        stopped_by_time = left_s() <= 0 or any("time" in c.status.lower() for c in candidates)
        relaxed = best.relaxed
        extra: dict[str, float | int | str] = {
            "relaxed_energy_per_bit_j": relaxed.energy_per_bit_j,
            "relaxed_energy_per_useful_bit_j": relaxed.energy_per_useful_bit_j,
            "relaxed_energy_j": relaxed.energy_j,
            "relaxed_shortfall_bits": float(relaxed.shortfall_bits.sum()),
            "start": best.label, "stopped_by_time": int(stopped_by_time)}
        tried = "; ".join(f"{c.label}: {c.status}, C2 {'met' if not c.played.rank()[0] else 'missed'}, "
                          f"{c.played.energy_per_bit_j * 1e6:.2f} uJ/bit" for c in candidates)
        notes = (f"{self.name}: best of {len(candidates)} candidates is {best.label} ({tried}); relaxed objective "
                 f"in solver_relaxed_* (a local optimum of a restricted model, neither a bound nor a score)")
        status = best.status + ("; stopped by the wall-time safety net" if stopped_by_time else "")
        return SolveResult(best.played.plan, SolveInfo(status=status, wall_time_s=time.perf_counter() - began,
                                                       iterations=sum(c.iterations for c in candidates),
                                                       notes=notes, extra=extra))

    def _finish(self, scenario: Scenario, model: SystemModel, label: str, point: ContinuousPlan,
                score: RelaxedScore, status: str, iterations: int, limits: OracleBudget, left_s: float,
                links: LinkState | None) -> Candidate:
        """Round ``point``'s moves (greedy schedule), then re-schedule them with the MILP (``links``: the
        point's ``link_state`` if known)."""
        links = links if links is not None else link_state(model, point.positions_m[1:])
        greedy = round_plan(scenario, point, point.shares_s * links.rates_bps.T, self.name)
        options = ScheduleOptions(**{**limits.schedule.__dict__,
                                     "time_limit_s": min(limits.schedule.time_limit_s, max(left_s, 1.0))})
        scheduled = schedule_milp(scenario, model, greedy, options, self.name)
        return Candidate(label, scheduled.played, score, point, f"{status}, schedule {scheduled.status}", iterations)


class ScaOracleSolver(OracleSolver):
    """SCA of the relaxation in CVXPY with Clarabel (``sca``), from every start."""

    name = "sca_oracle"


class NlpOracleSolver(OracleSolver):
    """``sca_oracle``, then the relaxation as one smooth NLP in CasADi, solved by IPOPT (``nlp``) from the best SCA
    answer for a capped number of iterations."""

    name = "nlp_oracle"
    polish_with_nlp = True
