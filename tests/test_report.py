"""docs/results is generated from the committed records alone, and regenerating it changes nothing."""

import shutil
from pathlib import Path

import pytest

from sagin_bench.report import FIGURES, write_reports
from sagin_bench.run import main as run_main

ROOT = Path(__file__).resolve().parent.parent


def test_committed_tables_match_the_committed_records(tmp_path) -> None:
    written = write_reports(ROOT / "results", tmp_path / "results", plots=False)
    assert {p.name for p in written} >= {"index.md", "dense_gts.md", "paper.md"}
    for path in written:
        committed = ROOT / "docs" / "results" / path.name
        assert committed.read_text() == path.read_text().replace(str(ROOT / "results"), "results"), path.name
    for family_md in written[1:]:
        for name, _ in FIGURES:
            assert (ROOT / "docs" / "results" / family_md.stem / name).exists()


def test_report_draws_every_figure_from_a_fresh_sweep(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "deep_urban", "--instances", "0", "--seeds", "0", "--solvers", "hover,tour",
                     "--out", str(tmp_path / "r")]) == 0
    write_reports(tmp_path / "r", tmp_path / "docs")
    for name, _ in FIGURES:
        assert (tmp_path / "docs" / "deep_urban" / name).stat().st_size > 5000
    text = (tmp_path / "docs" / "deep_urban.md").read_text()
    assert "`hover`" in text and "`tour`" in text and "ris_phases.png" in text


def test_report_without_records_is_a_clear_error(tmp_path, capsys) -> None:
    from sagin_bench.report import main

    assert main(["--results", str(tmp_path / "nothing"), "--docs", str(tmp_path / "d")]) == 2
    assert "no records" in capsys.readouterr().err


@pytest.fixture(autouse=True)
def _no_stray_output():
    yield
    shutil.rmtree(ROOT / "docs" / "results" / "__pycache__", ignore_errors=True)
