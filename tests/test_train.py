"""The A2C trainer: GAE / M24 targets, PopArt statistics, the C2 multipliers by hand; it learns on a tiny scenario
(the Lagrangian rises, the critic explains the returns), resumes bit for bit, stops on a non-finite loss, refuses
bad input in one line; and the six methods as solvers (committed policy or a failed record)."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import solver as marl_solver
from agents.a2c import lambda_returns, update_value_statistics
from agents.checkpoint import CheckpointError, load, policy_from_record, save_atomic
from agents.lagrangian import DemandMultipliers
from agents.methods import METHODS
from agents.rollout import Collector, action_space
from agents.train import LOG_COLUMNS, TrainConfig, Trainer, TrainingError, main
from sagin_bench.env import BatchedEnv
from sagin_bench.env.returns import spatially_discounted_rewards, spatiotemporal_returns
from sagin_bench.errors import InputError
from sagin_bench.evaluate import evaluate
from sagin_bench.solver import load_solver
from tests.conftest import tiny_scenario

TINY = TrainConfig(method="neurcomm", scenario="tiny", num_envs=16, rollout=3, hidden=16, lr_actor=3e-3,
                   lr_critic=3e-3, reward_scale=1e-5, lagrange_lr=0.0, lagrange_init=2.0, threads=1, seed=0,
                   constraint="lagrangian")
"""Tiny runs: one 3-slot episode per update, rewards of O(1), fixed multipliers (a fixed Lagrangian to raise)."""


@pytest.fixture(autouse=True)
def _restore_threads():
    """The tiny runs use one torch thread; give the rest of the suite its own setting back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_lambda_returns_are_m24_at_lambda_1_and_one_step_targets_at_0() -> None:
    torch.manual_seed(0)
    t, b, j = 5, 3, 4
    rewards, values, bootstrap = torch.rand(t, b, j), torch.rand(t, j, b), torch.rand(j, b)
    hops = torch.randint(0, 3, (t, b, j, j)).float()
    dones = torch.tensor([False, True, False, False, False])
    m23 = spatially_discounted_rewards(rewards, hops, 0.9).transpose(1, 2)
    m24 = spatiotemporal_returns(rewards, hops, bootstrap.T, 0.9, 0.9, dones.unsqueeze(-1).expand(t, b))
    torch.testing.assert_close(lambda_returns(m23, values, bootstrap, dones, 0.9, 1.0), m24.transpose(1, 2))
    following = torch.cat((values[1:], bootstrap.unsqueeze(0)))
    following[1] = 0.0                                                      # slot 1 ends an episode
    torch.testing.assert_close(lambda_returns(m23, values, bootstrap, dones, 0.9, 0.0), m23 + 0.9 * following)


def test_popart_statistics_are_the_targets_moments_and_values_are_preserved() -> None:
    """The first two calls average exactly (steps 1, 1/2): mean and std of both batches pooled; V is unchanged."""
    torch.manual_seed(0)
    space = action_space(BatchedEnv(tiny_scenario(), 1))
    policy = METHODS["ia2c"](2, 4, space, hidden=8).double()
    h, adj = torch.randn(2, 5, 8, dtype=torch.float64), torch.zeros(5, 2, 2, dtype=torch.bool)
    onehot = torch.zeros(2, 5, space.onehot_dim, dtype=torch.float64)
    first, second = 3.0 + 2.0 * torch.randn(7, 2, 5, dtype=torch.float64), torch.randn(7, 2, 5, dtype=torch.float64)
    obs = torch.rand(5, 2, 4, dtype=torch.float64)
    before = policy.value(h, adj, onehot, obs)
    update_value_statistics(policy, first, rate=0.01)
    update_value_statistics(policy, second, rate=0.01)
    both = torch.cat((first, second)).transpose(0, 1).reshape(2, -1)
    torch.testing.assert_close(policy.value_mean.squeeze(-1), both.mean(dim=1))
    torch.testing.assert_close(policy.value_std.squeeze(-1), both.std(dim=1, unbiased=False))
    torch.testing.assert_close(policy.value(h, adj, onehot, obs), before)
    assert int(policy.value_updates) == 2


