"""Each record's job time as if the job had run alone (issue 34).

A sweep shares work between jobs: ``sca_oracle`` reads the SCA stage that ``nlp_oracle`` computed on the same
instance, so its wall time leaves that stage out. An oracle records ``solver_alone_s``: its solve's wall time
plus the compute time of a stage it read from the cache. A record without it (older commits, other solvers)
is timed by its wall time.
"""

from __future__ import annotations

import math

import pandas as pd

ALONE_COLUMN = "solver_alone_s"
"""The record column with a solve's time alone, seconds (the solver's ``extra["alone_s"]``)."""


def _numbers(df: pd.DataFrame, column: str) -> pd.Series:
    """``df[column]`` as floats, NaN where missing or not a number (and all NaN without the column)."""
    if column not in df:
        return pd.Series(math.nan, index=df.index, dtype=float)
    return pd.to_numeric(df[column], errors="coerce").astype(float)


def has_alone_time(df: pd.DataFrame) -> pd.Series:
    """Per record whether it carries a finite ``solver_alone_s`` and ``solver_wall_time_s`` (bool Series)."""
    alone, own = _numbers(df, ALONE_COLUMN), _numbers(df, "solver_wall_time_s")
    return alone.notna() & own.notna()


def job_alone_s(df: pd.DataFrame) -> pd.Series:
    """Per record the job's time alone, seconds: ``wall_time_s`` plus the shared work its solve read instead of
    computing (``solver_alone_s - solver_wall_time_s``, at least 0) where the record has both, else ``wall_time_s``."""
    wall = _numbers(df, "wall_time_s")
    shared = (_numbers(df, ALONE_COLUMN) - _numbers(df, "solver_wall_time_s")).clip(lower=0.0)
    return wall + shared.where(has_alone_time(df), 0.0)
