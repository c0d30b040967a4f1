"""The scaling sweep's driver (issue 27, ``python -m agents.scaling``): the per-size training budget, the resume
rule of its policies, the training order and its rows, the runner's command line and bad input (no training or
solver runs here)."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pandas as pd
import pytest

from agents import scaling
from agents.solver import QUICK
from sagin_bench.job import run_job
from sagin_bench.results import Job
from sagin_bench.scaling_report import TRAINING_COLUMNS
from sagin_bench.scenario.scaling import member_path


def test_every_size_gets_the_same_uav_steps_in_whole_rollouts_and_at_least_min_updates() -> None:
    per_update = QUICK.rollout * QUICK.num_envs
    for j in (4, 8, 16):
        steps = scaling.training_steps(j)
        assert steps % per_update == 0 and scaling.UAV_STEPS - j * per_update < steps * j <= scaling.UAV_STEPS
    assert scaling.training_steps(128) == scaling.MIN_UPDATES * per_update       # 800k / 128 is under 20 updates
    cfg = scaling.training_config(8, "neurcomm", 10**6, "cpu")
    assert cfg.scenario.endswith("scaling/scale_j8.toml") and not cfg.scenario.startswith("/")   # from here
    assert (cfg.train_instances, cfg.threads) == ("fresh", 1)
    assert dataclasses.replace(cfg, scenario=QUICK.scenario, steps=QUICK.steps, method=QUICK.method,
                               threads=QUICK.threads) == QUICK


def test_a_policy_is_kept_only_with_its_configuration_and_training_row_of_this_commit(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(scaling, "checkpoint_path", lambda family, method: tmp_path / f"{family}__{method}.pt")
    cfg = scaling.training_config(4, "neurcomm", 10**6, "cpu")
    item = scaling.Training("scale_j4", 4, "neurcomm", cfg, "scale_j4")
    row = pd.DataFrame([dict.fromkeys(TRAINING_COLUMNS, 0) | {"family": "scale_j4", "method": "neurcomm",
                                                              "git_commit": "c1"}])
    assert not scaling._trained(item, row, "c1")                                 # nothing exported yet
    (tmp_path / "scale_j4__neurcomm.json").write_text(json.dumps({"config": dataclasses.asdict(cfg)}))
    assert scaling._trained(item, row, "c1")
    assert not scaling._trained(item, row, "c2")                                 # trained at another commit
    assert not scaling._trained(item, row.iloc[:0], "c1")                        # its compute was not recorded
    longer = dataclasses.replace(item, cfg=dataclasses.replace(cfg, steps=cfg.steps * 2))
    assert not scaling._trained(longer, row, "c1")


def test_the_largest_size_trains_first_and_each_row_joins_what_is_on_disk(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(scaling, "checkpoint_path", lambda family, method: tmp_path / f"{family}__{method}.pt")
    order = []

    def fake_training(folder, argv):
        order.append(folder.name)
        if folder.name == "scale_j8__neurcomm":        # another process adds its row meanwhile: it must stay
            scaling.write_training(tmp_path, dict.fromkeys(TRAINING_COLUMNS, 0) | {
                "family": "scale_j64", "uavs": 64, "method": "neurcomm", "git_commit": "other"})
            return 1, 2.0, "Traceback: failed"
        return 0, 1.0, json.dumps({"env_steps": 640, "updates": 1, "episodes": 1, "wall_time_s": 0.5})

    monkeypatch.setattr(scaling, "run_training", fake_training)
    assert scaling.train_sizes([4, 16, 8], ["neurcomm"], tmp_path, tmp_path / "runs", 1, 10**4, "cpu") == 1
    assert order == ["scale_free__neurcomm", "scale_j16__neurcomm", "scale_j8__neurcomm", "scale_j4__neurcomm"]
    rows = scaling.read_training(tmp_path)
    assert rows["family"].tolist() == ["scale_j4", "scale_j16", "scale_j16", "scale_j64"]  # j8 failed: no row
    by = rows.set_index(["family", "method"])
    assert by.loc[("scale_j16", "neurcomm"), "uav_steps"] == 640 * 16
    assert by.loc[("scale_j16", "neurcomm_free"), "uav_steps"] == 640 * 4                 # a part of its J = 4 episode
    assert by.loc[("scale_j16", "neurcomm_free"), "policy"].endswith("/scale_free__neurcomm.pt")


def test_the_runner_is_asked_for_the_member_with_the_sweep_flags() -> None:
    args = argparse.Namespace(instances="0-4", seeds="0", budget="quick", out="results/scaling", jobs=2,
                              executor="ray", job_timeout=900.0)
    argv = scaling.sweep_argv(16, ["hover", "sca_oracle"], args)
    assert argv[argv.index("--scenario") + 1].endswith("scaling/scale_j16.toml")
    assert argv[argv.index("--executor") + 1] == "ray" and argv[argv.index("--job-timeout") + 1] == "900"
    solvers = scaling.sweep_solvers(["neurcomm"])
    assert {"sca_oracle", "nlp_oracle", "cell_oracle", "patrol", "neurcomm", "neurcomm_greedy", "neurcomm_free",
            "neurcomm_free_greedy"} <= set(solvers)
    assert "ia2c" not in solvers and "ia2c_free" not in scaling.sweep_solvers(["ia2c"])


def test_the_size_free_policy_trains_on_the_sizes_up_to_16_at_their_policies_uav_steps_together() -> None:
    free, *per_size = scaling.trainings([32, 4, 16, 8], ["neurcomm"], scaling.UAV_STEPS, "cpu")
    assert [t.uavs for t in per_size] == [32, 16, 8, 4] and free.policy.name == "scale_free__neurcomm.pt"
    cfg = free.cfg
    assert (cfg.size_free, cfg.train_instances, cfg.scenario) == (1, "fresh", cfg.members[0])
    assert [m.rsplit("scale_j", 1)[1] for m in cfg.members] == ["4.toml", "8.toml", "16.toml"]
    cycle = 100 * QUICK.num_envs                                   # one N = 100 episode of each member per cycle
    assert cfg.steps % (3 * cycle) == 0
    matched = sum(scaling.training_steps(j) * j for j in (4, 8, 16))
    assert abs(scaling.uav_steps_of(cfg, cfg.steps) - matched) <= cycle * 28 / 2        # the nearest whole cycle
    assert scaling.uav_steps_of(cfg, 2 * 100 * QUICK.num_envs + 7) == cycle * 12 + 7 * 16
    assert scaling.trainings([32, 64], ["neurcomm"], scaling.UAV_STEPS, "cpu")[0].uavs == 64    # none <= 16


@pytest.mark.parametrize(("argv", "flag"), [
    (["--sizes", "4"], "--write-committed"),
    (["--sizes", "3", "--skip-training"], "--sizes"),
    (["--methods", "nope", "--skip-training"], "--methods"),
    (["--jobs", "0", "--skip-training"], "--jobs"),
    (["--train-only", "--skip-training"], "--train-only"),
    (["--train-only"], "--train-only"),
])
def test_bad_input_is_one_line_naming_the_flag(argv, flag, capsys) -> None:
    assert scaling.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert flag in err and len(err.splitlines()) == 1


def test_the_single_cell_oracles_on_a_member_with_cells_are_failed_records_not_a_crash() -> None:
    for name in ("sca_oracle", "nlp_oracle"):
        job = Job(family="scale_j8", instance=0, solver=name, seed=0, budget="quick", source=str(member_path(8)))
        record = run_job(job, False, "test")["record"]
        assert record["status"] == "failed" and "did not start" in record["error"] and "2 cells" in record["error"]
