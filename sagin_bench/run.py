"""``python -m sagin_bench.run``: score solvers on a scenario family, one record per (instance, solver, seed).

    python -m sagin_bench.run --scenario dense_gts [--solvers a,b] [--instances 0-4] [--seeds 0-2]
        [--budget quick|full] [--out DIR] [--save-plans] [--jobs N] [--executor local|ray]

Solvers come from the entry-point group ``sagin_bench.solvers``; each plan is scored by
``sagin_bench.evaluate`` alone. Records are appended to ``DIR/records.parquet`` (and ``records.csv``)
as each job finishes, atomically; a rerun skips recorded jobs; a failing solver becomes a failed record.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from . import __version__
from .errors import InputError, cli_entry
from .evaluate import evaluate
from .plan import save_plan
from .results import Job, ResultStore, aggregate, config_hash, evaluation_columns, trace_of
from .scenario import family_names, load_scenario
from .solver import BUDGETS, available_solvers, load_solver

REPO = Path(__file__).resolve().parent.parent


class RunError(InputError):
    """A bad command-line value of the runner."""


def parse_range(text: str, flag: str) -> list[int]:
    """``"0-4"``, ``"0,2,5"``, ``"3"`` or ``"0-2,7"`` -> sorted distinct non-negative integers."""
    values: set[int] = set()
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if sep else int(lo)
            if first < 0 or last < first:
                raise ValueError
            values.update(range(first, last + 1))
    except ValueError:
        raise RunError(flag, text, "must be like 0-4, 0,2,5 or 3 (non-negative, low-high)") from None
    return sorted(values)


def git_commit() -> str:
    """The checkout's commit (``-dirty`` when tracked files changed), or ``unknown`` outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
        return head.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_job(job: Job, plans_dir: str | None, commit: str) -> dict[str, Any]:
    """Solve, score and describe one job; never raises for a solver's failure (it becomes the record)."""
    scenario = load_scenario(job.family, job.instance)
    record: dict[str, Any] = {**dataclasses.asdict(job), "config_hash": config_hash(scenario, job.solver, job.budget),
                              "package_version": __version__, "git_commit": commit}
    start = time.perf_counter()
    try:
        solver = load_solver(job.solver)
        record["information"] = solver.information
        result = solver.solve(scenario, job.seed, job.budget)  # type: ignore[arg-type]
        record["wall_time_s"] = time.perf_counter() - start
        plan = dataclasses.replace(result.plan, solver=job.solver,
                                   meta={**dataclasses.asdict(job), "commit": commit, "version": __version__})
        ev = evaluate(scenario, plan, source=f"{job.solver}'s plan")
    except Exception as err:  # noqa: BLE001 - any failure of a solver is recorded, not raised
        record.update(status="failed", error=f"{type(err).__name__}: {err}",
                      wall_time_s=time.perf_counter() - start)
        record.setdefault("information", "")
        return {"record": record, "trace": None}
    record.update(status="ok", error="", solver_status=result.info.status, iterations=result.info.iterations,
                  notes=result.info.notes, **{f"solver_{k}": v for k, v in result.info.extra.items()},
                  **evaluation_columns(ev, scenario.num_gts))
    if plans_dir is not None:
        Path(plans_dir).mkdir(parents=True, exist_ok=True)
        save_plan(plan, Path(plans_dir) / f"{job.label}.npz")
    return {"record": record, "trace": trace_of(plan, ev)}


