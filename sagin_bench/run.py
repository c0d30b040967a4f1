"""``python -m sagin_bench.run``: score solvers on a scenario family, one record per (instance, solver, seed).

    python -m sagin_bench.run --scenario dense_gts [--solvers a,b] [--solver-families marl,heuristic]
        [--instances 0-4 | --split test|validation]
        [--seeds 0-2] [--budget smoke|quick|full] [--out DIR] [--save-plans] [--jobs N] [--executor local|ray]
        [--job-timeout SECONDS]
    python -m sagin_bench.run --list-solvers

Solvers come from the entry-point group ``sagin_bench.solvers``; each plan is scored by
``sagin_bench.evaluate`` alone. Records are appended to ``DIR/records.parquet`` as each job finishes, atomically
and through a write-ahead copy; a rerun skips recorded jobs; a failing solver becomes a failed record. One runner
at a time records into a folder: a second is refused in one line before it starts.
The local executor runs the jobs on worker processes: a job that runs past ``--job-timeout`` (default
per budget, ``DEFAULT_JOB_TIMEOUT_S``) is killed with its worker and becomes a failed record while the
sweep goes on, and the workers die with the runner (kill -9 or SIGTERM included).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import logging
import math
import multiprocessing
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from collections.abc import Iterator, Sequence
from importlib.metadata import entry_points
from multiprocessing.connection import wait as wait_ready
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from .cli import CommandParser
from .errors import MAX_CLI_INT, InputError, cli_entry, cli_int, parse_cli_int
from .locks import LockHeld, exclusive_or_refuse, refuse_if_held
from .plan import save_plan
from .pool_worker import READY, worker_main
from .results import Job, ResultStore, aggregate, config_hash, record_commits, short_commit
from .scenario import Scenario, family_names, load_family, load_scenario
from .scenario.splits import SPLITS, sweep_instances
from .solver import (
    BUDGETS,
    ENTRY_POINT_GROUP,
    SOLVER_FAMILIES,
    WORK_DIR_ENV,
    available_solvers,
    load_solver,
    registered_family,
    registered_min_cells,
    registered_plays,
    solver_family,
)

log = logging.getLogger(__name__)
RUN_LOCK = ".run.lock"
"""The lock file of ``--out`` that one runner holds for its whole sweep (a second one is refused)."""

REPO = Path(__file__).resolve().parent.parent


PROG = "python -m sagin_bench.run"


class RunError(InputError):
    """A bad command-line value of the runner."""


MAX_RANGE = 100_000
"""Most values a range argument may expand to."""


def parse_range(text: str, flag: str) -> list[int]:
    """``"0-4"``, ``"0,2,5"``, ``"3"`` or ``"0-2,7"`` -> sorted distinct non-negative integers (ASCII digits only,
    each at most ``MAX_CLI_INT``; no spaces, signs or underscores)."""
    values: set[int] = set()
    try:
        for part in text.split(","):
            lo, sep, hi = part.partition("-")
            first, last = parse_cli_int(lo), parse_cli_int(hi) if sep else parse_cli_int(lo)
            if first < 0 or last < first or last - first + len(values) >= MAX_RANGE:
                raise ValueError
            values.update(range(first, last + 1))
    except ValueError:
        raise RunError(flag, text, f"must be like 0-4, 0,2,5 or 3 (digits 0-9, each at most {MAX_CLI_INT}, "
                       f"low-high, at most {MAX_RANGE} values)") from None
    return sorted(values)


GENERATED_PATHS = ("results", "docs/results", "agents/checkpoints", "README.md")
"""Committed outputs of the project's own commands (``make results``, ``make marl-experiments``, ``make retrain``;
``make results`` rewrites the README's who-wins block). A change there is what a run writes, not the code it ran,
so it does not make a commit ``-dirty`` (``make reversal-check`` after ``make results`` records the same commit)."""


def git_commit() -> str:
    """The checkout's commit (``-dirty`` when tracked files outside ``GENERATED_PATHS`` changed), or ``unknown``
    outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                *(f":(exclude){p}" for p in GENERATED_PATHS)], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
        return head.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


