"""Result records: one row per (family, instance, solver, seed, budget), stored atomically, resumable, aggregated.

The table lives in ``DIR/records.parquet`` (the source of truth) with a CSV twin ``DIR/records.csv``;
``DIR/traces/`` holds the small per-job series the report plots (votes, rates, energy, trajectory of
UAV 0, MA choices, one slot's phases), and ``DIR/plans/`` the full plans when ``--save-plans`` is given.
Every write goes to a temporary file first and is renamed into place, so a crash or Ctrl-C leaves
either the old table or the new one, never half of one. A folder whose table or traces this module did not
write (random bytes, another program's CSV, a table without the key columns) is a ``RecordsError`` naming the
file, never a traceback and never overwritten.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from scipy import stats

from .errors import InputError
from .evaluate import Evaluation
from .plan import Plan
from .scenario import Scenario
from .scenario.model import NAME_PATTERN

JOB_COLUMNS: tuple[str, ...] = ("family", "instance", "solver", "seed", "budget")
"""One record per job: a new record for a job replaces the old one."""
KEY_COLUMNS: tuple[str, ...] = (*JOB_COLUMNS, "config_hash")
"""A job is done when a successful record with this key exists (the hash changes with the scenario)."""
CONSTRAINT_CODES: tuple[str, ...] = ("C3", "C4", "C5", "C6", "C7", "final")
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s", "solver_wall_time_s")
"""Columns that legitimately differ between two runs of the same job."""
REQUIRED_COLUMNS: tuple[str, ...] = (*KEY_COLUMNS, "status")
"""Columns every records table written by the runner has."""
TRACE_SLOT = 30
"""The slot (1-based, clamped to N) whose RIS phases the trace keeps for the phase-map plot."""


@dataclass(frozen=True)
class Job:
    """One unit of work of a sweep."""

    family: str
    """The family's name (what records and files are named by)."""
    instance: int
    solver: str
    seed: int
    budget: str
    source: str = ""
    """Where the family is read from: its name, or a family TOML path (default: ``family``)."""

    @property
    def key(self) -> tuple[Any, ...]:
        """The job's identity in the records."""
        return (self.family, self.instance, self.solver, self.seed, self.budget)

    @property
    def label(self) -> str:
        """``family__iI__solver__sS`` (file-name safe)."""
        return f"{self.family}__i{self.instance}__{self.solver}__s{self.seed}"


