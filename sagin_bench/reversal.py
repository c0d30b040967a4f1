"""``python -m sagin_bench.reversal``: do the tables' paired verdicts hold on fresh instances?

    python -m sagin_bench.reversal --results results [--validation results/validation] --check out/reversal
        [--run] [--families paper,dense_gts] [--jobs 2] [--json FILE] [--allow-dirty]

The committed records score the test instances (``sagin_bench.scenario.splits.TEST``). This check takes each named
family's representatives (the leaderboard's top solver of each solver family, chosen as the tables choose them,
validation included) and every pair of them, as the leaderboard's verdicts and the head-to-head counts compare them,
and recomputes each pair's paired verdict (``sagin_bench.paired.compare``) on the records in ``--check``: the same
solvers on instances of no set (``REVERSAL``, 20-39), seeds as in the committed records. A verdict *changes* when its
winner differs (a win lost, a win gained, or the winner reversed). ``--run`` first runs the representatives there
into ``--check`` (resumable; never into the committed records). Prints the table, and with ``--json`` writes the
counts and every pair.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass
from itertools import combinations
from pathlib import Path

import pandas as pd

from .cli import CommandParser
from .errors import InputError, cli_entry, cli_int
from .paired import compare, per_instance
from .report import leaders, load_validation
from .results import ResultStore, aggregate, check_provenance, run_metrics
from .run import main as run_main
from .scenario.splits import REVERSAL, split_of
from .selection import mark_choices, validation_choices

FAMILIES = ("paper", "dense_gts")
"""The families ``make reversal-check`` reruns: the paper's own and a dense one, each under 1 min per instance."""


@dataclass(frozen=True)
class PairVerdict:
    """One pair of representatives on one family: the winner on the test records and on the fresh ones (None: no
    significant difference), and how many instances each verdict stands on."""

    family: str
    a: str
    b: str
    test_winner: str | None
    fresh_winner: str | None
    test_instances: int
    fresh_instances: int

    @property
    def changed(self) -> bool:
        """Whether the fresh instances give another verdict."""
        return self.test_winner != self.fresh_winner


def representatives(test: pd.DataFrame, validation: pd.DataFrame | None) -> pd.DataFrame:
    """The leaderboard's representatives (``sagin_bench.report.leaders``) of the test records, chosen on the
    validation records where given (``sagin_bench.selection``)."""
    agg = aggregate(test).assign(yours=False)
    if validation is not None:
        agg = mark_choices(agg, validation_choices(validation, agg))
    return leaders(agg)


def verdict_changes(test: pd.DataFrame, fresh: pd.DataFrame, families: list[str],
                    validation: pd.DataFrame | None = None) -> list[PairVerdict]:
    """Every pair of ``families``' representatives (in rank order) with its paired verdict on ``test`` and on
    ``fresh`` records (record tables as ``ResultStore.load`` gives them)."""
    tops = representatives(test, validation)
    tables = {"test": per_instance(run_metrics(test)), "fresh": per_instance(run_metrics(fresh))}
    pairs = []
    for family in families:
        mine = list(tops[tops["family"] == family]["solver"])
        on = {k: t[t["family"] == family] for k, t in tables.items()}
        for a, b in combinations(mine, 2):
            c_test, c_fresh = compare(on["test"], a, b), compare(on["fresh"], a, b)
            pairs.append(PairVerdict(family, a, b, c_test.winner, c_fresh.winner, c_test.instances,
                                     c_fresh.instances))
    return pairs


def summary(pairs: list[PairVerdict]) -> dict[str, int]:
    """Counts: pairs, verdicts changed, test wins, test wins that held, were lost (no significant difference) or
    reversed on the fresh instances, and wins the fresh instances gave where the test gave none."""
    won = [p for p in pairs if p.test_winner is not None]
    return {"pairs": len(pairs), "changed": sum(p.changed for p in pairs), "test_wins": len(won),
            "wins_held": sum(p.fresh_winner == p.test_winner for p in won),
            "wins_lost": sum(p.fresh_winner is None for p in won),
            "wins_reversed": sum(p.fresh_winner not in (None, p.test_winner) for p in won),
            "wins_gained": sum(p.test_winner is None and p.fresh_winner is not None for p in pairs)}


