"""``python -m agents.scaling``: the scaling sweep of issue 27 (``make scaling``): one policy per size, then the
runner on every size of ``scenarios/scaling`` (docs/scenarios.md, the scaling series).

    python -m agents.scaling [--sizes 4,8,16,32,64,128] [--methods neurcomm] [--out results/scaling]
        [--runs out/scaling] [--instances 0-5] [--seeds 0] [--budget quick] [--executor local|ray] [--jobs 2]
        [--job-timeout 600] [--uav-steps 800000] [--device cpu] [--solvers a,b]
        [--write-committed [--train-only] | --skip-training]

1. Training (``--write-committed``; ``--skip-training`` uses the policies already there): first, per method with a
   size-free solver (``FREE_METHODS``), one size-free policy on the mix of the sweep's sizes J <= ``FREE_MAX_UAVS``
   (``free_config``: ``agents.train --mix``, episode e on member e mod M, at the UAV-steps of those sizes'
   policies together), exported to ``agents/checkpoints/scale_free__METHOD.pt`` and played at every size by
   ``METHOD_free`` (``agents.solver``); then per size J and method, the largest size first, one
   ``python -m agents.train`` (``agents.retrain.run_training``: one torch thread, ``--jobs`` at a time) with the
   committed policies' ``QUICK`` configuration on the member ``scale_jJ`` (fresh training instances >= 1000 every
   episode, never the scored ones), ``training_steps(J)`` env-steps (``--uav-steps`` UAV-steps, at least
   ``MIN_UPDATES`` updates), exported where the runner's learned solvers read it
   (``agents/checkpoints/scale_jJ__METHOD.pt``). Each policy's compute (env-steps, UAV-steps, wall time, device,
   threads) is a row of ``OUT/training.csv`` (``TRAINING_COLUMNS``), which the report amortises. A policy whose
   provenance holds the same configuration and whose row is of this commit is kept (a rerun at the same commit
   resumes). ``--train-only`` stops here: the largest size can train in one process while another records the
   rest (``--sizes 4,...,64 --skip-training`` once their policies are in).
2. Records: per size, smallest first, ``python -m sagin_bench.run`` on ``scenarios/scaling/scale_jJ.toml`` with the
   heuristics, the oracles (``STUDY_ORACLES``), each method with its greedy twin and each size-free solver with its
   twin, into ``OUT`` (one store for all sizes: the family names differ), ``--executor`` ``local`` or ``ray``
   (``RAY_ADDRESS``: a cluster of several machines, docs/usage.md). A job past ``--job-timeout`` and an oracle
   refusing a size (over its memory cap, or with cells) are failed records: the report's "did not finish".

Then ``python -m sagin_bench.scaling_report`` writes docs/results/scaling.md from ``OUT``.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

from sagin_bench.env.limits import check_device
from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.run import REPO, check_arguments, default_jobs, git_commit, job_seconds
from sagin_bench.run import main as run_main
from sagin_bench.scaling_report import TRAINING_COLUMNS, TRAINING_FILE
from sagin_bench.scaling_report import read_training as read_training_file
from sagin_bench.scenario import load_scenario
from sagin_bench.scenario.scaling import SIZES, family_name, member_path
from sagin_bench.solver import available_solvers, registered_family

from . import train
from .checkpoint import WRITE_COMMITTED
from .methods import METHODS
from .retrain import run_training
from .solver import FREE_FAMILY, FREE_SUFFIX, GREEDY_SUFFIX, QUICK, checkpoint_path

PROG = "python -m agents.scaling"
UAV_STEPS = 800_000
"""UAV-steps (env-steps x J) of each size's policy: a fifth of a committed family policy's (agents.retrain), the
same experience per UAV at every size."""
MIN_UPDATES = 20
"""Fewest A2C updates of a policy (the largest sizes: 20 rollouts of ``QUICK.rollout`` x ``QUICK.num_envs``)."""
DEFAULT_METHODS = ("neurcomm",)
DEFAULT_INSTANCES = "0-5"
"""Test instances scored per size: six, the fewest at which the paired comparison of the report (a Wilcoxon
signed-rank test at 0.05, ``sagin_bench.paired``) can find a difference at all (with five, its smallest two-sided
p is 2 / 2^5 = 0.0625)."""
DEFAULT_JOB_TIMEOUT_S = 600.0
"""Seconds a job may run: beyond it the job is a did-not-finish record. Ten minutes, the limit by which issue 27
measures where the oracles stop finishing; the runner's quick-budget default, 1800 s, would spend most of the sweep
on the oracles at 16 UAVs, which need about that long on a loaded machine (docs/usage.md)."""


def training_steps(uavs: int, uav_steps: int = UAV_STEPS) -> int:
    """Env-steps of the policy for J = ``uavs``: ``uav_steps / J`` in whole rollouts, at least ``MIN_UPDATES``."""
    per_update = QUICK.rollout * QUICK.num_envs
    return max(MIN_UPDATES, uav_steps // uavs // per_update) * per_update


def training_config(uavs: int, method: str, uav_steps: int, device: str) -> train.TrainConfig:
    """``QUICK`` on the member of J = ``uavs`` (its TOML's path relative to here, as the package names it:
    ``sagin_bench/families/scaling/scale_jJ.toml`` from the repository root), ``training_steps`` env-steps, one
    thread."""
    return dataclasses.replace(QUICK, method=method, scenario=os.path.relpath(member_path(uavs)),
                               steps=training_steps(uavs, uav_steps), device=device, threads=1)


STUDY_ORACLES = ("sca_oracle", "nlp_oracle", "cell_oracle")
"""The model-based solvers of the study on the series on cells (issue 36): `cell_oracle` solves every size;
`sca_oracle` and `nlp_oracle` refuse an instance with cells (J >= 8: a ``ValueError`` "did not start"), which the
runner records as a failed record, the report's "did not finish"."""
FREE_METHODS = ("neurcomm",)
"""Methods with a size-free solver ``METHOD_free`` (``agents.solver``): one policy trained on a mix of sizes."""
FREE_MAX_UAVS = 16
"""The size-free policy trains on the sweep's sizes J <= this (issue 36: one policy trained at J <= 16)."""


