"""How long ``make results`` takes, estimated from the job times of committed records, without running it.

``make results`` runs, per family, a ``--split validation`` sweep of the learned solvers and the heuristics
(``make validation``) and a ``--split test`` sweep of every solver, each on ``--jobs`` workers. This replays those
sweeps as the runner would queue them today (``sagin_bench.scenario.splits.sweep_instances``, the solvers'
``seeded`` and ``queue_priority``, ``sagin_bench.run.queue_order``): each job takes the mean wall time its family
and solver had on the recorded instance of the same position (instance ``i`` of the sweep: recorded instance number
``i`` mod the number recorded), less the time it waited on another job's SCA stage (``solver_sca_stage_wait_s``:
queued after ``nlp_oracle``, ``sca_oracle`` reads the stage instead); each job goes to the first free worker. A
sweep adds ``--sweep-overhead-s`` (starting the workers, loading the instances) and the report ``--report-s``.

    python benchmarks/results_time.py [--records results] [--jobs 2] [--sweep-overhead-s 15] [--report-s 120]
        [--validation-families marl,heuristic] [--oracle-factor 1.0] [--json]

The records' times were measured on whatever load their machine had (the records do not say); budgets are
iteration counts, so the plans do not depend on it, only these times do.
"""

from __future__ import annotations

import heapq
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from sagin_bench.bench_args import names, positive_factor, positive_int, seconds_at_least_zero
from sagin_bench.errors import ArgumentParser, InputError, cli_entry
from sagin_bench.results import LEARNED_FAMILIES, Job, ResultStore
from sagin_bench.run import _queue_priority, _seeded, queue_order
from sagin_bench.scenario.splits import sweep_instances
from sagin_bench.solver import SOLVER_FAMILIES

PROG = "python benchmarks/results_time.py"

VALIDATION_FAMILIES = (*LEARNED_FAMILIES, "heuristic")
"""The solver families ``make validation`` runs (``--solver-families marl,heuristic``)."""


def check_times(records: pd.DataFrame, source: str) -> None:
    """The columns ``estimate`` reads must be there, with an ok record's ``wall_time_s`` finite and >= 0 and its
    ``solver_sca_stage_wait_s`` within it; else an ``InputError`` naming ``source`` and the column."""
    for column in ("wall_time_s", "solver_family"):
        if column not in records:
            raise InputError(source, column, "missing column: the estimate replays each job's wall time by solver "
                             "family")
    ok = records[records["status"] == "ok"]
    wall = pd.to_numeric(ok["wall_time_s"], errors="coerce")
    if not (wall.notna() & (wall >= 0) & (wall < float("inf"))).all():
        raise InputError(source, "wall_time_s", "an ok record's wall time must be a finite number of seconds >= 0")
    if "solver_sca_stage_wait_s" in ok:
        wait = pd.to_numeric(ok["solver_sca_stage_wait_s"], errors="coerce").fillna(0.0)
        if not ((wait >= 0) & (wait <= wall)).all():
            raise InputError(source, "solver_sca_stage_wait_s", "must be seconds >= 0 within the record's "
                             "wall_time_s")


def makespan(durations: Sequence[float], workers: int) -> float:
    """Seconds until ``workers`` finish ``durations`` (seconds, in queue order), each job taken by the first
    worker to be free."""
    free = [0.0] * workers
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def job_seconds(records: pd.DataFrame) -> pd.Series:
    """Mean own wall time per (family, solver, recorded instance), s: ``wall_time_s`` less the wait on another
    job's SCA stage, over the successful records."""
    ok = records[records["status"] == "ok"]
    wait = ok["solver_sca_stage_wait_s"].fillna(0.0) if "solver_sca_stage_wait_s" in ok else 0.0
    return (ok.assign(own_s=ok["wall_time_s"] - wait)
            .groupby(["family", "solver", "instance"])["own_s"].mean())


def sweep_seconds(times: pd.Series, family: str, split: str, solvers: Sequence[str], seeds: int,
                  workers: int) -> tuple[float, float, int]:
    """(makespan s, worker-seconds, jobs) of a ``--split split`` sweep of ``family`` over ``solvers``."""
    instances = sweep_instances(split, family)
    jobs = [Job(family, i, s, seed, "quick") for i in instances for s in solvers
            for seed in range(seeds if _seeded(s) else 1)]
    jobs = queue_order(jobs, {s: _queue_priority(s) for s in solvers})
    recorded = {s: sorted(times[family][s].index) for s in solvers}
    durations = [float(times[family][j.solver][recorded[j.solver][k % len(recorded[j.solver])]])
                 for k, j in ((instances.index(j.instance), j) for j in jobs)]
    return makespan(durations, workers), sum(durations), len(jobs)


def estimate(records: pd.DataFrame, workers: int, sweep_overhead_s: float, report_s: float,
             validation_families: Sequence[str] = VALIDATION_FAMILIES, oracle_factor: float = 1.0) -> dict:
    """Per family and split the estimated minutes, jobs and worker-minutes, and the total in minutes.
    ``oracle_factor`` scales the model-based solvers' job times (two side by side run slower than one beside
    light jobs: 1.14 measured, docs/performance.md)."""
    times = job_seconds(records)
    model_based = set(records[records["solver_family"] == "model-based"]["solver"])
    times = times * [oracle_factor if s in model_based else 1.0 for s in times.index.get_level_values("solver")]
    kinds = records.groupby("solver")["solver_family"].first()
    seeds = int(records["seed"].nunique())
    rows = []
    for family in sorted(records["family"].unique()):
        every = sorted(times[family].index.get_level_values("solver").unique())
        for split, solvers in (("validation", [s for s in every if kinds[s] in validation_families]),
                               ("test", every)):
            span, work, n = sweep_seconds(times, family, split, solvers, seeds, workers)
            rows.append({"family": family, "split": split, "jobs": n, "worker_min": round(work / 60, 1),
                         "min": round((span + sweep_overhead_s) / 60, 1)})
    total = sum(r["min"] for r in rows) + report_s / 60
    return {"workers": workers, "sweep_overhead_s": sweep_overhead_s, "report_s": report_s, "sweeps": rows,
            "worker_min": round(sum(r["worker_min"] for r in rows), 1), "total_min": round(total, 1)}


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--records", default="results", help="the records folder whose job times are replayed")
    p.add_argument("--jobs", type=positive_int, default=2, help="workers per sweep (make results: 2)")
    p.add_argument("--sweep-overhead-s", type=seconds_at_least_zero, default=15.0,
                   help="per sweep: workers' start, instances")
    p.add_argument("--report-s", type=seconds_at_least_zero, default=120.0, help="the report (tables and plots), s")
    p.add_argument("--validation-families", default=",".join(VALIDATION_FAMILIES),
                   help="solver families of the validation sweeps (default: %(default)s, as make validation)")
    p.add_argument("--oracle-factor", type=positive_factor, default=1.0,
                   help="scale the model-based jobs' times (side by side: 1.14 measured, docs/performance.md)")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")
    args = p.parse_args(argv)
    records = ResultStore(Path(args.records)).load_some("records", "make results")
    check_times(records, str(ResultStore(Path(args.records)).parquet))
    families = names(args.validation_families, SOLVER_FAMILIES, PROG, "--validation-families")
    out = estimate(records, args.jobs, args.sweep_overhead_s, args.report_s, families, args.oracle_factor)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(pd.DataFrame(out["sweeps"]).to_string(index=False))
    print(f"total: {out['total_min']} min on {args.jobs} workers ({out['worker_min']} worker-min of jobs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
