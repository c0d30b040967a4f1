"""Choosing on validation instances: which learned solver and which heuristic stand for their solver family.

The tables compare the top solver of each solver family (``sagin_bench.report.leaders``). Picking that top solver on
the instances the tables score would let the choice ride on the test set's noise, so where validation records are
given (``make validation``: the learned solvers and the heuristics on validation instances 100-119,
``sagin_bench.scenario.splits``) each family's representative of a solver family is the one ranked first **on
validation**, by the tables' rule (``sagin_bench.results.aggregate``: C2-feasible share, then mean relative shortfall,
then energy per bit), among the solvers with a known trained policy (or not learned) that also ran on test. The
oracles are not run on validation: the model-based representative stays the test table's first-ranked
(``nlp_oracle`` starts from ``sca_oracle``'s answer and keeps it when IPOPT does not improve it).
"""

from __future__ import annotations

import pandas as pd

from .errors import InputError
from .results import aggregate, check_provenance, record_commits, short_commit
from .scenario.splits import split_of

CHOSEN_ON_VALIDATION = "validation"
"""``agg["chosen_on"]`` of a row chosen on validation; ``""`` otherwise."""


def check_validation_records(validation: pd.DataFrame, committed: pd.DataFrame, source: str,
                             allow_dirty: bool) -> None:
    """Refuse (``InputError`` naming ``source``) validation records with an instance outside the validation set,
    or, unless ``allow_dirty``, of several or a ``-dirty`` commit or of another commit than ``committed``."""
    bad = validation[[split_of(int(i)) != "validation" for i in validation["instance"]]]
    if not bad.empty:
        r = bad.iloc[0]
        raise InputError(source, "instance", f"{r['family']} instance {r['instance']} is not a validation instance "
                         "(100-199): choices are made on validation instances only")
    if allow_dirty:
        return
    check_provenance(validation, source)
    mine, theirs = record_commits(validation), record_commits(committed)
    if mine != theirs:
        raise InputError(source, "git_commit", f"validation records of {', '.join(map(short_commit, mine))}, the "
                         f"tables' of {', '.join(map(short_commit, theirs))}: rerun make validation at the tables' "
                         "commit (or --allow-dirty)")


def validation_choices(validation: pd.DataFrame, test_agg: pd.DataFrame) -> pd.DataFrame:
    """Per (family, solver family) of ``validation``'s records, the solver ranked first on them among those eligible
    for the leaderboard (known trained policy or not learned) that are ranked in ``test_agg`` too (an
    ``aggregate`` of the test records). Columns ``family``, ``solver_family``, ``solver``, ``instances`` (the
    validation instances it ran)."""
    columns = ["family", "solver_family", "solver", "instances"]
    if validation.empty:
        return pd.DataFrame(columns=columns)
    ranked = test_agg[test_agg["rank"].notna()][["family", "solver"]]
    agg = aggregate(validation).merge(ranked, on=["family", "solver"])
    eligible = agg[agg["rank"].notna() & agg["policy_trained"].astype(bool)].sort_values(["family", "rank"])
    return eligible.groupby(["family", "solver_family"], sort=True).head(1)[columns].reset_index(drop=True)


def mark_choices(agg: pd.DataFrame, choices: pd.DataFrame) -> pd.DataFrame:
    """``agg`` with ``chosen_on`` (``CHOSEN_ON_VALIDATION`` on each chosen row, else ``""``) and ``passed_over``
    (True on the other committed rows of a chosen row's family and solver family: ``leaders`` skips them)."""
    agg = agg.assign(chosen_on="", passed_over=False)
    for c in choices.itertuples():
        group = (agg["family"] == c.family) & (agg["solver_family"] == c.solver_family) & ~agg["yours"].astype(bool)
        chosen = group & (agg["solver"] == c.solver)
        agg.loc[chosen, "chosen_on"] = CHOSEN_ON_VALIDATION
        agg.loc[group & ~chosen, "passed_over"] = True
    return agg
