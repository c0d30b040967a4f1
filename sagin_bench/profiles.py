"""Performance profiles (Dolan & Moré 2002) of energy per bit, and a normalised score comparable across families.

A *problem* is one (family, instance). On each problem the best plan is the lowest energy per bit of any C2-feasible
run of any solver; a run's performance ratio is its energy per bit over that best, and infinite when the run is not
C2-feasible (or failed, or delivered no bit, or no solver met every demand on that problem). A solver's profile
rho(tau) is the share of problems on which its runs are within tau x the best, **per run**: each problem weighs the
same and contributes the share of its seeds' runs within tau (a deterministic solver's one run per problem counts 0
or 1). rho(1) is the share of problems on which the solver found the best plan; rho(tau) for large tau tends to its
C2-feasible share.

The normalised score of a run puts the certified lower bound at 1 and the reference solver (``random``) at 0:
``max(0, (E_ref − E) / (E_ref − B))`` for a C2-feasible run with energy per bit E, where B is the problem's certified
lower bound and E_ref the reference's mean energy per bit over its runs on that problem; 0 for a run that is not
C2-feasible (or failed). It lies in [0, 1]: the share of the way from the reference to the bound that a C2-feasible
plan covers. Problems without a reference run, or where E_ref <= B, have no score. A solver's aggregate is the mean
over problems of its per-problem mean over seeds, with a 95 % bootstrap interval over problems.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .results import bootstrap_ci

TAUS: np.ndarray = np.round(np.linspace(1.0, 2.0, 101), 6)
"""The tau grid of the profiles: 1 to 2 in steps of 0.01."""
REFERENCE = "random"
"""The solver the normalised score puts at 0."""
PROBLEM = ["family", "instance"]


def performance_ratios(runs: pd.DataFrame) -> pd.DataFrame:
    """Per run (``sagin_bench.results.run_metrics`` rows: family, instance, solver, seed, c2_feasible, epb_j) its
    ``ratio``: energy per bit over the problem's best C2-feasible energy per bit, ``inf`` when the run is not
    C2-feasible or the problem has no C2-feasible run."""
    feasible = (runs["c2_feasible"] == 1.0) & np.isfinite(runs["epb_j"].to_numpy(dtype=float))
    epb = runs["epb_j"].where(feasible)
    best = epb.groupby([runs[c] for c in PROBLEM]).transform("min")
    ratio = (epb / best).where(feasible, math.inf).fillna(math.inf)
    return runs[[*PROBLEM, "solver", "seed"]].assign(ratio=ratio.to_numpy(dtype=float))


def performance_profile(ratios: pd.DataFrame, taus: np.ndarray = TAUS) -> pd.DataFrame:
    """``[solvers, taus]``: per solver (index) and tau (columns) the share of the problems in ``ratios`` on which its
    runs are within tau of the best, each problem weighing the same (its seeds share it); a problem the solver did
    not run counts as not within."""
    problems = ratios[PROBLEM].drop_duplicates()
    within = ratios["ratio"].to_numpy()[:, None] <= np.asarray(taus)[None, :]
    per_run = pd.DataFrame(within.astype(float), columns=list(taus))
    per_run[["solver", *PROBLEM]] = ratios[["solver", *PROBLEM]].to_numpy()
    per_problem = per_run.groupby(["solver", *PROBLEM], sort=True).mean()
    return (per_problem.groupby(level="solver").sum() / len(problems)).rename_axis(columns="tau")


def profile_area(profile: pd.DataFrame) -> pd.Series:
    """Per solver the mean of its profile over the tau grid (1 would be the best plan on every problem)."""
    return profile.mean(axis=1)


def normalised_scores(runs: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """Per (family, instance, solver) the mean over seeds of the runs' normalised scores (module docstring), from
    ``run_metrics`` rows (which carry ``bound_j``, the certified lower bound); problems without a score left out."""
    ref = runs[runs["solver"] == reference].groupby(PROBLEM)["epb_j"].mean().rename("ref_j")
    bound = runs.groupby(PROBLEM)["bound_j"].first().rename("bound_j_problem")
    frame = runs.join(ref, on=PROBLEM).join(bound, on=PROBLEM)
    span = frame["ref_j"] - frame["bound_j_problem"]
    scored = np.isfinite(span.to_numpy(dtype=float)) & (span.to_numpy(dtype=float) > 0)
    feasible = (frame["c2_feasible"] == 1.0) & np.isfinite(frame["epb_j"].to_numpy(dtype=float))
    raw = ((frame["ref_j"] - frame["epb_j"]) / span).clip(lower=0.0)
    frame = frame.assign(score=raw.where(feasible, 0.0))[scored]
    return frame.groupby([*PROBLEM, "solver"], sort=True)["score"].mean().reset_index()


def aggregate_scores(scores: pd.DataFrame) -> pd.DataFrame:
    """Per solver (``normalised_scores`` rows pooled over families): ``score`` (mean over problems), ``ci_low``,
    ``ci_high`` (95 % bootstrap over problems), ``problems`` and ``families`` counted, best first."""
    rows = []
    for solver, group in scores.groupby("solver", sort=True):
        values = group["score"].to_numpy(dtype=float)
        low, high = bootstrap_ci(values)
        rows.append({"solver": solver, "score": float(values.mean()), "ci_low": low, "ci_high": high,
                     "problems": len(values), "families": int(group["family"].nunique())})
    out = pd.DataFrame(rows, columns=["solver", "score", "ci_low", "ci_high", "problems", "families"])
    return out.sort_values(["score", "solver"], ascending=[False, True], kind="stable").reset_index(drop=True)
