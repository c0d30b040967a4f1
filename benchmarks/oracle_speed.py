"""Solve time, iterations and optimality gap of the model-based oracles, and how they grow with N and J.

Each case runs a registered oracle (``sca_oracle``, ``nlp_oracle``) end to end at a budget (starts, SCA,
rounding, schedule MILP, and IPOPT for ``nlp_oracle``) on one instance and scores the plan with the
evaluator; the gap is its energy per bit over the certified C2-aware lower bound (docs/oracle.md; ``None``
where the bound is 0). Cases: ``paper`` and ``dense_gts`` instance 0, ``paper`` instance 0 with N in
{120, 240} slots (J = 10) and J in {5, 20} UAVs (N = 60; the added UAVs start where the first does; the
resized cases move the RIS half a cell), and any ``FAMILY:I`` (instance I of a family). Each row carries
the 1-minute load average before and after it: the budgets are iteration counts, so the plan does not
depend on the load, but the time does.

    python benchmarks/oracle_speed.py --json [--budget quick] [--solvers sca_oracle,nlp_oracle]
        [--cases all | paper,dense_gts:0,dense_gts:1,...] [--baseline BEFORE.json]

Each oracle runs alone (the SCA stage cache is cleared first), so ``nlp_oracle``'s time includes the stage it
shares with ``sca_oracle`` in a sweep. ``cpu_time_s`` is the process's CPU time (one torch and BLAS thread): on a
loaded machine it is the steadier figure; ``wall_time_s`` is what the goals name, on an idle one. ``cpu_parts_s``
says where the CPU time went (``PARTS``; each part inclusive of what it calls, so they overlap: the schedule's
HiGHS and plays are inside ``schedule``).

``--baseline`` takes this benchmark's JSON from an earlier commit (before a change) and adds to each row of the
same case, solver and budget its ``before_wall_time_s``, ``before_energy_per_bit_j``, ``before_c2_satisfied_fraction``
and ``speedup`` (before over after).

Goals (issue 34, 2 idle cores, each oracle alone): ``nlp_oracle`` <= 15 s and ``sca_oracle`` <= 5 s on a
``dense_gts`` instance, <= 60 s on a ``swarm`` one.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch
from cvxpy.reductions.solvers.conic_solvers import clarabel_conif

import solvers.nlp
import solvers.oracle
import solvers.relaxation
import solvers.rounding
import solvers.sca
import solvers.schedule
from sagin_bench.bound import energy_per_bit_bound
from sagin_bench.evaluate import evaluate
from sagin_bench.scenario import Scenario, load_scenario, scenario_from_dict
from sagin_bench.solver import load_solver
from solvers.stage_cache import sca_stage_cache

SOLVERS = ("sca_oracle", "nlp_oracle")

PARTS: dict[str, list[tuple[object, str]]] = {
    "sca_stage": [(solvers.oracle.OracleSolver, "_sca_stage")],
    "sca_subproblems": [(solvers.sca.ScaSubproblem, "solve")],
    "clarabel": [(clarabel_conif.CLARABEL, "solve_via_data")],
    "ipopt": [(solvers.oracle, "solve_nlp")],
    "schedule": [(solvers.oracle, "schedule_milp")],
    "highs": [(solvers.schedule, "_highs")],
    "plays": [(solvers.schedule, "play"), (solvers.rounding, "play"), (solvers.oracle, "play")],
    "link_state": [(m, "link_state") for m in (solvers.relaxation, solvers.sca, solvers.schedule, solvers.oracle,
                                               solvers.nlp)],
}
"""Where an oracle's CPU time goes: each part's functions, by the module or class attribute the oracle calls them
through. ``sca_stage`` is what ``sca_oracle`` costs alone, ``sca_subproblems`` the SCA's convex subproblems (CVXPY's
compilation and Clarabel), ``ipopt`` IPOPT and its CasADi model, ``schedule`` the schedule step (HiGHS, the
replays), ``plays`` every play through the environment (starts, rounding, replays)."""


@contextlib.contextmanager
def cpu_parts(totals: dict[str, float]) -> Iterator[None]:
    """Adds each part's CPU seconds (``time.process_time``) to ``totals`` while the block runs (``PARTS``' functions
    wrapped, restored afterwards). A function reached through several names counts once per call."""
    saved: list[tuple[object, str, object]] = []
    missing = object()

    def timed(part: str, function: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(function)
        def run(*args: Any, **kwargs: Any) -> Any:
            began = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                totals[part] = totals.get(part, 0.0) + time.process_time() - began
        return run

    for part, targets in PARTS.items():
        for owner, name in targets:
            saved.append((owner, name, vars(owner).get(name, missing)))
            setattr(owner, name, timed(part, getattr(owner, name)))
    try:
        yield
    finally:
        for owner, name, original in reversed(saved):
            if original is missing:
                delattr(owner, name)            # inherited: the base class's function shows through again
            else:
                setattr(owner, name, original)


def resized(base: Scenario, slots: int, uavs: int) -> Scenario:
    """``base`` with N = ``slots`` and J = ``uavs`` (extra UAVs copy the first UAV's start). The RIS moves half
    a cell east and north: with N >= 100 the paper's RIS cell centre becomes reachable, which the model
    forbids (an antenna on the reference element)."""
    doc = base.model_dump(mode="json")
    doc["slots"] = slots
    x, y, z = doc["ris"]["position_m"]
    doc["ris"]["position_m"] = [x + base.grid.cell_m / 2, y + base.grid.cell_m / 2, z]
    fleet = doc["uavs"]
    first_cell, first_level = fleet["start_cells"][0], fleet["start_levels"][0]
    fleet["count"] = uavs
    fleet["start_cells"] = (fleet["start_cells"] + [first_cell] * uavs)[:uavs]
    fleet["start_levels"] = (fleet["start_levels"] + [first_level] * uavs)[:uavs]
    if fleet.get("final_cells") is not None:
        fleet["final_cells"] = (fleet["final_cells"] + [fleet["final_cells"][0]] * uavs)[:uavs]
    return scenario_from_dict(doc, f"{base.family} N={slots} J={uavs}")


def cases() -> dict[str, Scenario]:
    """The benchmark's instances by name."""
    paper = load_scenario("paper", 0)
    out = {"paper": paper, "dense_gts": load_scenario("dense_gts", 0)}
    for n in (120, 240):
        out[f"paper_N{n}"] = resized(paper, n, paper.num_uavs)
    for j in (5, 20):
        out[f"paper_J{j}"] = resized(paper, paper.num_slots, j)
    return out


def run_case(name: str, scenario: Scenario, solver: str, budget: str) -> dict:
    """One oracle on one instance: wall time, iterations, status, score and gap."""
    sca_stage_cache.cache_clear()            # each oracle alone: its SCA stage computed, not read from a cache
    load_before = os.getloadavg()[0]
    parts: dict[str, float] = {}
    oracle = load_solver(solver)
    with cpu_parts(parts):
        began, cpu_began = time.perf_counter(), time.process_time()
        result = oracle.solve(scenario, 0, budget)  # type: ignore[arg-type]
        wall, cpu = time.perf_counter() - began, time.process_time() - cpu_began
    ev = evaluate(scenario, result.plan)
    bounds = energy_per_bit_bound(scenario)
    bound = bounds.energy_per_bit_j
    epb = ev.energy_per_bit_j
    return {"case": name, "solver": solver, "budget": budget, "N": scenario.num_slots, "J": scenario.num_uavs,
            "K": scenario.num_gts, "wall_time_s": round(wall, 2), "cpu_time_s": round(cpu, 2),
            "cpu_parts_s": {part: round(seconds, 2) for part, seconds in parts.items()},
            "sca_stage_s": result.info.extra.get("sca_stage_s"), "iterations": result.info.iterations,
            "status": result.info.status, "start": result.info.extra.get("start"),
            "stopped_by_time": result.info.extra.get("stopped_by_time"),
            "energy_per_bit_j": epb, "c2_satisfied_fraction": ev.c2_satisfied_fraction,
            "relaxed_energy_per_bit_j": result.info.extra.get("relaxed_energy_per_bit_j"),
            "gap": None if epb is None or bound <= 0 else epb / bound, "lower_bound_j_per_bit": bound,
            "demand_free_bound_j_per_bit": bounds.demand_free_energy_per_bit_j, "feasible": ev.feasible,
            "load_1min_before": round(load_before, 2), "load_1min_after": round(os.getloadavg()[0], 2)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON document at the end (each case's line also "
                   "goes to stderr as it finishes)")
    p.add_argument("--budget", default="quick")
    p.add_argument("--solvers", default=",".join(SOLVERS))
    p.add_argument("--cases", default="all", help="comma-separated case names, or all")
    p.add_argument("--baseline", type=Path, help="this benchmark's --json output from before a change")
    args = p.parse_args()
    before = {}
    if args.baseline is not None:
        try:
            rows_before = json.loads(args.baseline.read_text())["results"]
            before = {(r["case"], r["solver"], r["budget"]): r for r in rows_before}
        except (OSError, ValueError, KeyError, TypeError) as err:
            p.error(f"--baseline: {args.baseline}: not this benchmark's JSON ({err})")
    torch.set_num_threads(1)
    chosen = cases()
    if args.cases != "all":
        names = args.cases.split(",")
        for k in names:
            if k not in chosen and not (k.count(":") == 1 and k.split(":")[1].isdigit()):
                p.error(f"--cases: {k!r} is neither a case ({', '.join(chosen)}) nor FAMILY:INSTANCE")
        chosen = {k: chosen[k] if k in chosen else load_scenario(k.split(":")[0], int(k.split(":")[1]))
                  for k in names}
    rows = []
    for name, scenario in chosen.items():
        for solver in args.solvers.split(","):
            row = run_case(name, scenario, solver, args.budget)
            old = before.get((name, solver, args.budget))
            if old is not None:
                row.update(before_wall_time_s=old["wall_time_s"], before_energy_per_bit_j=old["energy_per_bit_j"],
                           before_c2_satisfied_fraction=old["c2_satisfied_fraction"],
                           speedup=round(old["wall_time_s"] / max(row["wall_time_s"], 1e-9), 2))
                if old.get("cpu_time_s") is not None:
                    row.update(before_cpu_time_s=old["cpu_time_s"],
                               cpu_speedup=round(old["cpu_time_s"] / max(row["cpu_time_s"], 1e-9), 2))
            rows.append(row)
            print(json.dumps(rows[-1]), file=sys.stderr if args.json else sys.stdout, flush=True)
    if args.json:
        print(json.dumps({"benchmark": "oracle_speed", "machine": platform.processor() or platform.machine(),
                          "cpus": os.cpu_count(), "results": rows}, indent=1))


if __name__ == "__main__":
    main()
