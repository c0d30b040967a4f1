"""``python -m agents.retrain``: regenerate the committed family policies (``make retrain``).

For each family and each of the six methods it runs the trainer's own command with the ``QUICK``
configuration of ``agents.solver`` (fresh instances >= 1000 every episode, seed 0) and exports the float16 policy
and its provenance JSON (command, git commit, seed, steps, the final multipliers) to
``agents/checkpoints/FAMILY__METHOD.pt``. The budget is the same number of UAV-steps for every policy
(``UAV_STEPS``: env-steps = UAV_STEPS / J, so the 32-UAV swarm is not 3x the others' cost), ``LONG`` times more
for ``neurcomm`` on ``paper`` and ``dense_gts``, which are trained first.

    python -m agents.retrain [--families paper,...] [--methods neurcomm,...] [--runs out/retrain] [--skip-existing]
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from sagin_bench.errors import ArgumentParser, InputError, cli_entry
from sagin_bench.scenario import load_scenario

from . import train
from .methods import METHODS
from .solver import QUICK, checkpoint_path

COMMITTED_FAMILIES = ("paper", "dense_gts", "sparse_wide", "deep_urban", "swarm", "no_ris", "fixed_antenna")
"""Families with committed policies: every family of the benchmark."""
UAV_STEPS = 300_000
"""UAV-steps (env-steps x J) of each committed policy, sized from the measured throughput (docs/marl.md)."""
LONG = {("paper", "neurcomm"): 8, ("dense_gts", "neurcomm"): 8}
"""Policies trained this many times longer (the paper's method on the paper's family and the default job's)."""


def budget_steps(family: str, method: str) -> int:
    """Env-steps of one committed policy: its share of ``UAV_STEPS`` (times ``LONG``), whole rollouts."""
    per_update = QUICK.rollout * QUICK.num_envs
    steps = UAV_STEPS * LONG.get((family, method), 1) // load_scenario(family, QUICK.instance).num_uavs
    return max(per_update, steps // per_update * per_update)


def train_argv(family: str, method: str, runs: Path) -> list[str]:
    """The ``agents.train`` command line of one committed policy."""
    cfg = dataclasses.replace(QUICK, method=method, scenario=family, steps=budget_steps(family, method))
    return train.config_argv(cfg) + ["--threads", "1", "--quiet", "--out", str(runs / f"{family}__{method}"),
                                     "--export", os.path.relpath(checkpoint_path(family, method))]


def planned(families: Sequence[str], methods: Sequence[str]) -> list[tuple[str, str]]:
    """(family, method) pairs in training order: the ``LONG`` ones first, then family by family."""
    pairs = [(f, m) for f in families for m in methods]
    return sorted(pairs, key=lambda p: p not in LONG)


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m agents.retrain", description=__doc__.splitlines()[0])
    p.add_argument("--families", default=",".join(COMMITTED_FAMILIES))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--runs", type=Path, default=Path("out/retrain"), help="training run folders")
    p.add_argument("--skip-existing", action="store_true", help="keep policies already in agents/checkpoints")
    args = p.parse_args(argv)
    methods = args.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise InputError("--methods", unknown[0], f"unknown method; known: {', '.join(METHODS)}")
    for family, method in planned(args.families.split(","), methods):
        if args.skip_existing and checkpoint_path(family, method).exists():
            continue
        print(f"retrain: {family} {method} ({budget_steps(family, method)} env-steps)", flush=True)
        status = train.main(train_argv(family, method, args.runs))
        if status:
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