def _worker_init(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def execute(jobs: Sequence[Job], executor: str, workers: int, plans_dir: str | None,
            commit: str) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run jobs on a local process pool or through Ray; yields (job, outcome) as each finishes."""
    if executor == "ray":
        import ray

        ray.init(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)  # RAY_ADDRESS picks a cluster
        remote = ray.remote(num_cpus=1)(run_job)
        pending = {remote.remote(job, plans_dir, commit): job for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(done[0]), ray.get(done[0])
        return
    threads = 1 if workers > 1 else 0
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init if threads else None,
                             initargs=(threads,) if threads else ()) as pool:
        futures = {pool.submit(run_job, job, plans_dir, commit): job for job in jobs}
        try:
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    yield futures.pop(future), future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def summary_table(df: pd.DataFrame) -> str:
    """A plain-text table of ``aggregate(df)``."""
    agg = aggregate(df)
    lines = [f"{'family':13s} {'solver':12s} {'info':6s} {'runs':>4s} {'EPB uJ/bit [95% CI]':>27s} "
             f"{'useful':>8s} {'C2 sat':>6s} {'C2 ok':>5s} {'feas':>5s} {'time s':>7s}"]
    for r in agg.itertuples():
        ci = f"{r.epb_mean_j * 1e6:8.3f} [{r.epb_ci_low_j * 1e6:7.3f}, {r.epb_ci_high_j * 1e6:7.3f}]"
        lines.append(f"{r.family:13s} {r.solver:12s} {r.information[:6]:6s} {r.runs:4d} {ci:>27s} "
                     f"{r.useful_epb_mean_j * 1e6:8.3f} {r.c2_satisfied_mean:6.2f} {r.c2_feasible_rate:5.2f} "
                     f"{r.feasible_rate:5.2f} {r.wall_time_mean_s:7.2f}")
    return "\n".join(lines)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 130 when interrupted)."""
    p = argparse.ArgumentParser(prog="python -m sagin_bench.run", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help=f"family: {', '.join(family_names())} (or a family TOML)")
    p.add_argument("--solvers", default=None, help="comma-separated registered solvers (default: all)")
    p.add_argument("--instances", default="0-4")
    p.add_argument("--seeds", default="0-2")
    p.add_argument("--budget", default="quick", help=f"one of {', '.join(BUDGETS)}")
    p.add_argument("--out", default="results", help="results directory (records.parquet, records.csv, traces/)")
    p.add_argument("--save-plans", action="store_true", help="store every plan as DIR/plans/*.npz")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (local executor)")
    p.add_argument("--executor", default="local", help="local | ray")
    p.add_argument("--traces", default="first", help="plot traces to keep: first (each solver's first instance "
                   "and seed of this sweep, what the report draws), all, or none")
    args = p.parse_args(argv)

    family = args.scenario
    if not Path(family).suffix == ".toml" and family not in family_names():
        raise RunError("--scenario", family, f"unknown family; known: {', '.join(family_names())}")
    registered = available_solvers()
    solvers = registered if args.solvers is None else [s.strip() for s in args.solvers.split(",") if s.strip()]
    unknown = [s for s in solvers if s not in registered]
    if unknown or not solvers:
        raise RunError("--solvers", ",".join(unknown) or "''", f"unknown solver; registered: {', '.join(registered)}")
    if args.budget not in BUDGETS:
        raise RunError("--budget", args.budget, f"must be one of {', '.join(BUDGETS)}")
    if args.executor not in ("local", "ray"):
        raise RunError("--executor", args.executor, "must be local or ray")
    if args.traces not in ("first", "all", "none"):
        raise RunError("--traces", args.traces, "must be first, all or none")
    if args.jobs < 1:
        raise RunError("--jobs", str(args.jobs), "must be >= 1")
    instances, seeds = parse_range(args.instances, "--instances"), parse_range(args.seeds, "--seeds")
    store = ResultStore(args.out)
    try:
        store.directory.mkdir(parents=True, exist_ok=True)
        probe = store.directory / ".write_probe"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise RunError("--out", str(args.out), f"cannot write there ({err.strerror})") from None

    for instance in instances:          # validate every instance up front: a bad family fails before any job
        load_scenario(family, instance)
    name = load_scenario(family, instances[0]).family
    done = store.done_keys()
    commit = git_commit()
    jobs = []
    for instance in instances:
        scenario = load_scenario(family, instance)
        for solver in solvers:
            h = config_hash(scenario, solver, args.budget)
            jobs += [Job(family, instance, solver, seed, args.budget) for seed in seeds
                     if (name, instance, solver, seed, args.budget, h) not in done]
    skipped = len(instances) * len(solvers) * len(seeds) - len(jobs)
    print(f"{name}: {len(jobs)} jobs to run, {skipped} already recorded in {store.parquet}", file=sys.stderr)
    plans_dir = str(store.plans) if args.save_plans else None
    finished = 0
    try:
        for job, outcome in tqdm(execute(jobs, args.executor, args.jobs, plans_dir, commit), total=len(jobs),
                                 desc=name, unit="job", file=sys.stderr, disable=not jobs):
            outcome["record"]["family"] = name
            store.append([outcome["record"]])
            first = (job.instance, job.seed) == (instances[0], seeds[0])
            keep = args.traces == "all" or (args.traces == "first" and first)
            if outcome["trace"] is not None and keep:
                store.write_trace(dataclasses.replace(job, family=name), outcome["trace"])
            finished += 1
    except KeyboardInterrupt:
        print(f"interrupted: {finished} finished records kept in {store.parquet}", file=sys.stderr)
        return 130
    df = store.load()
    mine = df[(df["family"] == name) & (df["budget"] == args.budget) & df["solver"].isin(solvers)
              & df["instance"].isin(instances) & df["seed"].isin(seeds)]
    failed = mine[mine["status"] != "ok"]
    print(summary_table(mine))
    for r in failed.itertuples():
        print(f"failed: {r.solver} instance {r.instance} seed {r.seed}: {r.error}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
