"""``python -m agents.retrain``: regenerate the committed quick-budget policies (``make retrain``).

For each family and each of the six methods it runs the trainer's own command with the ``QUICK``
configuration of ``agents.solver`` (instance 0, seed 0) and exports the float16 policy and its
provenance JSON (command, git commit, seed, steps) to ``agents/checkpoints/FAMILY__METHOD.pt``.

    python -m agents.retrain [--families paper,dense_gts] [--methods neurcomm,...] [--runs out/retrain]
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from sagin_bench.errors import ArgumentParser, InputError, cli_entry

from . import train
from .methods import METHODS
from .solver import QUICK, checkpoint_path

COMMITTED_FAMILIES = ("paper", "dense_gts")
"""Families with a committed quick-budget policy (the paper's setting and the default job's family)."""


def train_argv(family: str, method: str, runs: Path) -> list[str]:
    """The ``agents.train`` command line of one committed policy."""
    argv = train.config_argv(dataclasses.replace(QUICK, method=method, scenario=family))
    return argv + ["--threads", "1", "--quiet", "--out", str(runs / f"{family}__{method}"),
                   "--export", os.path.relpath(checkpoint_path(family, method))]


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m agents.retrain", description=__doc__.splitlines()[0])
    p.add_argument("--families", default=",".join(COMMITTED_FAMILIES))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--runs", type=Path, default=Path("out/retrain"), help="training run folders")
    args = p.parse_args(argv)
    methods = args.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise InputError("--methods", unknown[0], f"unknown method; known: {', '.join(METHODS)}")
    for family in args.families.split(","):
        for method in methods:
            print(f"retrain: {family} {method}", flush=True)
            status = train.main(train_argv(family, method, args.runs))
            if status:
                return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
