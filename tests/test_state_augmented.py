"""Issue 35: per-GT paced multipliers fed to the policy (state-augmented C2), and size-free policies that play every J
and K: the multipliers follow the instance, a served GT stops pulling, a binding demand's multiplier rises while a
slack one's falls to 0; one randomly initialised size-free policy plays three sizes into plans the evaluator scores,
draws differently with two seeds, and round-trips through its policy file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from agents import solver as marl_solver
from agents.checkpoint import CheckpointError, policy_from_record, policy_record
from agents.lagrangian import PacedMultipliers, credit_voters
from agents.rollout import Collector, demand_bits, play_episode
from agents.solver import QUICK
from agents.tokens import TOKEN_FEATURES, TOKEN_NAMES, split_tokens
from agents.train import build_policy
from sagin_bench.env import BatchedEnv
from sagin_bench.evaluate import evaluate
from sagin_bench.scenario import load_scenario

SIZE_FREE = dataclasses.replace(QUICK, hidden=8, size_free=1, threads=1, num_envs=2)
J16 = Path(__file__).resolve().parents[1] / "scenarios" / "scaling" / "scale_j16.toml"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _env(family: str | Path, instance: int, copies: int = 1, record: bool = True) -> BatchedEnv:
    return BatchedEnv(load_scenario(family, instance), copies, SIZE_FREE.env_options(record=record))


def test_a_served_gt_stops_pulling_its_multiplier_falls_and_its_bonus_is_zero() -> None:
    m = PacedMultipliers(step=0.5, window=5, init=1.0)
    m.start(torch.tensor([4.0, 4.0], dtype=torch.float64), num_envs=1, num_slots=20)
    bits = torch.zeros(1, 2, dtype=torch.float64)
    for n in range(1, 6):                                  # GT 0 gets its whole demand in slot 1, GT 1 its pace
        bits = bits + torch.tensor([[4.0 if n == 1 else 0.0, 0.2]], dtype=torch.float64)
        m.after_slot(n, bits)
    assert m.values[0, 0] == pytest.approx(0.5)            # one window met: fell by eta
    assert m.values[0, 1] == pytest.approx(1.0)            # on pace (1 / 4 of its demand in 5 of 20 slots): unchanged
    assert float(m.bonus(bits, bits + torch.tensor([[3.0, 0.0]], dtype=torch.float64))) == 0.0     # more for GT 0
    assert float(m.bonus(bits, bits + torch.tensor([[0.0, 0.4]], dtype=torch.float64))) == pytest.approx(0.1)


def test_two_gt_toy_the_binding_demand_rises_and_the_slack_one_falls_to_zero() -> None:
    m = PacedMultipliers(step=0.5, window=5, init=1.0)
    m.start(torch.tensor([100.0, 10.0], dtype=torch.float64), num_envs=1, num_slots=40)
    bits = torch.zeros(1, 2, dtype=torch.float64)
    for n in range(1, 41):                                 # GT 0 gets 1 bit a slot (pace 2.5), GT 1 is met in slot 1
        bits = bits + torch.tensor([[1.0, 10.0 if n == 1 else 0.0]], dtype=torch.float64)
        m.after_slot(n, bits)
        if n == 10:
            mid = m.values.clone()
    assert m.values[0, 0] > mid[0, 0] > 1.0                 # still short: keeps rising
    assert m.values[0, 1] == 0.0
    assert m.features()[0, 1] == 0.0 and m.features()[0, 0] == pytest.approx(float(torch.log1p(m.values[0, 0])))


def test_voter_credit_pays_the_served_gts_voters_the_fleets_total() -> None:
    gain = torch.tensor([[0.0, 0.3, 0.0], [0.5, 0.0, 0.0]], dtype=torch.float64)       # GT 1 served, then GT 0
    votes = torch.tensor([[1, 1, 0, 2], [0, 0, 2, 0]])
    paid = credit_voters(gain, votes)
    third = 4 / 3 * 0.5                                                                   # J g / n: 3 voters
    torch.testing.assert_close(paid, torch.tensor([[0.6, 0.6, 0.0, 0.0], [third, third, 0.0, third]],
                                                  dtype=torch.float64))
    torch.testing.assert_close(paid.sum(dim=-1), 4 * gain.sum(dim=-1))                    # J x the fleet term


def test_a_collector_with_voter_credit_trains_on_m22_plus_the_voters_share() -> None:
    """The same seeded slots with fleet and voter credit: M22 is the same, the bonus moves to the voters."""
    env = _env("paper", 1000, 2, record=False)
    policy = build_policy(SIZE_FREE, env)
    rollouts = []
    for credit in ("fleet", "voters"):
        torch.manual_seed(3)
        env = _env("paper", 1000, 2, record=False)
        rollouts.append(Collector(env, policy, PacedMultipliers(*policy.dual), credit=credit).collect(12))
    fleet, voters = rollouts
    torch.testing.assert_close(fleet.indices, voters.indices)                               # the same play
    torch.testing.assert_close(fleet.rewards.sum(dim=-1), voters.rewards.sum(dim=-1))       # the same total paid
    assert not torch.allclose(fleet.rewards, voters.rewards)                                 # ... to other UAVs
    with pytest.raises(ValueError, match="credit must be one of"):
        Collector(env, policy, None, credit="everyone")


def test_the_multipliers_follow_the_instance_without_stale_state() -> None:
    """An episode of paper (K = 6) then dense_gts (K = 36): demands, multipliers and the GT tokens switch at once."""
    torch.manual_seed(0)
    first, second = _env("paper", 1000, 2, record=False), _env("dense_gts", 1000, 2, record=False)
    policy = build_policy(SIZE_FREE, first)
    m = PacedMultipliers(*policy.dual)
    collector = Collector(first, policy, m, lambda episode: second)
    collector.collect(first.scenario.num_slots - 1)
    assert m.values.shape == (2, 6) and (m.values != 1.0).any()   # the dynamics ran... then the switch:
    collector.collect(1)                                           # the last slot of paper's episode ends it
    assert collector.env is second and collector.finished[0].multipliers.shape == (2, 6)
    torch.testing.assert_close(m.demand, demand_bits(second))
    assert m.values.shape == (2, 36) and (m.values == 1.0).all()
    rollout = collector.collect(1)
    _, tokens = split_tokens(rollout.obs[0])
    assert tokens.shape[-2:] == (36, TOKEN_FEATURES)
    lam = tokens[..., TOKEN_NAMES.index("multiplier")]
    assert torch.allclose(lam, torch.log1p(torch.tensor(1.0)).expand_as(lam))     # every GT starts at init


def test_one_size_free_policy_plays_every_size_into_scored_plans_and_round_trips() -> None:
    torch.manual_seed(0)
    policy = build_policy(SIZE_FREE, _env("dense_gts", 1000))
    assert all(p.shape[0] == 1 for p in policy.parameters())         # no per-UAV weights
    copy = policy_from_record(policy_record(policy, {}, half=False), "roundtrip")
    for family in ("paper", "dense_gts", J16):
        env = _env(family, 100)
        assert marl_solver._fits(policy, env)                        # the solver no longer refuses it
        plans = []
        for seed in (0, 1):
            torch.manual_seed(seed)
            plan, _ = play_episode(policy if seed == 0 else copy, env, greedy=False)
            ev = evaluate(env.scenario, plan)
            assert ev.other_constraints_met and ev.energy_j > 0
            plans.append(plan)
        assert (plans[0].votes != plans[1].votes).any()             # two seeds draw different actions
    torch.manual_seed(1)
    again, _ = play_episode(policy, env, greedy=False)               # the round-tripped copy played seed 1 alike
    assert (again.votes == plans[1].votes).all() and (again.cells == plans[1].cells).all()


def test_a_policy_file_with_a_bad_dual_rule_is_refused_in_one_line() -> None:
    record = policy_record(build_policy(SIZE_FREE, _env("paper", 1000)), {})
    record["dual"] = [0.5, 0, 1.0]
    with pytest.raises(CheckpointError, match="dual"):
        policy_from_record(record, "bad.pt")
