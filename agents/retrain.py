"""``python -m agents.retrain``: regenerate the committed family policies (``make retrain``).

For each family and each of the six methods it runs the trainer's own command (``python -m agents.train``, one torch
thread, ``--jobs`` of them at a time) with the ``QUICK`` configuration of ``agents.solver`` (fresh instances >= 1000
every episode, seed 0; ``FAMILY_CONFIG`` changes fields per family) and exports the float16 policy (with the final
multipliers in its metadata) and its provenance JSON (command, git commit, seed, steps, configuration) to
``agents/checkpoints/FAMILY__METHOD.pt`` with ``--write-committed`` (``make retrain`` passes it), else to
``RUNS/policies/FAMILY__METHOD.pt``, with its log of validations (``FAMILY__METHOD.log.csv``, ``agents.policy_log``).

The budget is a cap; the run's curve sets where it ends (``stopping``): the policy is validated ``VALIDATIONS``
times over the capped run (C2 first, greedy and drawn, on validation instances 100-104), training stops after
``PATIENCE`` validations in a row without a better score, and the exported policy is the best validated one.
With ``--write-committed`` that policy then meets the one committed before on other validation instances
(``agents.incumbent``) and replaces it only if it validates better (``agents/checkpoints/choices.csv``).

The cap is the same number of UAV-steps for every policy (``UAV_STEPS``: env-steps = UAV_STEPS / J, so the 32-UAV
swarm is not 3x the others' cost), ``LONG`` times more for ``neurcomm`` on ``paper`` and ``dense_gts``, which are
trained first. A run's output goes to
``RUNS/FAMILY__METHOD/train.out``; a failed run stops the rest (running ones finish).

    python -m agents.retrain [--families paper,...] [--methods neurcomm,...] [--runs out/retrain] [--jobs 2]
        [--skip-existing] [--write-committed]
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path

from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.run import default_jobs
from sagin_bench.scenario import family_names, load_scenario

from . import train
from .checkpoint import WRITE_COMMITTED, check_output
from .incumbent import install
from .methods import METHODS
from .solver import QUICK, checkpoint_path

COMMITTED_FAMILIES = ("paper", "dense_gts", "sparse_wide", "deep_urban", "swarm", "no_ris", "fixed_antenna")
"""Families with committed policies: every family of the benchmark."""
UAV_STEPS = 4_000_000
"""UAV-steps (env-steps x J) of each committed policy, sized from the measured throughput (docs/marl.md)."""
LONG = {("paper", "neurcomm"): 2, ("dense_gts", "neurcomm"): 4}
"""Policies trained this many times longer (the paper's method on the paper's family and the default job's)."""
FAMILY_CONFIG: dict[str, dict[str, float]] = {"dense_gts": {"entropy_final": 0.0}}
"""``TrainConfig`` fields a family's policies change from ``QUICK`` (chosen by the probes in docs/marl.md, on the
validation instances 100-119): on
``dense_gts`` the entropy bonus falls to 0 over the run, so the policy the runner draws from is nearly the greedy one
whose C2 the multipliers were trained toward."""


VALIDATIONS = 10
"""Validations over a run that reaches its cap (every cap / VALIDATIONS episodes, at least every episode)."""
PATIENCE = 4
"""Validations in a row without a better C2-first score after which a committed policy's training stops."""


def budget_steps(family: str, method: str) -> int:
    """Env-steps of one committed policy: its share of ``UAV_STEPS`` (times ``LONG``), whole rollouts."""
    per_update = QUICK.rollout * QUICK.num_envs
    steps = UAV_STEPS * LONG.get((family, method), 1) // load_scenario(family, QUICK.instance).num_uavs
    return max(per_update, steps // per_update * per_update)


def stopping(family: str, method: str) -> dict[str, int]:
    """The ``TrainConfig`` fields of the stopping rule: validate every cap / ``VALIDATIONS`` episodes (rounded
    down, at least 1), stop after ``PATIENCE`` validations without improvement."""
    sc = load_scenario(family, QUICK.instance)
    episodes = budget_steps(family, method) // (QUICK.num_envs * sc.num_slots)
    return {"validate_every": max(1, episodes // VALIDATIONS), "patience": PATIENCE}


def export_path(family: str, method: str, runs: Path, write_committed: bool) -> Path:
    """Where a policy goes: the committed ``agents/checkpoints/FAMILY__METHOD.pt`` with ``--write-committed``,
    else ``RUNS/policies/FAMILY__METHOD.pt``."""
    return checkpoint_path(family, method) if write_committed else runs / "policies" / f"{family}__{method}.pt"


def train_argv(family: str, method: str, runs: Path, write_committed: bool = False) -> list[str]:
    """The ``agents.train`` command line of one committed policy (exported where ``export_path`` says)."""
    cfg = dataclasses.replace(QUICK, method=method, scenario=family, steps=budget_steps(family, method),
                              **stopping(family, method), **FAMILY_CONFIG.get(family, {}))
    export = os.path.relpath(export_path(family, method, runs, write_committed))
    return train.config_argv(cfg) + ["--threads", "1", "--quiet", "--out", str(runs / f"{family}__{method}"),
                                     "--export", export] + ([WRITE_COMMITTED] if write_committed else [])


def run_training(folder: Path, argv: Sequence[str]) -> tuple[int, float, str]:
    """One ``agents.train`` subprocess with ``argv`` (one OpenMP thread), its output in ``folder/train.out`` (the
    folder emptied first); returns its exit status, wall time (s) and the last line of its output (the trainer's
    JSON summary when it succeeded)."""
    shutil.rmtree(folder, ignore_errors=True)       # a retrained policy starts from nothing, so does its run folder
    folder.mkdir(parents=True)
    start = time.perf_counter()
    with open(folder / "train.out", "w") as log:
        status = subprocess.run([sys.executable, "-m", "agents.train", *argv],
                                stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"},
                                check=False).returncode
    lines = (folder / "train.out").read_text().strip().splitlines()
    return status, time.perf_counter() - start, lines[-1] if lines else ""


def train_one(family: str, method: str, runs: Path, write_committed: bool) -> tuple[int, float, str]:
    """``run_training`` of one policy; with ``write_committed`` and a policy committed already, that incumbent is
    kept aside (``RUNS/incumbents/``) and meets the new one on validation (``python -m agents.incumbent``, its
    output in ``RUNS/FAMILY__METHOD/choice.out``): the better is committed, the choice recorded."""
    folder, committed = runs / f"{family}__{method}", export_path(family, method, runs, write_committed)
    incumbent = runs / "incumbents" / committed.name
    meet = write_committed and committed.exists()
    if meet:
        incumbent.parent.mkdir(parents=True, exist_ok=True)
        install(committed, incumbent)
    status, seconds, last = run_training(folder, train_argv(family, method, runs, write_committed))
    if status == 0 and meet:
        with open(folder / "choice.out", "w") as log:
            status = subprocess.run([sys.executable, "-m", "agents.incumbent", "--family", family, "--method",
                                     method, "--incumbent", str(incumbent), "--candidate", str(committed),
                                     WRITE_COMMITTED], stdout=log, stderr=subprocess.STDOUT,
                                    env={**os.environ, "OMP_NUM_THREADS": "1"}, check=False).returncode
    return status, seconds, last


PROG = "python -m agents.retrain"
MAX_JOBS = 256
"""Most training subprocesses at a time."""


def _names(text: str, flag: str, known: Sequence[str]) -> list[str]:
    """A comma-separated list of known names, each once; an empty or unknown entry is an ``InputError``."""
    names = [n.strip() for n in text.split(",")]
    for name in names:
        if name not in known:
            raise InputError(PROG, flag, f"{name!r} is not one of {', '.join(known)}")
    return list(dict.fromkeys(names))


def planned(families: Sequence[str], methods: Sequence[str]) -> list[tuple[str, str]]:
    """(family, method) pairs in training order: the ``LONG`` ones first, then family by family."""
    pairs = [(f, m) for f in families for m in methods]
    return sorted(pairs, key=lambda p: p not in LONG)


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--families", default=",".join(COMMITTED_FAMILIES))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--runs", type=Path, default=Path("out/retrain"), help="training run folders")
    p.add_argument("--jobs", type=cli_int, default=2, help="training runs at a time (one torch thread each)")
    p.add_argument("--skip-existing", action="store_true", help="keep policies already exported")
    p.add_argument(WRITE_COMMITTED, action="store_true", help="export to the committed agents/checkpoints/ "
                   "(make retrain); without it the policies go to RUNS/policies/")
    args = p.parse_args(argv)
    families, methods = _names(args.families, "--families", family_names()), _names(args.methods, "--methods",
                                                                                     list(METHODS))
    if not 1 <= args.jobs <= MAX_JOBS:
        raise InputError(PROG, "--jobs", f"{args.jobs} is outside [1, {MAX_JOBS}]")
    if args.jobs > default_jobs():
        print(f"--jobs {args.jobs}: this process may use {default_jobs()} cores; training at most {default_jobs()} "
              "at a time", file=sys.stderr)
        args.jobs = default_jobs()
    check_output(args.runs, PROG, "--runs", False, folder=True)     # run folders are emptied: never committed ones
    todo = [p for p in planned(families, methods)
            if not (args.skip_existing and export_path(*p, args.runs, args.write_committed).exists())]
    failed = 0
    with ThreadPoolExecutor(args.jobs) as pool:
        running: dict[Future, tuple[str, str]] = {}
        while (todo and not failed) or running:
            while todo and not failed and len(running) < args.jobs:
                family, method = todo.pop(0)
                print(f"retrain: {family} {method} ({budget_steps(family, method)} env-steps)", flush=True)
                running[pool.submit(train_one, family, method, args.runs, args.write_committed)] = (family, method)
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                family, method = running.pop(future)
                status, seconds, last = future.result()
                print(f"retrain: {family} {method} {'done' if status == 0 else 'FAILED'} in {seconds:.0f} s: {last}",
                      flush=True)
                failed = failed or status
    return failed


if __name__ == "__main__":
    sys.exit(main())
