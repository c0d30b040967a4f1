"""Choosing on validation: the learned solver and the heuristic standing for their solver family are the ones ranked
first on the validation records, named so in the tables, whatever the test records would have chosen."""

from pathlib import Path

from sagin_bench.report import main, write_reports
from sagin_bench.results import ResultStore
from tests.synthetic_records import record

LEARNED = {"solver_family": "marl", "solver_policy_source": "trained_family"}


def _store(path: Path, rows: list[dict]) -> Path:
    ResultStore(path).append(rows)
    return path


def _rows(instances: range, epb: dict[str, float], oracle: bool = True, **columns) -> list[dict]:
    """Every instance: the oracle at 3e-5 J/bit (if ``oracle``), and each of ``epb``'s solvers at its energy per
    bit."""
    kinds = {"a": LEARNED, "b": LEARNED, "tour": {}, "patrol": {}}
    rows = []
    for i in instances:
        rows += [record("oracle", i, epb=3e-5, solver_family="model-based", **columns)] if oracle else []
        rows += [record(s, i, epb=e, **kinds[s], **columns) for s, e in epb.items()]
    return rows


TEST_EPB = {"a": 5e-5, "b": 4e-5, "tour": 6e-5, "patrol": 7e-5}
"""On test, ``b`` beats ``a`` and ``tour`` beats ``patrol``."""
VALIDATION_EPB = {"a": 4e-5, "b": 5e-5, "tour": 7e-5, "patrol": 6e-5}
"""On validation the other way round: the choices must follow these."""


def _board(docs: Path) -> str:
    index = (docs / "index.md").read_text()
    return index.split("## Leaderboard")[1].split("## Across families: the normalised score")[0]


def test_learned_and_heuristic_representatives_are_chosen_on_validation(tmp_path) -> None:
    # family g has test records only: its representatives stay the test table's first-ranked
    results = _store(tmp_path / "r", _rows(range(6), TEST_EPB) + [record("tour", i, family="g") for i in range(6)])
    validation = _store(tmp_path / "v", _rows(range(100, 104), VALIDATION_EPB, oracle=False))
    write_reports(results, tmp_path / "plain", plots=False)
    assert "(no validation records were given)" in (tmp_path / "plain" / "f.md").read_text()
    plain = _board(tmp_path / "plain")
    assert "| f | `oracle` (model-based) | `b` (MARL) | `tour` (heuristic) |" in plain        # test's first-ranked
    write_reports(results, tmp_path / "docs", plots=False, validation=validation)
    board = _board(tmp_path / "docs")
    assert "| f | `oracle` (model-based) | `a`† (MARL) | `patrol`† (heuristic) |" in board
    assert "marked † (chosen on validation)" in board
    assert "| `a` (MARL) |" in board and "`b`" not in board
    assert f"validation instances 100–103 (4 per family, `{validation}`)" in board      # the folder given
    family = (tmp_path / "docs" / "f.md").read_text()
    # the model-based representative is always the test table's first-ranked: the index says so once
    assert "Representatives [chosen on validation](index.md#leaderboard): learned `a`, heuristic `patrol`.\n" in family
    assert "(no validation records of this family)" in (tmp_path / "docs" / "g.md").read_text()
    table = [line.split(" | ")[0][2:] for line in family.splitlines() if line.startswith("| `")]   # rank order
    assert table == ["`oracle`", "`b`", "`a`", "`tour`", "`patrol`"]       # the table itself still ranks on test


def test_validation_records_must_be_validation_instances_of_the_tables_commit(tmp_path, capsys) -> None:
    results = _store(tmp_path / "r", _rows(range(3), TEST_EPB))
    docs = ["--docs", str(tmp_path / "d"), "--no-plots", "--results", str(results)]
    on_test = _store(tmp_path / "t", _rows(range(19, 21), VALIDATION_EPB))
    assert main([*docs, "--validation", str(on_test)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "instance: f instance 19 is not a validation instance" in err
    other = _store(tmp_path / "o", _rows(range(100, 102), VALIDATION_EPB, git_commit="f" * 40))
    assert main([*docs, "--validation", str(other)]) == 2
    assert "rerun make validation at the tables' commit" in capsys.readouterr().err
    assert main([*docs, "--validation", str(other), "--allow-dirty"]) == 0
    assert main([*docs, "--validation", str(tmp_path / "none")]) == 2
    assert "no validation records: run `make validation` first" in capsys.readouterr().err
