"""docs/results is generated from the records alone: ranked feasibility first, with the commit(s) under every
table, refused from records of several or dirty commits, and byte-identical when regenerated."""

from pathlib import Path

from sagin_bench.report import FIGURES, TRADEOFF, main, min_verdict_instances, write_reports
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
    board = index.split("## Leaderboard")[1].split("## Across families: the normalised score")[0]
    rows = [line for line in board.splitlines() if line.startswith("| f |")]
    # one row per family, its representatives in rank order (no `random` run here, so no normalised score):
    # tour meets every demand, so it beats the cheap hover; `briefly` is untrained, so MARL has no representative
    assert rows[0] == ("| f | `oracle` (model-based) | `tour` (heuristic) | no MARL solver: none with a known "
                       "trained policy (untrained or unknown ones are in the tables) |")
    assert index.count("| g | `tour` (heuristic) | no model-based solver: none in these records | no MARL solver: "
                       "none in these records |") == 1
    # two instances: the paired test cannot call 25 % less energy per bit a win
    assert "| f | `oracle` (model-based) | `tour` (heuristic) | no significant difference | energy per bit | " \
           "−25.0 %" in board
    assert "Not available" in index and "`mappo` (2 runs failed: RuntimeError: no trained policy fits" in index
    assert "## Every solver" not in index                              # the full tables are on the family pages
    # how to read the tables says what only some records need where they need it: an untrained row, no user's rows
    assert "`untrained`: trained briefly at solve time" in index and "Rows marked *yours*" not in index
    assert "so fewer than 6 never give a win: f (2 instances), g (2 instances)." in index
    family = (docs / "f.md").read_text()
    table = [line for line in family.splitlines() if line.startswith("| `")]       # its rows, in rank order
    # the table ranks every row by the rule, the untrained one labelled so; only the leaderboard leaves it out
    assert [line.split(" | ")[0][2:] for line in table] == ["`briefly`", "`oracle`", "`tour`", "`hover`"]
    assert "Rows in rank order ([ranking rule and verdicts](index.md#leaderboard)" in family
    assert "| MARL (untrained) |" in table[0] and "mappo" not in "".join(table)
    assert "Relaxation's local optimum, µJ/bit (not a bound): `oracle` 29.000." in family
    assert "not achieved" not in family and "achieves it" not in family


def test_verdicts_and_head_to_head_come_from_the_paired_test(tmp_path) -> None:
    # six instances: the oracle at 3e-5 J/bit on each, tour at 4e-5 (every relative difference -0.25: interval
    # [-0.25, -0.25], exact Wilcoxon p = 2 / 2^6 = 0.031); hover never meets every demand; random at 6e-5.
    rows = []
    for i in range(6):
        rows += [record("oracle", i, epb=3e-5, solver_family="model-based"), record("tour", i, epb=4e-5),
                 record("hover", i, epb=1e-5, shortfall=0.3), record("random", i, epb=6e-5)]
    docs, readme = tmp_path / "docs", tmp_path / "README.md"
    readme.write_text("<!-- who-wins:start --><!-- who-wins:end -->\n")
    write_reports(_store(tmp_path / "r", rows), docs, plots=False, readme=readme)
    assert ("First-ranked: `oracle` (model-based) on 1 of 1 families. The first-ranked plans (`oracle`) use 3.00 × "
            "(f) to 3.00 × (f) the certified lower bound; the optimum lies in between. Verdicts are paired over 6 "
            "test instances per family. Wins / no significant difference / losses over the families: model-based "
            "against heuristic 1 / 0 / 0. Per family") in readme.read_text()
    index = (docs / "index.md").read_text()
    assert ("| f | `oracle` (model-based) | `tour` (heuristic) | wins | energy per bit | −25.0 % (−25.0 to −25.0) | "
            "0.031 | 6 / 0 of 6 |") in index
    assert "Solver families head to head" not in index           # the counts are the README's (above) and findings'
    assert "never give a win" not in index                             # six instances can give one
    assert "against MARL" not in readme.read_text()                     # no MARL solver in these records
    # normalised score: the oracle (6e-5 - 3e-5) / (6e-5 - 1e-5) = 0.6 on every instance, tour 0.4, hover 0 (never
    # C2-feasible), random 0
    assert "| model-based | `oracle` | 0.600 |\n" in index and "| heuristic | `tour` | 0.400 |\n" in index
    assert "Every row is over 6 instances and 1 family." in index
    assert "| f | `oracle` (model-based) 0.60 | `tour` (heuristic) 0.40 |" in index


