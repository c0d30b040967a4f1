"""Paired comparisons of two solvers on the instances both ran: per-instance differences, a paired bootstrap interval
and a Wilcoxon signed-rank test on them, and the verdict they allow.

Seeds of one instance are not independent draws (deterministic solvers repeat themselves), so every comparison is on
per-instance means over seeds first (``per_instance``). The criteria follow the ranking rule
(``sagin_bench.results.feasibility_first_key``), in its order:

1. ``c2_feasible_share``: the share of the instance's runs that are C2-feasible, A − B, on every shared instance;
2. ``relative_shortfall``: the mean relative shortfall, A − B, on every shared instance (a failed run counts as 1);
3. ``energy_per_bit``: A's energy per bit over B's, minus 1 (a relative difference), on the shared instances where
   both have a C2-feasible run (each side's mean over its C2-feasible runs of that instance).

A difference is *significant* when its paired 95 % bootstrap interval of the mean excludes 0 **and** the two-sided
Wilcoxon signed-rank test (``scipy.stats.wilcoxon``, zero differences dropped) gives p < 0.05. The verdict is decided
by the first criterion whose difference is significant; when none is, there is no significant difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from .results import bootstrap_ci, feasibility_first_key

ALPHA = 0.05
"""The Wilcoxon test's level (two-sided); the bootstrap interval is the matching 95 %."""
CRITERIA: tuple[str, ...] = ("c2_feasible_share", "relative_shortfall", "energy_per_bit")
"""The paired criteria, in the ranking rule's order."""
HIGHER_IS_BETTER: dict[str, bool] = {"c2_feasible_share": True, "relative_shortfall": False, "energy_per_bit": False}


def per_instance(runs: pd.DataFrame) -> pd.DataFrame:
    """Per-instance means over seeds of ``sagin_bench.results.run_metrics`` rows.

    One row per (family, solver, instance) with ``c2_feasible_share`` (share of the instance's runs that are
    C2-feasible), ``shortfall`` (mean relative shortfall, failed runs as 1), ``epb_feasible_j`` (mean energy per bit
    of its C2-feasible runs, J/bit, NaN when none is) and ``epb_j`` (mean over its runs that delivered a bit)."""
    frame = runs.assign(epb_feasible_j=runs["epb_j"].where(runs["c2_feasible"] == 1.0))
    grouped = frame.groupby(["family", "solver", "instance"], sort=True)
    return pd.DataFrame({"c2_feasible_share": grouped["c2_feasible"].mean(), "shortfall": grouped["shortfall"].mean(),
                         "epb_feasible_j": grouped["epb_feasible_j"].mean(),
                         "epb_j": grouped["epb_j"].mean()}).reset_index()


@dataclass(frozen=True)
class PairedDifference:
    """One criterion's per-instance differences of A against B: their mean with a paired bootstrap CI, the Wilcoxon
    signed-rank p-value, and on how many instances A is better, equal, worse."""

    criterion: str
    """One of ``CRITERIA``."""
    n: int
    """Instances compared."""
    mean: float
    """Mean of the per-instance differences (share and shortfall: A − B; energy per bit: A / B − 1); NaN when n = 0."""
    ci_low: float
    ci_high: float
    p_value: float
    """Two-sided Wilcoxon signed-rank p (zero differences dropped; 1 when every difference is 0; NaN when n = 0)."""
    better: int
    equal: int
    worse: int

    @property
    def significant(self) -> bool:
        """Whether the 95 % interval excludes 0 and the Wilcoxon test rejects at ``ALPHA``."""
        interval = math.isfinite(self.ci_low) and math.isfinite(self.ci_high) and (self.ci_low > 0 or self.ci_high < 0)
        return interval and self.p_value < ALPHA

    @property
    def favours_a(self) -> bool:
        """Whether the mean difference is in A's favour (meaningful when ``significant``)."""
        return (self.mean > 0) == HIGHER_IS_BETTER[self.criterion]


def paired_difference(criterion: str, a: np.ndarray, b: np.ndarray, seed: int = 0) -> PairedDifference:
    """The ``criterion``'s paired difference of ``[n]`` per-instance values ``a`` against ``b`` (aligned by
    instance; energy per bit in J/bit, compared as the relative difference a / b − 1)."""
    if criterion not in HIGHER_IS_BETTER:
        raise ValueError(f"criterion must be one of {CRITERIA}, not {criterion!r}")
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"a and b must be aligned 1-D arrays, got shapes {a.shape} and {b.shape}")
    d = a / b - 1 if criterion == "energy_per_bit" else a - b
    sign = 1.0 if HIGHER_IS_BETTER[criterion] else -1.0
    n = len(d)
    if n == 0:
        return PairedDifference(criterion, 0, math.nan, math.nan, math.nan, math.nan, 0, 0, 0)
    low, high = bootstrap_ci(d, seed=seed)
    p = 1.0 if np.all(d == 0) else float(stats.wilcoxon(d, zero_method="wilcox").pvalue)
    return PairedDifference(criterion, n, float(d.mean()), low, high, p, better=int((sign * d > 0).sum()),
                            equal=int((d == 0).sum()), worse=int((sign * d < 0).sum()))


@dataclass(frozen=True)
class Comparison:
    """Solver A against solver B on one family: each criterion's ``PairedDifference`` and the per-instance counts by
    the ranking rule (on each instance's means over seeds)."""

    a: str
    b: str
    differences: tuple[PairedDifference, ...]
    """In ``CRITERIA`` order."""
    instances: int
    """Instances both ran."""
    better: int
    """Instances on which A ranks above B by ``feasibility_first_key`` (its per-instance means); likewise below."""
    equal: int
    worse: int

    @property
    def deciding(self) -> PairedDifference | None:
        """The first significant difference, or None (no significant difference)."""
        return next((d for d in self.differences if d.significant), None)

    @property
    def winner(self) -> str | None:
        """The solver the deciding difference favours, or None."""
        d = self.deciding
        return None if d is None else (self.a if d.favours_a else self.b)


def _instance_key(row: pd.Series) -> tuple[float, float, float]:
    share = float(row["c2_feasible_share"])
    epb = row["epb_feasible_j"] if share > 0 else row["epb_j"]
    return feasibility_first_key(share, float(row["shortfall"]), float(epb))


def compare(table: pd.DataFrame, a: str, b: str) -> Comparison:
    """Solver ``a`` against ``b`` on the instances both ran, from one family's ``per_instance`` rows."""
    left = table[table["solver"] == a].set_index("instance")
    right = table[table["solver"] == b].set_index("instance")
    shared = left.index.intersection(right.index).sort_values()
    left, right = left.loc[shared], right.loc[shared]
    both = (left["epb_feasible_j"].notna() & right["epb_feasible_j"].notna()).to_numpy()
    differences = (
        paired_difference("c2_feasible_share", left["c2_feasible_share"].to_numpy(),
                          right["c2_feasible_share"].to_numpy()),
        paired_difference("relative_shortfall", left["shortfall"].to_numpy(), right["shortfall"].to_numpy()),
        paired_difference("energy_per_bit", left["epb_feasible_j"].to_numpy()[both],
                          right["epb_feasible_j"].to_numpy()[both]))
    keys = [(_instance_key(left.loc[i]), _instance_key(right.loc[i])) for i in shared]
    return Comparison(a, b, differences, len(shared), better=sum(x < y for x, y in keys),
                      equal=sum(x == y for x, y in keys), worse=sum(x > y for x, y in keys))
