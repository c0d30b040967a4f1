"""The MARL experiment machinery: the job list, the strongest-baseline rule, skipping and resuming jobs, and a
report whose verdict on the paper's claim is computed from the data."""

from __future__ import annotations

import dataclasses
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from agents import experiment_report
from agents.experiment import main, run_experiment, run_job, write_kept_log
from agents.experiment_jobs import (
    ALPHA,
    BASELINES,
    KEPT_LOG,
    OURS,
    SCORE_METRICS,
    SEEDS,
    TRAINING_METRICS,
    ExperimentJob,
    alpha_jobs,
    comparison_jobs,
    config_difference,
    final_metrics,
    planned_jobs,
    read_log,
    read_summaries,
    read_summary,
    strongest_baseline,
)
from agents.methods import METHODS
from agents.train import LOG_COLUMNS, TrainConfig, Trainer
from sagin_bench.errors import InputError
from sagin_bench.results import ResultStore

TINY = TrainConfig(ris_mode="gradient", num_envs=1, rollout=60, hidden=8, threads=1, checkpoint_every=1, steps=180)
"""Tiny real runs on paper: one 60-slot episode per update, three updates."""


@pytest.fixture(autouse=True)
def _restore_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_the_job_list_has_the_required_shape() -> None:
    jobs = comparison_jobs()
    assert len(jobs) == 60 and len({j.label for j in jobs}) == 60
    assert Counter(j.family for j in jobs) == {"paper": 30, "dense_gts": 30}
    assert Counter(j.method for j in jobs) == dict.fromkeys(METHODS, 10)
    assert {j.alpha for j in jobs} == {0.9} and {j.seed for j in jobs} == set(range(5))
    study = alpha_jobs("dial")
    assert len(study) == 6 and {(j.family, j.method) for j in study} == {("paper", "dial")}
    assert Counter(j.alpha for j in study) == {0.8: 3, 1.0: 3} and {j.seed for j in study} == {0, 1, 2}
    assert len(planned_jobs(None)) == 66 and len({j.label for j in planned_jobs("dial")}) == 72
    assert jobs[0].label == "paper__neurcomm__a0.9__s0"


def _summary(job: ExperimentJob, base: TrainConfig, reward: float) -> dict[str, object]:
    final = dict.fromkeys(TRAINING_METRICS, 0.0) | {"spatial_reward": reward}
    return {"label": job.label, "steps": base.steps, "config": dataclasses.asdict(job.config(base)), "final": final}


def test_the_strongest_baseline_is_the_best_mean_final_reward_once_all_its_runs_exist() -> None:
    runs = [ExperimentJob("paper", m, ALPHA, s) for m in BASELINES for s in SEEDS]
    base = dataclasses.replace(TINY, steps=100)
    summaries = {j.label: _summary(j, base, 1.0 + (j.method == "fprint") + 0.1 * j.seed) for j in runs}
    assert strongest_baseline(summaries, base) == "fprint"
    assert strongest_baseline(summaries, dataclasses.replace(base, steps=200)) is None     # another budget
    assert strongest_baseline(summaries, dataclasses.replace(base, lr_actor=1e-3)) is None  # another recipe
    del summaries[runs[0].label]
    assert strongest_baseline(summaries, base) is None                     # a run missing
    summaries[runs[0].label] = {"label": runs[0].label, "steps": 100, "final": {"mean_reward": 9.0}}
    assert strongest_baseline(summaries, base) is None                     # a run by older code


def test_a_field_an_older_configuration_lacks_holds_its_default_there() -> None:
    stored = dataclasses.asdict(TINY)
    del stored["entropy_final"]                                  # written before the field existed
    assert config_difference(stored, TINY) is None
    assert config_difference(stored, dataclasses.replace(TINY, entropy_final=0.5)) == (
        "entropy_final (1.0 there, 0.5 here)")