def sweep_solvers(methods: Sequence[str]) -> list[str]:
    """Every registered heuristic, the study's oracles (``STUDY_ORACLES``), then each method and its greedy twin,
    then each size-free solver of ``methods`` (``FREE_METHODS``) and its twin."""
    fixed = [s for s in available_solvers() if registered_family(s) == "heuristic" or s in STUDY_ORACLES]
    free = [m + FREE_SUFFIX for m in methods if m in FREE_METHODS]
    return fixed + [name for m in [*methods, *free] for name in (m, m + GREEDY_SUFFIX)]


def free_sizes(sizes: Sequence[int]) -> list[int]:
    """The mix of the size-free policy: the sweep's sizes J <= ``FREE_MAX_UAVS``, smallest first."""
    return sorted(j for j in sizes if j <= FREE_MAX_UAVS)


def free_config(sizes: Sequence[int], method: str, uav_steps: int, device: str) -> train.TrainConfig:
    """``QUICK``, size-free, on the mix of ``sizes`` (``--scenario`` its smallest member: the greedy evaluation's),
    in whole cycles of one episode per member: as many as make the UAV-steps nearest to the size-specific
    policies' of those sizes together (sum of ``training_steps(J) x J``), so both kinds get the same compute."""
    paths = [os.path.relpath(member_path(j)) for j in sorted(sizes)]
    slots = load_scenario(paths[0], 0).num_slots                 # N: the same at every size of the series
    per_cycle = slots * QUICK.num_envs * sum(sizes)               # UAV-steps of one episode per member
    target = sum(training_steps(j, uav_steps) * j for j in sizes)
    cycles = max(1, round(target / per_cycle))
    return dataclasses.replace(QUICK, method=method, scenario=paths[0], mix=",".join(paths), size_free=1,
                               steps=cycles * len(sizes) * slots * QUICK.num_envs, device=device, threads=1)