DEFAULT_JOB_TIMEOUT_S: dict[str, float] = {"smoke": 600.0, "quick": 1800.0, "full": 4 * 3600.0}
"""Wall-clock seconds one job may take before it is killed, per budget: far above what every registered solver
needs (the oracles stop themselves at 30 s, 100 s and 900 s; learned solvers train within minutes at full)."""


@contextlib.contextmanager
def _light_main() -> Iterator[None]:
    """While a worker is spawned, hide this process's ``__main__`` (``python -m sagin_bench.run`` would otherwise be
    re-imported by every worker, numpy and torch included, before the worker can arm its death with the runner):
    the worker imports ``sagin_bench.pool_worker`` alone first."""
    main = sys.modules["__main__"]
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


class _Worker:
    """One worker process of the local pool, the job it runs (if any) and when that job's time is up."""

    def __init__(self, ctx: Any, threads: int) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=worker_main, args=(child, threads, os.getpid()), daemon=True)
        with _light_main():
            self.process.start()
        child.close()
        self.ready = False
        self.job: Job | None = None
        self.started = self.deadline = 0.0

    def wait_ready(self) -> None:
        """Take the worker's ready message; a worker that dies while starting is an error of the installation."""
        try:
            message = self.conn.recv()
        except (EOFError, OSError):
            message = None
        if message != READY:
            self.process.join()
            raise RuntimeError(f"a worker process died while starting (exit code {self.process.exitcode})")
        self.ready = True

    def submit(self, job: Job, keep_plans: bool, commit: str, timeout_s: float) -> None:
        self.conn.send((job, keep_plans, commit))
        self.job, self.started = job, time.monotonic()
        self.deadline = self.started + timeout_s if timeout_s > 0 else math.inf

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join()
        self.conn.close()


def _pool_run(jobs: Sequence[Job], workers: int, keep_plans: bool, commit: str,
              timeout_s: float) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run ``jobs`` on at most ``workers`` processes, yielding (job, outcome) as each finishes; a worker is started
    only for a job no idle or starting worker will take (one job: one worker, whatever ``workers``). A job past
    ``timeout_s`` (0: no limit) or whose worker dies becomes a failed record; its worker is replaced and the sweep
    goes on."""
    threads = 1                 # one torch thread per job at every --jobs (torch's default oversubscribes a core)
    ctx = multiprocessing.get_context("spawn")
    queue = collections.deque(jobs)
    pool: list[_Worker] = []
    try:
        while True:
            for worker in [w for w in pool if w.ready and w.job is None and not w.process.is_alive()]:
                worker.kill()               # an idle worker that died (killed from outside): replace it
                pool.remove(worker)
            while len(pool) < workers and sum(w.job is None for w in pool) < len(queue):
                pool.append(_Worker(ctx, threads))
            for worker in pool:
                if worker.ready and worker.job is None and queue:
                    worker.submit(queue.popleft(), keep_plans, commit, timeout_s)
            busy = [w for w in pool if w.job is not None]
            starting = [w for w in pool if not w.ready]
            if not busy and not starting:
                return
            wait_s = min((w.deadline for w in busy), default=math.inf) - time.monotonic()
            wait_ready([w.conn for w in busy + starting] + [w.process.sentinel for w in busy + starting],
                       timeout=None if math.isinf(wait_s) else max(wait_s, 0.0))
            for worker in starting:
                if worker.conn.poll() or not worker.process.is_alive():
                    worker.wait_ready()
            for worker in busy:
                outcome, job = _finished(worker, commit, timeout_s)
                if outcome is None:
                    continue
                if worker.job is not None:          # the worker died or ran out of time: replace it
                    worker.kill()
                    pool.remove(worker)
                worker.job = None
                yield job, outcome
    finally:
        for worker in pool:
            worker.kill()


def _finished(worker: _Worker, commit: str, timeout_s: float) -> tuple[dict[str, Any] | None, Job]:
    """The outcome of ``worker``'s job if it has one now: its result, or a failed record when the worker died or the
    job is past its deadline; None while it is still running. ``worker.job`` is cleared only for a result."""
    job = worker.job
    assert job is not None
    if worker.conn.poll():
        try:
            outcome = worker.conn.recv()
        except (EOFError, OSError):
            outcome = None
        if outcome is not None:
            worker.job = None
            return outcome, job
    from .job import failed_outcome  # here, not at the top: the runner's first line comes before torch

    elapsed = time.monotonic() - worker.started
    if not worker.process.is_alive():
        return failed_outcome(job, "", commit, f"worker process died (exit code {worker.process.exitcode}; crashed "
                              "or called os._exit)", elapsed), job
    if time.monotonic() >= worker.deadline:
        return failed_outcome(job, "", commit, f"timed out after {timeout_s:g} s (--job-timeout); the solver was "
                              "stopped", elapsed), job
    return None, job


def execute(jobs: Sequence[Job], executor: str, workers: int, keep_plans: bool, commit: str,
            timeout_s: float = 0.0) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run jobs on a local process pool or through Ray; yields (job, outcome) as each finishes.

    Plans travel back to this process with the outcome, so ``--save-plans`` writes them here even when
    Ray runs the jobs on other machines. ``timeout_s`` (seconds per job, 0: none) applies to both executors.
    """
    if executor == "ray":
        yield from _ray_run(jobs, keep_plans, commit, timeout_s)
        return
    yield from _pool_run(jobs, workers, keep_plans, commit, timeout_s)


