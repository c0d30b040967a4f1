"""Behaviour cloning of the oracle (agents.expert, agents.bc): the tracking expert replays a plan, cloning lowers the
imitation loss, ``--init-policy`` starts training from a policy file, the plan cache is reused, and ``neurcomm_bc``
plays its committed file or refuses without one (the committed ``paper`` policy plays a validation instance)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import expert as expert_module
from agents import solver as marl_solver
from agents.bc import CloneConfig, clone, clone_episode
from agents.checkpoint import load
from agents.expert import OraclePlans, TrackingExpert, tracked_plan
from agents.rollout import action_space
from agents.solver import QUICK
from agents.train import Trainer, main
from sagin_bench.env import BatchedEnv
from sagin_bench.errors import InputError
from sagin_bench.evaluate import evaluate
from sagin_bench.scenario import Scenario, load_scenario
from solvers.heuristics import PatrolSolver, RandomSolver
from tests.conftest import hover_plan, tiny_scenario

TOY = dataclasses.replace(QUICK, scenario="tiny", hidden=8, num_envs=4, rollout=3, steps=12, threads=1,
                          train_instances="fixed", instance=0, eval_every=1000)
"""The committed recipe (paced multipliers, GT-scored heads) at toy sizes on the tiny scenario."""


@pytest.fixture(autouse=True)
def _restore_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _space(sc: Scenario):
    env = BatchedEnv(sc, 1, TOY.env_options(record=True))
    return env, action_space(env, bool(TOY.mask_votes), TOY.slot_choices, bool(TOY.gt_heads))


def test_expert_replays_a_plan_within_one_grid_step_per_slot() -> None:
    """A random plan (one M3 move per slot) is replayed cell for cell; the patrol's too; MA and votes are the plan's,
    each duration the slot head's nearest."""
    sc = tiny_scenario()
    env, space = _space(sc)
    for plan in (RandomSolver().solve(sc, 3, "smoke").plan, PatrolSolver().solve(sc, 0, "smoke").plan):
        tracked = tracked_plan(sc, plan, space, TOY.env_options(record=True))
        step = np.abs(tracked.cells - plan.cells).sum(axis=-1)
        assert step.max() <= 1 and np.abs(tracked.levels - plan.levels).max() <= 1
        np.testing.assert_array_equal(tracked.cells, plan.cells)
        np.testing.assert_array_equal(tracked.votes, plan.votes)
        np.testing.assert_array_equal(tracked.ma, plan.ma)
        nearest = space.slot_durations_s().numpy()[np.abs(plan.slot_s[:, None] - space.slot_durations_s().numpy())
                                                   .argmin(axis=1)]
        assert (tracked.slot_s >= nearest - 1e-6).all()          # M4 may only raise the proposal
    far = hover_plan(sc)                                         # a UAV two cells off its track moves one step
    far.cells[1:, 0] = far.cells[0, 0] + np.array([2, 0])
    env.reset()
    idx = TrackingExpert(far, space).indices(env)
    assert idx.shape == (5, sc.num_uavs, 1) and int(idx[0, 0, 0]) == 2 and int(idx[0, 1, 0]) == 4   # east; hover


def test_cloning_lowers_the_imitation_loss_on_a_toy() -> None:
    torch.set_num_threads(1)
    sc = tiny_scenario()
    plan = PatrolSolver().solve(sc, 0, "smoke").plan
    cfg = CloneConfig(episodes=15, num_envs=4, lr=2e-2, learner_share=0.5, bptt=3)
    policy, losses = clone([(sc, plan)], TOY, cfg)
    env = BatchedEnv(sc, 4, TOY.env_options(record=False))
    fresh, _ = clone([(sc, plan)], TOY, dataclasses.replace(cfg, episodes=1, lr=0.0))
    held = [clone_episode(p, env, TrackingExpert(plan, p.space), torch.optim.SGD(p.parameters(), lr=0.0), 0.0, cfg,
                          torch.Generator().manual_seed(1), train=False) for p in (fresh, policy)]
    assert held[1] < 0.5 * held[0] and np.mean(losses[-5:]) < np.mean(losses[:5])


