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
from sagin_bench.scaling_report import TRAINING_COLUMNS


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
    row = pd.DataFrame([dict.fromkeys(TRAINING_COLUMNS, 0) | {"family": "scale_j4", "method": "neurcomm",
                                                              "git_commit": "c1"}])
    assert not scaling._trained(cfg, row, "scale_j4", "c1")                      # nothing exported yet
    (tmp_path / "scale_j4__neurcomm.json").write_text(json.dumps({"config": dataclasses.asdict(cfg)}))
    assert scaling._trained(cfg, row, "scale_j4", "c1")
    assert not scaling._trained(cfg, row, "scale_j4", "c2")                      # trained at another commit
    assert not scaling._trained(cfg, row.iloc[:0], "scale_j4", "c1")             # its compute was not recorded
    assert not scaling._trained(dataclasses.replace(cfg, steps=cfg.steps * 2), row, "scale_j4", "c1")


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
    assert order == ["scale_j16__neurcomm", "scale_j8__neurcomm", "scale_j4__neurcomm"]
    rows = scaling.read_training(tmp_path)
    assert rows["family"].tolist() == ["scale_j4", "scale_j16", "scale_j64"]          # j8 failed: no row
    assert rows.set_index("family").loc["scale_j16", "uav_steps"] == 640 * 16


def test_the_runner_is_asked_for_the_member_with_the_sweep_flags() -> None:
    args = argparse.Namespace(instances="0-4", seeds="0", budget="quick", out="results/scaling", jobs=2,
                              executor="ray", job_timeout=900.0)
    argv = scaling.sweep_argv(16, ["hover", "sca_oracle"], args)
    assert argv[argv.index("--scenario") + 1].endswith("scaling/scale_j16.toml")
    assert argv[argv.index("--executor") + 1] == "ray" and argv[argv.index("--job-timeout") + 1] == "900"
    solvers = scaling.sweep_solvers(["neurcomm"])
    assert {"sca_oracle", "nlp_oracle", "patrol", "neurcomm", "neurcomm_greedy"} <= set(solvers)
    assert "ia2c" not in solvers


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
