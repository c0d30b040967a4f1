"""Training one size-free policy on a mix of sizes (``agents.train --mix``, issue 35 item 2): episode e plays member
e mod M's fresh instance, the carry, multipliers and observation follow the member, a resumed run continues the
same member sequence bit for bit, and a mix a rollout cannot span is refused in one line; ``neurcomm_free`` plays
the exported policy at a size it did not train on."""

from __future__ import annotations

import dataclasses
import os

import pytest
import torch

from agents import solver, train
from agents.solver import NeurCommFreeGreedySolver, NeurCommFreeSolver, NoPolicyError
from agents.train import TrainConfig, Trainer
from sagin_bench.errors import InputError
from sagin_bench.evaluate import evaluate
from sagin_bench.scenario import load_scenario
from sagin_bench.scenario.scaling import member_path
from sagin_bench.scenario.splits import TRAINING_FIRST

J4, J8, J16 = (os.path.relpath(member_path(j)) for j in (4, 8, 16))
EPISODE = 100 * 2
"""Env-steps of one episode of a scaling member (N = 100 slots) in B = 2 copies."""
TINY = TrainConfig(method="neurcomm", scenario=J4, mix=f"{J4},{J8}", size_free=1, train_instances="fresh",
                   rollout=100, num_envs=2, hidden=8, steps=EPISODE, eval_every=100, threads=1)


def test_a_mix_switches_members_and_the_state_follows_the_instance_and_a_resume_continues_it(tmp_path) -> None:
    first = Trainer(TINY, tmp_path)
    assert (first.env.num_uavs, first.env.scenario.instance) == (4, TRAINING_FIRST)
    first.train()
    env, col = first.env, first.collector                 # episode 1: the J = 8 member's instance 1001
    assert (env.num_uavs, env.scenario.num_gts, env.scenario.instance) == (8, 32, TRAINING_FIRST + 1)
    assert col.carry.h.shape[:2] == (8, 2) and col.obs.shape[:2] == (2, 8)
    assert first.multipliers.values.shape == (2, 32)      # paced: one per copy and GT of the new instance
    resumed = Trainer.resume(tmp_path, steps=2 * EPISODE)
    assert resumed.env.num_uavs == 8
    resumed.train()
    whole = Trainer(dataclasses.replace(TINY, steps=2 * EPISODE), None)
    whole.train()
    assert (resumed.env.num_uavs, resumed.env.scenario.instance) == (4, TRAINING_FIRST + 2)
    for key, value in whole.policy.state_dict().items():
        assert torch.equal(value, resumed.policy.state_dict()[key]), key


def test_a_mix_needs_a_size_free_fresh_run_with_the_scenario_among_its_members() -> None:
    for change in ({"size_free": 0}, {"train_instances": "fixed"}, {"scenario": "paper"}):
        with pytest.raises(InputError, match="--mix"):
            dataclasses.replace(TINY, **change).check()
    assert TINY.members == [J4, J8] and dataclasses.replace(TINY, mix="").members == [J4]


def test_a_member_whose_episode_a_rollout_cannot_end_with_is_refused_in_one_line(tmp_path, capsys) -> None:
    argv = ["--mix", f"{J4},{J8}", "--size-free", "1", "--train-instances", "fresh", "--rollout", "30",
            "--out", str(tmp_path / "run")]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "--mix" in err and "N = 100" in err and len(err.splitlines()) == 1


def test_neurcomm_free_plays_the_mix_policy_at_a_size_it_did_not_train_on(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(solver, "CHECKPOINTS", tmp_path)
    sc = load_scenario(J16, 0)                             # J = 16, K = 64: the tiny mix trained at J = 4 and 8
    with pytest.raises(NoPolicyError, match="scale_free__neurcomm.pt; make scaling trains it"):
        NeurCommFreeSolver().solve(sc, 0, "quick")
    with pytest.raises(NoPolicyError, match="full budget"):
        NeurCommFreeSolver().solve(sc, 0, "full")
    Trainer(TINY, None).export(tmp_path / "scale_free__neurcomm.pt", "test")   # untrained: the plumbing only
    result = NeurCommFreeGreedySolver().solve(sc, 0, "quick")
    assert result.plan.solver == "neurcomm_free_greedy" and "scale_free__neurcomm.pt" in result.info.notes
    assert evaluate(sc, result.plan).energy_per_bit_j is not None        # a plan of all 16 UAVs, scored strictly
