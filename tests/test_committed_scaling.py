"""The committed scaling study (results/scaling/) is every job of ``make scaling``, from one clean commit that also
trained every size's committed policy, and docs/results/scaling.md is exactly what the report makes of it."""

from pathlib import Path

import pandas as pd

from agents.scaling import DEFAULT_INSTANCES, DEFAULT_METHODS, sweep_solvers
from sagin_bench.results import ResultStore, check_provenance
from sagin_bench.scaling_report import FIGURE_DIR, PAGE, TRAINING_FILE, write_scaling_report
from sagin_bench.scenario.scaling import SIZES, family_name

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "scaling"


def test_every_job_of_the_sweep_is_recorded_once_by_one_clean_commit_that_trained_the_policies() -> None:
    df = ResultStore(OUT).load()
    commit = check_provenance(df, "results/scaling")
    first, last = map(int, DEFAULT_INSTANCES.split("-"))
    planned = {(family_name(j), s, i) for j in SIZES for s in sweep_solvers(DEFAULT_METHODS)
               for i in range(first, last + 1)}
    recorded = list(zip(df["family"], df["solver"], df["instance"], strict=True))
    assert len(recorded) == len(set(recorded)) and set(recorded) == planned
    training = pd.read_csv(OUT / TRAINING_FILE)
    assert sorted(training["uavs"]) == sorted(SIZES) and set(training["method"]) == set(DEFAULT_METHODS)
    assert set(training["git_commit"]) == {commit}
    assert all((ROOT / p).is_file() and (ROOT / p).with_suffix(".json").is_file() for p in training["policy"])


def test_the_committed_page_is_what_the_committed_records_give(tmp_path: Path) -> None:
    made = write_scaling_report(OUT, tmp_path).read_text().replace(f"{OUT}", "results/scaling")
    assert (ROOT / "docs" / "results" / PAGE).read_text() == made
    assert {p.name for p in (tmp_path / FIGURE_DIR).glob("*.png")} \
        <= {p.name for p in (ROOT / "docs" / "results" / FIGURE_DIR).glob("*.png")}