def uav_steps_of(cfg: train.TrainConfig, env_steps: int) -> int:
    """UAV-steps of ``env_steps`` of ``cfg``'s run: episode e (N slots x B copies) on member e mod M, a partial
    last episode counted at its member's J."""
    uavs = [load_scenario(m, 0).num_uavs for m in cfg.members]
    episode = cfg.num_envs * load_scenario(cfg.members[0], 0).num_slots
    done, partial = divmod(env_steps, episode)
    cycles, rest = divmod(done, len(uavs))
    return (cycles * sum(uavs) + sum(uavs[:rest])) * episode + uavs[rest] * partial


@dataclasses.dataclass(frozen=True)
class Training:
    """One policy of the sweep: its ``training.csv`` row's family and J, its method, configuration and file."""

    family: str
    """``scale_jJ``; a size-free policy: its mix's largest member (``training.csv`` names series members)."""
    uavs: int
    method: str
    """The method, or the size-free solver ``METHOD_free`` (``training.csv``'s method)."""
    cfg: train.TrainConfig
    stem: str
    """The policy file's family stem: ``scale_jJ``, or ``FREE_FAMILY`` for a size-free policy."""

    @property
    def policy(self) -> Path:
        """Where the runner's solver reads it (``agents/checkpoints/STEM__METHOD.pt``)."""
        return checkpoint_path(self.stem, self.cfg.method)


def trainings(sizes: Sequence[int], methods: Sequence[str], uav_steps: int, device: str) -> list[Training]:
    """The sweep's policies in training order: the size-free ones first (the longest runs), then per size, the
    largest first, one per method."""
    mix = free_sizes(sizes)
    free = [Training(family_name(mix[-1]), mix[-1], m + FREE_SUFFIX, free_config(mix, m, uav_steps, device),
                     FREE_FAMILY) for m in methods if m in FREE_METHODS and mix]
    return free + [Training(family_name(j), j, m, training_config(j, m, uav_steps, device),
                            family_name(j)) for j in sorted(sizes, reverse=True) for m in methods]


def _trained(item: Training, rows: pd.DataFrame, commit: str) -> bool:
    """Whether ``item``'s policy is exported (its provenance of the same configuration) and has its training row,
    trained at ``commit`` (a policy of another commit is trained again, as the runner redoes other commits'
    records)."""
    provenance = item.policy.with_suffix(".json")
    row = rows[(rows["family"] == item.family) & (rows["method"] == item.method) & (rows["git_commit"] == commit)]
    if not provenance.is_file() or row.empty:
        return False
    return json.loads(provenance.read_text(encoding="utf-8")).get("config") == dataclasses.asdict(item.cfg)


def read_training(out: Path) -> pd.DataFrame:
    """``OUT/training.csv`` (empty with ``TRAINING_COLUMNS`` when absent), checked by
    ``sagin_bench.scaling_report.read_training``."""
    return read_training_file(out / TRAINING_FILE)


