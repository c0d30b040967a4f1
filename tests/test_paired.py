"""Paired comparisons on hand-computed examples: per-instance means over seeds first, the relative energy difference
on instances where both are C2-feasible, the bootstrap interval and the Wilcoxon test both required for a win."""

import math

import pytest

from sagin_bench.paired import compare, paired_difference, per_instance
from sagin_bench.results import run_metrics
from tests.synthetic_records import frame, record


def _table(rows: list[dict]):
    return per_instance(run_metrics(frame(rows)))


def test_a_small_consistent_margin_on_five_instances_is_not_significant() -> None:
    # B: 10 µJ/bit on instances 0-4 (one seed). A, two seeds each, means over seeds first:
    #   i0 (10.5 + 11.5)/2 = 11, i1 12, i2 13, i3 14, i4 (9 + 10)/2 = 9.5
    # relative differences A/B - 1: +0.10, +0.20, +0.30, +0.40, -0.05; mean 0.95 / 5 = 0.19.
    # Wilcoxon: ranks of |d| 0.05 -> 1 (negative), 0.1 -> 2, 0.2 -> 3, 0.3 -> 4, 0.4 -> 5, so W- = 1; exact two-sided
    # p = 2 * #{subsets of {1..5} with rank sum <= 1} / 2^5 = 2 * 2 / 32 = 0.125 (>= 0.05: no win).
    # The bootstrap: a resample mean is <= 0 only with four or five draws of -0.05 (probability ~0.7 % < 2.5 %), so
    # the 95 % interval excludes 0 by itself; the Wilcoxon test still says no.
    a_seeds = {0: (10.5, 11.5), 1: (12, 12), 2: (13, 13), 3: (14, 14), 4: (9, 10)}
    rows = [record("B", i, epb=10e-6) for i in range(5)]
    rows += [record("A", i, s, epb=e * 1e-6) for i, pair in a_seeds.items() for s, e in enumerate(pair)]
    c = compare(_table(rows), "A", "B")
    share, shortfall, energy = c.differences
    assert c.instances == 5 and energy.n == 5
    assert energy.mean == pytest.approx(0.19)
    assert energy.p_value == pytest.approx(0.125)
    assert energy.ci_low > 0 and energy.ci_high <= 0.4
    assert (energy.better, energy.equal, energy.worse) == (1, 0, 4)
    assert not energy.significant
    assert share.mean == 0 and share.p_value == 1 and not share.significant and not shortfall.significant
    assert c.deciding is None and c.winner is None
    assert (c.better, c.equal, c.worse) == (1, 0, 4)          # by the ranking rule on the per-instance means


def test_six_consistent_differences_win_and_feasibility_decides_first() -> None:
    # Six instances, A 10 % above B on each: W- = 0, exact two-sided p = 2 / 2^6 = 0.03125 < 0.05, and every
    # resample mean is 0.1 (interval [0.1, 0.1]): significant, B wins on energy.
    d = paired_difference("energy_per_bit", [11e-6] * 6, [10e-6] * 6)
    assert d.mean == pytest.approx(0.1) and d.p_value == pytest.approx(0.03125)
    assert d.significant and not d.favours_a
    # C: C2-feasible on all six instances at 50 µJ/bit; D falls short (relative shortfall 0.2) at 1 µJ/bit.
    # Share differences 1 on each instance: interval [1, 1], p = 0.03125: C wins on feasibility, whatever the energy;
    # the energy criterion has no instance where both are C2-feasible.
    rows = [record("C", i, epb=50e-6) for i in range(6)] + [record("D", i, epb=1e-6, shortfall=0.2) for i in range(6)]
    c = compare(_table(rows), "C", "D")
    share, shortfall, energy = c.differences
    assert (share.mean, share.ci_low, share.ci_high) == (1, 1, 1) and share.p_value == pytest.approx(0.03125)
    assert shortfall.mean == pytest.approx(-0.2) and shortfall.favours_a
    assert energy.n == 0 and math.isnan(energy.mean) and not energy.significant
    assert c.deciding is share and c.winner == "C" and (c.better, c.worse) == (6, 0)
    assert compare(_table(rows), "D", "C").winner == "C"


def test_only_shared_instances_are_paired() -> None:
    rows = [record("A", i, epb=10e-6) for i in range(4)] + [record("B", i, epb=12e-6) for i in (2, 3, 4)]
    c = compare(_table(rows), "A", "B")
    assert c.instances == 2 and all(d.n == 2 for d in c.differences)
    with pytest.raises(ValueError, match="criterion"):
        paired_difference("speed", [1.0], [1.0])
