"""The A2C trainer: it learns on a tiny scenario, resumes bit for bit, stops on a non-finite loss, refuses bad
input in one line; and the six methods as solvers."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import pytest
import torch

from agents import solver as marl_solver
from agents.checkpoint import load, policy_from_record
from agents.rollout import greedy_episode
from agents.train import LOG_COLUMNS, TrainConfig, Trainer, TrainingError, main
from sagin_bench.env import Actions, BatchedEnv
from sagin_bench.evaluate import evaluate
from tests.conftest import tiny_scenario

TINY = TrainConfig(method="neurcomm", scenario="tiny", ris_mode="gradient", num_envs=8, rollout=15, hidden=32,
                   reward_scale=1e-5, lr_actor=1e-3, threads=1, seed=0)
"""Tiny runs: many small updates (3-slot episodes) and rewards of O(1)."""


@pytest.fixture(autouse=True)
def _restore_threads():
    """The tiny runs use one torch thread; give the rest of the suite its own setting back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def random_mean_reward(cfg: TrainConfig, copies: int = 256) -> float:
    """Mean local reward of uniformly random valid actions (the ``random`` heuristic's policy)."""
    sc = tiny_scenario()
    env = BatchedEnv(sc, copies, cfg.env_options(record=False))
    gen = torch.Generator().manual_seed(0)
    total, shape = 0.0, (copies, sc.num_uavs)
    ints = lambda n: torch.randint(0, n, shape, generator=gen)  # noqa: E731
    while not env.done:
        action = Actions(hor=ints(5), ver=ints(3), ma=ints(sc.num_ma_positions), vote=ints(sc.num_gts),
                         slot=1.0 + 2.0 * torch.rand(shape, generator=gen),
                         phase=(2 * torch.rand(*shape, 2, generator=gen) - 1) * math.pi)
        total += float(env.step(action).reward.mean())
    return total / sc.num_slots


def test_short_training_beats_random_on_mean_reward() -> None:
    trainer = Trainer(dataclasses.replace(TINY, steps=20_000), None, tiny_scenario())
    trainer.train()
    _, greedy = greedy_episode(trainer.policy, trainer.eval_env)
    baseline = random_mean_reward(TINY)
    assert greedy > 1.08 * baseline, (greedy, baseline)


def _run(out: Path, updates: int) -> Trainer:
    cfg = dataclasses.replace(TINY, method="dial", rollout=5, num_envs=2, steps=updates * 10, checkpoint_every=1)
    trainer = Trainer(cfg, out, tiny_scenario())
    trainer.train()
    return trainer


def test_resume_reproduces_the_uninterrupted_run_bit_for_bit(tmp_path: Path) -> None:
    whole = _run(tmp_path / "whole", 6)                   # rollouts of 5 slots cut the 3-slot episodes mid-way
    _run(tmp_path / "parts", 3)
    resumed = Trainer.resume(tmp_path / "parts", steps=60, scenario=tiny_scenario())
    resumed.train()
    assert resumed.updates == whole.updates == 6
    for (name, a), b in zip(whole.policy.state_dict().items(), resumed.policy.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    ref, got = whole.optim.state_dict()["state"], resumed.optim.state_dict()["state"]
    assert all(torch.equal(ref[k]["exp_avg_sq"], got[k]["exp_avg_sq"]) for k in ref)
    rows = lambda p: [{k: r[k] for k in LOG_COLUMNS if k != "wall_time_s"}  # noqa: E731
                      for r in csv.DictReader((p / "log.csv").open())]
    assert rows(tmp_path / "whole") == rows(tmp_path / "parts")
    assert rows(tmp_path / "whole")[0]["greedy_energy_per_bit_j"] != ""
    saved = load(tmp_path / "parts" / "checkpoint.pt")   # weights_only=True
    assert saved["counters"]["updates"] == 6 and not list((tmp_path / "parts").glob("*.tmp"))


def test_a_non_finite_loss_stops_and_keeps_the_last_checkpoint(tmp_path: Path) -> None:
    trainer = _run(tmp_path, 1)
    before = (tmp_path / "checkpoint.pt").read_bytes()
    with torch.no_grad():
        trainer.policy.critic.weight.fill_(math.nan)
    trainer.cfg = dataclasses.replace(trainer.cfg, steps=40)
    with pytest.raises(TrainingError, match="update 2: loss is nan.*last good checkpoint"):
        trainer.train()
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


@pytest.mark.parametrize(("argv", "message"), [
    (["--alpha", "1.5"], "--alpha: must be in [0, 1]"),
    (["--method", "qmix"], "invalid choice"),
    (["--scenario", "atlantis"], "atlantis"),
    (["--resume"], "checkpoint.pt: <file>: no such file"),
])
def test_bad_cli_input_is_one_line_and_exit_2(tmp_path: Path, capsys, argv: list[str], message: str) -> None:
    assert main([*argv, "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_cli_trains_exports_and_the_policy_file_loads(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["--method", "ia2c", "--scenario", "paper", "--ris-mode", "full", "--num-envs", "2",
                 "--rollout", "30", "--hidden", "8", "--steps", "60", "--threads", "1", "--quiet",
                 "--out", str(out), "--export", str(tmp_path / "p.pt")]) == 0
    assert '"updates": 1' in capsys.readouterr().out
    record = load(tmp_path / "p.pt")
    assert record["method"] == "ia2c" and record["state"]["lstm.weight"].dtype == torch.float16
    policy = policy_from_record(record, "p.pt")                  # the full mode's wrapped-Gaussian phase head
    assert policy.space.periodic_phases and policy.actor.angle_mean.weight.shape[-1] == 256
    assert "python -m agents.train --method ia2c" in (tmp_path / "p.json").read_text()


def test_solver_without_a_fitting_policy_trains_briefly_and_says_so(tmp_path: Path, monkeypatch) -> None:
    sc = tiny_scenario()
    monkeypatch.setattr(marl_solver, "CHECKPOINTS", tmp_path)
    first = marl_solver.ConseNetSolver().solve(sc, 0, "quick")
    assert "no committed policy for family 'tiny'" in first.info.notes
    assert evaluate(sc, first.plan).feasible and first.plan.solver == "consenet"
    # a policy of another size under this family's name is not used
    trainer = Trainer(dataclasses.replace(TINY, method="consenet", steps=1, rollout=3, num_envs=1, hidden=4), None,
                      tiny_scenario(uavs={"count": 3, "start_cells": [[0, 0], [5, 5], [1, 1]],
                                          "start_levels": [50, 50, 50]}))
    trainer.export(tmp_path / "tiny__consenet.pt", "test")
    second = marl_solver.ConseNetSolver().solve(sc, 0, "quick")
    assert "does not fit" in second.info.notes and evaluate(sc, second.plan).feasible