def test_multiplier_update_bonus_and_penalty_by_hand() -> None:
    """D = (2, 4) bits; two copies deliver (1, 4) and (3, 8): g = mean(clip(1 - b / D, -1, 1)) = (0, -0.5)."""
    m = DemandMultipliers(torch.tensor([2.0, 4.0]), lr=0.1, init=1.0, shared=False)
    bits = torch.tensor([[1.0, 4.0], [3.0, 8.0]], dtype=torch.float64)
    torch.testing.assert_close(m.penalty(bits), torch.tensor([0.5, 0.0], dtype=torch.float64))   # lambda = 1
    torch.testing.assert_close(m.update(bits), torch.tensor([0.0, -0.5], dtype=torch.float64))
    torch.testing.assert_close(m.values, torch.tensor([1.0, 0.95], dtype=torch.float64))
    # a slot taking copy 0 from (0, 3) to (1, 5) bits: 1 * (0.5 - 0) + 0.95 * (1 - 0.75) = 0.7375
    before, after = torch.tensor([[0.0, 3.0]], dtype=torch.float64), torch.tensor([[1.0, 5.0]], dtype=torch.float64)
    torch.testing.assert_close(m.bonus(before, after), torch.tensor([0.7375], dtype=torch.float64))
    # shared: mean relative shortfall s = (mean(0.5, 0), mean(0, 0)) = (0.25, 0); step 0.1 * (0.125 - 0.02)
    shared = DemandMultipliers(torch.tensor([2.0, 4.0]), lr=0.1, init=1.0, shared=True, target=0.02)
    torch.testing.assert_close(shared.shortfall(bits), torch.tensor([0.25, 0.0], dtype=torch.float64))
    shared.update(bits)
    torch.testing.assert_close(shared.values, torch.tensor([1.0105], dtype=torch.float64))
    low = DemandMultipliers(torch.tensor([2.0, 4.0]), lr=10.0, init=1.0, shared=False)
    low.update(bits)
    assert low.values.tolist() == [1.0, 0.0]                                # projected onto lambda >= 0


def test_over_serving_one_gt_cannot_lower_the_shared_multiplier_while_another_is_short() -> None:
    """The flaw of the earlier shared step, mean_k clip(1 - b_k / D_k, -1, 1): a GT served nothing (+1) and one
    served twice its demand (-1) cancelled, so the fleet could lower lambda by over-serving the GTs it reaches."""
    m = DemandMultipliers(torch.tensor([4.0, 4.0]), lr=0.1, init=1.0, shared=True, target=0.02)
    m.update(torch.tensor([[0.0, 8.0]], dtype=torch.float64))       # GT 0 short by all, GT 1 served twice
    torch.testing.assert_close(m.values, torch.tensor([1.048], dtype=torch.float64))   # 1 + 0.1 (0.5 - 0.02)
    surplus = DemandMultipliers(torch.tensor([4.0, 4.0]), lr=0.1, init=1.0, shared=True, target=0.02)
    surplus.update(torch.tensor([[0.0, 400.0]], dtype=torch.float64))   # any surplus: the same step
    torch.testing.assert_close(surplus.values, m.values)
    met = DemandMultipliers(torch.tensor([4.0, 4.0]), lr=0.1, init=1.0, shared=True, target=0.02)
    met.update(torch.tensor([[3.96, 4.0], [4.0, 9.0]], dtype=torch.float64))   # s = 0.005, 0: within delta
    torch.testing.assert_close(met.values, torch.tensor([1.0 + 0.1 * (0.0025 - 0.02)], dtype=torch.float64))
    assert met.values.item() < 1.0                                   # lambda falls once demands are met to delta
    with pytest.raises(ValueError, match="target must be in"):
        DemandMultipliers(torch.ones(2), 0.1, 1.0, shared=True, target=1.0)


def lagrangian(trainer: Trainer, copies: int = 512) -> float:
    """Mean per-UAV Lagrangian of the stochastic policy over ``copies`` episodes (the trainer's multipliers)."""
    env = BatchedEnv(trainer.scenario, copies, trainer.cfg.env_options(record=False))
    fixed = DemandMultipliers(trainer.multipliers.demand, 0.0, 0.0, False)
    fixed.values = trainer.multipliers.values.clone()
    collector = Collector(env, trainer.policy, fixed)
    torch.manual_seed(1)
    collector.collect(trainer.scenario.num_slots)
    return collector.finished[0].lagrangian


