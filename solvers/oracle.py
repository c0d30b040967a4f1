"""The model-based family as solvers: ``sca_oracle`` (CVXPY + Clarabel) and ``nlp_oracle`` (CasADi + IPOPT).

Every start (``starts.STARTS``: tour, patrol, a TSP visiting order) gets a few SCA iterations on the
relaxation (``relaxation``); the start whose iterate is best under the feasibility-first rule (on the
relaxed score) goes on for the rest of the iteration budget. Its answer's moves are rounded through the
environment (``rounding``), and the exact schedule step (``schedule``) re-chooses each slot's GT and
duration on that trajectory by a MILP. ``nlp_oracle`` then runs IPOPT, for a capped number of iterations,
from that SCA answer, and rounds and schedules that too. Every candidate (the starts' own plans included) has been
played through the environment; the best under the feasibility-first rule (C2 met, then the smaller
relative shortfall, then energy per bit) is returned, and the runner scores it with the evaluator.

The SCA stage (everything before IPOPT) is kept by instance, budget and code version (``stage_cache``: in
memory, and under the run's work folder, ``$SAGIN_BENCH_WORK_DIR``, which the runner sets), so ``nlp_oracle`` after
``sca_oracle`` on the same instance and budget does not solve it again (``extra["sca_stage_cached"]``). A job that
needs a stage another process is computing waits for it (a file lock per key) instead of solving it twice.

Budgets are iteration counts and tolerances, so a solve does not depend on the machine's load; one
wall-time cap per solve is kept as a safety net, and a solve that hits it says so (status and
``extra["stopped_by_time"]``). The relaxed objective travels in ``SolveInfo.extra`` under ``relaxed_*``:
a local optimum of a restricted model (docs/oracle.md), neither a bound nor a score.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sagin_bench.evaluate import relative_shortfall
from sagin_bench.results import run_key
from sagin_bench.scenario import Scenario
from sagin_bench.scenario.model import scenario_job_size
from sagin_bench.scenario.size import MAX_JOB_BYTES
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .nlp import solve_nlp
from .relaxation import ContinuousPlan, LinkState, RelaxedScore, continuous_from_plan, link_state, relaxed_score
from .rounding import round_plan
from .sca import ScaOptions, ScaRun
from .schedule import ScheduleOptions, play, schedule_milp
from .stage_cache import Candidate, ScaStage, sca_stage_cache
from .starts import STARTS


@dataclass(frozen=True)
class OracleBudget:
    """What an oracle may do: counts and tolerances only, plus the safety net."""

    screen_iterations: int
    """SCA subproblems every start gets before the best one is chosen."""
    sca_iterations: int
    """SCA subproblems of the chosen start, its screening ones included (``screen_iterations`` or more)."""
    nlp_iterations: int
    """IPOPT iterations from the SCA's answer (``nlp_oracle``), at most."""
    tolerance: float
    """The SCA's stopping tolerance (relative improvement of an accepted step)."""
    nlp_work: float = math.inf
    """IPOPT iterations times N J K at most: an IPOPT iteration's cost grows with the instance, so large
    instances get proportionally fewer iterations (``nlp_iteration_cap``)."""
    nlp_tolerance: float = 1e-6
    """IPOPT's ``tol`` (it stops there, or at its ``acceptable_tol`` default, or at the iteration cap). A looser
    stop (``acceptable_tol`` 1e-4 after 5 iterations) lost the best plan on ``paper`` 100: 20.60 against 20.50
    uJ/bit after the full 300 iterations."""
    nlp_hessian: str = "auto"
    """IPOPT's Hessian: ``exact``, ``limited-memory`` (L-BFGS, from ``WARM_START``), or ``auto``: exact where
    ``nlp_work`` does not cap the iterations (small instances: there it beat the SCA's plan on ``paper`` 19 of 20
    times), else limited-memory (an iteration a third of an exact one on ``dense_gts``, where exact never won)."""
    large_fleet_uavs: int | None = None
    """Fleets of more UAVs than this screen each start for ``large_fleet_screen_iterations`` and go on to
    ``large_fleet_sca_iterations``: a subproblem couples every UAV of a slot in each rate row, so its cost grows
    about as J^2 (a ``swarm`` subproblem, J = 32, takes 25x a ``dense_gts`` one). None: no such rule."""
    large_fleet_screen_iterations: int = 1
    large_fleet_sca_iterations: int = 3
    gts_per_slot: int | None = None
    """The SCA's time shares only for the strongest (GT, slot) pairs (``ScaOptions.gts_per_slot``); None: all."""
    slots_per_gt: int | None = None
    schedule: ScheduleOptions = field(default_factory=ScheduleOptions)
    safety_time_s: float = 3600.0
    """Wall-time safety net for the whole solve; a hit is recorded, never expected."""