def test_a_finished_job_is_skipped_and_an_interrupted_one_resumes(tmp_path: Path) -> None:
    out, runs = tmp_path / "marl", tmp_path / "runs"
    finished, interrupted = ExperimentJob("paper", "ia2c", ALPHA, 0), ExperimentJob("paper", "neurcomm", ALPHA, 1)
    stale = ExperimentJob("paper", "dial", ALPHA, 0)                  # a summary by older code: a metric missing
    recipe = ExperimentJob("paper", "fprint", ALPHA, 0)               # a summary of another recipe
    for job, summary in ((finished, _summary(finished, TINY, 0.0)),
                         (stale, {"label": stale.label, "steps": TINY.steps, "final": {"mean_reward": 0.0}}),
                         (recipe, _summary(recipe, dataclasses.replace(TINY, lr_actor=1e-3), 0.0))):
        (out / job.label).mkdir(parents=True)
        (out / job.label / "summary.json").write_text(json.dumps(summary))
    Trainer(interrupted.config(dataclasses.replace(TINY, steps=60)), runs / interrupted.label).train()  # 1 of 3
    patterns = [finished.label, interrupted.label, stale.label, recipe.label]
    outcomes = run_experiment(TINY, out, runs, workers=1, patterns=patterns, progress=False)
    assert outcomes == {"skipped": [finished.label], "scored": [], "trained": sorted([stale.label, recipe.label]),
                        "resumed": [interrupted.label], "failed": []}
    rows = read_log(out / interrupted.label / KEPT_LOG)
    assert [(r["episode"], r["env_steps"]) for r in rows] == [("1", "60"), ("2", "120"), ("3", "180")]
    summary = json.loads((out / interrupted.label / "summary.json").read_text())
    assert (summary["env_steps"], summary["updates"], summary["config"]["seed"]) == (180, 3, 1)
    assert math.isfinite(summary["final"]["td_error"]) and not list(out.rglob("*.tmp"))
    assert sorted(run_experiment(TINY, out, runs, 1, patterns, progress=False)["skipped"]) == sorted(patterns)
    score = {k: summary["final"].pop(k) for k in SCORE_METRICS}        # the stochastic episodes' score: in range,
    assert score["stochastic_energy_per_bit_j"] > 0 and all(0 <= score[k] <= 1 for k in SCORE_METRICS[1:])
    (out / interrupted.label / "summary.json").write_text(json.dumps(summary))  # added to a summary without it,
    assert run_job(interrupted, TINY, out, runs) == "scored"                  # the same again (seeded)
    assert {k: read_summary(out / interrupted.label / "summary.json")["final"][k] for k in SCORE_METRICS} == score
    (out / interrupted.label / "summary.json").unlink()              # a checkpoint of another configuration, and
    with pytest.raises(InputError, match="hidden"):                   # no summary saying what trained it
        run_job(interrupted, dataclasses.replace(TINY, hidden=16, steps=240), out, runs)


