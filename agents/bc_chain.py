"""``python -m agents.bc_chain``: the chain oracle -> tracked oracle -> policies -> random on validation instances.

    python -m agents.bc_chain --family paper --instances 100-104 --policy cloned=FILE.pt --policy tuned=FILE.pt ...

Every row is scored C2 first, as ``agents.validation`` scores policies: the share of C2-feasible episodes, the mean
relative shortfall and the mean energy per bit (µJ/bit). ``oracle`` is ``sca_oracle`` at ``--budget``; ``tracked``
its plan followed by ``agents.expert.TrackingExpert`` in the policies' environment (what the grid action space
costs); each ``--policy NAME=FILE`` is a policy file played greedily and drawn (``validation_score``); ``random`` the
registered heuristic (seed 0). One markdown table row per entry goes to stdout, with each row's CPU seconds.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sagin_bench.env import BatchedEnv
from sagin_bench.errors import ArgumentParser, InputError, cli_entry
from sagin_bench.evaluate import evaluate
from sagin_bench.plan import Plan
from sagin_bench.run import parse_range
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.solver import load_solver

from .bc import policy_config
from .checkpoint import load, policy_from_record
from .expert import tracked_plan
from .rollout import action_space
from .validation import relative_shortfall, validation_score


def plan_scores(pairs: Sequence[tuple[Scenario, Plan]]) -> tuple[float, float, float]:
    """(C2-feasible fraction, mean relative shortfall, mean µJ/bit over plans that delivered bits) of the plans."""
    evs = [(sc, evaluate(sc, plan)) for sc, plan in pairs]
    energies = [ev.energy_per_bit_j for _, ev in evs if ev.energy_per_bit_j is not None]
    return (float(np.mean([ev.c2_satisfied_fraction == 1.0 for _, ev in evs])),
            float(np.mean([relative_shortfall(sc, ev) for sc, ev in evs])),
            float(np.mean(energies)) * 1e6 if energies else math.inf)


def _row(name: str, scores: tuple[float, float, float], cpu_s: float) -> str:
    feasible, shortfall, uj = scores
    return f"| {name} | {feasible:.0%} | {shortfall:.3f} | {uj:.2f} | {cpu_s:.0f} |"


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    prog = "python -m agents.bc_chain"
    p = ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--family", required=True)
    p.add_argument("--instances", default="100-104")
    p.add_argument("--budget", default="smoke", choices=("smoke", "quick"))
    p.add_argument("--policy", action="append", default=[], help="NAME=FILE.pt, a policy file to play")
    args = p.parse_args(argv)
    instances = parse_range(args.instances, "--instances")
    if any(not 100 <= i < 200 for i in instances):
        raise InputError(prog, "--instances", "must be validation instances (100-199)")
    policies = []
    for entry in args.policy:
        name, sep, file = entry.partition("=")
        if not sep or not name or not file:
            raise InputError(prog, "--policy", f"{entry!r} is not NAME=FILE.pt")
        policies.append((name, Path(file)))
    scenarios = [load_scenario(args.family, i) for i in instances]
    options = policy_config(args.family).env_options(record=True)
    print("| entry | C2-feasible | mean shortfall | µJ/bit | CPU s |\n| --- | --- | --- | --- | --- |")
    began = time.process_time()
    oracle = [(sc, load_solver("sca_oracle").solve(sc, 0, args.budget).plan) for sc in scenarios]
    print(_row(f"sca_oracle ({args.budget})", plan_scores(oracle), time.process_time() - began), flush=True)
    began = time.process_time()
    cfg = policy_config(args.family)
    tracked = []
    for sc, plan in oracle:
        env = BatchedEnv(sc, 1, options)
        space = action_space(env, bool(cfg.mask_votes), cfg.slot_choices, bool(cfg.gt_heads))
        tracked.append((sc, tracked_plan(sc, plan, space, options)))
    print(_row("tracked oracle", plan_scores(tracked), time.process_time() - began), flush=True)
    for name, file in policies:
        began = time.process_time()
        policy = policy_from_record(load(file), str(file))
        score = validation_score(policy, args.family, instances, options)
        for way in ("greedy", "stochastic"):
            scores = tuple(score[f"val_{way}_{m}"] for m in ("c2_feasible_fraction", "mean_shortfall", "uj_per_bit"))
            print(_row(f"{name} ({way})", scores, time.process_time() - began), flush=True)  # type: ignore[arg-type]
    began = time.process_time()
    randomised = [(sc, load_solver("random").solve(sc, 0, args.budget).plan) for sc in scenarios]
    print(_row("random", plan_scores(randomised), time.process_time() - began), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