ORACLE_BUDGETS: dict[str, OracleBudget] = {
    "smoke": OracleBudget(screen_iterations=1, sca_iterations=1, nlp_iterations=10, nlp_work=3.6e4, tolerance=1e-3,
                          schedule=ScheduleOptions(dinkelbach_rounds=1, node_limit=1, mip_rel_gap=1e-2)),
    "quick": OracleBudget(screen_iterations=3, sca_iterations=6, nlp_iterations=300, nlp_work=1.08e6,
                          tolerance=1e-3, large_fleet_uavs=16, gts_per_slot=8, slots_per_gt=12,
                          schedule=ScheduleOptions(dinkelbach_rounds=2, node_limit=50, mip_rel_gap=2e-3)),
    "full": OracleBudget(screen_iterations=40, sca_iterations=40, nlp_iterations=300, tolerance=1e-4,
                         safety_time_s=14400.0,
                         schedule=ScheduleOptions(dinkelbach_rounds=6, node_limit=2000, mip_rel_gap=1e-4)),
}


WARM_START = {"warm_start_init_point": "yes", "bound_push": 1e-6, "bound_frac": 1e-6,
              "warm_start_bound_push": 1e-6, "warm_start_bound_frac": 1e-6,
              "warm_start_slack_bound_push": 1e-6, "warm_start_slack_bound_frac": 1e-6}
"""IPOPT's options that keep its first iterate at the SCA's answer: its default pushes the start 1e-2 into the
bounds' interior, which on ``dense_gts`` 0 costs the first 30 iterations (relaxed 45.1 uJ/bit after them, from the
SCA's 38.1; with these 38.05)."""


def sca_iterations(scenario: Scenario, limits: OracleBudget) -> tuple[int, int]:
    """(SCA subproblems per start in the screening, subproblems of the chosen start in all) on ``scenario``."""
    if limits.large_fleet_uavs is not None and scenario.num_uavs > limits.large_fleet_uavs:
        return limits.large_fleet_screen_iterations, limits.large_fleet_sca_iterations
    return limits.screen_iterations, limits.sca_iterations


