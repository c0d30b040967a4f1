"""Statistics of the records: bootstrap intervals and the per-(family, solver) aggregation."""

import math

import numpy as np
import pandas as pd
import pytest

from sagin_bench.results import aggregate, bootstrap_ci


def test_bootstrap_ci_brackets_the_mean_and_shrinks_with_n() -> None:
    rng = np.random.default_rng(0)
    small, large = rng.normal(10, 2, 8), rng.normal(10, 2, 200)
    lo_s, hi_s = bootstrap_ci(small)
    lo_l, hi_l = bootstrap_ci(large)
    assert lo_s < small.mean() < hi_s and lo_l < large.mean() < hi_l
    assert (hi_l - lo_l) < (hi_s - lo_s)
    # a normal sample of 200: the interval is about mean +- 1.96 * s / sqrt(n)
    assert hi_l - lo_l == pytest.approx(2 * 1.96 * large.std(ddof=1) / math.sqrt(200), rel=0.15)
    assert bootstrap_ci(small) == bootstrap_ci(small)          # seeded


def test_bootstrap_ci_edge_cases() -> None:
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([3.0])))
    assert bootstrap_ci(np.array([2.0, 2.0, 2.0])) == (2.0, 2.0)
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([1.0, math.nan, 2.0])))


def _records(rows):
    base = {"family": "f", "budget": "quick", "information": "centralised", "status": "ok", "wall_time_s": 1.0,
            "energy_per_useful_bit_j": 1.0, "c2_satisfied_fraction": 0.5, "c2_feasible": False, "feasible": True}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_aggregate_averages_seeds_within_an_instance() -> None:
    # instance 0: seeds give 1 and 3 (mean 2); instance 1: 4; so the mean over instances is 3, not 8/3
    df = _records([{"solver": "s", "instance": 0, "seed": 0, "energy_per_bit_j": 1.0},
                   {"solver": "s", "instance": 0, "seed": 1, "energy_per_bit_j": 3.0},
                   {"solver": "s", "instance": 1, "seed": 0, "energy_per_bit_j": 4.0}])
    row = aggregate(df).iloc[0]
    assert row["epb_mean_j"] == 3.0 and row["instances"] == 2 and row["runs"] == 3


def test_aggregate_counts_failures_and_runs_without_bits() -> None:
    df = _records([{"solver": "s", "instance": 0, "seed": 0, "energy_per_bit_j": 1.0},
                   {"solver": "s", "instance": 1, "seed": 0, "energy_per_bit_j": math.nan},
                   {"solver": "s", "instance": 2, "seed": 0, "energy_per_bit_j": math.nan, "status": "failed"}])
    row = aggregate(df).iloc[0]
    assert (row["runs"], row["failed"], row["no_bits"], row["instances"]) == (3, 1, 1, 1)
    assert row["epb_mean_j"] == 1.0 and math.isnan(row["epb_ci_low_j"])