def config_hash(scenario: Scenario, solver: str, budget: str) -> str:
    """A short hash of everything that determines a job's result apart from the seed and code version."""
    payload = json.dumps({"scenario": scenario.to_json_dict(), "solver": solver, "budget": budget}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def evaluation_columns(ev: Evaluation, num_gts: int) -> dict[str, Any]:
    """The evaluator's metrics as flat record columns (violation counts by constraint; ``undefined_metrics`` names
    the metrics that overflowed float64, and why, as JSON: such a run is never feasible)."""
    counts = {f"violations_{code}": 0 for code in CONSTRAINT_CODES}
    for v in ev.violations:
        counts[f"violations_{v.constraint}"] += 1
    return {
        "energy_j": ev.energy_j, "energy_per_uav_j": json.dumps(ev.energy_per_uav_j),
        "bits_per_gt": json.dumps(ev.bits_per_gt), "energy_per_bit_j": _nan_if_none(ev.energy_per_bit_j),
        "energy_per_useful_bit_j": _nan_if_none(ev.energy_per_useful_bit_j),
        "bits_total": float(sum(ev.bits_per_gt)), "c2_satisfied_fraction": ev.c2_satisfied_fraction,
        "c2_satisfied_gts": round(ev.c2_satisfied_fraction * num_gts), "c2_feasible": ev.c2_satisfied_fraction == 1.0,
        "c2_shortfall_bits": ev.c2_shortfall_bits, "mission_time_s": ev.mission_time_s,
        "feasible": ev.feasible, "violations": len(ev.violations), **counts,
        "undefined_metrics": json.dumps(ev.undefined) if ev.undefined else "",
    }


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else value


def trace_of(plan: Plan, ev: Evaluation) -> dict[str, Any]:
    """The small series the report plots, from a plan and its evaluation."""
    slot = min(TRACE_SLOT, plan.num_slots) - 1
    return {   # rounded to what a plot can show, to keep the committed traces small
        "uav0_cells": plan.cells[:, 0].tolist(), "uav0_levels": plan.levels[:, 0].tolist(),
        "votes": plan.votes.tolist(), "served_gt": ev.served_gt.tolist(), "ma": plan.ma.tolist(),
        "slot_s": np.round(plan.slot_s, 6).tolist(), "served_rate_bps": np.round(ev.served_rate_bps).tolist(),
        "slot_energy_j": np.round(ev.slot_energy_j.sum(axis=1), 3).tolist(),
        "phase_slot": slot + 1, "uav0_phases": np.round(plan.phases[slot, 0], 4).tolist(),
    }


class RecordsError(InputError):
    """A records folder holds a table or trace that the runner did not write (or that was damaged)."""


def _reason(err: BaseException) -> str:
    """One line about why a file could not be read."""
    first = (str(err).strip().splitlines() or [""])[0][:120]
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


class ResultStore:
    """The records of one results directory: load, append atomically, know what is done."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.parquet = self.directory / "records.parquet"
        self.csv = self.directory / "records.csv"
        self.traces = self.directory / "traces"
        self.plans = self.directory / "plans"

    def load(self) -> pd.DataFrame:
        """All records (an empty frame if there are none yet); a table the runner did not write is a
        ``RecordsError`` naming ``records.parquet``."""
        if not self.parquet.exists():
            return pd.DataFrame()
        try:
            df = pd.read_parquet(self.parquet)
        except (OSError, ValueError, pa.ArrowException) as err:
            raise RecordsError(str(self.parquet), "<file>", f"not a records table ({_reason(err)})") from None
        _check_columns(df, str(self.parquet))
        return df

    def done_keys(self) -> set[tuple[Any, ...]]:
        """Keys (``KEY_COLUMNS``) of the jobs recorded successfully; failed jobs are run again."""
        df = self.load()
        if df.empty:
            return set()
        ok = df[df["status"] == "ok"]
        return {tuple(row) for row in ok[list(KEY_COLUMNS)].itertuples(index=False, name=None)}

    def _csv_rows(self) -> int:
        """Rows of the CSV twin; a CSV the runner did not write is a ``RecordsError`` (it is never overwritten)."""
        try:
            twin = pd.read_csv(self.csv)
        except (OSError, ValueError, UnicodeDecodeError, pd.errors.EmptyDataError, pd.errors.ParserError) as err:
            raise RecordsError(str(self.csv), "<file>", f"not the CSV twin of records.parquet ({_reason(err)}); "
                               "move it away and the runner rewrites it") from None
        _check_columns(twin, str(self.csv))
        return len(twin)

    def repair(self) -> None:
        """Rewrite the CSV twin from the parquet table if a crash left it behind (missing or short)."""
        df = self.load()
        if self.csv.exists() and self._csv_rows() == len(df):
            return
        if not df.empty:
            _atomic(self.csv, lambda p: df.to_csv(p, index=False))

    def append(self, records: Iterable[dict[str, Any]]) -> None:
        """Add records, replacing any earlier record of the same job, and rewrite both files atomically.

        Both files are written in full to temporary names before either is renamed, the parquet table last (its
        rename is the commit): a table that cannot be written (say, a number parquet cannot hold) leaves both
        files as they were.
        """
        new = pd.DataFrame(list(records))
        if new.empty:
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        old = self.load()
        df = pd.concat([old, new], ignore_index=True) if not old.empty else new
        df = df.drop_duplicates(list(JOB_COLUMNS), keep="last")
        df = df.sort_values(list(JOB_COLUMNS[:4]), kind="stable").reset_index(drop=True)
        csv_tmp, parquet_tmp = _tmp(self.csv), _tmp(self.parquet)
        try:
            df.to_csv(csv_tmp, index=False)
            df.to_parquet(parquet_tmp, index=False)
            os.replace(csv_tmp, self.csv)
            os.replace(parquet_tmp, self.parquet)
        finally:
            csv_tmp.unlink(missing_ok=True)
            parquet_tmp.unlink(missing_ok=True)

    def write_trace(self, job: Job, trace: dict[str, Any]) -> Path:
        """Store a job's trace (gzip JSON), atomically."""
        self.traces.mkdir(parents=True, exist_ok=True)
        path = self.traces / f"{job.label}.json.gz"
        _atomic(path, lambda p: p.write_bytes(gzip.compress(json.dumps(trace).encode(), mtime=0)))
        return path

    def has_trace(self, job: Job) -> bool:
        """Whether the job's trace is stored."""
        return (self.traces / f"{job.label}.json.gz").exists()

    def read_trace(self, label: str) -> dict[str, Any] | None:
        """A job's trace, or None if it has none; a damaged trace is a ``RecordsError`` naming it."""
        path = self.traces / f"{label}.json.gz"
        if not path.exists():
            return None
        try:
            trace = json.loads(gzip.decompress(path.read_bytes()))
        except (OSError, EOFError, zlib.error, ValueError) as err:
            raise RecordsError(str(path), "<file>", f"not a gzip JSON trace ({_reason(err)})") from None
        if not isinstance(trace, dict):
            raise RecordsError(str(path), "<file>", "not a trace (a JSON object)")
        return trace


def _check_columns(df: pd.DataFrame, source: str) -> None:
    """The key columns must be there, and the names that become file names (family, solver) must be names."""
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise RecordsError(source, missing[0], "missing column: not a records table written by sagin_bench.run")
    for column in ("family", "solver"):
        names = df[column].astype(str)
        bad = ~names.str.fullmatch(NAME_PATTERN)
        if bad.any():
            raise RecordsError(source, column, f"{names[bad].iloc[0]!r} is not a name (it would name files)")


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def _atomic(path: Path, write: Any) -> None:
    tmp = _tmp(path)
    write(tmp)
    os.replace(tmp, path)


# ---- statistics -------------------------------------------------------------------------------------

def bootstrap_ci(values: np.ndarray, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Bootstrap confidence interval of the mean (scipy.stats.bootstrap, percentile, 10 000 resamples,
    seeded); NaN when fewer than two values; a zero-width interval when all values are equal."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2 or not np.isfinite(values).all():
        return math.nan, math.nan
    if np.all(values == values[0]):
        return float(values[0]), float(values[0])
    res = stats.bootstrap((values,), np.mean, confidence_level=confidence, n_resamples=10_000,
                          random_state=np.random.default_rng(seed), method="percentile")
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def aggregate(df: pd.DataFrame) -> pd.DataFrame:
    """Per (family, solver): energy per bit, mean over instances of the mean over seeds, with a 95 % bootstrap
    CI over instances (seeds of one instance are not independent draws: deterministic solvers repeat
    themselves); mean energy per useful bit, C2 satisfied fraction, C2-feasible and constraint-feasible
    rates, solve time, the optimality gap (energy per bit over the instance's certified lower bound,
    ``sagin_bench.bound``; at least 1, averaged like energy per bit), the mean relaxed energy per bit of
    solvers that report one (``solver_relaxed_energy_per_bit_j``: what a relaxation reached, not what its plan
    achieves), and counts of runs, failures and runs that delivered no bit (their energy per bit is undefined
    and they are left out of its mean)."""
    rows = []
    for (family, solver), group in df.groupby(["family", "solver"], sort=True):
        ok = group[group["status"] == "ok"]
        delivered = ok[np.isfinite(ok["energy_per_bit_j"].to_numpy(dtype=float))]
        per_instance = delivered.groupby("instance")["energy_per_bit_j"].mean().to_numpy(dtype=float)
        gaps = (delivered.groupby("instance")["optimality_gap"].mean().to_numpy(dtype=float)
                if "optimality_gap" in delivered else np.array([]))
        low, high = bootstrap_ci(per_instance)
        relaxed = (ok["solver_relaxed_energy_per_bit_j"].to_numpy(dtype=float)
                   if "solver_relaxed_energy_per_bit_j" in ok else np.array([]))
        relaxed = relaxed[np.isfinite(relaxed)]
        rows.append({
            "family": family, "solver": solver, "information": group["information"].iloc[0],
            "runs": len(group), "failed": int((group["status"] != "ok").sum()),
            "no_bits": len(ok) - len(delivered), "instances": len(per_instance),
            "epb_mean_j": float(per_instance.mean()) if len(per_instance) else math.nan,
            "epb_ci_low_j": low, "epb_ci_high_j": high,
            "gap_mean": float(gaps.mean()) if len(gaps) else math.nan,
            "relaxed_epb_mean_j": float(relaxed.mean()) if len(relaxed) else math.nan,
            "useful_epb_mean_j": float(np.nanmean(ok["energy_per_useful_bit_j"])) if len(ok) else math.nan,
            "c2_satisfied_mean": float(ok["c2_satisfied_fraction"].mean()) if len(ok) else math.nan,
            "c2_feasible_rate": float(ok["c2_feasible"].mean()) if len(ok) else math.nan,
            "feasible_rate": float(ok["feasible"].mean()) if len(ok) else math.nan,
            "wall_time_mean_s": float(group["wall_time_s"].mean()),
        })
    return pd.DataFrame(rows)