def write_training(out: Path, row: dict[str, object]) -> None:
    """Add ``row`` (``TRAINING_COLUMNS``) to ``OUT/training.csv`` as it is on disk now, replacing an older row of
    its (family, method), and write it atomically, sorted by size, under a lock (``OUT/.training.csv.lock``):
    rows another process writes meanwhile stay."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / f".{TRAINING_FILE}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rows = pd.concat([read_training(out), pd.DataFrame([row])], ignore_index=True)
        rows = rows.drop_duplicates(["family", "method"], keep="last").sort_values(["uavs", "method"],
                                                                                  kind="stable")
        tmp = out / f".{TRAINING_FILE}.tmp"
        rows[list(TRAINING_COLUMNS)].to_csv(tmp, index=False)
        os.replace(tmp, out / TRAINING_FILE)


def train_sizes(sizes: Sequence[int], methods: Sequence[str], out: Path, runs: Path, jobs: int, uav_steps: int,
                device: str) -> int:
    """Train the policies of ``sizes`` x ``methods`` (``trainings``) not yet trained (``_trained``), ``jobs`` at a
    time in ``trainings``' order (the longest first: the others run beside it), recording each in
    ``OUT/training.csv`` as soon as it ends; returns 1 when a training failed (the others finish), else 0."""
    rows = read_training(out)
    commit = git_commit()
    todo = [item for item in trainings(sizes, methods, uav_steps, device) if not _trained(item, rows, commit)]

    def one(item: Training) -> tuple[Training, int, float, str]:
        run = runs / f"{item.stem}__{item.cfg.method}"
        print(f"scaling: training {item.policy.name} ({item.cfg.steps} env-steps, "
              f"{uav_steps_of(item.cfg, item.cfg.steps)} UAV-steps)", flush=True)
        argv = [*train.config_argv(item.cfg), "--quiet", "--out", str(run), "--export",
                os.path.relpath(item.policy), WRITE_COMMITTED]
        return (item, *run_training(run, argv))

    failed = 0
    with ThreadPoolExecutor(jobs) as pool:
        for done in as_completed([pool.submit(one, item) for item in todo]):
            item, status, seconds, last = done.result()
            print(f"scaling: {item.policy.name} {'trained' if status == 0 else 'FAILED'} in {seconds:.0f} s: {last}",
                  flush=True)
            try:
                summary = json.loads(last) if status == 0 else None
            except ValueError:
                summary = None
            if summary is None:
                failed = 1
                continue
            write_training(out, {"family": item.family, "uavs": item.uavs, "method": item.method,
                                 "env_steps": summary["env_steps"],
                                 "uav_steps": uav_steps_of(item.cfg, summary["env_steps"]),
                                 "updates": summary["updates"], "episodes": summary["episodes"],
                                 "wall_time_s": summary["wall_time_s"], "device": device, "threads": 1,
                                 "git_commit": commit, "policy": policy_name(item.stem, item.cfg.method)})
    return failed


def policy_name(stem: str, method: str) -> str:
    """The policy's file as ``training.csv`` names it: relative to the repository root, whatever the working
    directory (``agents/checkpoints/STEM__METHOD.pt``)."""
    path = checkpoint_path(stem, method).resolve()
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


def sweep_argv(uavs: int, solvers: Sequence[str], args: argparse.Namespace) -> list[str]:
    """The runner's command line for the member of J = ``uavs`` (``args``: this command's parsed flags)."""
    a = vars(args)
    return ["--scenario", str(member_path(uavs)), "--instances", a["instances"], "--seeds", a["seeds"],
            "--solvers", ",".join(solvers), "--budget", a["budget"], "--out", str(a["out"]), "--jobs",
            str(a["jobs"]), "--executor", a["executor"], "--job-timeout", f"{a['job_timeout']:g}", "--traces", "none"]


def _list(text: str, flag: str, known: Sequence[object], kind: type = str) -> list:
    """A comma-separated list of known values (each once, in the given order); else an ``InputError``."""
    values = []
    for item in text.split(","):
        try:
            value = kind(item.strip())
        except ValueError:
            value = None
        if value not in known:
            raise InputError(PROG, flag, f"{item.strip()!r} is not one of {', '.join(map(str, known))}")
        values.append(value)
    return list(dict.fromkeys(values))


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default=",".join(map(str, SIZES)), help="fleet sizes J of the series")
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS), help="learned methods: one policy per size each")
    p.add_argument("--out", type=Path, default=Path("results/scaling"), help="records and training.csv")
    p.add_argument("--runs", type=Path, default=Path("out/scaling"), help="training run folders")
    p.add_argument("--solvers", default=None, help="the runner's solvers (default: every heuristic and oracle, "
                   "and each method with its greedy twin)")
    p.add_argument("--instances", default=DEFAULT_INSTANCES, help="test instances scored per size")
    p.add_argument("--seeds", default="0", help="seeds of the seeded solvers")
    p.add_argument("--budget", default="quick", help="the runner's budget")
    p.add_argument("--executor", default="local", help="local | ray (RAY_ADDRESS: a cluster)")
    p.add_argument("--jobs", type=cli_int, default=2, help="local jobs (and trainings) at a time")
    p.add_argument("--job-timeout", type=job_seconds, default=DEFAULT_JOB_TIMEOUT_S, help="seconds per job (0: none)")
    p.add_argument("--uav-steps", type=cli_int, default=UAV_STEPS, help="UAV-steps of each policy")
    p.add_argument("--device", default="cpu", help="torch device of the trainings (cpu, cuda)")
    p.add_argument("--skip-training", action="store_true", help="use the policies already in agents/checkpoints")
    p.add_argument("--train-only", action="store_true", help="train (with --write-committed) and record nothing: "
                   "e.g. the largest size's policy beside a run recording the others with --skip-training")
    p.add_argument(WRITE_COMMITTED, action="store_true", help="train and export the per-size policies to "
                   "agents/checkpoints/scale_jJ__METHOD.pt, where the runner reads them (make scaling)")
    args = p.parse_args(argv)
    sizes = _list(args.sizes, "--sizes", SIZES, int)
    methods = _list(args.methods, "--methods", list(METHODS))
    if args.jobs < 1:
        raise InputError(PROG, "--jobs", f"{args.jobs} must be >= 1")
    if args.jobs > default_jobs():
        print(f"--jobs {args.jobs}: this process may use {default_jobs()} cores; running at most {default_jobs()} at "
              "a time", file=sys.stderr)
        args.jobs = default_jobs()
    if args.train_only and (args.skip_training or not args.write_committed):
        raise InputError(PROG, "--train-only", f"trains and exports, so it needs {WRITE_COMMITTED} and not "
                         "--skip-training")
    if not (args.skip_training or args.write_committed):
        raise InputError(PROG, WRITE_COMMITTED, "training exports each size's policy to agents/checkpoints/, where "
                         f"the runner reads it: pass {WRITE_COMMITTED}, or --skip-training to use those there")
    solvers = args.solvers.split(",") if args.solvers else sweep_solvers(methods)
    check_before_training(args, sizes, solvers)
    if not args.skip_training and train_sizes(sizes, methods, args.out, args.runs, args.jobs, args.uav_steps,
                                              args.device):
        return 1
    if args.train_only:
        return 0
    return max(run_main(sweep_argv(j, solvers, args)) for j in sizes)


def _check_folder(path: Path, flag: str) -> None:
    """``path`` must be a folder this process can write (created if missing); else an ``InputError``."""
    if os.path.lexists(path) and not path.is_dir():
        raise InputError(PROG, flag, f"{path} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write_probe.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise InputError(PROG, flag, f"cannot write in {path} ({err.strerror or err})") from None


def check_before_training(args: argparse.Namespace, sizes: Sequence[int], solvers: Sequence[str]) -> None:
    """Everything that could refuse the sweep, before any training starts or any committed policy is touched:
    ``--out`` and ``--runs`` writable folders, ``OUT/training.csv`` readable, ``--device`` present, and the
    runner's whole command line for every size (``sagin_bench.run.check_arguments``: solvers, seeds, instances,
    budget, executor, Ray's address)."""
    _check_folder(args.out, "--out")
    read_training(args.out)
    if not args.skip_training:
        _check_folder(args.runs, "--runs")
        check_device(args.device, PROG, "--device")
    if not args.train_only:
        for j in sizes:
            check_arguments(sweep_argv(j, solvers, args))


if __name__ == "__main__":
    sys.exit(main())
