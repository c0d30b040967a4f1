"""The committed records (results/) come from one clean commit, cover what `make results` runs, and the committed
tables (docs/results/) are exactly what the report makes of them."""

from pathlib import Path

from sagin_bench.report import FIGURES, TIMING, TRADEOFF, write_reports
from sagin_bench.results import ResultStore, check_provenance, is_clean_commit

ROOT = Path(__file__).resolve().parent.parent


def test_committed_records_carry_one_clean_commit() -> None:
    df = ResultStore(ROOT / "results").load()
    assert not df.empty
    assert is_clean_commit(check_provenance(df, "results/records.parquet"))


def test_committed_records_cover_five_instances_of_every_solver_and_family() -> None:
    df = ResultStore(ROOT / "results").load()
    for (family, solver), group in df.groupby(["family", "solver"]):
        assert sorted(group["instance"].unique()) == [0, 1, 2, 3, 4], (family, solver)
        assert sorted(group["seed"].unique()) in ([0], [0, 1, 2]), (family, solver)


def test_committed_tables_match_the_committed_records(tmp_path) -> None:
    written = write_reports(ROOT / "results", tmp_path / "results", plots=False)
    assert {p.name for p in written} >= {"index.md", TIMING, "dense_gts.md", "paper.md"}
    for path in written:
        committed = ROOT / "docs" / "results" / path.name
        assert committed.read_text() == path.read_text().replace(str(ROOT / "results"), "results"), path.name
    assert (ROOT / "docs" / "results" / TRADEOFF).exists()
    for family_md in (p for p in written if p.name not in ("index.md", TIMING)):
        for name in (*(n for n, _ in FIGURES), TRADEOFF):
            assert (ROOT / "docs" / "results" / family_md.stem / name).exists()
