"""The report's input columns (issue 26, item 4): whatever a records table holds in them, ``sagin_bench.report``
gives a one-line error naming the file and the column (exit 2) or tables computed from consistent records; never a
traceback, never a winner ranked from a stale or non-finite column."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sagin_bench.report import main as report_main
from sagin_bench.results import RecordsError, ResultStore
from tests.synthetic_records import failed, record

MUTABLE = ("instance", "seed", "energy_j", "bits_total", "energy_per_bit_j", "optimality_gap", "epb_lower_bound_j",
           "c2_satisfied_fraction", "wall_time_s", "status", "c2_feasible")


def _row(solver: str, instance: int, energy_j: float, bits: float) -> dict:
    epb = energy_j / bits
    return record(solver, instance, epb=epb, energy_j=energy_j, bits_total=bits, undefined_metrics="")


def _table() -> pd.DataFrame:
    rows = [_row("tour", i, 40.0 + i, 1e6) for i in (0, 1)] + [_row("hover", i, 30.0, 1e6) for i in (0, 1)]
    return pd.DataFrame(rows + [failed("random", 0)])


def _report(tmp_path: Path, df: pd.DataFrame, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    results = tmp_path / "r"
    shutil.rmtree(results, ignore_errors=True)
    results.mkdir()
    df.to_parquet(results / "records.parquet", index=False)
    rc = report_main(["--results", str(results), "--docs", str(tmp_path / "d"), "--no-plots", "--allow-dirty"])
    return rc, capsys.readouterr().err.strip()


def _consistent(df: pd.DataFrame) -> bool:
    """Every ok record's energy, bits, energy per bit and gap agree with one another, restated from the model
    (M18: energy per bit = energy / bits; the gap is energy per bit over the bound)."""
    ok = df[df["status"] == "ok"]
    for r in ok.itertuples():
        values = [r.energy_j, r.bits_total, r.energy_per_bit_j, r.optimality_gap, r.epb_lower_bound_j]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            return False
        if r.bits_total <= 0 or r.energy_j < 0 or r.epb_lower_bound_j <= 0:
            return False
        if not (math.isclose(r.energy_per_bit_j, r.energy_j / r.bits_total, rel_tol=1e-9)
                and math.isclose(r.optimality_gap, r.energy_per_bit_j / r.epb_lower_bound_j, rel_tol=1e-9)):
            return False
    return True


hostile = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                    st.text(max_size=8), st.sampled_from(["nan", "inf", "1e400", "", "ok", "failed", "3"]),
                    st.booleans(), st.none())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(column=st.sampled_from(MUTABLE), value=hostile, row=st.integers(0, 4), whole=st.booleans())
def test_any_value_in_any_input_column_is_refused_in_one_line_or_consistent(tmp_path, capsys, column, value, row,
                                                                             whole) -> None:
    df = _table()
    if whole:
        df[column] = [value] * len(df)
    else:
        df[column] = df[column].astype(object)
        df.at[row, column] = value
    try:
        df.to_parquet(tmp_path / "probe.parquet", index=False)
    except Exception:  # noqa: BLE001 - a table pyarrow cannot hold mixed: store the column as text instead
        df[column] = df[column].astype(str)
    rc, err = _report(tmp_path, df, capsys)
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert "\n" not in err and err.startswith("error: ") and "records.parquet" in err, err
    else:
        loaded = pd.read_parquet(tmp_path / "r" / "records.parquet")
        assert _consistent(loaded), (column, value, row, whole)
        assert pd.api.types.is_integer_dtype(loaded["instance"]) and pd.api.types.is_integer_dtype(loaded["seed"])


@pytest.mark.parametrize(("edit", "column"), [
    (lambda df: df.assign(instance=df["instance"].astype(str)), "instance"),
    (lambda df: df.assign(energy_j=np.where(df.index == 0, math.nan, df["energy_j"])), "energy_j"),
    (lambda df: df.assign(energy_j=np.where(df.index == 0, math.inf, df["energy_j"])), "energy_j"),
    (lambda df: df.assign(energy_per_bit_j=np.where(df.index == 2, math.nan, df["energy_per_bit_j"])),
     "energy_per_bit_j"),
    (lambda df: df.assign(optimality_gap=df["optimality_gap"] * 0.5), "optimality_gap"),   # a stale gap
    (lambda df: df.assign(status=df["status"].replace("failed", "crashed")), "status"),
])
def test_the_issues_records_are_refused_naming_the_column(edit, column: str, tmp_path, capsys) -> None:
    rc, err = _report(tmp_path, edit(_table()), capsys)
    assert rc == 2 and "\n" not in err and f"records.parquet: {column}: " in err, err


def test_consistent_records_give_the_tables(tmp_path, capsys) -> None:
    rc, err = _report(tmp_path, _table(), capsys)
    assert rc == 0, err
    assert "`hover`" in (tmp_path / "d" / "f.md").read_text()


def test_records_parquet_that_is_a_folder_or_a_link_is_not_a_records_table(tmp_path) -> None:
    (tmp_path / "a" / "records.parquet").mkdir(parents=True)
    with pytest.raises(RecordsError, match=r"records.parquet: <file>: not a records table \(not a regular file"):
        ResultStore(tmp_path / "a").load()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "records.parquet").symlink_to(tmp_path / "missing")
    with pytest.raises(RecordsError, match=r"records.parquet: <file>: not a records table"):
        ResultStore(tmp_path / "b").load()