def test_your_records_beside_the_committed_ones(tmp_path, capsys) -> None:
    committed = _store(tmp_path / "committed", _mixed_records())
    dirty = CLEAN[:-1] + "9-dirty"
    mine = _store(tmp_path / "mine", [record(s, i, epb=e, git_commit=dirty) for i in (0, 1)
                                      for s, e in (("mysolver", 2.5e-5), ("tour", 3.5e-5))]
                  + [record("mysolver", 0, family="h", git_commit=dirty)])   # a family the committed rows lack
    docs = tmp_path / "docs"
    assert main(["--results", str(committed), "--docs", str(docs), "--no-plots", "--also", str(mine)]) == 0
    family = (docs / "f.md").read_text()
    table = [line for line in family.splitlines() if line.startswith("| `")]       # its rows, in rank order
    mark = f"(yours: {mine}, {dirty[:12]}-dirty)"
    assert [line.split(" | ")[0][2:] for line in table] == ["`briefly`", f"`mysolver` {mark}", "`oracle`",
                                                            f"`tour` {mark}", "`tour`", "`hover`"]
    assert f"all from commit {CLEAN[:12]}" in family and "Your records: 4, from " in family
    own = (docs / "h.md").read_text()
    index = (docs / "index.md").read_text()
    assert f"| `mysolver` {mark} |" in own and "no solver has a successful run with a known policy" in index
    board = index.split("## Leaderboard")[1].split("## Across families: the normalised score")[0]
    assert "yours" not in board and "mysolver" not in board          # the leaderboard is the committed records'
    yours = index.split("## Your records beside the committed ones")[1]
    assert "Rows marked *yours* come from `--also`" in index
    # two shared instances: no paired verdict is possible, and the row says so; both means over those two only
    assert (f"| f | `mysolver` {mark} | `oracle` | 2 | 100% / 100% | 25.000 / 30.000 | none possible: 2 shared "
            "instances (at least 6 needed)") in yours
    # the committed records' provenance check still applies
    dirty_committed = _store(tmp_path / "dirty", [record("s", 0, git_commit=dirty)])
    assert main(["--results", str(dirty_committed), "--docs", str(tmp_path / "d2"), "--no-plots",
                 "--also", str(mine)]) == 2
    assert "git_commit" in capsys.readouterr().err
    assert main(["--results", str(committed), "--docs", str(tmp_path / "d3"), "--no-plots",
                 "--also", str(tmp_path / "nothing")]) == 2
    assert "no records" in capsys.readouterr().err


def test_your_records_of_another_scenario_under_a_shipped_name_are_refused(tmp_path, capsys) -> None:
    committed = _store(tmp_path / "committed", [record("tour", 0, family="paper")])
    mine = _store(tmp_path / "mine", [record("mysolver", 0, family="paper", config_hash="not-the-shipped-one")])
    assert main(["--results", str(committed), "--docs", str(tmp_path / "d"), "--no-plots", "--also", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{mine / 'records.parquet'}: config_hash: family 'paper' instance 0" in err


def test_readme_who_wins_verdict(tmp_path, capsys) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\nintro\n\n<!-- who-wins:start -->\nold\n<!-- who-wins:end -->\n\nrest\n")
    results = _store(tmp_path / "r", _mixed_records())
    docs = tmp_path / "docs"
    assert main(["--results", str(results), "--docs", str(docs), "--no-plots", "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# x\n\nintro\n\n<!-- who-wins:start -->\n<!-- generated") and text.endswith(
        "<!-- who-wins:end -->\n\nrest\n") and "old" not in text
    # f: the oracle first, no significant difference from tour (two instances); g: tour alone; no MARL solver ranks
    assert ("\n\nFirst-ranked: `oracle` (model-based) on 1, `tour` (heuristic) on 1 of 2 families. The first-ranked "
            "plans (`oracle`, `tour`) use 3.00 × (f) to 5.00 × (g) the certified lower bound; the optimum lies in "
            "between. Verdicts are paired over 2 test instances per family. Wins / no significant difference / "
            "losses over the families: model-based against heuristic 0 / 1 / 0 (1 not compared). Per family, with "
            "figures and what the records cannot say yet: [findings](docs/findings.md).\n<!-- who-wins:end -->") in text
    assert "MARL against" not in text and "|" not in text                # no pair that compared nothing; no table
    first = readme.read_bytes()
    assert main(["--results", str(results), "--docs", str(docs), "--no-plots", "--readme", str(readme)]) == 0
    assert readme.read_bytes() == first
    bare = tmp_path / "BARE.md"
    bare.write_text("no markers\n")
    assert main(["--results", str(results), "--docs", str(docs), "--no-plots", "--readme", str(bare)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{bare}: <!-- who-wins:start -->" in err and bare.read_text() == "no markers\n"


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


def test_a_family_that_sweeps_fewer_test_instances_says_so(tmp_path) -> None:
    # swarm sweeps the first 10 test instances (splits.SHORT_TEST), every other family all 20
    rows = [record(s, i, epb=e, family=family, solver_family=k) for family, n in (("f", 20), ("swarm", 10))
            for i in range(n) for s, e, k in (("oracle", 3e-5, "model-based"), ("tour", 4e-5, "heuristic"))]
    docs = tmp_path / "docs"
    write_reports(_store(tmp_path / "r", rows), docs, plots=False)
    reason = "(of the 20: its oracle needs over a minute per instance, `sagin_bench/scenario/splits.py`)"
    assert f"20 test instances per family (swarm: 10 test instances {reason}) × up to 1 seeds" in (
        docs / "index.md").read_text()
    assert f"10 test instances {reason} × 1 seeds" in (docs / "swarm.md").read_text()
    assert "20 test instances × 1 seeds" in (docs / "f.md").read_text()
    write_reports(_store(tmp_path / "other", [record("tour", i) for i in (0, 25)]), tmp_path / "d2", plots=False)
    assert "2 instances × 1 seeds" in (tmp_path / "d2" / "f.md").read_text()     # not all of the test set


def test_six_instances_are_the_fewest_that_can_give_a_verdict() -> None:
    # with n instances the smallest two-sided Wilcoxon p is 2 / 2^n: 1/16 at 5, 1/32 at 6
    assert min_verdict_instances(0.05) == 6 and min_verdict_instances(0.01) == 8
