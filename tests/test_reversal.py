"""The reversal check counts the paired verdicts of the tables' representatives that change on fresh instances
(synthetic records, no solving)."""

import json
from pathlib import Path

from sagin_bench.results import ResultStore
from sagin_bench.reversal import main, summary, verdict_changes
from tests.synthetic_records import record

LEARNED = {"solver_family": "marl", "solver_policy_source": "trained_family"}


def _rows(instances: range, tour_epb: float, learned_epb: float) -> list[dict]:
    """The oracle at 3e-5 J/bit, tour and the learned solver at the given energies per bit, on every instance."""
    rows = []
    for i in instances:
        rows += [record("oracle", i, epb=3e-5, solver_family="model-based"), record("tour", i, epb=tour_epb),
                 record("learned", i, epb=learned_epb, **LEARNED)]
    return rows


def test_verdicts_that_change_on_fresh_instances_are_counted(tmp_path, capsys) -> None:
    # test (6 instances, each relative difference the same: Wilcoxon p = 0.031): the oracle beats both, the learned
    # solver (3.5e-5) beats tour (4e-5). Fresh: tour level with the oracle, so two verdicts change and one holds.
    test = ResultStore(tmp_path / "r")
    test.append(_rows(range(6), 4e-5, 3.5e-5))
    fresh = ResultStore(tmp_path / "fresh")
    fresh.append(_rows(range(20, 26), 3e-5, 3.5e-5))
    pairs = verdict_changes(test.load(), fresh.load(), ["f"])
    got = {(p.a, p.b): (p.test_winner, p.fresh_winner, p.changed) for p in pairs}
    assert got == {("oracle", "learned"): ("oracle", "oracle", False),
                   ("oracle", "tour"): ("oracle", None, True),
                   ("learned", "tour"): ("learned", "tour", True)}
    assert summary(pairs) == {"pairs": 3, "changed": 2, "test_wins": 3, "wins_held": 1, "wins_lost": 1,
                              "wins_reversed": 1, "wins_gained": 0}
    out = tmp_path / "rev.json"
    assert main(["--results", str(test.directory), "--check", str(fresh.directory), "--families", "f",
                 "--json", str(out)]) == 0
    assert "2 of 3 paired verdicts change on the fresh instances" in capsys.readouterr().out
    assert json.loads(out.read_text())["summary"]["changed"] == 2


def test_fresh_records_must_be_of_no_set_and_apart_from_the_tables(tmp_path, capsys) -> None:
    results = tmp_path / "r"
    ResultStore(results).append(_rows(range(3), 4e-5, 3.5e-5))
    on_test = tmp_path / "t"
    ResultStore(on_test).append(_rows(range(2), 4e-5, 3.5e-5))
    for check, message in ((on_test, "instance 0 belongs to the test set"),
                           (results, "--check: " + str(results) + ": must not be the tables' records folder"),
                           (tmp_path / "none", "no fresh-instance records")):
        assert main(["--results", str(results), "--check", str(check), "--families", "f"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and message in err, err
    assert main(["--results", str(results), "--check", str(on_test), "--families", "paper"]) == 2
    assert "--families: paper: paper: not in" in capsys.readouterr().err


def test_the_fresh_instances_are_the_reversal_set() -> None:
    from sagin_bench.scenario.splits import REVERSAL, split_of

    assert {split_of(i) for i in REVERSAL} == {"none"} and len(REVERSAL) == 20
    assert Path("Makefile").read_text().count("sagin_bench.reversal --run") == 1


def test_run_puts_only_the_representatives_on_the_fresh_instances(tmp_path, monkeypatch) -> None:
    # the verdicts compare the top solver of each solver family: patrol (a worse heuristic) is not rerun
    from sagin_bench import reversal

    calls: list[list[str]] = []
    monkeypatch.setattr(reversal, "run_main", lambda argv: calls.append(argv) or 0)
    test = ResultStore(tmp_path / "r")
    test.append(_rows(range(3), 4e-5, 3.5e-5) + [record("patrol", i, epb=9e-5) for i in range(3)])
    reversal.run_fresh(tmp_path / "fresh", ["f"], test.load(), None, 2)
    (argv,) = calls
    opts = dict(zip(argv[::2], argv[1::2], strict=True))
    assert opts["--solvers"].split(",") == ["oracle", "learned", "tour"]
    assert opts["--instances"] == "20-39" and opts["--out"] == str(tmp_path / "fresh") and opts["--seeds"] == "0"