RAY_CONNECT_TIMEOUT_S = 10.0
"""Seconds to wait for the Ray head ``RAY_ADDRESS`` names to accept a connection (Ray itself retries for minutes)."""


def check_ray_address() -> None:
    """Where ``RAY_ADDRESS`` is ``HOST:PORT`` (a cluster's head), refuse in one line unless it accepts a TCP
    connection within ``RAY_CONNECT_TIMEOUT_S``; unset (a local cluster), ``auto`` or ``local`` are left to Ray."""
    address = os.environ.get("RAY_ADDRESS", "").strip()
    if address in ("", "auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isascii() and port.isdigit() and 0 < int(port) < 65536):
        raise RunError("RAY_ADDRESS", address, "must be HOST:PORT of a Ray head (or auto, or unset: a local one)")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise RunError("RAY_ADDRESS", address, f"no Ray head answers there within {RAY_CONNECT_TIMEOUT_S:g} s "
                       f"({err.strerror or type(err).__name__}): start it with `ray start --head`, or unset "
                       "RAY_ADDRESS for a local cluster") from None


def _ray_run(jobs: Sequence[Job], keep_plans: bool, commit: str,
             timeout_s: float) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run ``jobs`` as Ray tasks of one CPU each (``run_job`` sets one torch thread) on the cluster ``RAY_ADDRESS``
    names (``ray start --head`` on the first machine, ``ray start --address HEAD:6379`` on the others; a local one
    when unset). At most as many jobs are in flight as the cluster has CPUs, so a job's time counts from its
    submission; a job past ``timeout_s`` (0: no limit) is cancelled (its worker killed) and becomes a failed record,
    like a task whose worker died, and the sweep goes on."""
    import ray

    from .job import failed_outcome, run_job

    env = {"OMP_NUM_THREADS": "1", **({WORK_DIR_ENV: os.environ[WORK_DIR_ENV]} if WORK_DIR_ENV in os.environ else {})}
    ray.init(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": env})
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
    queue = collections.deque(jobs)
    pending: dict[Any, tuple[Job, float]] = {}
    while queue or pending:
        while queue and len(pending) < slots:
            job = queue.popleft()
            pending[remote.remote(job, keep_plans, commit)] = (job, time.monotonic())
        limit = timeout_s if timeout_s > 0 else math.inf
        wait_s = min(started + limit for _, started in pending.values()) - time.monotonic()
        done, _ = ray.wait(list(pending), num_returns=1, timeout=None if math.isinf(wait_s) else max(wait_s, 0.0))
        for ref in done:
            job, started = pending.pop(ref)
            try:
                yield job, ray.get(ref)
            except ray.exceptions.RayError as err:   # the worker died: the job fails, the sweep goes on
                yield job, failed_outcome(job, "", commit, f"worker died: {type(err).__name__}",
                                          time.monotonic() - started)
        for ref, (job, started) in list(pending.items()):
            if time.monotonic() - started >= limit:
                ray.cancel(ref, force=True)
                del pending[ref]
                yield job, failed_outcome(job, "", commit, f"timed out after {timeout_s:g} s (--job-timeout); the "
                                          "solver was stopped", time.monotonic() - started)


class Terminated(KeyboardInterrupt):
    """The runner received SIGTERM: it stops like on Ctrl-C (workers killed, finished records kept), exit 143."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


MAX_JOB_TIMEOUT_S = 7 * 86400.0
"""Longest ``--job-timeout``: 7 days, far above every budget's default and well inside what the pool's wait can be
given (the OS timers hold at most 2^31 ms, ~24.8 days)."""


def job_seconds(text: str) -> float:
    """``argparse`` type of ``--job-timeout``: a number of seconds in [0, ``MAX_JOB_TIMEOUT_S``] (0: no limit)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0 <= value <= MAX_JOB_TIMEOUT_S):
        raise argparse.ArgumentTypeError(f"{text} must be a number of seconds in [0, {MAX_JOB_TIMEOUT_S:g}] "
                                         "(0: no limit)")
    return value


def _queue_priority(solver: str) -> int:
    """A solver's ``queue_priority`` (0 when it declares none or fails to load)."""
    try:
        return int(getattr(load_solver(solver), "queue_priority", 0))
    except Exception:  # noqa: BLE001 - the failure is recorded per job by run_job
        return 0


def queue_order(jobs: Sequence[Job], priorities: dict[str, int]) -> list[Job]:
    """``jobs`` in the order the workers take them: by the solvers' ``priorities`` (higher first; a solver not
    named counts 0), otherwise in the given order (a stable sort). The longest jobs start first so the workers
    finish together, and a job that reuses another's cached work runs after it instead of waiting on its lock
    (``sagin_bench.solver.Solver``, ``queue_priority``)."""
    return sorted(jobs, key=lambda job: -priorities.get(job.solver, 0))


def _seeded(solver: str) -> bool:
    """Whether a solver uses its seed (a solver that fails to load counts as seeded: its jobs fail one by one)."""
    try:
        return bool(getattr(load_solver(solver), "seeded", True))
    except Exception:  # noqa: BLE001 - the failure is recorded per job by run_job
        return True


COST_SOURCES: tuple[Path, ...] = (REPO / "results", REPO / "results" / "validation")
"""Records (besides the sweep's own folder) whose measured job times give the progress bar its ETA."""
BAR_FORMAT = "{desc}: {n_fmt}/{total_fmt} jobs |{bar}| {elapsed}{postfix}"
"""The progress bar without tqdm's rate-based ETA, which a queue of the longest jobs first makes hours too long."""


def job_costs(directories: Sequence[Path]) -> dict[tuple[str, str], float]:
    """Mean wall time (s) of the successful records per (family, solver) in the records folders ``directories``
    (the first folder that has a pair wins; a folder without readable records adds nothing)."""
    costs: dict[tuple[str, str], float] = {}
    for directory in directories:
        try:
            df = ResultStore(directory).load()
        except InputError:
            continue
        if df.empty or "wall_time_s" not in df:
            continue
        ok = df[df["status"] == "ok"]
        for (family, solver), wall in ok.groupby(["family", "solver"])["wall_time_s"].mean().items():
            costs.setdefault((str(family), str(solver)), float(wall))
    return costs


def eta_text(remaining: Sequence[Job], costs: dict[tuple[str, str], float], workers: int,
             running_s: float = 0.0) -> str:
    """``about 12 min left (measured job times)`` for the jobs ``remaining`` on ``workers``: their summed measured
    cost shared by the workers, never less than the longest, less the ``running_s`` seconds the workers have spent
    on them since the last job finished; empty when a remaining job has no measured cost."""
    if not remaining or any((j.family, j.solver) not in costs for j in remaining):
        return ""
    each = [costs[(j.family, j.solver)] for j in remaining]
    left_s = max(sum(each) / max(1, min(workers, len(each))), max(each)) - running_s
    if left_s < 60:
        return "under 1 min left (measured job times)"
    return f"about {math.ceil(left_s / 60)} min left (measured job times)"


BAR_TICK_S = 5.0
"""Seconds between redraws of the progress bar on a terminal while no job finishes (its clock and ETA move on)."""


@contextlib.contextmanager
def ticking(bar: tqdm, postfix: Any) -> Iterator[None]:
    """Redraw ``bar`` every ``BAR_TICK_S`` with ``postfix()`` (its ETA text) while the block runs, so that a
    terminal sees the clock move while the longest jobs (first in the queue) run; nothing off a terminal."""
    stop = threading.Event()

    def tick() -> None:
        while not stop.wait(BAR_TICK_S):
            bar.postfix = postfix()
            bar.refresh()

    ticker = threading.Thread(target=tick, name="progress-bar", daemon=True)
    if not bar.disable and sys.stderr.isatty():
        ticker.start()
    try:
        yield
    finally:
        stop.set()
        if ticker.is_alive():
            ticker.join()


def solver_listing() -> str:
    """One line per registered solver: name, solver family, information, and where it is registered (the entry
    point's ``module:Class`` and the distribution declaring it)."""
    lines = [f"{'solver':15s} {'solver family':13s} {'information':13s} registered as"]
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            cls = ep.load()
            family, information = solver_family(cls), str(getattr(cls, "information", "?"))
        except Exception as err:  # noqa: BLE001 - a broken plug-in is listed with why it does not load
            family, information = "unknown", f"does not load ({type(err).__name__})"
        dist = f" ({ep.dist.name} {ep.dist.version})" if ep.dist is not None else ""
        lines.append(f"{ep.name:15s} {family:13s} {information:13s} {ep.value}{dist}")
    return "\n".join(lines)


def default_jobs() -> int:
    """The cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count`` where it does not exist)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _interval(mean: float, low: float, high: float) -> str:
    """``mean [low, high]`` in uJ/bit, or the mean alone with ``n=1`` when there is no interval (one instance)."""
    if math.isnan(low) or math.isnan(high):
        return f"{mean * 1e6:8.3f} (n=1)" if math.isfinite(mean) else f"{mean * 1e6:8.3f}"
    return f"{mean * 1e6:8.3f} [{low * 1e6:7.3f}, {high * 1e6:7.3f}]"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with each flag's default, except where there is none to show (None, a switch that is off)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False) or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


def summary_table(df: pd.DataFrame) -> str:
    """A plain-text table of ``aggregate(df)`` in its rank order (feasibility first: share of C2-feasible runs,
    mean relative shortfall, energy per bit over feasible runs), with the records' commit(s) below it."""
    agg = aggregate(df)
    lines = [f"{'family':13s} {'#':>2s} {'solver':15s} {'solver fam.':11s} {'policy':23s} {'runs':>4s} {'C2 ok':>5s} "
             f"{'short':>6s} {'EPB feas':>8s} {'EPB all uJ/bit [95% CI]':>27s} {'gap':>5s} {'time s':>7s}"]
    for r in agg.itertuples():
        rank = "-" if math.isnan(r.rank) else f"{int(r.rank)}"
        ci = _interval(r.epb_mean_j, r.epb_ci_low_j, r.epb_ci_high_j)
        lines.append(f"{r.family:13s} {rank:>2s} {r.solver:15s} {r.solver_family:11s} {r.policy:23s} "
                     f"{r.runs:4d} {r.feasible_share:5.2f} {100 * r.shortfall_mean:5.1f}% "
                     f"{r.epb_feasible_mean_j * 1e6:8.3f} {ci:>27s} {r.gap_feasible_mean:5.2f} "
                     f"{r.wall_time_mean_s:7.2f}")
    lines.append("records from commit(s) " + ", ".join(short_commit(c) for c in record_commits(df)))
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A sweep's checked command line: what ``_sweep`` runs."""

    args: argparse.Namespace
    store: ResultStore
    scenarios: dict[int, Scenario]
    """Instance -> its scenario (every one loaded: a bad family fails before any job)."""
    solvers: list[str]
    instances: list[int]
    seeds: list[int]
    timeout_s: float
    """Seconds per job (0: no limit)."""


def _parser() -> CommandParser:
    p = CommandParser(prog=PROG, description=__doc__.splitlines()[0],
                       formatter_class=_HelpFormatter)
    p.add_argument("--scenario", help=f"family: {', '.join(family_names())} (or a family TOML), or several "
                   "separated by commas (one sweep, one progress bar); required but with --list-solvers")
    p.add_argument("--list-solvers", action="store_true",
                   help="print every registered solver (name, solver family, information, entry point) and exit")
    p.add_argument("--solvers", default=None, help="comma-separated registered solvers (default: all)")
    p.add_argument("--solver-families", default=None, help="comma-separated solver families: only the named (or "
                   f"all registered) solvers of these ({', '.join(SOLVER_FAMILIES)})")
    p.add_argument("--instances", default=None,
                   help="instances, like 0-4 or 0,2,5 (default 0-4; sagin_bench/scenario/splits.py)")
    p.add_argument("--split", default=None, choices=sorted(SPLITS),
                   help="sweep an instance set instead of --instances: test (0-19, the tables; the first 10 for a "
                   "family whose oracle needs over a minute per instance) or validation (100-119 of 100-199, "
                   "selection only); sagin_bench/scenario/splits.py")
    p.add_argument("--seeds", default="0-2", help="seeds, like 0-2 (a solver that ignores its seed runs the first)")
    p.add_argument("--budget", default="quick", help=f"one of {', '.join(BUDGETS)}")
    p.add_argument("--out", default="out/results",
                   help="results directory (records.parquet, traces/); the committed records are in results/ "
                   "(make results)")
    p.add_argument("--save-plans", action="store_true", help="store every plan as DIR/plans/*.npz")
    p.add_argument("--jobs", type=cli_int, default=default_jobs(),
                   help="worker processes at most (local executor; never more than the jobs or the cores this "
                   "process may use, the default)")
    p.add_argument("--executor", default="local", help="local | ray")
    p.add_argument("--job-timeout", type=job_seconds, default=None,
                   help="seconds one job may run before it is stopped and recorded as failed (0: no limit; default "
                   + ", ".join(f"{b} {t:g}" for b, t in DEFAULT_JOB_TIMEOUT_S.items()) + ")")
    p.add_argument("--traces", default="first", help="plot traces to keep: first (each solver's first instance "
                   "and seed of this sweep, what the report draws), all, or none")
    return p


def check_arguments(argv: Sequence[str]) -> Sweep:
    """Parse and check every flag of a sweep (``--out`` is created and must be writable, the family's instances
    load, a Ray cluster must answer) and run nothing; a bad one is an ``InputError``. ``agents.scaling`` checks its
    runner command lines so before it trains anything."""
    return _checked(_parser().parse_args(list(argv)))


def _checked(args: argparse.Namespace) -> Sweep:
    """``check_arguments`` of a parsed command line: the checks that need no solver first, then one line saying
    what loads (the solvers' classes and the instances import torch, CVXPY and CasADi: seconds), then the rest."""
    if args.scenario is None:
        raise InputError(PROG, "<arguments>", "the following arguments are required: --scenario")
    if args.split is not None and args.instances is not None:
        raise RunError("--split", args.split, "give --split or --instances, not both")

    family = args.scenario
    if not Path(family).suffix == ".toml" and family not in family_names():
        raise RunError("--scenario", family, f"unknown family; known: {', '.join(family_names())}")
    registered = available_solvers()
    named = registered if args.solvers is None else [s.strip() for s in args.solvers.split(",") if s.strip()]
    solvers = list(dict.fromkeys(named))     # a solver named twice runs once
    unknown = [s for s in solvers if s not in registered]
    if unknown or not solvers:
        raise RunError("--solvers", ",".join(unknown) or "''", f"unknown solver; registered: {', '.join(registered)}")
    kinds = None if args.solver_families is None else [f.strip() for f in args.solver_families.split(",") if f.strip()]
    if kinds is not None and (not kinds or any(f not in SOLVER_FAMILIES for f in kinds)):
        raise RunError("--solver-families", args.solver_families, f"must name some of {', '.join(SOLVER_FAMILIES)}")
    if args.budget not in BUDGETS:
        raise RunError("--budget", args.budget, f"must be one of {', '.join(BUDGETS)}")
    if args.executor not in ("local", "ray"):
        raise RunError("--executor", args.executor, "must be local or ray")
    if args.traces not in ("first", "all", "none"):
        raise RunError("--traces", args.traces, "must be first, all or none")
    if args.jobs < 1:
        raise RunError("--jobs", str(args.jobs), "must be >= 1")
    if args.jobs > default_jobs() and args.executor == "local":
        log.warning("--jobs %d: this process may use %d cores; running at most %d workers", args.jobs,
                    default_jobs(), default_jobs())
        args.jobs = default_jobs()
    spec = load_family(family).spec
    instances = (sweep_instances(args.split, spec.name) if args.split is not None
                 else parse_range("0-4" if args.instances is None else args.instances, "--instances"))
    seeds = parse_range(args.seeds, "--seeds")
    timeout_s = DEFAULT_JOB_TIMEOUT_S[args.budget] if args.job_timeout is None else args.job_timeout
    store = ResultStore(args.out)
    try:
        store.directory.mkdir(parents=True, exist_ok=True)
        probe = store.directory / ".write_probe"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise RunError("--out", str(args.out), f"cannot write there ({err.strerror})") from None
    try:                                     # refused before the first log line, so the refusal is one line
        refuse_if_held(store.directory / RUN_LOCK)
    except LockHeld as err:
        raise held_refusal(args.out, err) from None
    if args.executor == "ray":
        check_ray_address()

    log.info("%s: loading %d solvers and %d instances", spec.name, len(solvers), len(instances))
    if args.solvers is None:                 # the default: only solvers meant for the family's cells and policies
        cells = 1 if spec.cells is None else spec.cells.count
        solvers = [s for s in solvers if registered_min_cells(s) <= cells and registered_plays(s, spec.name)]
        if not solvers:
            raise RunError("--scenario", family, "no registered solver is meant for this family's cells and policies")
    if kinds is not None:
        solvers = [s for s in solvers if registered_family(s) in kinds]
        if not solvers:
            raise RunError("--solver-families", args.solver_families, "no solver of these families is selected")
    scenarios = {i: load_scenario(family, i) for i in instances}   # a bad family fails before any job
    return Sweep(args, store, scenarios, solvers, instances, seeds, timeout_s)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 130 when interrupted)."""
    args = _parser().parse_args(argv)
    if args.list_solvers:
        print(solver_listing())
        return 0
    sweeps = [_checked(one) for one in per_family(args)]
    try:
        with exclusive_or_refuse(sweeps[0].store.directory / RUN_LOCK):   # one runner per folder, the whole sweep
            return _sweep(sweeps)
    except LockHeld as err:
        raise held_refusal(args.out, err) from None


def held_refusal(out: Path, err: LockHeld) -> RunError:
    """The one-line refusal of a second runner on the folder ``out``."""
    return RunError("--out", str(out), f"another sagin_bench.run (process {err.pid or 'unknown'}) is recording into "
                    "this folder: wait for it to end, or pass another --out")


def per_family(args: argparse.Namespace) -> list[argparse.Namespace]:
    """The command line once per family of a comma-separated ``--scenario`` (itself when it names one)."""
    names = list(dict.fromkeys(f.strip() for f in (args.scenario or "").split(",")))
    if len(names) < 2:
        return [args]
    return [argparse.Namespace(**{**vars(args), "scenario": name}) for name in names]


def planned_jobs(sweep: Sweep, done: set[tuple[Any, ...]]) -> list[Job]:
    """The jobs of one family's checked sweep not yet (successfully) recorded in ``done``, or whose trace or plan
    is wanted and lost. A solver that ignores its seed (``seeded = False``) runs the sweep's first seed only."""
    args, store, instances, seeds = sweep.args, sweep.store, sweep.instances, sweep.seeds
    source = str(Path(args.scenario).resolve()) if Path(args.scenario).suffix == ".toml" else args.scenario
    name = sweep.scenarios[instances[0]].family
    solver_seeds = {s: seeds if _seeded(s) else seeds[:1] for s in sweep.solvers}
    jobs: list[Job] = []
    for instance, scenario in sweep.scenarios.items():
        for solver in sweep.solvers:
            h = config_hash(scenario, solver, args.budget)
            for seed in solver_seeds[solver]:
                job = Job(name, instance, solver, seed, args.budget, source=source)
                wants_trace = args.traces == "all" or (args.traces == "first" and (instance, seed) == (
                    instances[0], seeds[0]))
                missing = ((wants_trace and not store.has_trace(job))
                           or (args.save_plans and not (store.plans / f"{job.label}.npz").exists()))
                if (*job.key, h) not in done or missing:
                    jobs.append(job)
    skipped = len(instances) * sum(len(v) for v in solver_seeds.values()) - len(jobs)
    log.info("%s: %d jobs to run, %d already recorded in %s", name, len(jobs), skipped, store.parquet)
    return jobs


