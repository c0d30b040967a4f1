"""The committed MARL experiments (results/marl/) are the whole planned job list, trained by one clean commit with
the current recipe (``agents.experiment_jobs.BASE``), and docs/results/marl.md is exactly what the report makes of
them."""

from pathlib import Path

from agents.experiment_jobs import BASE, SCORE_METRICS, is_finished, planned_jobs, read_summaries, strongest_baseline
from agents.experiment_report import write_report

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "marl"


def test_every_planned_job_is_committed_finished_with_the_current_recipe_by_one_clean_commit() -> None:
    summaries = read_summaries(OUT, complete=True)
    jobs = planned_jobs(strongest_baseline(summaries, BASE))
    assert sorted(summaries) == sorted(j.label for j in jobs)
    assert all(is_finished(summaries[j.label], j.config(BASE)) for j in jobs)
    assert all(set(SCORE_METRICS) <= set(s["final"]) for s in summaries.values())
    commits = {s["git_commit"] for s in summaries.values()}
    assert len(commits) == 1 and not commits.pop().endswith("-dirty")


def test_the_committed_report_is_what_the_committed_runs_give(tmp_path: Path) -> None:
    written = write_report(OUT, ROOT / "results", tmp_path)
    made = written[0].read_text().replace(f"{ROOT}/", "")
    assert (ROOT / "docs" / "results" / "marl.md").read_text() == made
    assert {p.name for p in written[1:]} <= {p.name for p in (ROOT / "docs" / "results" / "marl").glob("*.png")}
