"""``python -m agents.experiment``: the MARL experiments of the paper (issue 5), resumable, and their report.

    python -m agents.experiment run [--out results/marl] [--runs out/marl/runs] [--jobs 2] [--steps N]
        [--only 'paper__neurcomm__*,...']
    python -m agents.experiment report [--out results/marl] [--results results] [--docs docs/results]

The job list (``planned_jobs``): the six methods at alpha = 0.9 with seeds 0..4 on instance 0 of ``paper``
and of ``dense_gts`` (60 jobs), then the alpha study on ``paper`` with seeds 0..2: alpha = 0.8 and 1.0 for
``neurcomm`` and for the strongest baseline (12 jobs; alpha = 0.9 comes from the first 60). The strongest
baseline (``strongest_baseline``) is the baseline with the highest mean over seeds of the final M23 reward
(the trained objective) on ``paper`` at alpha = 0.9, chosen once all 25 of those runs are finished; its alpha
jobs start then.

Each job is one ``python -m agents.train`` subprocess with 1 torch thread (``BASE``; ``--jobs`` of them at a
time). Its run folder (checkpoint, full log) is ``RUNS/LABEL``; what is kept (and committed) is
``OUT/LABEL/log.csv.xz`` (the per-episode log, at most ``MAX_LOG_ROWS`` rows, 6 significant digits) and
``OUT/LABEL/summary.json`` (configuration, counters, final training metrics, and the trained policy played
stochastically on its instance with ``EVAL_SEEDS``, as the runner's solver plays it), both written atomically, the
summary last: a job whose summary holds the same configuration (``--steps`` included) is finished and skipped on a
rerun (scored first if its summary predates the stochastic score); one with a checkpoint and no summary resumes
with the trainer's ``--resume``; one without either starts afresh, and so does one whose summary is of another
configuration or lacks a metric of ``TRAINING_METRICS`` (written by older code).
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import io
import json
import lzma
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Literal

from tqdm import tqdm

from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.run import git_commit

from .checkpoint import write_json_atomic
from .experiment_jobs import (
    ALPHA,
    BASE,
    BASELINES,
    EVAL_SEEDS,
    KEPT_LOG,
    OURS,
    SCORE_METRICS,
    SEEDS,
    STEPS,
    ExperimentJob,
    alpha_jobs,
    comparison_jobs,
    config_difference,
    final_metrics,
    is_finished,
    planned_jobs,
    read_log,
    read_summaries,
    read_summary,
    strongest_baseline,
)
from .train import LOG_COLUMNS, TrainConfig, Trainer, config_argv

MAX_LOG_ROWS = 400
"""The kept log has at most this many episode rows (evenly spaced, first and last kept)."""

def _short(value: str) -> str:
    try:
        number = float(value)
    except ValueError:
        return value
    return value if number.is_integer() and "." not in value else f"{number:.6g}"


def write_kept_log(rows: Sequence[dict[str, str]], path: Path) -> int:
    """Write at most ``MAX_LOG_ROWS`` evenly spaced rows (first and last kept), numbers to 6 significant digits,
    atomically, as CSV (xz-compressed when ``path`` ends in ``.xz``, as ``KEPT_LOG`` does); returns the number of
    rows written."""
    n = len(rows)
    keep = (sorted({round(i * (n - 1) / (MAX_LOG_ROWS - 1)) for i in range(MAX_LOG_ROWS)})
            if n > MAX_LOG_ROWS else range(n))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, LOG_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: _short(rows[i].get(k, "")) for k in LOG_COLUMNS} for i in keep)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    text = buf.getvalue().encode()
    tmp.write_bytes(lzma.compress(text, preset=9 | lzma.PRESET_EXTREME) if path.suffix == ".xz" else text)
    os.replace(tmp, path)
    return len(keep)



# ---- running one job -------------------------------------------------------------------------------

class JobFailed(RuntimeError):
    """A training subprocess failed; the message is one line."""


Outcome = Literal["skipped", "scored", "trained", "resumed"]

_children: set[subprocess.Popen[bytes]] = set()
_children_lock = threading.Lock()


def _stored_config_differs(run_dir: Path, cfg: TrainConfig) -> str | None:
    """The first field (but ``steps``) in which ``run_dir/config.json`` differs from ``cfg``, if any."""
    path = run_dir / "config.json"
    if not path.exists():
        return "config.json (missing)"
    return config_difference(json.loads(path.read_text()), cfg)


_score_lock = threading.Lock()


def final_score(run_dir: Path) -> dict[str, float]:
    """``SCORE_METRICS`` of the policy in ``run_dir/checkpoint.pt`` (``Trainer.stochastic_score`` with
    ``EVAL_SEEDS``); one job at a time, since the episodes draw from torch's process-wide generator."""
    with _score_lock:
        return Trainer.resume(run_dir).stochastic_score(EVAL_SEEDS)