def test_a_short_run_raises_the_lagrangian_and_the_critic_explains_the_returns() -> None:
    trainer = Trainer(dataclasses.replace(TINY, steps=16 * 3 * 150), None, tiny_scenario())
    start = lagrangian(trainer)
    evs = []
    while trainer.env_steps < 16 * 3 * 150:
        trainer.cfg = dataclasses.replace(trainer.cfg, steps=trainer.env_steps + 48)
        trainer.train()
        evs.append(trainer.last_stats.explained_variance)
    end = lagrangian(trainer)
    assert end > start + 0.1 * abs(start), (start, end)
    assert sum(evs[-20:]) / 20 > 0.5, evs[-20:]


FRESH = dataclasses.replace(TINY, method="dial", scenario="paper", rollout=25, num_envs=2, hidden=4,
                            train_instances="fresh", instance=100, lagrange_lr=0.5, grad_ratio_every=2)
"""Fresh ``paper`` instances every 60-slot episode, rollouts of 25 slots, shared moving multipliers."""


PACED = dataclasses.replace(FRESH, constraint="paced", size_free=1, validate_every=2, validation_instances=1)
"""``FRESH`` with the paced multipliers, a size-free policy and the validation score every 2 episodes."""


def _run(out: Path, updates: int, fresh: bool | str = False) -> Trainer:
    base = (PACED if fresh == "paced" else FRESH) if fresh else dataclasses.replace(
        TINY, method="dial", rollout=5, num_envs=2, lagrange_lr=0.5, grad_ratio_every=2)
    cfg = dataclasses.replace(base, steps=updates * base.rollout * 2, checkpoint_every=1)
    trainer = Trainer(cfg, out, None if fresh else tiny_scenario())
    trainer.train()
    return trainer


def test_fresh_instances_switch_the_demands_the_bonus_and_the_dual_step_see() -> None:
    """Every episode of a fresh-instance run plays another instance; the multipliers must use that instance's D_k
    (before the fix they kept the first training instance's demands for the whole run)."""
    cfg = dataclasses.replace(FRESH, scenario="deep_urban", steps=3 * 80 * 2, rollout=80)   # demands vary by instance
    trainer = Trainer(cfg)
    demands = []
    seen = []
    original_update = trainer.multipliers.update

    def spy(bits: torch.Tensor) -> torch.Tensor:
        seen.append(trainer.multipliers.demand.clone())     # what the dual step divides by
        demands.append(torch.as_tensor(trainer.env.scenario.gts.demand_bits, dtype=torch.float64))
        return original_update(bits)

    trainer.multipliers.update = spy
    trainer.train()
    assert len(seen) == 3
    assert not torch.equal(demands[0], demands[1])            # the instances' demands differ
    for used, own in zip(seen, demands, strict=True):
        torch.testing.assert_close(used, own)
    now = torch.as_tensor(trainer.env.scenario.gts.demand_bits, dtype=torch.float64)
    torch.testing.assert_close(trainer.multipliers.demand, now)   # the bonus of the next episode: its own demands
    bits = torch.as_tensor(now).unsqueeze(0)                     # every demand exactly met ...
    torch.testing.assert_close(trainer.multipliers.penalty(bits), torch.zeros(1, dtype=torch.float64))
    torch.testing.assert_close(trainer.multipliers.violation(bits), torch.zeros(now.numel(), dtype=torch.float64))


def test_per_gt_multipliers_refuse_an_instance_with_another_number_of_gts() -> None:
    m = DemandMultipliers(torch.ones(3), 0.1, 1.0, shared=False)
    with pytest.raises(ValueError, match="per-GT"):
        m.set_demand(torch.ones(4))