def test_init_policy_loads_the_weights_the_first_update_starts_from(tmp_path: Path, capsys) -> None:
    sc = tiny_scenario()
    source = Trainer(dataclasses.replace(TOY, seed=7), None, sc)
    source.export(tmp_path / "bc.pt", "test")
    trainer = Trainer(TOY, None, sc)
    before = {k: v.clone() for k, v in trainer.policy.state_dict().items()}
    trainer.init_policy(tmp_path / "bc.pt")
    stored = load(tmp_path / "bc.pt")["state"]
    lstm = trainer.policy.state_dict()["lstm.weight"]
    assert torch.equal(lstm, stored["lstm.weight"].float()) and not torch.equal(lstm, before["lstm.weight"])
    trainer.cfg = dataclasses.replace(TOY, steps=TOY.rollout * TOY.num_envs)       # exactly one update
    trainer.train()
    moved = (trainer.policy.state_dict()["lstm.weight"] - stored["lstm.weight"].float()).abs().max()
    assert trainer.updates == 1 and float(moved) <= 1.01 * TOY.lr_actor   # one Adam step from the loaded weights
    assert main(["--out", str(tmp_path / "run"), "--resume", "--init-policy", str(tmp_path / "bc.pt")]) != 0
    assert "--init-policy: a resumed run continues from its checkpoint" in capsys.readouterr().err


def test_oracle_plans_are_cached_and_never_recomputed(tmp_path: Path, monkeypatch) -> None:
    calls: list[int] = []

    class Stub:
        def solve(self, scenario: Scenario, seed: int, budget: str):
            calls.append(scenario.instance)
            return type("R", (), {"plan": hover_plan(scenario)})()

    monkeypatch.setattr(expert_module, "load_solver", lambda name: Stub())
    store = OraclePlans(tmp_path, "paper")
    _, first = store.get(1000)
    _, again = OraclePlans(tmp_path, "paper").get(1000)
    assert calls == [1000] and store.cached() == [1000] and (tmp_path / "paper" / "plans" / "1000.json").exists()
    np.testing.assert_array_equal(first.cells, again.cells)
    with pytest.raises(InputError, match="not a training instance"):
        store.get(100)


def test_neurcomm_bc_plays_its_file_at_every_budget_or_refuses(tmp_path: Path, monkeypatch) -> None:
    sc = tiny_scenario(instance=1)
    monkeypatch.setattr(marl_solver, "CHECKPOINTS", tmp_path)
    with pytest.raises(marl_solver.NoPolicyError, match="no committed neurcomm_bc policy"):
        marl_solver.NeurCommBCSolver().solve(sc, 0, "quick")
    Trainer(TOY, None, tiny_scenario()).export(tmp_path / "tiny__neurcomm_bc.pt", "test")
    played = marl_solver.NeurCommBCGreedySolver().solve(sc, 0, "full")      # never trains on the instance
    assert played.info.extra["policy_source"] == "trained_family" and played.plan.solver == "neurcomm_bc_greedy"


def test_the_committed_paper_policy_plays_a_validation_instance() -> None:
    torch.set_num_threads(1)
    sc = load_scenario("paper", 100)
    played = marl_solver.NeurCommBCGreedySolver().solve(sc, 0, "quick")
    ev = evaluate(sc, played.plan)
    assert ev.other_constraints_met and ev.c2_satisfied_fraction == 1.0 and "paper__neurcomm_bc.pt" in played.info.notes


def test_the_runner_runs_a_learned_solver_by_default_only_where_its_policy_is_committed(tmp_path) -> None:
    from sagin_bench.run import check_arguments

    paper = check_arguments(["--scenario", "paper", "--instances", "0", "--out", str(tmp_path / "a")])
    dense = check_arguments(["--scenario", "dense_gts", "--instances", "0", "--out", str(tmp_path / "b")])
    assert {"neurcomm_bc", "neurcomm_bc_greedy", "neurcomm"} <= set(paper.solvers)
    assert "neurcomm_bc" not in dense.solvers and "neurcomm" in dense.solvers      # no dense_gts__neurcomm_bc.pt
    named = check_arguments(["--scenario", "dense_gts", "--instances", "0", "--solvers", "neurcomm_bc",
                             "--out", str(tmp_path / "c")])
    assert named.solvers == ["neurcomm_bc"]                           # named, it runs (and records why it fails)
