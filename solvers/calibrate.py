"""Demand calibration check: does C2 bind in a family the way the benchmark needs it to?

    python -m solvers.calibrate [FAMILY ...] [--instances 0-4] [--json]

For every instance it runs the heuristics and asks two questions (issue 4): does ``hover`` fail C2
(some GT unmet) on every instance, and does the best heuristic (most GTs satisfied) satisfy some but
not all GTs on most instances? The family TOMLs' demand ranges were set with this tool; the figures
it prints are the ones quoted in docs/scenarios.md.
"""

from __future__ import annotations

import json
import sys

from sagin_bench.errors import ArgumentParser, cli_entry
from sagin_bench.evaluate import evaluate
from sagin_bench.run import parse_range
from sagin_bench.scenario import load_scenario

from .heuristics import HoverSolver, NearestGtSolver, PatrolSolver, RandomSolver, TourSolver

HEURISTICS = (RandomSolver, HoverSolver, NearestGtSolver, TourSolver, PatrolSolver)
CALIBRATED = ("dense_gts", "sparse_wide", "deep_urban", "swarm", "no_ris", "fixed_antenna")


def calibrate(family: str, instances: list[int]) -> dict[str, object]:
    """GTs satisfied per heuristic and instance, and whether the two conditions hold."""
    table: dict[str, list[int]] = {h.name: [] for h in HEURISTICS}
    num_gts = []
    for i in instances:
        sc = load_scenario(family, i)
        num_gts.append(sc.num_gts)
        for cls in HEURISTICS:
            ev = evaluate(sc, cls().solve(sc, 0, "quick").plan)
            table[cls.name].append(round(ev.c2_satisfied_fraction * sc.num_gts))
    best = [max(table[h.name][n] for h in HEURISTICS) for n in range(len(instances))]
    hover_fails = all(s < k for s, k in zip(table["hover"], num_gts, strict=True))
    binding = sum(0 < b < k for b, k in zip(best, num_gts, strict=True))
    return {"family": family, "instances": instances, "gts": num_gts, "satisfied": table, "best": best,
            "hover_fails_everywhere": hover_fails, "best_partial_instances": binding,
            "ok": hover_fails and binding > len(instances) / 2}


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point: exit 0 when every family passes, 1 otherwise."""
    p = ArgumentParser(prog="python -m solvers.calibrate", description=__doc__.splitlines()[0])
    p.add_argument("families", nargs="*", default=list(CALIBRATED))
    p.add_argument("--instances", default="0-4")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    instances = parse_range(args.instances, "--instances")
    reports = [calibrate(f, instances) for f in args.families]
    if args.json:
        print(json.dumps(reports, indent=2))
    for r in reports:
        if not args.json:
            print(f"{r['family']}: K = {r['gts'][0]}, GTs satisfied per instance {r['instances']}")
            for name, counts in r["satisfied"].items():  # type: ignore[union-attr]
                print(f"  {name:11s} {counts}")
            print(f"  hover fails C2 everywhere: {r['hover_fails_everywhere']}; best heuristic partial on "
                  f"{r['best_partial_instances']} of {len(instances)} instances -> {'ok' if r['ok'] else 'NOT OK'}")
    return 0 if all(r["ok"] for r in reports) else 1


if __name__ == "__main__":
    sys.exit(main())