def test_the_kept_log_is_downsampled_keeping_the_ends(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("agents.experiment.MAX_LOG_ROWS", 5)
    rows = [dict.fromkeys(LOG_COLUMNS, "") | {"episode": str(i), "mean_reward": str(i / 3)} for i in range(1, 12)]
    assert write_kept_log(rows, tmp_path / "log.csv") == 5
    kept = read_log(tmp_path / "log.csv")
    assert [r["episode"] for r in kept] == ["1", "3", "6", "9", "11"] and kept[1]["mean_reward"] == "1"


def test_the_xz_kept_log_reads_back_as_its_csv_text(tmp_path: Path) -> None:
    rows = [dict.fromkeys(LOG_COLUMNS, "") | {"episode": str(i), "mean_reward": str(i / 7)} for i in range(1, 30)]
    write_kept_log(rows, tmp_path / "log.csv")
    write_kept_log(rows, tmp_path / KEPT_LOG)
    plain, packed = (pd.DataFrame(read_log(tmp_path / n)) for n in ("log.csv", KEPT_LOG))
    assert packed.equals(plain) and packed["mean_reward"].iloc[2] == "0.428571"
    assert (tmp_path / KEPT_LOG).stat().st_size < (tmp_path / "log.csv").stat().st_size


def _write_synthetic(out: Path, best: str) -> None:
    """Every planned job with 20 episodes: ``best`` learns fastest to the highest reward with the lowest errors."""
    rng = np.random.default_rng(0)
    for job in planned_jobs("commnet"):
        good = job.method == best
        final, rate, error = (2.0, 0.5, 0.1) if good else (1.0 + 0.1 * list(METHODS).index(job.method), 0.15, 1.0)
        rows = []
        for e in range(1, 21):
            reward = final * (1 - math.exp(-rate * e)) + 0.01 * rng.standard_normal()
            rows.append({"episode": e, "env_steps": 100 * e, "updates": e, "mean_reward": reward,
                         "spatial_reward": 3 * reward, "mean_degree": 1.0 + 0.1 * e,
                         "td_error": error * (1 + 0.05 * job.seed), "advantage_error": 2 * error, "entropy": 1.0,
                         "explained_variance": 1 - error / 2, "lagrangian": reward, "train_c2_satisfied_fraction": 1.0,
                         "multiplier_mean": 0.0,
                         "greedy_mean_reward": reward, "greedy_energy_per_bit_j": 2e-5 / final,
                         "greedy_c2_satisfied_fraction": 1.0, "wall_time_s": e})
        rows = [{k: str(v) for k, v in r.items()} for r in rows]
        write_kept_log(rows, out / job.label / KEPT_LOG)
        summary = {"label": job.label, **dataclasses.asdict(job), "steps": 2000, "env_steps": 2000, "updates": 20,
                   "train_wall_time_s": 20.0,
                   "config": dataclasses.asdict(job.config(dataclasses.replace(TINY, steps=2000))),
                   "final": final_metrics(rows) | {"stochastic_energy_per_bit_j": 3e-5 / final,
                                                   "stochastic_c2_satisfied_fraction": 0.5,
                                                   "stochastic_c2_feasible_fraction": 0.0}}
        (out / job.label / "summary.json").write_text(json.dumps(summary))


def test_the_report_writes_its_files_and_its_verdict_follows_the_data(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(experiment_report, "GRID_POINTS", 8)
    results = tmp_path / "results"
    ResultStore(results).append([{"family": "paper", "instance": 0, "solver": "hover", "seed": s, "budget": "quick",
                                  "config_hash": "synthetic", "status": "ok", "energy_per_bit_j": 2.8e-5,
                                  "c2_satisfied_fraction": 1.0}
                                 for s in (0, 1)])
    _write_synthetic(tmp_path / "ours", OURS)
    written = experiment_report.write_report(tmp_path / "ours", results, tmp_path / "docs")
    names = {p.name for p in written}
    assert {"marl.md", "learning_paper.png", "learning_dense_gts.png", "diagnostics_paper.png", "alpha_td_error.png",
            "alpha_advantage_error.png", "alpha_reward.png", "alpha_spatial_reward.png", "alpha_degree.png"} <= names
    text = (tmp_path / "docs" / "marl.md").read_text()
    assert "**Verdict: the claim holds here**" in text and "72 of 72 planned jobs" in text
    assert "**commnet**" in text and "| `hover` | records | 28.000 |" in text      # seeds said once, below
    assert "Seeds: 5 per policy trained here; records: 2." in text
    assert "| `neurcomm` | stochastic | 15.000 | 50" in text
    assert "| `neurcomm` | greedy | 10.000 | 100" in text
    assert "At alpha = 0.9: the paper table above." in text     # the alpha table leaves out the paper table's rows
    assert "at 3 of 3 alpha values" in text
    assert "Over neurcomm's and commnet's runs, per alpha:" in text and "(`records`, budget quick)" in text
    assert all(f"\n| {a:g} | " in text for a in (0.8, 0.9, 1))

    _write_synthetic(tmp_path / "theirs", "commnet")                  # the same data, another method best
    runs, logs = experiment_report.load_runs(tmp_path / "theirs", read_summaries(tmp_path / "theirs", complete=True))
    tables = {f: experiment_report.standings(runs[(runs["family"] == f) & (runs["alpha"] == ALPHA)],
                                             logs[(logs["family"] == f) & (logs["alpha"] == ALPHA)])
              for f in ("paper", "dense_gts")}
    paragraph = experiment_report.claim_paragraph(tables, None, None)
    assert "**Verdict: the claim does not hold here**" in paragraph and "best commnet" in paragraph
    assert "| 1 of 6 |" not in paragraph and "| 2 of 6 |" in paragraph


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--jobs", "0"]) == 2
    assert main(["run", "--only", "nothing*"]) == 2
    assert main(["report", "--out", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and "--jobs" in lines[0] and "--only" in lines[1] and "no finished job" in lines[2]


def test_the_behaviour_sentence_reports_first_and_final_values_and_names_clustering_only_when_seen() -> None:
    def logs(degree_end: float) -> pd.DataFrame:
        rows = [{"label": f"r{r}", "episode": e, "spatial_reward": 0.1 + 0.1 * e, "mean_reward": 0.03 - 0.001 * e,
                 "mean_degree": 1.0 + (degree_end - 1.0) * e / 9} for r in range(2) for e in range(10)]
        return pd.DataFrame(rows)

    def final(log: pd.DataFrame) -> pd.DataFrame:       # a summary's final metrics: here the last of 10 episodes
        return log.sort_values("episode").groupby("label").tail(1)

    clustered = experiment_report.behaviour_sentence(final(logs(8.0)), logs(8.0))
    assert "Over all 2 runs" in clustered and "neighbours per UAV 1 → 8 (+700 %)" in clustered
    assert "M23 reward (Mbit/J) 0.1 → 1 (+900 %)" in clustered and "learned to cluster" in clustered
    assert "learned to cluster" not in experiment_report.behaviour_sentence(final(logs(0.5)), logs(0.5))


def test_the_report_turns_scaled_rewards_and_errors_into_mbit_per_j() -> None:
    """Rewards of 0.32 at the default scale 1e-7 are 3.2e6 bits/J: 3.2 Mbit/J; a squared error scales squared."""
    frame = pd.DataFrame({"spatial_reward": [0.32], "mean_reward": [0.035], "td_error": [0.5],
                          "advantage_error": [1.0], "mean_degree": [8.0]})
    got = experiment_report.in_mbit_per_j(frame, pd.Series([1e-7]))
    assert got.iloc[0].to_dict() == pytest.approx({"spatial_reward": 3.2, "mean_reward": 0.35, "td_error": 5.0,
                                                   "advantage_error": 100.0, "mean_degree": 8.0})
