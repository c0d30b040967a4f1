"""One job of a sweep: solve, score with the evaluator, describe as a record (``run_job``), in any process.

The runner's local workers (``sagin_bench.pool_worker``) and Ray's import this module; ``sagin_bench.run`` gathers
the records.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from . import __version__
from .bound import EnergyPerBitBound, energy_per_bit_bound
from .evaluate import evaluate
from .results import Job, config_hash, evaluation_columns, trace_of
from .scenario import Scenario, load_scenario
from .solver import load_solver, solver_family


def _job_columns(job: Job) -> dict[str, Any]:
    return {"family": job.family, "instance": job.instance, "solver": job.solver, "seed": job.seed,
            "budget": job.budget}


def failed_outcome(job: Job, config: str, commit: str, error: str, wall_time_s: float = math.nan) -> dict[str, Any]:
    """The outcome of a job whose solver (or worker process) failed."""
    record = {**_job_columns(job), "config_hash": config, "package_version": __version__, "git_commit": commit,
              "information": "", "status": "failed", "error": error, "wall_time_s": wall_time_s}
    return {"record": record, "trace": None, "plan": None}


_BOUNDS: dict[str, EnergyPerBitBound] = {}
"""This process's certified bounds by instance (its scenario's JSON): one LP per instance, not per job."""


def instance_bound(scenario: Scenario) -> EnergyPerBitBound:
    """``energy_per_bit_bound(scenario)``, computed once per instance in this process."""
    key = scenario.model_dump_json()
    if key not in _BOUNDS:
        _BOUNDS[key] = energy_per_bit_bound(scenario)
    return _BOUNDS[key]


def run_job(job: Job, keep_plan: bool, commit: str) -> dict[str, Any]:
    """Solve, score and describe one job. Never raises for a solver's failure: anything the solver or the
    scoring throws (even ``SystemExit``) becomes a failed record; only ``KeyboardInterrupt`` propagates."""
    import torch

    torch.set_num_threads(1)    # one torch thread per job in every executor (the Ray and local workers alike)
    scenario = load_scenario(job.source or job.family, job.instance)
    config = config_hash(scenario, job.solver, job.budget)
    start = time.perf_counter()
    try:
        solver = load_solver(job.solver)
        result = solver.solve(scenario, job.seed, job.budget)  # type: ignore[arg-type]
        plan = dataclasses.replace(result.plan, solver=job.solver,
                                   meta={**_job_columns(job), "commit": commit, "version": __version__})
        ev = evaluate(scenario, plan, source=f"{job.solver}'s plan")
        trace = trace_of(plan, ev)
    except KeyboardInterrupt:
        raise
    except BaseException as err:  # noqa: BLE001 - a solver's failure is the record, not the sweep's end
        return failed_outcome(job, config, commit, f"{type(err).__name__}: {err}", time.perf_counter() - start)
    bounds = instance_bound(scenario)
    bound = bounds.energy_per_bit_j
    epb = ev.energy_per_bit_j
    record = {**_job_columns(job), "config_hash": config, "package_version": __version__, "git_commit": commit,
              "information": solver.information, "solver_family": solver_family(solver), "status": "ok", "error": "",
              "epb_lower_bound_j": bound, "optimality_gap": math.nan if epb is None else epb / bound,
              "bound_demands_meetable": bounds.demands_meetable,
              "wall_time_s": time.perf_counter() - start, "solver_wall_time_s": result.info.wall_time_s,
              "solver_status": result.info.status,
              "iterations": result.info.iterations, "notes": result.info.notes,
              **{f"solver_{k}": v for k, v in result.info.extra.items()},
              **evaluation_columns(ev, scenario.gts.demand_bits)}
    return {"record": record, "trace": trace, "plan": plan if keep_plan else None}


