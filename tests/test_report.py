"""docs/results is generated from the records alone: ranked feasibility first, with the commit(s) under every
table, refused from records of several or dirty commits, and byte-identical when regenerated."""

from pathlib import Path

from sagin_bench.report import FIGURES, TRADEOFF, main, write_reports
from sagin_bench.results import ResultStore
from sagin_bench.run import main as run_main
from tests.synthetic_records import CLEAN, failed, record


def _store(path: Path, rows: list[dict]) -> Path:
    ResultStore(path).append(rows)
    return path


def _mixed_records() -> list[dict]:
    """Family f: a model-based solver meeting every demand at 3e-5 J/bit, two heuristics (one meeting every demand
    at 4e-5, one falling short cheaply), an untrained MARL solver that would otherwise win, a MARL solver whose
    every run failed; family g: one heuristic. Two instances each."""
    rows = []
    for i in (0, 1):
        rows += [record("oracle", i, epb=3e-5, solver_family="model-based", solver_relaxed_energy_per_bit_j=2.9e-5),
                 record("tour", i, epb=4e-5), record("hover", i, epb=1e-5, shortfall=0.3),
                 record("briefly", i, epb=2e-5, solver_family="marl", notes="trained 480 env-steps"),
                 failed("mappo", i, error="RuntimeError: no trained policy fits family 'f'", solver_family="marl"),
                 record("tour", i, epb=5e-5, family="g")]
    return rows


def test_report_draws_every_figure_from_a_fresh_sweep(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "deep_urban", "--instances", "0", "--seeds", "0", "--solvers", "hover,tour",
                     "--out", str(tmp_path / "r")]) == 0
    write_reports(tmp_path / "r", tmp_path / "docs", allow_dirty=True)   # the checkout may have local changes
    for name, _ in FIGURES:
        assert (tmp_path / "docs" / "deep_urban" / name).stat().st_size > 5000
    assert (tmp_path / "docs" / "deep_urban" / TRADEOFF).stat().st_size > 5000
    assert (tmp_path / "docs" / TRADEOFF).stat().st_size > 5000
    text = (tmp_path / "docs" / "deep_urban.md").read_text()
    assert "`hover`" in text and "`tour`" in text and "ris_phases.png" in text and TRADEOFF in text


def test_report_without_records_is_a_clear_error(tmp_path, capsys) -> None:
    assert main(["--results", str(tmp_path / "nothing"), "--docs", str(tmp_path / "d")]) == 2
    assert "no records" in capsys.readouterr().err


def test_report_refuses_dirty_or_mixed_records_unless_told(tmp_path, capsys) -> None:
    for name, commits in (("dirty", [CLEAN + "-dirty"] * 2), ("mixed", [CLEAN, "f" * 40])):
        results = _store(tmp_path / name, [record("s", i, git_commit=c) for i, c in enumerate(commits)])
        docs = tmp_path / f"docs_{name}"
        assert main(["--results", str(results), "--docs", str(docs), "--no-plots"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "git_commit" in err and "--allow-dirty" in err, err
        assert not docs.exists()
        assert main(["--results", str(results), "--docs", str(docs), "--no-plots", "--allow-dirty"]) == 0
        for page in ("index.md", "f.md"):
            text = (docs / page).read_text()
            assert "not one clean commit" in text and all(c[:12] in text for c in commits)
    clean = _store(tmp_path / "clean", [record("s", 0)])
    assert main(["--results", str(clean), "--docs", str(tmp_path / "docs_clean"), "--no-plots"]) == 0
    assert f"all from commit {CLEAN[:12]}" in (tmp_path / "docs_clean" / "f.md").read_text()


def test_leaderboard_tables_and_footnotes(tmp_path) -> None:
    docs = tmp_path / "docs"
    write_reports(_store(tmp_path / "r", _mixed_records()), docs, plots=False)
    index = (docs / "index.md").read_text()
    board = index.split("## Leaderboard")[1].split("## The trade-off")[0]
    rows = [line for line in board.splitlines() if line.startswith("| f |")]
    assert rows[0].startswith("| f | model-based | `oracle` |") and "| 3.00 |" in rows[0]     # gap 3e-5 / 1e-5
    assert rows[1].startswith("| f | heuristic | `tour` |")           # meets every demand: beats the cheap hover
    assert rows[2].startswith("| f | MARL | – | none with a known trained policy")   # `briefly` is untrained
    assert index.count("| g | MARL | – | none in these records |") == 1
    assert "model-based wins with `oracle`" in board and "25.0 % less energy per bit" in board
    assert "intervals overlap" not in board                             # both solvers are exactly repeatable
    assert "Not available" in index and "`mappo` (2 runs failed: RuntimeError: no trained policy fits" in index
    family = (docs / "f.md").read_text()
    table = [line for line in family.splitlines() if line.startswith("| ") and "`" in line]
    # the table ranks every row by the rule, the untrained one labelled so; only the leaderboard leaves it out
    assert [line.split(" | ")[1] for line in table] == ["`briefly`", "`oracle`", "`tour`", "`hover`"]
    assert "| untrained |" in table[0] and "mappo" not in "".join(table)
    assert "relaxation's local optimum µJ/bit (not a bound)" in family and "| 29.000 |" in table[1]
    assert "not achieved" not in family and "achieves it" not in family


def test_a_second_report_changes_no_byte(tmp_path) -> None:
    results = _store(tmp_path / "r", _mixed_records())
    first, second = tmp_path / "a", tmp_path / "b"
    write_reports(results, first)
    write_reports(results, second)
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert Path("index.md") in files and Path(TRADEOFF) in files and Path("f") / TRADEOFF in files
    assert files == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file())
    for name in files:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name


def test_margin_names_the_deciding_criterion_and_overlapping_intervals() -> None:
    from sagin_bench.report import margin
    from sagin_bench.results import aggregate
    from tests.synthetic_records import frame

    agg = aggregate(frame([record("a", 0, epb=2e-5), record("a", 1, epb=3e-5), record("a", 2, epb=2.5e-5),
                           record("b", 0, epb=2.1e-5), record("b", 1, epb=3.1e-5), record("b", 2, epb=2.6e-5),
                           record("c", 0, epb=1e-5, shortfall=0.2), record("c", 1, epb=1e-5, shortfall=0.1)]))
    a, b, c = (next(agg[agg["solver"] == s].itertuples()) for s in "abc")
    assert margin(a, b) == "3.8 % less energy per bit (25.000 vs 26.000 µJ/bit) — the 95 % intervals overlap"
    assert margin(a, c).startswith("100 points more C2-feasible runs (100 % vs 0 %)")