def run_job(job: ExperimentJob, base: TrainConfig, out: Path, runs: Path) -> Outcome:
    """Train ``job`` (or finish or skip it, see the module docstring) and write its kept log and summary.

    Raises:
        InputError: the run folder holds a checkpoint of another configuration.
        JobFailed: the trainer exited with an error.
    """
    cfg = job.config(base)
    summary_path = out / job.label / "summary.json"
    summary = read_summary(summary_path, complete=False) if summary_path.exists() else None
    run_dir = runs / job.label
    if is_finished(summary, cfg):
        if set(SCORE_METRICS) <= set(summary["final"]) or not (run_dir / "checkpoint.pt").exists():
            return "skipped"
        summary["final"] |= final_score(run_dir)                 # a summary written before the score existed
        write_json_atomic(summary, summary_path)
        return "scored"
    stale = summary is not None and not is_finished(summary, dataclasses.replace(cfg, steps=summary["steps"]))
    if stale and run_dir.exists():
        shutil.rmtree(run_dir)                 # by older code or of another configuration: train afresh
    resume = (run_dir / "checkpoint.pt").exists()
    if resume and (field := _stored_config_differs(run_dir, cfg)):
        raise InputError(str(run_dir), field, "the checkpoint is of another configuration; remove the folder "
                                              "or pass another --runs")
    if not resume and run_dir.exists():
        shutil.rmtree(run_dir)                 # no checkpoint yet: nothing to continue (a stale log would be appended)
    run_dir.mkdir(parents=True, exist_ok=True)
    argv = (["--resume", "--steps", str(cfg.steps)] if resume else config_argv(cfg)) + ["--quiet", "--out",
                                                                                           str(run_dir)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with (run_dir / "train.stderr").open("ab") as err:
        proc = subprocess.Popen([sys.executable, "-m", "agents.train", *argv], stdout=subprocess.DEVNULL, stderr=err,
                                env=env)
        with _children_lock:
            _children.add(proc)
        try:
            status = proc.wait()
        finally:
            with _children_lock:
                _children.discard(proc)
    if status != 0:
        lines = (run_dir / "train.stderr").read_text(errors="replace").strip().splitlines()
        raise JobFailed(f"{job.label}: agents.train exit {status}: {lines[-1] if lines else 'no message'}")
    rows = read_log(run_dir / "log.csv")
    kept = write_kept_log(rows, out / job.label / KEPT_LOG)
    last = rows[-1]
    summary = {"label": job.label, **dataclasses.asdict(job), "steps": cfg.steps,
               "env_steps": int(last["env_steps"]), "updates": int(last["updates"]), "episodes": int(last["episode"]),
               "train_wall_time_s": round(float(last["wall_time_s"]), 1), "log_rows": len(rows),
               "log_rows_kept": kept, "git_commit": git_commit(), "config": dataclasses.asdict(cfg),
               "final": final_metrics(rows) | final_score(run_dir)}
    write_json_atomic(summary, summary_path)
    return "resumed" if resume else "trained"


def _stop_children() -> None:
    with _children_lock:
        for proc in _children:
            proc.terminate()


# ---- the whole list --------------------------------------------------------------------------------

def select(jobs: Iterable[ExperimentJob], patterns: Sequence[str]) -> list[ExperimentJob]:
    """The jobs whose label matches one of the glob ``patterns`` (all of them when there are none)."""
    return [j for j in jobs if not patterns or any(fnmatch.fnmatchcase(j.label, p) for p in patterns)]


def run_experiment(base: TrainConfig, out: Path, runs: Path, workers: int, patterns: Sequence[str] = (),
                   progress: bool = True) -> dict[str, list[str]]:
    """Run (finish, skip) the selected jobs, ``workers`` at a time, and the strongest baseline's alpha jobs as soon
    as it is known; returns the labels by outcome, sorted (``failed``: one line each)."""
    outcomes: dict[str, list[str]] = {"skipped": [], "scored": [], "trained": [], "resumed": [], "failed": []}
    first = select(comparison_jobs() + alpha_jobs(OURS), patterns)
    bar = tqdm(total=len(first), unit="job", disable=not progress, dynamic_ncols=True)
    baseline: str | None = None
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending: dict[Future[Outcome], ExperimentJob] = {pool.submit(run_job, j, base, out, runs): j for j in first}
        try:
            while pending or baseline is None:
                if baseline is None and (baseline := strongest_baseline(read_summaries(out), base)):
                    second = select(alpha_jobs(baseline), patterns)
                    bar.total += len(second)
                    bar.refresh()
                    bar.write(f"strongest baseline: {baseline} ({len(second)} alpha-study jobs)")
                    pending.update({pool.submit(run_job, j, base, out, runs): j for j in second})
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    job = pending.pop(future)
                    try:
                        outcomes[future.result()].append(job.label)
                    except JobFailed as err:
                        outcomes["failed"].append(str(err))
                        bar.write(f"failed: {err}")
                    bar.update()
                    bar.set_postfix_str(job.label)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            _stop_children()
            raise
    bar.close()
    if baseline is None:
        print("alpha study of the strongest baseline not started: it waits for every baseline's paper runs at "
              f"alpha = {ALPHA} ({len(SEEDS)} seeds each)", file=sys.stderr)
    return {k: sorted(v) for k, v in outcomes.items()}


# ---- command line ----------------------------------------------------------------------------------

def _parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m agents.experiment", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train every job (skip finished ones, resume interrupted ones)")
    run.add_argument("--out", type=Path, default=Path("results/marl"), help="kept logs and summaries")
    run.add_argument("--runs", type=Path, default=Path("out/marl/runs"), help="run folders (checkpoints, full logs)")
    run.add_argument("--jobs", type=cli_int, default=2, help="training subprocesses at a time")
    run.add_argument("--steps", type=cli_int, default=STEPS, help=f"env-steps per job (default {STEPS})")
    run.add_argument("--only", default="", help="comma-separated glob patterns on job labels, e.g. 'paper__*__s0'")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    report = sub.add_parser("report", help="write docs/results/marl.md and its figures")
    report.add_argument("--out", type=Path, default=Path("results/marl"), help="kept logs and summaries")
    report.add_argument("--results", type=Path, default=Path("results"), help="the heuristics' records")
    report.add_argument("--docs", type=Path, default=Path("docs/results"), help="where marl.md and marl/ go")
    return p


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "report":
        from .experiment_report import write_report  # matplotlib and pandas only for the report

        for path in write_report(args.out, args.results, args.docs):
            print(f"wrote {path}")
        return 0
    if args.jobs < 1:
        raise InputError("python -m agents.experiment run", "--jobs", "must be >= 1")
    if args.steps < 1:
        raise InputError("python -m agents.experiment run", "--steps", "must be >= 1")
    patterns = [p for p in args.only.split(",") if p]
    every = planned_jobs(None) + [j for b in BASELINES for j in alpha_jobs(b)]
    unmatched = [p for p in patterns if not select(every, [p])]
    if unmatched:
        raise InputError("python -m agents.experiment run", "--only", f"{unmatched[0]!r} matches no job label "
                         "(FAMILY__METHOD__aALPHA__sSEED, e.g. paper__neurcomm__a0.9__s0)")
    try:
        outcomes = run_experiment(dataclasses.replace(BASE, steps=args.steps), args.out, args.runs, args.jobs,
                                  patterns, progress=not args.quiet)
    except KeyboardInterrupt:
        print("interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    print(json.dumps({k: len(v) for k, v in outcomes.items()}))
    for line in outcomes["failed"]:
        print(f"error: {line}", file=sys.stderr)
    return 1 if outcomes["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
