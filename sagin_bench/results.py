"""Result records: one row per (family, instance, solver, seed, budget), stored atomically, resumable, aggregated.

The table lives in ``DIR/records.parquet`` (a CSV copy on demand: ``python -m sagin_bench.results export-csv DIR``);
``DIR/traces/`` holds the small per-job series the report plots (votes, rates, energy, every UAV's cells, UAV 0's
altitude, MA choices, one slot's phases), and ``DIR/plans/`` the full plans when ``--save-plans`` is given.
Every write goes to a temporary file first and is renamed into place, so a crash or Ctrl-C leaves
either the old table or the new one, never half of one; records are appended through a write-ahead copy under a
lock, so two writers of one folder, or one killed, lose no row (``ResultStore``). A folder whose table or traces
this module did not write (random bytes, another program's file, a table without the key columns) is a
``RecordsError`` naming the file, never a traceback and never overwritten.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import json
import lzma
import math
import os
import re
import shutil
import sys
import time
import uuid
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa

from .cli import CommandParser
from .errors import InputError, cli_entry
from .locks import held
from .plan import Plan
from .scenario import Scenario, family_names, load_scenario
from .scenario.model import NAME_PATTERN
from .solver import registered_family

if TYPE_CHECKING:     # the evaluator (torch) is imported where it is used: the runner's first line comes before it
    from .evaluate import Evaluation

PARQUET_OPTIONS: dict[str, Any] = {"compression": "zstd", "compression_level": 3}
"""How every records table is written: zstd at level 3 is a third smaller than parquet's default snappy for the
same write time (the committed tables: 5.8 MB snappy, 3.9 MB zstd)."""


def compact_options(df: pd.DataFrame) -> dict[str, Any]:
    """How ``ResultStore.compact`` rewrites a finished table: zstd at level 19, the float columns byte-stream split
    (their bytes grouped by significance, no dictionary), about 15 % smaller than ``PARQUET_OPTIONS``: too slow for
    every merge."""
    floats = [str(c) for c in df.columns if pd.api.types.is_float_dtype(df[c])]
    return {"compression": "zstd", "compression_level": 19, "use_byte_stream_split": floats or False,
            "use_dictionary": [str(c) for c in df.columns if str(c) not in floats]}


TRACE_SUFFIXES = (".json.xz", ".json.gz")
"""A stored trace's file endings: xz JSON (written since issue 37, two thirds of gzip's bytes), gzip JSON (read)."""
XZ_PRESET = 9 | lzma.PRESET_EXTREME
"""The xz preset of a trace: the same input gives the same bytes."""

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


def evaluation_columns(ev: Evaluation, demand_bits: Sequence[float]) -> dict[str, Any]:
    """The evaluator's metrics as flat record columns (violation counts by constraint; ``undefined_metrics`` names
    the metrics that overflowed float64, and why, as JSON: such a run is never feasible); ``demand_bits`` is the
    scenario's ``[K]`` demands D_k (bits), for the relative shortfall. ``c2_feasible`` (C2 met),
    ``other_constraints_met`` (no violation of C1, C3-C8 or the final position) and ``feasible`` (all of C1-C8)
    are the evaluator's three verdicts."""
    from .evaluate import relative_shortfall

    num_gts = len(demand_bits)
    counts = {f"violations_{code}": 0 for code in CONSTRAINT_CODES}
    for v in ev.violations:
        counts[f"violations_{v.constraint}"] += 1
    return {
        "energy_j": ev.energy_j, "energy_per_uav_j": json.dumps(ev.energy_per_uav_j),
        "bits_per_gt": json.dumps(ev.bits_per_gt), "energy_per_bit_j": _nan_if_none(ev.energy_per_bit_j),
        "energy_per_useful_bit_j": _nan_if_none(ev.energy_per_useful_bit_j),
        "bits_total": float(sum(ev.bits_per_gt)), "c2_satisfied_fraction": ev.c2_satisfied_fraction,
        "c2_satisfied_gts": round(ev.c2_satisfied_fraction * num_gts), "c2_feasible": ev.c2_feasible,
        "c2_shortfall_bits": ev.c2_shortfall_bits,
        "c2_relative_shortfall": relative_shortfall(ev.bits_per_gt, demand_bits), "mission_time_s": ev.mission_time_s,
        "other_constraints_met": ev.other_constraints_met, "feasible": ev.feasible,
        "violations": len(ev.violations), **counts,
        "undefined_metrics": json.dumps(ev.undefined) if ev.undefined else "",
    }


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else value