def text(pairs: list[PairVerdict]) -> str:
    """A markdown table of every pair and a one-line count."""
    def name(w: str | None) -> str:
        return "no significant difference" if w is None else f"`{w}` wins"

    lines = ["| family | A | B | test instances | verdict on test | fresh instances | verdict on fresh | changed |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {p.family} | `{p.a}` | `{p.b}` | {p.test_instances} | {name(p.test_winner)} | {p.fresh_instances} "
              f"| {name(p.fresh_winner)} | {'yes' if p.changed else 'no'} |" for p in pairs]
    s = summary(pairs)
    lines.append(f"\n{s['changed']} of {s['pairs']} paired verdicts change on the fresh instances; of the "
                 f"{s['test_wins']} wins on test, {s['wins_held']} held, {s['wins_lost']} became no significant "
                 f"difference, {s['wins_reversed']} reversed; {s['wins_gained']} new wins.")
    return "\n".join(lines) + "\n"


def _load(directory: Path, what: str) -> pd.DataFrame:
    store = ResultStore(directory)
    df = store.load()
    if df.empty:
        raise InputError(str(store.parquet), "<records>", f"no {what} records")
    return df


def run_fresh(check: Path, families: list[str], test: pd.DataFrame, validation: pd.DataFrame | None,
              jobs: int) -> None:
    """Run ``families``' representatives (``representatives``: the only solvers the verdicts compare) on the
    ``REVERSAL`` instances, with the test records' seeds, into ``check``."""
    tops = representatives(test, validation)
    for family in families:
        rows = test[test["family"] == family]
        solvers = ",".join(tops[tops["family"] == family]["solver"])
        seeds = ",".join(str(s) for s in sorted(set(rows["seed"])))
        status = run_main(["--scenario", family, "--instances", f"{REVERSAL.start}-{REVERSAL.stop - 1}", "--seeds",
                           seeds, "--solvers", solvers, "--jobs", str(jobs), "--traces", "none", "--out", str(check)])
        if status:
            raise SystemExit(status)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = CommandParser(prog="python -m sagin_bench.reversal", description=__doc__.splitlines()[0])
    p.add_argument("--results", default="results", help="the tables' records (default: %(default)s)")
    p.add_argument("--validation", metavar="DIR", help="validation records the representatives are chosen on")
    p.add_argument("--check", required=True, metavar="DIR", help="the fresh instances' records (not results/)")
    p.add_argument("--run", action="store_true", help=f"first run the jobs on instances {REVERSAL.start}-"
                   f"{REVERSAL.stop - 1} into --check (resumable)")
    p.add_argument("--families", default=",".join(FAMILIES), help="comma-separated (default: %(default)s)")
    p.add_argument("--jobs", type=cli_int, default=2, help="worker processes with --run (default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="also write the counts and every pair as JSON")
    p.add_argument("--allow-dirty", action="store_true", help="records of several or -dirty commits")
    args = p.parse_args(argv)
    results, check = Path(args.results), Path(args.check)
    if check.resolve() == results.resolve():
        raise InputError("--check", str(check), "must not be the tables' records folder")
    test = _load(results, "test")
    if not args.allow_dirty:
        check_provenance(test, str(ResultStore(results).parquet))
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    missing = [f for f in families if f not in set(test["family"])]
    if missing or not families:
        raise InputError("--families", args.families, f"{', '.join(missing) or 'none'}: not in {results}'s records")
    validation = load_validation(Path(args.validation), test, args.allow_dirty) if args.validation else None
    if args.run:
        run_fresh(check, families, test, validation, args.jobs)
    fresh = _load(check, "fresh-instance")
    outside = fresh[[split_of(int(i)) != "none" for i in fresh["instance"]]]
    if not outside.empty:
        raise InputError(str(ResultStore(check).parquet), "instance", f"instance {outside.iloc[0]['instance']} "
                         f"belongs to the {split_of(int(outside.iloc[0]['instance']))} set: fresh instances are of "
                         f"no set ({REVERSAL.start}-{REVERSAL.stop - 1})")
    pairs = verdict_changes(test, fresh, families, validation)
    print(text(pairs), end="")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps({"summary": summary(pairs), "pairs": [asdict(p) | {"changed": p.changed}
                                                                         for p in pairs]}, indent=2) + "\n")
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