@pytest.mark.parametrize("fresh", [False, True, "paced"])
def test_resume_reproduces_the_uninterrupted_run_bit_for_bit(tmp_path: Path, fresh: bool | str) -> None:
    whole = _run(tmp_path / "whole", 6, fresh)       # rollouts of 5 (25) slots cut the 3 (60)-slot episodes mid-way
    _run(tmp_path / "parts", 3, fresh)
    state = load(tmp_path / "parts" / "checkpoint.pt")
    del state["config"]["entropy_final"]               # a checkpoint written before the field existed
    save_atomic(state, tmp_path / "parts" / "checkpoint.pt")
    log = tmp_path / "parts" / "log.csv"
    before = (log.stat().st_ino, log.stat().st_mtime_ns)
    scenario = None if fresh else tiny_scenario()
    Trainer.resume(tmp_path / "parts", scenario=scenario)   # a log that ends at the checkpoint is not rewritten
    assert (log.stat().st_ino, log.stat().st_mtime_ns) == before
    lines = log.read_text().splitlines()
    log.write_text("\n".join([*lines, lines[-1].replace(lines[-1].split(",")[0], "99", 1)]) + "\n")
    resumed = Trainer.resume(tmp_path / "parts", steps=whole.env_steps, scenario=scenario)
    resumed.train()
    assert resumed.updates == whole.updates == 6
    assert torch.equal(resumed.multipliers.values, whole.multipliers.values)
    assert resumed.env.scenario.instance == whole.env.scenario.instance
    for (name, a), b in zip(whole.policy.state_dict().items(), resumed.policy.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    ref, got = whole.optim.state_dict()["state"], resumed.optim.state_dict()["state"]
    assert all(torch.equal(ref[k]["exp_avg_sq"], got[k]["exp_avg_sq"]) for k in ref)
    rows = lambda p: [{k: r[k] for k in LOG_COLUMNS if k != "wall_time_s"}  # noqa: E731
                      for r in csv.DictReader((p / "log.csv").open())]
    assert rows(tmp_path / "whole") == rows(tmp_path / "parts")
    assert rows(tmp_path / "whole")[0]["greedy_energy_per_bit_j"] != ""
    assert rows(tmp_path / "whole")[0]["explained_variance"] != "" and rows(tmp_path / "whole")[0]["grad_ratio"] != ""
    if fresh == "paced":
        assert rows(tmp_path / "whole")[1]["val_greedy_uj_per_bit"] != ""
        assert 0.0 <= float(rows(tmp_path / "whole")[0]["multiplier_positive_fraction"]) <= 1.0
    saved = load(tmp_path / "parts" / "checkpoint.pt")   # weights_only=True
    assert saved["counters"]["updates"] == 6 and not list((tmp_path / "parts").glob("*.tmp"))


def test_resume_refuses_a_fresh_instance_run_from_before_the_shared_tolerance(tmp_path: Path) -> None:
    """Such a run's shared multiplier followed a dual rule that no longer exists: resuming it would silently change
    its recipe mid-run."""
    _run(tmp_path / "old", 1, fresh=True)
    state = load(tmp_path / "old" / "checkpoint.pt")
    del state["config"]["lagrange_target"]
    save_atomic(state, tmp_path / "old" / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="lagrange_target"):
        Trainer.resume(tmp_path / "old")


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


def test_solver_without_a_fitting_policy_fails_and_says_so(tmp_path: Path, monkeypatch) -> None:
    """Quick budget: no committed policy, one of other sizes, or one trained on the very instance is an error (the
    runner's failed record), never an untrained network's plan or a score on training data; a fitting one is played
    from the job's seed (same seed, same plan) or greedily."""
    trained_on = tiny_scenario()                       # the policies below train on instance 0 (fixed)
    sc = tiny_scenario(instance=1)                     # and are scored on instance 1, the same layout
    monkeypatch.setattr(marl_solver, "CHECKPOINTS", tmp_path)
    with pytest.raises(marl_solver.NoPolicyError, match="no committed consenet policy for family 'tiny'"):
        marl_solver.ConseNetSolver().solve(sc, 0, "quick")
    small = tiny_scenario(uavs={"count": 3, "start_cells": [[0, 0], [5, 5], [1, 1]], "start_levels": [50, 50, 50]})
    other = Trainer(dataclasses.replace(TINY, method="consenet", steps=3, num_envs=1, hidden=4), None, small)
    other.export(tmp_path / "tiny__consenet.pt", "test")
    with pytest.raises(marl_solver.NoPolicyError, match="does not fit"):
        marl_solver.ConseNetSolver().solve(sc, 0, "smoke")
    fitting = Trainer(dataclasses.replace(TINY, method="consenet", steps=3, num_envs=1, hidden=4), None, trained_on)
    fitting.export(tmp_path / "tiny__consenet.pt", "test")
    with pytest.raises(marl_solver.TrainedInstanceError, match="trained on tiny instances 0: instance 0"):
        marl_solver.ConseNetSolver().solve(trained_on, 0, "quick")
    first, again = (marl_solver.ConseNetSolver().solve(sc, 0, "quick") for _ in range(2))
    assert first.info.extra["policy_source"] == "trained_family" and "seed 0" in first.info.notes
    assert evaluate(sc, first.plan).other_constraints_met and first.plan.solver == "consenet"
    assert np.array_equal(first.plan.cells, again.plan.cells) and np.array_equal(first.plan.votes, again.plan.votes)
    plans = [marl_solver.ConseNetSolver().solve(sc, seed, "quick").plan for seed in range(1, 6)]
    assert any(not np.array_equal(p.votes, first.plan.votes) or not np.array_equal(p.cells, first.plan.cells)
               for p in plans)                                            # the seed draws the actions
    greedy = marl_solver.ConseNetSolver(greedy=True).solve(sc, 0, "quick")
    assert "greedy" in greedy.info.notes and marl_solver.ConseNetSolver.family == "marl"
    twin = load_solver("consenet_greedy")             # the registered greedy twin plays the same policy's argmax
    assert (twin.method, twin.family, twin.seeded, marl_solver.ConseNetSolver.seeded) == ("consenet", "marl", False,
                                                                                          True)
    played = twin.solve(sc, 3, "quick").plan
    assert played.solver == "consenet_greedy" and np.array_equal(played.cells, greedy.plan.cells)
    assert np.array_equal(played.votes, greedy.plan.votes)


def test_entropy_bonus_falls_linearly_to_its_final_fraction() -> None:
    cfg = dataclasses.replace(TINY, entropy_beta=0.02, entropy_final=0.25, steps=1000)
    assert [cfg.loss_weights(env_steps=n).entropy_beta for n in (0, 500, 1000, 4000)] == pytest.approx(
        [0.02, 0.0125, 0.005, 0.005])
    assert TINY.loss_weights(env_steps=10**6).entropy_beta == TINY.entropy_beta   # default 1: constant


def test_a_run_whose_entropy_bonus_anneals_uses_it_and_cannot_be_extended(tmp_path: Path, monkeypatch) -> None:
    from agents import train as train_module

    betas = []
    update = train_module.a2c_update
    monkeypatch.setattr(train_module, "a2c_update",
                        lambda p, o, r, w: betas.append(w.entropy_beta) or update(p, o, r, w))
    cfg = dataclasses.replace(TINY, method="ia2c", num_envs=2, steps=18, entropy_final=0.0)    # 3 updates of 6
    Trainer(cfg, tmp_path, tiny_scenario()).train()
    assert betas == pytest.approx([TINY.entropy_beta * f for f in (1, 2 / 3, 1 / 3)])
    with pytest.raises(InputError, match="--steps: cannot move the end of a run whose entropy bonus anneals"):
        Trainer.resume(tmp_path, steps=24, scenario=tiny_scenario())
    assert Trainer.resume(tmp_path, steps=18, scenario=tiny_scenario()).env_steps == 18


def test_retrain_commands_carry_the_family_settings(tmp_path) -> None:
    from agents import retrain

    dense, paper = (retrain.train_argv(f, "ia2c", tmp_path) for f in ("dense_gts", "paper"))
    assert dense[dense.index("--entropy-final") + 1] == "0.0" and "--entropy-final" not in paper
    assert dense[dense.index("--steps") + 1] == str(retrain.budget_steps("dense_gts", "ia2c"))
    for argv in (dense, paper):                             # the stopping rule: about VALIDATIONS validations a run
        every, patience = int(argv[argv.index("--validate-every") + 1]), int(argv[argv.index("--patience") + 1])
        assert patience == retrain.PATIENCE and every >= 1
    assert int(paper[paper.index("--validate-every") + 1]) == 400_000 // (32 * 60) // retrain.VALIDATIONS


def test_retrain_runs_the_trainer_and_stops_at_the_first_failure(tmp_path, monkeypatch, capsys) -> None:
    """``make retrain``'s driver: each policy is one trainer subprocess whose output lands in its run folder; a
    failed one is reported and no further run starts (with one job at a time the second never runs)."""
    from agents import retrain

    monkeypatch.setattr(retrain, "train_argv", lambda family, method, runs, committed: ["--method", method, "--steps",
                                                                                       "-5", "--out", str(runs / "x")])
    assert retrain.main(["--families", "paper", "--methods", "ia2c,dial", "--jobs", "1", "--runs", str(tmp_path)]) != 0
    out = capsys.readouterr().out
    assert "retrain: paper ia2c FAILED" in out and "paper dial" not in out
    assert [p.name for p in tmp_path.iterdir()] == ["paper__ia2c"]
    assert "--steps: '-5' is not a whole number" in (tmp_path / "paper__ia2c" / "train.out").read_text()
