"""Dolan-Moré profiles on a three-solver toy table (hand-computed), and the normalised score."""

import numpy as np
import pytest

from sagin_bench.profiles import aggregate_scores, normalised_scores, performance_profile, performance_ratios
from sagin_bench.results import run_metrics
from tests.synthetic_records import frame, record


def test_profile_of_three_solvers() -> None:
    # energy per bit in µJ/bit, (f) = C2-feasible, (i) = not:
    #   instance 0: X 10 (f), Y 12 (f), Z 8 (i)             best 10: X 1, Y 1.2, Z inf
    #   instance 1: X 15 (f), Y 10 (f), Z 10.5 (f, seed 0) and 9 (i, seed 1)
    #                                                       best 10: X 1.5, Y 1, Z 1.05 and inf
    #   instance 2: X 5 (i), Y 6 (i), Z 7 (i)               no C2-feasible run: inf for all
    # rho over the 3 problems at tau = 1, 1.1, 1.3, 1.6, 2 (Z's seeds share instance 1: 1/2 of 1/3):
    #   X: 1/3, 1/3, 1/3, 2/3, 2/3    Y: 1/3, 1/3, 2/3, 2/3, 2/3    Z: 0, 1/6, 1/6, 1/6, 1/6
    def r(solver, instance, epb, feasible=True, seed=0):
        return record(solver, instance, seed, epb=epb * 1e-6, shortfall=0.0 if feasible else 0.1)
    rows = [r("X", 0, 10), r("Y", 0, 12), r("Z", 0, 8, False),
            r("X", 1, 15), r("Y", 1, 10), r("Z", 1, 10.5), r("Z", 1, 9, False, seed=1),
            r("X", 2, 5, False), r("Y", 2, 6, False), r("Z", 2, 7, False)]
    ratios = performance_ratios(run_metrics(frame(rows)))
    assert np.isinf(ratios["ratio"]).sum() == 5          # Z on 0, Z seed 1 on 1, all three on 2
    profile = performance_profile(ratios, np.array([1.0, 1.1, 1.3, 1.6, 2.0]))
    expected = {"X": [1 / 3, 1 / 3, 1 / 3, 2 / 3, 2 / 3], "Y": [1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3],
                "Z": [0, 1 / 6, 1 / 6, 1 / 6, 1 / 6]}
    assert list(profile.index) == ["X", "Y", "Z"]
    for solver, values in expected.items():
        assert profile.loc[solver].to_numpy() == pytest.approx(values), solver


def test_normalised_score_puts_the_bound_at_one_and_random_at_zero() -> None:
    # bound 10 µJ/bit (record's default), random 30 (not C2-feasible) on both instances.
    # instance 0: X 20 (f) -> (30 - 20) / (30 - 10) = 0.5; Y 25 (i) -> 0; Z 35 (f) -> max(0, -0.25) = 0
    # instance 1: X 15 (f) -> 0.75; Y 12 (f) -> 0.9; Z 10 (f) -> 1
    # aggregate: X 0.625, Y 0.45, Z 0.5, random 0
    def r(solver, instance, epb, feasible=True):
        return record(solver, instance, epb=epb * 1e-6, shortfall=0.0 if feasible else 0.1)
    rows = [r("random", i, 30, False) for i in (0, 1)]
    rows += [r("X", 0, 20), r("Y", 0, 25, False), r("Z", 0, 35), r("X", 1, 15), r("Y", 1, 12), r("Z", 1, 10)]
    scores = normalised_scores(run_metrics(frame(rows)))
    got = {(s.solver, s.instance): s.score for s in scores.itertuples()}
    assert got == pytest.approx({("X", 0): 0.5, ("Y", 0): 0.0, ("Z", 0): 0.0, ("random", 0): 0.0,
                                 ("X", 1): 0.75, ("Y", 1): 0.9, ("Z", 1): 1.0, ("random", 1): 0.0})
    agg = aggregate_scores(scores).set_index("solver")
    assert list(agg.index) == ["X", "Z", "Y", "random"]
    assert agg["score"].to_dict() == pytest.approx({"X": 0.625, "Z": 0.5, "Y": 0.45, "random": 0.0})
    assert agg.loc["X", "ci_low"] >= 0.5 and agg.loc["X", "ci_high"] <= 0.75 and agg.loc["X", "problems"] == 2
