"""The timing page's time alone: a job that read a cached SCA stage counts the stage's compute time (synthetic
records, no solver runs)."""

from __future__ import annotations

import math

from sagin_bench.report import timing_page
from sagin_bench.results import aggregate
from sagin_bench.scaling_report import solve_seconds
from sagin_bench.timing import has_alone_time, job_alone_s
from tests.synthetic_records import frame, record

ORACLE = {"solver_family": "model-based"}


def _records():
    return frame([
        # nlp_oracle computed the stage (20 s of its 30 s): alone = wall
        record("nlp_oracle", 0, wall_time_s=31.0, solver_wall_time_s=30.0, solver_alone_s=30.0, **ORACLE),
        # sca_oracle read it from the cache: 0.5 s of its own, 20.5 s alone
        record("sca_oracle", 0, wall_time_s=1.0, solver_wall_time_s=0.5, solver_alone_s=20.5, **ORACLE),
        # an older sca_oracle record, without the column: its wall time, marked
        record("sca_oracle", 1, wall_time_s=2.0, solver_wall_time_s=1.5, **ORACLE),
        record("nlp_oracle", 1, wall_time_s=40.0, solver_wall_time_s=39.0, solver_alone_s=39.0, **ORACLE),
        record("tour", 0, wall_time_s=3.0), record("tour", 1, wall_time_s=5.0),
    ])


def test_job_alone_adds_the_cached_stage_and_falls_back_to_wall_time() -> None:
    df = _records()
    assert list(has_alone_time(df)) == [True, True, False, True, False, False]
    assert list(job_alone_s(df)) == [31.0, 21.0, 2.0, 40.0, 3.0, 5.0]
    assert math.isnan(job_alone_s(df.assign(wall_time_s=math.nan)).iloc[0])


def test_timing_page_shows_alone_beside_wall_and_marks_old_records() -> None:
    df = _records()
    agg = aggregate(df)
    agg = agg.assign(yours=False, label=agg["solver"])
    page = timing_page(agg, df, "HEADER", "COMMITS")
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in page.splitlines()
            if line.startswith("| `")}
    assert rows["`sca_oracle`"] == "11.50 (1.50 wall) *"      # (21 + 2) / 2 alone, (1 + 2) / 2 wall
    assert rows["`nlp_oracle`"] == "35.50"                      # alone = wall: no bracket
    assert rows["`tour`"] == "4.00"                             # a heuristic shares nothing: not marked
    assert list(rows) == ["`nlp_oracle`", "`sca_oracle`", "`tour`"]   # the slowest first
    assert "(older commits): 1 oracle record." in page and "in brackets, leaves the stage out" in page
    full = df[df["solver_alone_s"].notna() | (df["solver"] == "tour")]
    assert "older commits" not in timing_page(agg, full, "HEADER", "COMMITS")
    tour = df[df["solver"] == "tour"]                            # shares no stage: alone = wall
    same = timing_page(aggregate(tour).assign(yours=False, label=lambda a: a["solver"]), tour, "HEADER", "COMMITS")
    assert "wall)" not in same and "in brackets" not in same    # no bracket: no sentence explaining one


def test_scaling_cost_reads_the_time_alone_where_there_is_no_anytime_curve() -> None:
    df = _records()
    seconds = solve_seconds(df)
    assert list(seconds) == [30.0, 20.5, 1.5, 39.0, 3.0, 5.0]   # tour: no solver time recorded, its wall_time_s
