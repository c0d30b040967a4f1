"""The committed records (results/, results/validation/) come from one clean commit, cover what `make results` runs,
and the committed tables (docs/results/) are exactly what the report makes of them (choosing on validation)."""

from pathlib import Path

from sagin_bench.report import FIGURES, TIMING, TRADEOFF, write_reports
from sagin_bench.results import ResultStore, check_provenance, is_clean_commit
from sagin_bench.scenario.splits import sweep_instances

ROOT = Path(__file__).resolve().parent.parent
VALIDATION = ROOT / "results" / "validation"


def test_committed_records_carry_one_clean_commit() -> None:
    df = ResultStore(ROOT / "results").load()
    assert not df.empty
    assert is_clean_commit(check_provenance(df, "results/records.parquet"))


def test_committed_records_cover_the_test_instances_of_every_solver_and_family() -> None:
    df = ResultStore(ROOT / "results").load()
    for (family, solver), group in df.groupby(["family", "solver"]):
        assert sorted(group["instance"].unique()) == sweep_instances("test", family), (family, solver)
        assert sorted(group["seed"].unique()) in ([0], [0, 1, 2]), (family, solver)


def test_committed_validation_records_cover_the_chosen_families_at_the_tables_commit() -> None:
    # make validation: the learned solvers and the heuristics on the validation sweep, at the records' commit
    tables, df = ResultStore(ROOT / "results").load(), ResultStore(VALIDATION).load()
    assert set(df["git_commit"]) == set(tables["git_commit"])
    assert set(df["solver_family"]) == {"marl", "heuristic"} and set(df["family"]) == set(tables["family"])
    for (family, solver), group in df.groupby(["family", "solver"]):
        assert sorted(group["instance"].unique()) == sweep_instances("validation", family), (family, solver)


def test_committed_tables_match_the_committed_records(tmp_path) -> None:
    written = write_reports(ROOT / "results", tmp_path / "results", plots=False, validation=VALIDATION)
    assert {p.name for p in written} >= {"index.md", TIMING, "dense_gts.md", "paper.md"}
    for path in written:
        committed = ROOT / "docs" / "results" / path.name
        assert committed.read_text() == path.read_text().replace(str(ROOT / "results"), "results"), path.name
    assert (ROOT / "docs" / "results" / TRADEOFF).exists()
    for family_md in (p for p in written if p.name not in ("index.md", TIMING)):
        for name in (*(n for n, _ in FIGURES), TRADEOFF):
            assert (ROOT / "docs" / "results" / family_md.stem / name).exists()