def _sweep(sweeps: Sequence[Sweep]) -> int:
    """Run checked sweeps of one records folder (one per family) as one queue under one progress bar, holding the
    folder's run lock; returns the exit status."""
    args, store = sweeps[0].args, sweeps[0].store
    firsts = {s.scenarios[s.instances[0]].family: (s.instances[0], s.seeds[0]) for s in sweeps}
    done = store.done_keys()
    commit = git_commit()
    jobs = queue_order([j for s in sweeps for j in planned_jobs(s, done)],
                       {solver: _queue_priority(solver) for solver in {x for s in sweeps for x in s.solvers}})
    finished = 0
    previous = signal.signal(signal.SIGTERM, _terminate)
    previous_work = os.environ.get(WORK_DIR_ENV)
    own_work = not previous_work                    # unset or empty: this sweep's own folder, removed after it
    os.environ[WORK_DIR_ENV] = previous_work or str(store.directory / ".work")   # solvers' shared work, git-ignored;
    # the spawned (or Ray's) workers inherit it, and the caller's environment is restored after the sweep
    Path(os.environ[WORK_DIR_ENV]).mkdir(parents=True, exist_ok=True)
    try:
        costs = job_costs([store.directory, *COST_SOURCES]) if jobs else {}
        remaining = {j.key: j for j in jobs}
        label = next(iter(firsts)) if len(firsts) == 1 else f"{len(firsts)} families"
        last_done, guard = time.monotonic(), threading.Lock()     # guard: the bar's ticker reads them too

        def eta() -> str:
            with guard:
                return eta_text(list(remaining.values()), costs, args.jobs, time.monotonic() - last_done)

        bar = tqdm(total=len(jobs), desc=label, file=sys.stderr, bar_format=BAR_FORMAT,
                   disable=not jobs or not log.isEnabledFor(logging.INFO),                 # -q: no bar
                   postfix=eta())
        with ticking(bar, eta):
            for job, outcome in execute(jobs, args.executor, args.jobs, args.save_plans, commit,
                                        sweeps[0].timeout_s):
                first = (job.instance, job.seed) == firsts[job.family]
                if outcome["trace"] is not None and (args.traces == "all" or (args.traces == "first" and first)):
                    store.write_trace(job, outcome["trace"])
                if outcome["plan"] is not None:
                    store.plans.mkdir(parents=True, exist_ok=True)
                    save_plan(outcome["plan"], store.plans / f"{job.label}.npz")
                store.append([outcome["record"]])          # last: the record is the commit of the job
                finished += 1
                with guard:
                    remaining.pop(job.key, None)
                    last_done = time.monotonic()
                bar.postfix = eta()
                bar.update()
        bar.close()
    except KeyboardInterrupt as err:
        log.warning("interrupted: %d finished records kept in %s", finished, store.parquet)
        return 143 if isinstance(err, Terminated) else 130   # the work folder stays: a rerun resumes with it
    else:
        if own_work:                                    # this sweep's own work folder: done with (it can be GBs)
            shutil.rmtree(os.environ[WORK_DIR_ENV], ignore_errors=True)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if previous_work is None:
            del os.environ[WORK_DIR_ENV]
        else:
            os.environ[WORK_DIR_ENV] = previous_work
    df = store.load()
    for sweep, name in zip(sweeps, firsts, strict=True):
        mine = df[(df["family"] == name) & (df["budget"] == args.budget) & df["solver"].isin(sweep.solvers)
                  & df["instance"].isin(sweep.instances) & df["seed"].isin(sweep.seeds)]
        print(summary_table(mine))
        for r in mine[mine["status"] != "ok"].itertuples():
            log.warning("failed: %s instance %s seed %s: %s", r.solver, r.instance, r.seed, r.error)
    return 0


if __name__ == "__main__":
    sys.exit(main())
