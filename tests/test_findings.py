"""docs/results/findings.md: what the benchmark found, under ``MAX_WORDS`` words, exactly what the findings module
makes of the committed records; its sentences about size follow the scaling rows they are given."""

from pathlib import Path

import pandas as pd

from sagin_bench.findings import FIGURE_DIR, MAX_WORDS, PAGE, SIZES, WINNERS, leader_text, size_sentence, write_findings

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "results"


def test_committed_findings_page_is_what_the_records_make_and_short(tmp_path) -> None:
    written = write_findings(ROOT / "results", ROOT / "results" / "marl", ROOT / "results" / "scaling",
                             tmp_path, validation=ROOT / "results" / "validation", plots=False)
    committed = (DOCS / PAGE).read_text(encoding="utf-8")
    assert committed == written.read_text(encoding="utf-8").replace(str(ROOT / "results"), "results")
    assert len(committed.split()) <= MAX_WORDS
    for name in (WINNERS, SIZES):
        assert (DOCS / FIGURE_DIR / name).is_file() and f"({FIGURE_DIR}/{name})" in committed


def test_the_readme_links_the_findings_first() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    links = [line for line in readme.splitlines() if "](docs/" in line]
    assert "docs/results/findings.md" in links[0]


def _row(uavs: int, kind: str, solver: str, share: float, shortfall: float, dnf: bool = False) -> dict:
    return {"uavs": uavs, "solver_family": kind, "solver": solver, "feasible_share": share,
            "shortfall_mean": shortfall, "dnf": dnf, "gap_feasible_mean": 1.1 if share else float("nan")}


def test_size_sentence_names_where_demands_stop_being_met_and_oracles_stop_finishing() -> None:
    rows = pd.DataFrame([
        _row(4, "model-based", "nlp_oracle", 1, 0), _row(4, "marl", "neurcomm", 1, 0),
        _row(8, "model-based", "nlp_oracle", 1, 0), _row(8, "marl", "neurcomm", 0.5, 0.1),
        _row(16, "model-based", "nlp_oracle", 0, 1, dnf=True), _row(16, "marl", "neurcomm", 0, 0.3),
        _row(32, "model-based", "nlp_oracle", 0, 1, dnf=True), _row(32, "marl", "neurcomm", 0, 0.5)])
    text = size_sentence(rows)
    assert "At J = 4, each solver family's best" in text        # at 8 MARL misses a demand in some runs
    assert "From J = 16 on, no solver meets every demand" in text
    assert "From J = 16 on, no oracle finishes" in text
    rows.loc[rows["uavs"] == 32, "feasible_share"] = 0.5            # a feasible run at 32: nothing stops
    assert "no solver meets" not in size_sentence(rows)


def test_leader_cells_say_gap_share_or_demand_met() -> None:
    assert leader_text(pd.Series(_row(4, "marl", "a", 1, 0))) == "`a` 1.10"
    assert leader_text(pd.Series(_row(4, "marl", "a", 0.4, 0.01))) == "`a` 1.10, 40%"
    assert leader_text(pd.Series(_row(4, "marl", "a", 0, 0.25))) == "`a` 75% met"
    assert leader_text(None) == "–"