def trace_of(plan: Plan, ev: Evaluation) -> dict[str, Any]:
    """The small series the report plots, from a plan and its evaluation."""
    slot = min(TRACE_SLOT, plan.num_slots) - 1
    return {   # rounded to what a plot can show, to keep the committed traces small
        "uav0_cells": plan.cells[:, 0].tolist(), "uav0_levels": plan.levels[:, 0].tolist(),
        "uav_cells": plan.cells.tolist(),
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
    """The records of one results directory: load, append atomically under a lock, know what is done.

    ``append`` first writes the new records to a file of their own under ``DIR/.records.pending/`` (the
    write-ahead copy), then, holding ``DIR/.records.lock``, merges every pending file into ``records.parquet``
    (written to a temporary name of its own and renamed) and deletes the files it merged. A writer killed at any
    point leaves its rows in the table or in a pending file, which ``load`` reads and the next ``append`` merges;
    two writers wait for each other instead of overwriting each other's rows. Before each rename the old table is
    kept as ``DIR/.records.previous.parquet`` (a hard link: no copy), named when ``records.parquet`` is damaged."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.parquet = self.directory / "records.parquet"
        self.previous = self.directory / ".records.previous.parquet"
        self.pending = self.directory / ".records.pending"
        self.lock = self.directory / ".records.lock"
        self.traces = self.directory / "traces"
        self.plans = self.directory / "plans"

    def _load_table(self) -> pd.DataFrame:
        """``records.parquet`` alone, checked (an empty frame if there is none)."""
        if not os.path.lexists(self.parquet):
            return pd.DataFrame()
        if not self.parquet.is_file():
            raise RecordsError(str(self.parquet), "<file>", "not a records table (not a regular file: a folder, a "
                               "broken link or a device)")
        try:
            df = pd.read_parquet(self.parquet)
        except (OSError, ValueError, pa.ArrowException) as err:
            where = (f"; the table before its last write is {self.previous}: copy it over records.parquet and "
                     "rerun to redo the jobs after it" if self.previous.is_file() else "")
            raise RecordsError(str(self.parquet), "<file>", f"not a records table ({_reason(err)}){where}") from None
        _check_columns(df, str(self.parquet))
        check_record_values(df, str(self.parquet))     # before the upgrade, which relies on booleans
        return df

    def _pending_files(self) -> list[Path]:
        """The write-ahead files not yet merged, oldest first (their names start with the time they were written)."""
        if not self.pending.is_dir():
            return []
        return sorted(p for p in self.pending.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))

    def _merged(self, table: pd.DataFrame, files: Sequence[Path]) -> pd.DataFrame:
        """``table`` with the records of the pending ``files`` (read in order, a later record of a job replacing an
        earlier one), sorted by job; a pending file that vanished meanwhile was merged by another writer."""
        frames = [table] if not table.empty else []
        for path in files:
            try:
                frame = pd.read_parquet(path)
            except FileNotFoundError:
                continue
            except (OSError, ValueError, pa.ArrowException) as err:
                raise RecordsError(str(path), "<file>", f"not a pending record of sagin_bench.run ({_reason(err)}); "
                                   "move it away to go on without it") from None
            _check_columns(frame, str(path))
            check_record_values(frame, str(path))
            frames.append(frame)
        if not frames:
            return pd.DataFrame()
        df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
        df = df.drop_duplicates(list(JOB_COLUMNS), keep="last")
        return df.sort_values(list(JOB_COLUMNS[:4]), kind="stable").reset_index(drop=True)

    def load(self) -> pd.DataFrame:
        """All records, the pending ones included (an empty frame if there are none yet); a table the runner did
        not write is a ``RecordsError`` naming ``records.parquet`` (or the pending file)."""
        if not self._pending_files():
            return upgrade_columns(self._load_table())
        with contextlib.ExitStack() as stack:
            with contextlib.suppress(OSError):     # a folder this user cannot write has no writer either
                stack.enter_context(held(self.lock, shared=True))   # no writer deleting merged files meanwhile
            return upgrade_columns(self._merged(self._load_table(), self._pending_files()))

    def load_some(self, what: str, command: str) -> pd.DataFrame:
        """``load``, but no records is an ``InputError`` naming ``records.parquet``: "no WHAT: run `COMMAND`
        first" (a report's input)."""
        df = self.load()
        if df.empty:
            raise InputError(str(self.parquet), "<records>", f"no {what}: run `{command}` first")
        return df

    def done_keys(self) -> set[tuple[Any, ...]]:
        """Keys (``KEY_COLUMNS``) of the jobs recorded successfully; failed jobs are run again."""
        df = self.load()
        if df.empty:
            return set()
        ok = df[df["status"] == "ok"]
        return {tuple(row) for row in ok[list(KEY_COLUMNS)].itertuples(index=False, name=None)}

    def append(self, records: Iterable[dict[str, Any]]) -> None:
        """Add records, replacing any earlier record of the same job: the write-ahead copy first, then the merge
        into ``records.parquet`` under the folder's lock (the class's docstring). A table that cannot be written
        (say, a number parquet cannot hold) raises before anything is renamed: every file stays as it was."""
        new = pd.DataFrame(list(records))
        if new.empty:
            return
        self.pending.mkdir(parents=True, exist_ok=True)
        entry = self.pending / f"{time.time_ns():020d}-{os.getpid()}-{uuid.uuid4().hex[:8]}.parquet"
        _atomic(entry, lambda p: new.to_parquet(p, index=False, **PARQUET_OPTIONS))
        with held(self.lock):
            self._merge_pending()

    def _merge_pending(self) -> None:
        """Merge the pending write-ahead files into ``records.parquet`` and delete them; the caller holds
        ``self.lock``."""
        files = self._pending_files()
        if not files:
            return
        df = self._merged(self._load_table(), files)
        tmp = _tmp(self.parquet)
        try:
            df.to_parquet(tmp, index=False, **PARQUET_OPTIONS)
            if self.parquet.is_file():
                self.previous.unlink(missing_ok=True)
                with contextlib.suppress(OSError):      # a file system without hard links keeps no previous table
                    os.link(self.parquet, self.previous)
            os.replace(tmp, self.parquet)
        finally:
            tmp.unlink(missing_ok=True)
        for path in files:
            path.unlink(missing_ok=True)

    def compact(self) -> tuple[int, int]:
        """Rewrite ``records.parquet`` with ``compact_options`` under the folder's lock, after checking that the
        rewritten table reads back equal to the old one (else a ``RecordsError``, the table unchanged); returns
        the sizes before and after in bytes."""
        with held(self.lock):
            df = self._load_table()
            before = self.parquet.stat().st_size
            tmp = _tmp(self.parquet)
            try:
                df.to_parquet(tmp, index=False, **compact_options(df))
                if not pd.read_parquet(tmp).equals(df):
                    raise RecordsError(str(self.parquet), "<file>", "the rewritten table does not read back equal")
                os.replace(tmp, self.parquet)
            finally:
                tmp.unlink(missing_ok=True)
        return before, self.parquet.stat().st_size

    def export_csv(self, target: Path, overwrite: bool = False) -> int:
        """Write every record as CSV to ``target`` (atomically; an existing file only with ``overwrite``); returns
        the number of rows."""
        df = self.load_some("records", "python -m sagin_bench.run")
        if target.exists() and not overwrite:
            raise InputError(str(target), "<file>", "exists: pass --overwrite to replace it")
        _atomic(target, lambda p: df.to_csv(p, index=False))
        return len(df)

    def write_trace(self, job: Job, trace: dict[str, Any]) -> Path:
        """Store a job's trace (xz JSON, ``TRACE_SUFFIXES[0]``), atomically."""
        self.traces.mkdir(parents=True, exist_ok=True)
        path = self.traces / f"{job.label}{TRACE_SUFFIXES[0]}"
        _atomic(path, lambda p: p.write_bytes(lzma.compress(json.dumps(trace).encode(), preset=XZ_PRESET)))
        return path

    def _trace_path(self, label: str) -> Path | None:
        """The stored trace of ``label`` (xz, or gzip as older sweeps wrote it), or None."""
        return next((p for p in (self.traces / f"{label}{s}" for s in TRACE_SUFFIXES) if p.exists()), None)

    def has_trace(self, job: Job) -> bool:
        """Whether the job's trace is stored."""
        return self._trace_path(job.label) is not None

    def read_trace(self, label: str) -> dict[str, Any] | None:
        """A job's trace, or None if it has none; a damaged trace is a ``RecordsError`` naming it."""
        path = self._trace_path(label)
        if path is None:
            return None
        unpack = lzma.decompress if path.suffix == ".xz" else gzip.decompress
        try:
            trace = json.loads(unpack(path.read_bytes()))
        except (OSError, EOFError, zlib.error, lzma.LZMAError, ValueError) as err:
            raise RecordsError(str(path), "<file>", f"not a compressed JSON trace ({_reason(err)})") from None
        if not isinstance(trace, dict):
            raise RecordsError(str(path), "<file>", "not a trace (a JSON object)")
        return trace


def upgrade_columns(df: pd.DataFrame) -> pd.DataFrame:
    """Records written before the verdicts were renamed, in today's names: their ``feasible`` column meant what
    ``other_constraints_met`` means now (no violation of C1, C3-C8 or the final position), so it is renamed and
    ``feasible`` becomes ``c2_feasible and other_constraints_met`` (all of C1-C8; empty where either is, as for
    failed jobs). Records in today's names are returned as they are."""
    if "other_constraints_met" in df or "feasible" not in df:
        return df
    df = df.rename(columns={"feasible": "other_constraints_met"})
    other = df["other_constraints_met"].astype("boolean")
    c2 = df["c2_feasible"].astype("boolean") if "c2_feasible" in df else pd.Series(pd.NA, df.index, dtype="boolean")
    both = other & c2
    both[other.isna() | c2.isna()] = pd.NA
    df.insert(df.columns.get_loc("other_constraints_met") + 1, "feasible",
              both if both.isna().any() else both.astype(bool))
    return df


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


STATUSES = ("ok", "failed")
INTEGER_COLUMNS = ("instance", "seed")
NUMBER_COLUMNS = ("epb_lower_bound_j", "optimality_gap", "wall_time_s", "solver_wall_time_s", "energy_j",
                  "energy_per_bit_j", "energy_per_useful_bit_j", "bits_total", "c2_satisfied_fraction",
                  "c2_shortfall_bits", "c2_relative_shortfall", "mission_time_s", "iterations",
                  "solver_relaxed_energy_per_bit_j")
"""Columns that must hold numbers (NaN where a record has none) wherever a records table has them."""
BOOLEAN_COLUMNS = ("c2_feasible", "other_constraints_met", "feasible")
RELATIVE_TOLERANCE = 1e-9
"""How far a stored ratio may be from the ratio of the stored columns (float64 rounding of the same division)."""


def _first_bad(df: pd.DataFrame, mask: Any, column: str) -> str:
    row = int(np.flatnonzero(np.asarray(mask))[0])
    return f"row {row} ({df['solver'].iloc[row]!s:.40}, instance {df['instance'].iloc[row]!s:.20}): {column} = " \
           f"{df[column].iloc[row]!r:.40}"


def _close(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise: both NaN, or both finite and equal to ``RELATIVE_TOLERANCE``."""
    with np.errstate(invalid="ignore"):
        return (np.isnan(a) & np.isnan(b)) | (np.isfinite(a) & np.isfinite(b)
                                              & (np.abs(a - b) <= RELATIVE_TOLERANCE * np.abs(b)))


def check_record_values(df: pd.DataFrame, source: str) -> None:
    """Refuse a records table whose values the runner could not have written (``RecordsError``, one line naming the
    column and the first bad row), instead of ranking from it:

    - ``status`` is ``ok`` or ``failed``; ``instance`` and ``seed`` are integers >= 0; ``NUMBER_COLUMNS`` hold
      numbers, ``BOOLEAN_COLUMNS`` booleans (no strings in either);
    - on an ok record whose metrics are all defined (``undefined_metrics`` empty): energy ``energy_j`` and
      ``bits_total`` are finite and >= 0, ``energy_per_bit_j`` is ``energy_j / bits_total`` (NaN when no bit was
      delivered), ``c2_satisfied_fraction`` is in [0, 1] and ``c2_feasible`` says whether it is 1;
    - ``optimality_gap`` is ``energy_per_bit_j / epb_lower_bound_j`` (a stale gap would rank by another energy).

    A check runs only where the table has the columns it needs (older records lack some)."""
    if df.empty:
        return
    status = df["status"]
    bad = ~status.isin(STATUSES)
    if bad.any():
        raise RecordsError(source, "status", f"{_first_bad(df, bad, 'status')}: must be one of {', '.join(STATUSES)}")
    for column in INTEGER_COLUMNS:
        if not pd.api.types.is_integer_dtype(df[column]) or pd.api.types.is_bool_dtype(df[column]):
            values = pd.to_numeric(df[column], errors="coerce")
            whole = values.notna() & (values == values.round())
            raise RecordsError(source, column, f"{_first_bad(df, ~whole if (~whole).any() else whole, column)}: "
                               f"must hold integers (the column is {df[column].dtype})")
        if (df[column] < 0).any():
            raise RecordsError(source, column, f"{_first_bad(df, df[column] < 0, column)}: must be >= 0")
    for column in NUMBER_COLUMNS:
        if column in df and (not pd.api.types.is_numeric_dtype(df[column]) or pd.api.types.is_bool_dtype(df[column])):
            if df[column].isna().all():
                continue                    # a column no record filled (pandas gives it no number type)
            values = pd.to_numeric(df[column], errors="coerce")
            bad = values.isna() & df[column].notna()
            raise RecordsError(source, column, f"{_first_bad(df, bad if bad.any() else df[column].notna(), column)}"
                               f": must hold numbers (the column is {df[column].dtype})")
    for column in BOOLEAN_COLUMNS:
        if column in df:
            ok_values = df.loc[status == "ok", column]
            if not pd.api.types.is_bool_dtype(ok_values) and not ok_values.map(lambda v: isinstance(v, (bool,
                                                                                         np.bool_))).all():
                raise RecordsError(source, column, f"must hold booleans on ok records (the column is "
                                   f"{df[column].dtype})")
    ok = (status == "ok").to_numpy()
    defined = ok & ((df["undefined_metrics"].fillna("") == "").to_numpy() if "undefined_metrics" in df else True)

    def number(column: str) -> np.ndarray:
        return df[column].to_numpy(dtype=float, na_value=np.nan)

    if {"energy_j", "bits_total"} <= set(df):
        energy, bits = number("energy_j"), number("bits_total")
        for column, values in (("energy_j", energy), ("bits_total", bits)):
            bad = defined & ~(np.isfinite(values) & (values >= 0))
            if bad.any():
                raise RecordsError(source, column, f"{_first_bad(df, bad, column)}: an ok record's must be a finite "
                                   "number >= 0 (undefined_metrics is empty)")
        if "energy_per_bit_j" in df:
            with np.errstate(divide="ignore", invalid="ignore"):
                want = np.where(bits > 0, energy / np.where(bits > 0, bits, 1.0), np.nan)
            bad = defined & ~_close(number("energy_per_bit_j"), want)
            if bad.any():
                raise RecordsError(source, "energy_per_bit_j", f"{_first_bad(df, bad, 'energy_per_bit_j')}: is not "
                                   "energy_j / bits_total of its record (NaN only when no bit was delivered)")
    if "c2_satisfied_fraction" in df:
        share = number("c2_satisfied_fraction")
        bad = defined & ~((share >= 0) & (share <= 1))
        if bad.any():
            raise RecordsError(source, "c2_satisfied_fraction",
                               f"{_first_bad(df, bad, 'c2_satisfied_fraction')}: must be in [0, 1]")
        if "c2_feasible" in df:
            bad = defined & (df["c2_feasible"].to_numpy() != (share == 1.0))
            if bad.any():
                raise RecordsError(source, "c2_feasible", f"{_first_bad(df, bad, 'c2_feasible')}: must say whether "
                                   "c2_satisfied_fraction is 1")
    if {"optimality_gap", "energy_per_bit_j", "epb_lower_bound_j"} <= set(df):
        bound = number("epb_lower_bound_j")
        bad = ok & ~(np.isfinite(bound) & (bound > 0))
        if bad.any():
            raise RecordsError(source, "epb_lower_bound_j", f"{_first_bad(df, bad, 'epb_lower_bound_j')}: an ok "
                               "record's bound must be a finite number > 0")
        with np.errstate(divide="ignore", invalid="ignore"):
            want = number("energy_per_bit_j") / np.where(ok, bound, 1.0)
        bad = defined & ~_close(number("optimality_gap"), np.where(np.isfinite(want), want, np.nan))
        if bad.any():
            raise RecordsError(source, "optimality_gap", f"{_first_bad(df, bad, 'optimality_gap')}: is not "
                               "energy_per_bit_j / epb_lower_bound_j of its record (a stale gap)")


def _tmp(path: Path) -> Path:
    """A temporary name beside ``path``, unique to this process and call (two writers never share one)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")


def _atomic(path: Path, write: Any) -> None:
    """``write(tmp)`` to a temporary name, then rename it to ``path`` (removed if the write fails)."""
    tmp = _tmp(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


# ---- statistics -------------------------------------------------------------------------------------

def bootstrap_ci(values: np.ndarray, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Bootstrap confidence interval of the mean (scipy.stats.bootstrap, percentile, 10 000 resamples,
    seeded); NaN when fewer than two values; a zero-width interval when all values are equal."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2 or not np.isfinite(values).all():
        return math.nan, math.nan
    if np.all(values == values[0]):
        return float(values[0]), float(values[0])
    from scipy import stats

    res = stats.bootstrap((values,), np.mean, confidence_level=confidence, n_resamples=10_000,
                          random_state=np.random.default_rng(seed), method="percentile")
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def feasibility_first_key(feasible_share: float, relative_shortfall: float,
                          energy_per_bit_j: float) -> tuple[float, float, float]:
    """The ranking rule of every table, the runner's summary and the index, as a sort key (smaller is better).

    Deb's (2000) feasibility-first comparison for P1: more C2-feasible beats less; then the smaller relative
    shortfall (``relative_shortfall``) wins; then the lower energy per bit (J/bit; undefined sorts last). For one
    run ``feasible_share`` is 1 or 0 (a feasible run has shortfall 0, so energy per bit decides between feasible
    runs). For a solver (``aggregate``) it is the share of its runs that are C2-feasible, the shortfall is the mean
    over its runs, and the energy per bit is the mean over its feasible runs (over all its runs when none is
    feasible): a solver that meets every demand more often ranks first whatever its energy."""
    def finite(x: float) -> float:
        return x if math.isfinite(x) else math.inf
    return (-feasible_share if math.isfinite(feasible_share) else 0.0, finite(relative_shortfall),
            finite(energy_per_bit_j))


def run_key(bits_per_gt: Sequence[float], demand_bits: Sequence[float],
            energy_per_bit_j: float) -> tuple[float, float, float]:
    """``feasibility_first_key`` of one run (or one candidate plan) from its ``[K]`` delivered bits and demands:
    C2 met (every b_k >= D_k), its relative shortfall, its energy per bit."""
    from .evaluate import relative_shortfall

    met = bool(np.all(np.asarray(bits_per_gt, dtype=float) >= np.asarray(demand_bits, dtype=float)))
    return feasibility_first_key(float(met), relative_shortfall(bits_per_gt, demand_bits), energy_per_bit_j)


# ---- provenance ---------------------------------------------------------------------------------------

CLEAN_COMMIT_LENGTH = 40
"""A clean ``git_commit`` is a bare 40-hex-digit hash (no ``-dirty``, not ``unknown``)."""


class ProvenanceError(InputError):
    """Records that do not come from one clean commit, where tables need that."""


def record_commits(df: pd.DataFrame) -> list[str]:
    """The distinct ``git_commit`` values of the records, sorted; ``unknown`` for a record without one."""
    if df.empty:
        return []
    if "git_commit" not in df:
        return ["unknown"]
    return sorted(df["git_commit"].fillna("unknown").astype(str).unique())


def is_clean_commit(commit: str) -> bool:
    """Whether ``commit`` names a clean tree's commit (a bare hash, not ``-dirty`` or ``unknown``)."""
    return len(commit) == CLEAN_COMMIT_LENGTH and all(c in "0123456789abcdef" for c in commit)


def short_commit(commit: str) -> str:
    """A commit as its first 12 hex digits, keeping a ``-dirty`` suffix."""
    return commit[:12] + ("-dirty" if commit.endswith("-dirty") else "") if commit != "unknown" else commit


def check_provenance(df: pd.DataFrame, source: str) -> str:
    """The one clean commit every record comes from; a one-line ``ProvenanceError`` naming ``source`` when the
    records come from several commits or from a ``-dirty`` or unknown one."""
    commits = record_commits(df)
    if len(commits) == 1 and is_clean_commit(commits[0]):
        return commits[0]
    shown = ", ".join(short_commit(c) for c in commits[:4]) + (", …" if len(commits) > 4 else "")
    what = "a tree with uncommitted changes or no git" if len(commits) == 1 else f"{len(commits)} commits"
    raise ProvenanceError(source, "git_commit", f"records come from {what} ({shown}); tables need one clean "
                          "commit: rerun `make results` from a clean tree, or pass --allow-dirty")


def prepare_regeneration(directory: str | Path, commit: str, allow_dirty: bool = False) -> None:
    """Before ``make results``: refuse (``SystemExit`` with one line) unless ``commit`` is clean or ``allow_dirty``;
    then delete the directory's records and traces unless they all come from ``commit``, so a regeneration at a
    new commit starts afresh and an interrupted one at the same commit resumes."""
    if not (is_clean_commit(commit) or allow_dirty):
        raise SystemExit(f"make results: the tree is not one clean commit ({short_commit(commit)}): commit first, "
                         "or make results ALLOW_DIRTY=1")
    store = ResultStore(directory)
    if record_commits(store.load()) in ([], [commit]):
        return
    for path in (store.parquet, store.previous):
        path.unlink(missing_ok=True)
    shutil.rmtree(store.pending, ignore_errors=True)
    shutil.rmtree(store.traces, ignore_errors=True)


# ---- aggregation --------------------------------------------------------------------------------------

POLICY_LABELS: dict[str, str] = {"trained_family": "trained on the family", "trained_instance":
                                 "trained on the instance", "library": "library policy"}
"""How the tables name a learned solver's ``solver_policy_source``."""
UNTRAINED_LABEL = "untrained"
UNKNOWN_POLICY_LABEL = "unknown"
NOT_LEARNED_LABEL = "not learned"
LEARNED_FAMILIES = ("marl",)
"""Solver families whose plans come from a learned policy (they must say where it came from)."""
_BRIEF_UPDATE_NOTE = re.compile(r"trained \d+ env-steps")
"""What older MARL records' notes say when the solver trained a network briefly at solve time (no policy fitted)."""


def _column(df: pd.DataFrame, name: str, default: float = math.nan) -> pd.Series:
    """Column ``name`` as floats, ``default`` where the records lack it (older records, failed jobs)."""
    if name not in df:
        return pd.Series(default, index=df.index, dtype=float)
    return pd.to_numeric(df[name], errors="coerce").astype(float)


def _shortfalls(df: pd.DataFrame) -> pd.Series:
    """Each record's relative shortfall: the recorded ``c2_relative_shortfall``, or for older records without it,
    computed from ``bits_per_gt`` and the demands of the shipped family of that name, only where the record's
    ``config_hash`` proves it was that scenario (NaN otherwise)."""
    short = _column(df, "c2_relative_shortfall")
    missing = short.isna() & (df["status"] == "ok")
    if not missing.any() or "bits_per_gt" not in df:
        return short
    from .evaluate import relative_shortfall

    scenarios: dict[tuple[str, int], Scenario] = {}
    for index, row in df[missing].iterrows():
        key = (str(row["family"]), int(row["instance"]))
        if key[0] not in family_names():
            continue
        if key not in scenarios:
            scenarios[key] = load_scenario(*key)
        sc = scenarios[key]
        if config_hash(sc, str(row["solver"]), str(row["budget"])) == row.get("config_hash"):
            short[index] = relative_shortfall(json.loads(row["bits_per_gt"]), sc.gts.demand_bits)
    return short


def run_metrics(df: pd.DataFrame) -> pd.DataFrame:
    """One row per record with the metrics the tables use, failed records included as what they delivered:
    C2-infeasible, relative shortfall 1, no energy per bit. Columns: family, solver, instance, seed, ok,
    c2_feasible, shortfall, epb_j, gap, bound_j, relaxed_epb_j, c2_satisfied, other_constraints_met (records in
    the old names read through ``upgrade_columns``), wall_time_s."""
    df = upgrade_columns(df)
    ok = (df["status"] == "ok").to_numpy()
    runs = df[["family", "solver", "instance", "seed"]].copy()
    runs["ok"] = ok
    runs["c2_feasible"] = np.where(ok, _column(df, "c2_feasible", 0.0).fillna(0.0), 0.0)
    runs["shortfall"] = np.where(ok, _shortfalls(df), 1.0)
    for name, column in (("epb_j", "energy_per_bit_j"), ("gap", "optimality_gap"), ("bound_j", "epb_lower_bound_j"),
                         ("relaxed_epb_j", "solver_relaxed_energy_per_bit_j"),
                         ("c2_satisfied", "c2_satisfied_fraction"),
                         ("other_constraints_met", "other_constraints_met")):
        runs[name] = np.where(ok, _column(df, name=column), math.nan)
    runs["wall_time_s"] = _column(df, "wall_time_s")
    return runs


def _mean_over_instances(runs: pd.DataFrame, column: str) -> np.ndarray:
    """``[I]`` per instance the mean over seeds of ``column``'s finite values (instances with none left out)."""
    finite = runs[np.isfinite(runs[column].to_numpy(dtype=float))]
    return finite.groupby("instance")[column].mean().to_numpy(dtype=float)


def _mean_ci(per_instance: np.ndarray) -> tuple[float, float, float]:
    low, high = bootstrap_ci(per_instance)
    return (float(per_instance.mean()) if len(per_instance) else math.nan), low, high


def _text_values(group: pd.DataFrame, column: str) -> list[str]:
    if column not in group:
        return []
    return sorted({str(v) for v in group[column] if isinstance(v, str) and v})


def _solver_family(group: pd.DataFrame, solver: str) -> str:
    recorded = _text_values(group, "solver_family")
    return recorded[0] if len(recorded) == 1 else ("mixed" if recorded else registered_family(solver))


def _policy(group: pd.DataFrame, solver_family: str) -> tuple[str, bool]:
    """The label of where a solver's policy came from, and whether it is known to be a trained policy."""
    sources = _text_values(group[group["status"] == "ok"], "solver_policy_source")
    if sources:
        return ", ".join(POLICY_LABELS.get(s, s) for s in sources), all(s in POLICY_LABELS for s in sources)
    if solver_family not in LEARNED_FAMILIES:
        return NOT_LEARNED_LABEL, True
    if any(_BRIEF_UPDATE_NOTE.search(n) for n in _text_values(group, "notes")):
        return UNTRAINED_LABEL, False
    return UNKNOWN_POLICY_LABEL, False


def aggregate(df: pd.DataFrame) -> pd.DataFrame:
    """Per (family, solver) one row, ranked within each family by ``feasibility_first_key`` (column ``rank``,
    1 = best; solvers without a successful run are unranked and last).

    Every mean is over instances of the mean over seeds, with a 95 % bootstrap CI over instances (seeds of one
    instance are not independent draws: deterministic solvers repeat themselves). Failed runs count as C2-infeasible
    with relative shortfall 1. Columns: ``feasible_share`` (share of C2-feasible runs), ``shortfall_mean`` (mean
    relative shortfall, ``relative_shortfall``), ``epb_feasible_mean_j`` (energy per bit over the C2-feasible runs)
    and ``epb_mean_j`` (over every run that delivered a bit), each with ``*_ci_low``/``*_ci_high``;
    ``gap_feasible_mean`` (energy per bit over the instance's certified lower bound, ``sagin_bench.bound``, over
    the feasible runs), ``bound_mean_j``, ``relaxed_epb_mean_j`` (the energy per bit of the local optimum a
    solver's relaxation reached, ``solver_relaxed_energy_per_bit_j``: neither a bound nor an achieved score),
    ``c2_satisfied_mean``, ``feasible_rate`` (share of runs with ``other_constraints_met``: no violation of C1,
    C3-C8; C2 is ``feasible_share``), ``wall_time_mean_s``; ``solver_family``
    (recorded, else the registered solver's), ``policy`` and ``policy_trained`` (``_policy``), ``commits``
    (``record_commits``), the first ``error`` of its failed runs, and counts ``runs``, ``failed``, ``no_bits``
    (successful runs that delivered no bit), ``instances``."""
    rows = []
    if df.empty:
        return pd.DataFrame(rows)
    runs = run_metrics(df)
    for (family, solver), group in df.groupby(["family", "solver"], sort=True):
        r = runs.loc[group.index]
        ok = r[r["ok"]]
        solver_family = _solver_family(group, str(solver))
        policy, trained = _policy(group, solver_family)
        share = _mean_ci(_mean_over_instances(r, "c2_feasible"))
        shortfall = _mean_ci(_mean_over_instances(r, "shortfall"))
        feasible_runs = ok[ok["c2_feasible"] == 1.0]
        epb_feasible = _mean_ci(_mean_over_instances(feasible_runs, "epb_j"))
        epb = _mean_ci(_mean_over_instances(ok, "epb_j"))
        errors = _text_values(group[group["status"] != "ok"], "error")
        info = _text_values(group, "information")

        def mean(column: str, runs_: pd.DataFrame = ok) -> float:
            values = _mean_over_instances(runs_, column)
            return float(values.mean()) if len(values) else math.nan

        rows.append({
            "family": family, "solver": solver, "solver_family": solver_family, "policy": policy,
            "policy_trained": trained, "information": info[0] if info else "",
            "runs": len(group), "failed": len(r) - len(ok), "no_bits": int((~np.isfinite(ok["epb_j"])).sum()),
            "instances": int(r["instance"].nunique()),
            "feasible_share": share[0], "feasible_ci_low": share[1], "feasible_ci_high": share[2],
            "shortfall_mean": shortfall[0], "shortfall_ci_low": shortfall[1], "shortfall_ci_high": shortfall[2],
            "epb_feasible_mean_j": epb_feasible[0], "epb_feasible_ci_low_j": epb_feasible[1],
            "epb_feasible_ci_high_j": epb_feasible[2],
            "epb_mean_j": epb[0], "epb_ci_low_j": epb[1], "epb_ci_high_j": epb[2],
            "gap_feasible_mean": mean("gap", feasible_runs), "bound_mean_j": mean("bound_j"),
            "relaxed_epb_mean_j": mean("relaxed_epb_j"), "c2_satisfied_mean": mean("c2_satisfied"),
            "feasible_rate": mean("other_constraints_met"), "wall_time_mean_s": float(r["wall_time_s"].mean()),
            "commits": ", ".join(short_commit(c) for c in record_commits(group)),
            "error": errors[0] if errors else "",
        })
    return rank(pd.DataFrame(rows))


def solver_key(row: Any) -> tuple[float, ...]:
    """``feasibility_first_key`` of an ``aggregate`` row (energy per bit over feasible runs, or over all runs when
    none is feasible), then the energy per bit over all runs."""
    epb = row.epb_feasible_mean_j if row.feasible_share > 0 else row.epb_mean_j
    epb_all = row.epb_mean_j if math.isfinite(row.epb_mean_j) else math.inf
    return (*feasibility_first_key(row.feasible_share, row.shortfall_mean, epb), epb_all)


def rank(agg: pd.DataFrame) -> pd.DataFrame:
    """``agg`` sorted by family, then best first by ``solver_key`` (ties by solver name), with ``rank`` 1, 2, …
    within each family; rows without a successful run (``failed == runs``) unranked (NaN) and last."""
    available = (agg["failed"] < agg["runs"]).to_numpy()
    keys = [(row.family, not available[i], *(solver_key(row) if available[i] else ()), row.solver)
            for i, row in enumerate(agg.itertuples())]
    order = sorted(range(len(agg)), key=lambda i: keys[i])
    out = agg.iloc[order].reset_index(drop=True)
    ranks = out[out["failed"] < out["runs"]].groupby("family").cumcount() + 1
    out.insert(1, "rank", ranks.reindex(out.index).astype(float))
    return out


# ---- command line -------------------------------------------------------------------------------------

@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sagin_bench.results export-csv DIR [--to FILE] [--overwrite]``: the records as CSV (default
    ``DIR/records.csv``), made on demand; ``records.parquet`` stays the source of truth.
    ``python -m sagin_bench.results compact DIR``: rewrite the table with ``compact_options``, values unchanged."""
    p = CommandParser(prog="python -m sagin_bench.results",
                       description="Export a records folder's table as CSV, or rewrite it compressed.")
    commands = p.add_subparsers(dest="command", required=True)
    export = commands.add_parser("export-csv", help="write DIR/records.parquet (and pending records) as CSV")
    export.add_argument("directory", type=Path, help="a records folder (sagin_bench.run --out)")
    export.add_argument("--to", type=Path, default=None, help="the CSV file (default DIR/records.csv)")
    export.add_argument("--overwrite", action="store_true", help="replace the CSV file if it exists")
    compact = commands.add_parser("compact", help="rewrite DIR/records.parquet compressed (values unchanged)")
    compact.add_argument("directory", type=Path, help="a records folder (sagin_bench.run --out)")
    args = p.parse_args(argv)
    if args.command == "compact":
        before, after = ResultStore(args.directory).compact()
        print(f"{args.directory / 'records.parquet'}: {before} -> {after} bytes, values unchanged")
        return 0
    target = args.to if args.to is not None else args.directory / "records.csv"
    rows = ResultStore(args.directory).export_csv(target, args.overwrite)
    print(f"{rows} records written to {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
