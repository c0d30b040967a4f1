"""Hand-made result records for the tests of aggregation, ranking, provenance and the report (no solver runs)."""

from __future__ import annotations

import json
import math
from typing import Any

import pandas as pd

CLEAN = "0123456789abcdef0123456789abcdef01234567"
"""A clean commit hash (40 hex digits)."""


def record(solver: str, instance: int = 0, seed: int = 0, *, epb: float = 2e-5, shortfall: float = 0.0,
           **columns: Any) -> dict[str, Any]:
    """One successful record of family ``f``: energy per bit ``epb`` (J/bit), relative shortfall ``shortfall``
    (C2-feasible when 0), bound 1e-5 J/bit; ``columns`` override or add columns."""
    return {"family": "f", "instance": instance, "solver": solver, "seed": seed, "budget": "quick",
            "config_hash": "h", "git_commit": CLEAN, "information": "centralised", "solver_family": "heuristic",
            "status": "ok", "error": "", "epb_lower_bound_j": 1e-5,
            "optimality_gap": epb / 1e-5 if math.isfinite(epb) else math.nan, "wall_time_s": 1.0,
            "notes": "", "energy_per_bit_j": epb, "bits_per_gt": json.dumps([1.0, 1.0]),
            "c2_satisfied_fraction": 1.0 if shortfall == 0 else 0.5, "c2_feasible": shortfall == 0,
            "c2_relative_shortfall": shortfall, "feasible": True, **columns}


def failed(solver: str, instance: int = 0, seed: int = 0, error: str = "RuntimeError: boom",
           **columns: Any) -> dict[str, Any]:
    """A failed record as the runner writes it (no metric columns)."""
    return {"family": "f", "instance": instance, "solver": solver, "seed": seed, "budget": "quick",
            "config_hash": "h", "git_commit": CLEAN, "information": "", "status": "failed", "error": error,
            "wall_time_s": 0.5, **columns}


def frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Records as the store loads them."""
    return pd.DataFrame(rows)
