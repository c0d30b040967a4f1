"""Whether each scored instance's demands can be met at all (C2), from the records: a status and its witness.

- ``proven satisfiable``: some scored plan of the instance meets every demand (C2) and every other rule
  (the evaluator's ``feasible``); the witness is the cheapest such run (e.g. an oracle whose stage-1 schedule,
  ``solvers/schedule.py``, reached every demand).
- ``proven unsatisfiable``: the certified bound's program (``bound.fractional_bound`` with the demand rows) is
  infeasible, so no plan meets C2 (record column ``bound_demands_meetable`` false).
- ``unknown``: neither.

The evaluator is not involved: this reads what the runner recorded.
"""

from __future__ import annotations

import pandas as pd

SATISFIABLE = "proven satisfiable"
UNSATISFIABLE = "proven unsatisfiable"
UNKNOWN = "unknown"


def instance_satisfiability(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (family, instance) of the records ``df``: ``c2_status`` (one of the three above) and
    ``c2_witness`` (for a satisfiable instance, the solver and seed of its cheapest C2-feasible run; else '')."""
    rows = []
    for (family, instance), runs in df.groupby(["family", "instance"], sort=True):
        ok = runs[(runs["status"] == "ok") & runs["feasible"].fillna(False).astype(bool)
                  & (runs["c2_satisfied_fraction"] == 1.0)]
        meetable = runs["bound_demands_meetable"] if "bound_demands_meetable" in runs else pd.Series(dtype=object)
        if len(ok):
            best = ok.loc[ok["energy_per_bit_j"].idxmin()]
            status, witness = SATISFIABLE, f"{best['solver']} seed {int(best['seed'])}"
        elif (~meetable.dropna().astype(bool)).any():
            status, witness = UNSATISFIABLE, ""
        else:
            status, witness = UNKNOWN, ""
        rows.append({"family": family, "instance": int(instance), "c2_status": status, "c2_witness": witness})
    return pd.DataFrame(rows, columns=["family", "instance", "c2_status", "c2_witness"])


def instance_ranges(instances: list[int]) -> str:
    """``0–4, 7, 9–10``: sorted instance numbers with runs of consecutive ones written as ranges."""
    runs: list[list[int]] = []
    for i in sorted(instances):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(f"{r[0]}–{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)


def satisfiability_line(df: pd.DataFrame) -> str:
    """Markdown, one line for a family's page: the C2 status of its instances in ``df``, grouped by status and
    witness (each group once, with its instances), so no phrase repeats per instance."""
    table = instance_satisfiability(df)
    counts = table["c2_status"].value_counts()
    groups = table.groupby(["c2_status", "c2_witness"], sort=True)["instance"]
    parts = [f"{status}" + (f" by `{witness}`" if witness else "")
             + f" on instance{'s' if len(g) > 1 else ''} {instance_ranges(list(g))}" for (status, witness), g in groups]
    summary = ", ".join(f"{int(counts.get(s, 0))} {s}" for s in (SATISFIABLE, UNSATISFIABLE, UNKNOWN))
    return f"C2 satisfiability ({summary}): " + "; ".join(parts) + ".\n"
