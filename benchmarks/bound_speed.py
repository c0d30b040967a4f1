"""Time the certified energy-per-bit lower bound (``sagin_bench.bound``) over the scaling series, J = 4 to 128.

For each size of ``scenarios/scaling`` and each of ``--instances`` test instances, the wall and CPU time of
``energy_per_bit_bound`` (building its linear program and solving it, in one process on one torch thread),
the bound (J/bit), whether it finds the demands meetable, the wall and CPU time and value of the least-shortfall
bound (``least_relative_shortfall``, on its own: its rates computed again) and, outside the clock, the bound's
demand headroom (``demand_headroom``: the largest factor on every demand that its model can still meet). The
instance is loaded before the clock starts.
Each size carries the 1-minute load average before and after it: the bound's value does not depend on the load,
its time does.

    python benchmarks/bound_speed.py --json [--sizes 4,8,16,32,64,128] [--instances 3] [--uavs-per-cell U]

With ``--uavs-per-cell U`` each instance is first split into J / U cells (``sagin_bench.scenario.cells``, M25);
the default 0 keeps the series' own cells (J / 4 since issue 36).

Goals (issues 27 and 36): each bound in under 10 s per instance at J = 128 on the 2-core CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from sagin_bench.bound import demand_headroom, energy_per_bit_bound, least_relative_shortfall
from sagin_bench.scenario import load_scenario
from sagin_bench.scenario.cells import split_into_cells
from sagin_bench.scenario.scaling import SIZES, family_name, member_path

TARGET_S = 10.0
"""Seconds per instance and bound at the largest size (issues 27, 36)."""


def time_size(uavs: int, instances: int, uavs_per_cell: int = 0) -> dict[str, object]:
    """The bounds on instances 0 .. ``instances`` - 1 of ``scale_jJ`` (split into J / ``uavs_per_cell`` cells unless
    it is 0): wall and CPU seconds, J/bit, meetability, the least-shortfall bound's seconds and value, and demand
    headroom each."""
    load_before = os.getloadavg()[0]
    seconds, cpu, values, meetable, headroom = [], [], [], [], []
    shortfall_seconds, shortfall_cpu, shortfall = [], [], []
    for instance in range(instances):
        scenario = load_scenario(str(member_path(uavs)), instance)
        if uavs_per_cell:
            scenario = split_into_cells(scenario, max(1, uavs // uavs_per_cell))
        began, began_cpu = time.perf_counter(), time.process_time()
        bound = energy_per_bit_bound(scenario)
        seconds.append(round(time.perf_counter() - began, 3))
        cpu.append(round(time.process_time() - began_cpu, 3))
        values.append(bound.energy_per_bit_j)
        meetable.append(bound.demands_meetable)
        began, began_cpu = time.perf_counter(), time.process_time()
        shortfall.append(least_relative_shortfall(scenario))
        shortfall_seconds.append(round(time.perf_counter() - began, 3))
        shortfall_cpu.append(round(time.process_time() - began_cpu, 3))
        headroom.append(round(demand_headroom(scenario), 4))
    return {"J": uavs, "family": family_name(uavs), "cells": scenario.num_cells, "seconds": seconds,
            "cpu_s": cpu, "max_s": max(seconds), "energy_per_bit_j": values, "demands_meetable": meetable,
            "shortfall_seconds": shortfall_seconds, "shortfall_cpu_s": shortfall_cpu,
            "shortfall_max_s": max(shortfall_seconds), "least_relative_shortfall": shortfall,
            "demand_headroom": headroom,
            "load_before": round(load_before, 2), "load_after": round(os.getloadavg()[0], 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="fleet sizes J, comma-separated")
    parser.add_argument("--instances", type=int, default=3, help="test instances per size (0, 1, ...)")
    parser.add_argument("--uavs-per-cell", type=int, default=0, help="split each instance into J / U cells (0: one)")
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    args = parser.parse_args()
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes: {args.sizes!r} is not a comma-separated list of integers")
    if unknown := sorted(set(sizes) - set(SIZES)):
        parser.error(f"--sizes: {unknown} are not sizes of the series ({', '.join(map(str, SIZES))})")
    if args.instances < 1:
        parser.error(f"--instances: must be at least 1 (got {args.instances})")
    if args.uavs_per_cell < 0:
        parser.error(f"--uavs-per-cell: must be 0 (one cell) or positive (got {args.uavs_per_cell})")
    torch.set_num_threads(1)
    rows = [time_size(j, args.instances, args.uavs_per_cell) for j in sizes]
    largest = max(rows, key=lambda r: r["J"])
    print(json.dumps({"benchmark": "bound_speed", "machine": platform.processor() or platform.machine(),
                      "cpus": os.cpu_count(), "target_s": TARGET_S, "sizes": rows,
                      "largest_meets_target": largest["max_s"] < TARGET_S,
                      "largest_shortfall_meets_target": largest["shortfall_max_s"] < TARGET_S}, indent=1))


if __name__ == "__main__":
    main()
