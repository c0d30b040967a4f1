"""Time the strict evaluator on a paper-size plan (J=10, K=6, N=60, M=256) and a swarm-size plan.

Prints JSON: per case the median, best and 90th-percentile wall time of ``evaluate`` over repeats,
with and without a prebuilt ``SystemModel`` (reused when scoring many plans of one instance).
Target (issue 2): median <= 20 ms for the paper size on the 2-core CI machine.

    python benchmarks/evaluate_speed.py --json
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import torch

from sagin_bench.bench_args import positive_int
from sagin_bench.errors import ArgumentParser, cli_entry
from sagin_bench.evaluate import evaluate
from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.system import SystemModel


def random_walk_plan(sc: Scenario, seed: int) -> Plan:
    """A plan with random one-cell moves, random votes, MA indices and phases (feasible by construction)."""
    rng = np.random.default_rng(seed)
    n, j, m = sc.num_slots, sc.num_uavs, sc.num_ris_elements
    g = sc.grid
    steps = np.array([[0, 1], [0, -1], [1, 0], [-1, 0], [0, 0]])
    cells = [np.asarray(sc.uavs.start_cells)]
    levels = [np.asarray(sc.uavs.start_levels)]
    for _ in range(n):
        moved = cells[-1] + steps[rng.integers(0, 5, j)]
        ok = ((moved >= 0) & (moved < [g.nx, g.ny])).all(axis=1)
        cells.append(np.where(ok[:, None], moved, cells[-1]))
        raised = levels[-1] + rng.integers(-1, 2, j)
        levels.append(np.where((raised >= g.level_min) & (raised <= g.level_max), raised, levels[-1]))
    return Plan(cells=np.stack(cells), levels=np.stack(levels), slot_s=np.full(n, sc.uavs.slot_max_s),
                ma=rng.integers(0, sc.num_ma_positions, (n, j)), votes=rng.integers(0, sc.num_gts, (n, j)),
                phases=rng.uniform(-np.pi, np.pi, (n, j, m)))


def time_case(sc: Scenario, repeats: int) -> dict[str, object]:
    plan = random_walk_plan(sc, 0)
    assert evaluate(sc, plan).other_constraints_met
    model = SystemModel.build(sc)
    out: dict[str, object] = {"J": sc.num_uavs, "K": sc.num_gts, "N": sc.num_slots, "M": sc.num_ris_elements}
    for label, kwargs in (("cold", {}), ("prebuilt_model", {"model": model})):
        for _ in range(3):
            evaluate(sc, plan, **kwargs)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            evaluate(sc, plan, **kwargs)
            times.append(time.perf_counter() - t0)
        times.sort()
        out[label] = {"median_ms": 1e3 * statistics.median(times), "best_ms": 1e3 * times[0],
                      "p90_ms": 1e3 * times[int(0.9 * (len(times) - 1))]}
    return out


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = ArgumentParser(prog="python benchmarks/evaluate_speed.py", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=positive_int, default=50)
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    args = parser.parse_args(argv)
    result = {
        "benchmark": "evaluate_speed",
        "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
                    "python": platform.python_version(), "processor": platform.machine()},
        "target_paper_median_ms": 20.0,
        "paper": time_case(load_scenario("paper", 0), args.repeats),
        "swarm": time_case(load_scenario("swarm", 0), args.repeats),
        "deep_urban_64x64_ris": time_case(load_scenario("deep_urban", 0), max(5, args.repeats // 5)),
    }
    result["paper_meets_target"] = result["paper"]["cold"]["median_ms"] <= 20.0  # type: ignore[index]
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
