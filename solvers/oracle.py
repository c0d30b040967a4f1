"""The model-based family as solvers: ``sca_oracle`` (CVXPY + Clarabel) and ``nlp_oracle`` (CasADi + IPOPT).

Every start (``starts.STARTS``: tour, patrol, a TSP visiting order) gets a few SCA iterations on the
relaxation (``relaxation``); the start whose iterate is best under the feasibility-first rule (on the
relaxed score) goes on for the rest of the iteration budget. Its answer's moves are rounded through the
environment (``rounding``), and the exact schedule step (``schedule``) re-chooses each slot's GT and
duration on that trajectory by a MILP. ``nlp_oracle`` then runs IPOPT, for a capped number of iterations,
from that SCA answer, and rounds and schedules that too. Every candidate (the starts' own plans included) has been
played through the environment; the best under the feasibility-first rule (C2 met, then the smaller
relative shortfall, then energy per bit) is returned, and the runner scores it with the evaluator.

The SCA stage (everything before IPOPT) is kept by instance, budget and code version (``ScaStageCache``: in
memory, and under the run's work folder, ``$SAGIN_BENCH_WORK_DIR``, which the runner sets), so ``nlp_oracle`` after
``sca_oracle`` on the same instance and budget does not solve it again (``extra["sca_stage_cached"]``). A job that
needs a stage another process is computing waits for it (a file lock per key) instead of solving it twice.

Budgets are iteration counts and tolerances, so a solve does not depend on the machine's load; one
wall-time cap per solve is kept as a safety net, and a solve that hits it says so (status and
``extra["stopped_by_time"]``). The relaxed objective travels in ``SolveInfo.extra`` under ``relaxed_*``:
a local optimum of a restricted model (docs/oracle.md), neither a bound nor a score.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import hashlib
import json
import math
import os
import pickle
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sagin_bench.evaluate import relative_shortfall
from sagin_bench.results import run_key
from sagin_bench.scenario import Scenario
from sagin_bench.scenario.model import scenario_job_size
from sagin_bench.scenario.size import MAX_JOB_BYTES
from sagin_bench.solver import WORK_DIR_ENV, Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .nlp import solve_nlp
from .relaxation import ContinuousPlan, LinkState, RelaxedScore, continuous_from_plan, link_state, relaxed_score
from .rounding import round_plan
from .sca import ScaOptions, ScaRun
from .schedule import Played, ScheduleOptions, play, schedule_milp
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
    "smoke": OracleBudget(screen_iterations=1, sca_iterations=1, nlp_iterations=10, tolerance=1e-3,
                          schedule=ScheduleOptions(dinkelbach_rounds=1, node_limit=1, mip_rel_gap=1e-2)),
    "quick": OracleBudget(screen_iterations=3, sca_iterations=6, nlp_iterations=300, nlp_work=1.08e6,
                          tolerance=1e-3, large_fleet_uavs=16, gts_per_slot=8, slots_per_gt=12,
                          schedule=ScheduleOptions(dinkelbach_rounds=2, node_limit=50, mip_rel_gap=2e-3)),
    "full": OracleBudget(screen_iterations=40, sca_iterations=40, nlp_iterations=300, tolerance=1e-4,
                         safety_time_s=14400.0,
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
    elapsed_s: float = 0.0
    """Seconds from the start of the SCA stage that led to it (in whichever job computed the stage) to this
    candidate's plan being played: with the job's setup time, a point of the anytime curve (``anytime_trace``)."""


@dataclass(frozen=True)
class ScaStage:
    """What ``sca_oracle`` computes and ``nlp_oracle`` starts from: every candidate so far and the best SCA one."""

    candidates: tuple[Candidate, ...]
    best: Candidate
    seconds: float
    """Wall time the stage took to compute (in whichever job computed it), s."""


CACHE_SUBDIR = "sca_stage"
"""The SCA stages' folder under the run's work folder (``sagin_bench.solver.WORK_DIR_ENV``)."""


def code_version() -> str:
    """A hash of every source file the SCA stage runs (``sagin_bench`` and ``solvers``): a cached stage is
    reused only by the same code."""
    digest = hashlib.sha256()
    for package in (Path(__file__).parent, Path(__file__).parents[1] / "sagin_bench"):
        for source in sorted(package.rglob("*.py")):
            digest.update(str(source.relative_to(package.parent)).encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


class ScaStageCache:
    """The SCA stage by (instance, budget, code version): in memory, and in the run's work folder if set (one
    pickle per key, written to a temporary file and renamed, so a reader never sees half a file; ``claim`` holds
    the key's lock file while a process looks the stage up and computes it). A stage the wall-time safety net
    stopped is not kept (it depends on the clock)."""

    def __init__(self) -> None:
        self._memory: dict[str, ScaStage] = {}
        self._version = code_version()

    def key(self, scenario: Scenario, budget: str) -> str:
        text = f"{scenario.model_dump_json()}|{budget}|{ORACLE_BUDGETS[budget]!r}|{self._version}"
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _path(self, key: str) -> Path | None:
        folder = os.environ.get(WORK_DIR_ENV)
        return Path(folder) / CACHE_SUBDIR / f"sca_stage_{key}.pkl" if folder else None

    @contextlib.contextmanager
    def claim(self, scenario: Scenario, budget: str) -> Iterator[None]:
        """Hold the key's lock (``fcntl.flock`` on ``KEY.lock`` beside the stage; released when the holder exits or
        dies): a second process that needs the same stage blocks here until the first has stored it."""
        path = self._path(self.key(scenario, budget))
        if path is None:
            yield
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.with_suffix(".lock").open("a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def load(self, scenario: Scenario, budget: str) -> ScaStage | None:
        key = self.key(scenario, budget)
        if key in self._memory:
            return self._memory[key]
        path = self._path(key)
        if path is None or not path.is_file():
            return None
        with path.open("rb") as handle:
            stage = pickle.load(handle)  # noqa: S301 - written by this code, keyed by its own hash
        self._memory[key] = stage
        return stage

    def store(self, scenario: Scenario, budget: str, stage: ScaStage) -> None:
        if any("time" in c.status.lower() for c in stage.candidates):
            return
        key = self.key(scenario, budget)
        self._memory[key] = stage
        path = self._path(key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("wb", dir=path.parent, prefix=path.name, suffix=".tmp",
                                         delete=False) as handle:
            pickle.dump(stage, handle)
        os.replace(handle.name, path)


@functools.cache
def sca_stage_cache() -> ScaStageCache:
    """This process's ``ScaStageCache``."""
    return ScaStageCache()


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
            result = solve_nlp(model, best_sca.point, target, iterations, max(left_s(), 1.0),
                               min(limits.tolerance, 1e-6))
            candidates.append(dataclasses.replace(
                self._finish(scenario, model, f"{best_sca.label}/nlp", result.plan, result.score, result.status,
                             result.iterations, limits, left_s(), None), elapsed_s=elapsed_s()))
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
        status = best.status + ("; stopped by the wall-time safety net" if stopped_by_time else "")
        return SolveResult(best.played.plan, SolveInfo(status=status, wall_time_s=time.perf_counter() - began,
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
    queue_priority = -1
    """After every other job of a sweep: ``nlp_oracle``'s jobs have stored its SCA stage by then."""


class NlpOracleSolver(OracleSolver):
    """``sca_oracle``, then the relaxation as one smooth NLP in CasADi, solved by IPOPT (``nlp``) from the best SCA
    answer for a capped number of iterations."""

    name = "nlp_oracle"
    polish_with_nlp = True
    queue_priority = 2
    """First in a sweep: the longest job, and the one that computes the SCA stage ``sca_oracle`` reuses."""