def nlp_iteration_cap(scenario: Scenario, limits: OracleBudget) -> int:
    """IPOPT's iteration cap on ``scenario``: ``limits.nlp_iterations``, or fewer where ``limits.nlp_work``
    divided by N J K is smaller (at least 1)."""
    size = scenario.slots * scenario.num_uavs * scenario.num_gts
    return int(max(1, min(limits.nlp_iterations, limits.nlp_work // size)))


def nlp_hessian(scenario: Scenario, limits: OracleBudget) -> str:
    """IPOPT's Hessian on ``scenario``: ``limits.nlp_hessian``, with ``auto`` resolved (``exact`` where
    ``nlp_iteration_cap`` is the full ``limits.nlp_iterations``, else ``limited-memory``)."""
    if limits.nlp_hessian != "auto":
        return limits.nlp_hessian
    return "exact" if nlp_iteration_cap(scenario, limits) >= limits.nlp_iterations else "limited-memory"


ANYTIME_FORMAT = "sagin-anytime/1"


def anytime_trace(candidates: list[Candidate], setup_s: float, total_s: float) -> str:
    """The oracle's anytime curve as JSON (``SolveInfo.extra["anytime"]``, record column ``solver_anytime``,
    docs/formats.md): every candidate's ``[setup_s + elapsed_s, c2_met, relative shortfall, energy per bit J/bit]``
    in time order, as the environment scored it, and the solve's ``setup_s + total_s`` (``elapsed_s`` and
    ``total_s`` count from the SCA stage's start, ``setup_s`` is the job's time before it, s); the best plan by time
    T is the best under the feasibility-first rule of the points at or before T."""
    points = sorted(([round(setup_s + c.elapsed_s, 3), int(c.played.c2_met),
                      round(relative_shortfall(c.played.bits_per_gt, c.played.demand_bits), 6),
                      c.played.energy_per_bit_j if math.isfinite(c.played.energy_per_bit_j) else None]
                     for c in candidates), key=lambda p: p[0])
    return json.dumps({"format": ANYTIME_FORMAT, "total_s": round(setup_s + total_s, 3), "points": points},
                      separators=(",", ":"))


class OracleSizeError(RuntimeError):
    """The instance's estimated oracle job exceeds the size cap (a family with ``job_size_cap = "oracles"``, whose
    larger instances load for the other solvers): the oracle refuses it before allocating anything."""


class OracleSolver:
    """Starts, SCA, rounding, schedule MILP (and IPOPT for ``nlp_oracle``): the shared driver of the two oracles."""

    name = "sca_oracle"
    family = "model-based"
    information: Information = "centralised"
    seeded = False
    """Deterministic: the runner runs one seed."""
    polish_with_nlp = False

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """Raises ``OracleSizeError`` when the instance's estimated job memory exceeds ``MAX_JOB_BYTES``, ``ValueError``
        on an instance with several cells (M25), which the oracles do not model yet."""
        if scenario.num_cells > 1:
            raise ValueError(f"did not start: {self.name} models one cell (M16) and this instance has "
                             f"{scenario.num_cells} cells (M25)")
        size = scenario_job_size(scenario)
        if size.memory_bytes > MAX_JOB_BYTES:
            raise OracleSizeError(f"did not start: one {self.name} job on this instance would need {size.text()} "
                                  f"(sagin_bench/scenario/size.py), more than the {MAX_JOB_BYTES / 1e9:.3g} GB cap")
        began = time.perf_counter()
        limits = ORACLE_BUDGETS[budget]
        model = SystemModel.build(scenario)
        demands = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
        target = demands * (1.0 + ScaOptions().demand_margin)

        def left_s() -> float:
            return limits.safety_time_s - (time.perf_counter() - began)

        cache = sca_stage_cache()
        waited = time.perf_counter()
        setup_s = waited - began           # the anytime clock: this setup, the stage's own time, what follows it
        with cache.claim(scenario, budget):
            waited = time.perf_counter() - waited       # another job computing the same stage: not this job's work
            began += waited
            stage = cache.load(scenario, budget)
            cached = stage is not None
            if stage is None:
                computing = time.perf_counter()
                stage = self._sca_stage(scenario, model, limits, target, left_s, computing)
                cache.store(scenario, budget, stage)
        stage_done = time.perf_counter()

        def elapsed_s() -> float:        # since the stage began: a cached stage counts the time it took to compute
            return stage.seconds + time.perf_counter() - stage_done

        candidates, best_sca = list(stage.candidates), stage.best
        if self.polish_with_nlp:
            iterations = nlp_iteration_cap(scenario, limits)
            hessian = nlp_hessian(scenario, limits)
            result = solve_nlp(model, best_sca.point, target, iterations, max(left_s(), 1.0),
                               limits.nlp_tolerance, hessian, WARM_START if hessian == "limited-memory" else None)
            candidates.append(dataclasses.replace(
                self._finish(scenario, model, f"{best_sca.label}/nlp", result.plan, result.score, result.status,
                             result.iterations, limits, left_s(), result.links), elapsed_s=elapsed_s()))
        best = min(candidates, key=lambda c: c.played.rank())
        stopped_by_time = left_s() <= 0 or any("time" in c.status.lower() for c in candidates)
        relaxed = best.relaxed
        extra: dict[str, float | int | str] = {
            "relaxed_energy_per_bit_j": relaxed.energy_per_bit_j,
            "relaxed_energy_per_useful_bit_j": relaxed.energy_per_useful_bit_j,
            "relaxed_energy_j": relaxed.energy_j,
            "relaxed_shortfall_bits": float(relaxed.shortfall_bits.sum()),
            "start": best.label, "stopped_by_time": int(stopped_by_time), "sca_stage_cached": int(cached),
            "sca_stage_wait_s": round(waited, 3)}
        tried = "; ".join(f"{c.label}: {c.status}, C2 {'met' if c.played.c2_met else 'missed'}, "
                          f"{c.played.energy_per_bit_j * 1e6:.2f} uJ/bit" for c in candidates)
        notes = (f"{self.name}: best of {len(candidates)} candidates is {best.label} ({tried}); relaxed objective "
                 f"in solver_relaxed_* (a local optimum of a restricted model, neither a bound nor a score)")
        extra["anytime"] = anytime_trace(candidates, setup_s, elapsed_s())
        wall_s = time.perf_counter() - began
        # what this solve would have cost alone: a stage read from the cache counts the time it took to compute
        extra["sca_stage_s"] = round(stage.seconds, 3)
        extra["alone_s"] = round(wall_s + (stage.seconds if cached else 0.0), 3)
        status = best.status + ("; stopped by the wall-time safety net" if stopped_by_time else "")
        return SolveResult(best.played.plan, SolveInfo(status=status, wall_time_s=wall_s,
                                                       iterations=sum(c.iterations for c in candidates),
                                                       notes=notes, extra=extra))

    def _sca_stage(self, scenario: Scenario, model: SystemModel, limits: OracleBudget, target: np.ndarray,
                   left_s: Callable[[], float], began: float) -> ScaStage:
        """The starts, their SCA screening, the chosen start's SCA, rounding and schedule (and the fallback over
        the other starts when it misses C2): what both oracles share. ``began``: ``time.perf_counter()`` when the
        stage started (for ``ScaStage.seconds``)."""
        candidates: list[Candidate] = []
        runs: list[tuple[str, ScaRun]] = []
        screen, total = sca_iterations(scenario, limits)
        for start_cls in STARTS:
            start_played = play(scenario, start_cls(), self.name)
            start = continuous_from_plan(model, start_played.plan)
            start_links = link_state(model, start.positions_m[1:])
            candidates.append(Candidate(start_cls.name, start_played, relaxed_score(model, start, start_links), start,
                                        "start", 0, time.perf_counter() - began))
            options = ScaOptions(max_iterations=total, tolerance=limits.tolerance, time_limit_s=max(left_s(), 0.0),
                                 gts_per_slot=limits.gts_per_slot, slots_per_gt=limits.slots_per_gt)
            run = ScaRun(model, start, options, target, start_links)
            runs.append((start_cls.name, run.advance(screen)))
        # the start the SCA goes on with: the best screened iterate under the feasibility-first rule (relaxed score)
        label, chosen = min(runs, key=lambda r: run_key(r[1].score.bits, r[1].score.demand_bits,
                                                        r[1].score.energy_per_bit_j))
        chosen.advance(total - len(chosen.history))
        result = chosen.result()
        spent = sum(len(r.history) for _, r in runs)                 # subproblems solved, screening included
        best_sca = dataclasses.replace(self._finish(scenario, model, f"{label}/sca", result.plan, result.score,
                                                    result.status, spent, limits, left_s(), result.links),
                                       elapsed_s=time.perf_counter() - began)
        finished = [best_sca]
        if not best_sca.played.c2_met:       # fall back: the other starts' screened iterates, rounded and scheduled
            for other, run in runs:
                if run is not chosen:
                    screened = run.result()
                    finished.append(dataclasses.replace(
                        self._finish(scenario, model, f"{other}/sca", screened.plan, screened.score, screened.status,
                                     0, limits, left_s(), screened.links), elapsed_s=time.perf_counter() - began))
            best_sca = min(finished, key=lambda c: c.played.rank())
        candidates += finished
        return ScaStage(tuple(candidates), best_sca, time.perf_counter() - began)

    def _finish(self, scenario: Scenario, model: SystemModel, label: str, point: ContinuousPlan,
                score: RelaxedScore, status: str, iterations: int, limits: OracleBudget, left_s: float,
                links: LinkState | None) -> Candidate:
        """Round ``point``'s moves (greedy schedule), then re-schedule them with the MILP (``links``: the
        point's ``link_state`` if known). Always both: on ``paper`` 100 the schedule step took IPOPT's rounding
        from 24.88 to 20.50 uJ/bit (the best plan), where the rounding alone was 1.21 x the SCA plan's."""
        links = links if links is not None else link_state(model, point.positions_m[1:])
        greedy = round_plan(scenario, point, point.shares_s * links.rates_bps.T, self.name)
        options = ScheduleOptions(**{**limits.schedule.__dict__,
                                     "time_limit_s": min(limits.schedule.time_limit_s, max(left_s, 1.0))})
        scheduled = schedule_milp(scenario, model, greedy, options, self.name)
        return Candidate(label, scheduled.played, score, point, f"{status}, schedule {scheduled.status}", iterations)


class ScaOracleSolver(OracleSolver):
    """SCA of the relaxation in CVXPY with Clarabel (``sca``), from every start."""

    name = "sca_oracle"
    queue_priority = -1
    """After every other job of a sweep: ``nlp_oracle``'s jobs have stored its SCA stage by then."""


class NlpOracleSolver(OracleSolver):
    """``sca_oracle``, then the relaxation as one smooth NLP in CasADi, solved by IPOPT (``nlp``) from the best SCA
    answer for a capped number of iterations."""

    name = "nlp_oracle"
    polish_with_nlp = True
    queue_priority = 2
    """First in a sweep: the longest job, and the one that computes the SCA stage ``sca_oracle`` reuses."""
