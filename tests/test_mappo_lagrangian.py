"""MAPPO-Lagrangian: the in-house paced multipliers in MAPPO's env, its validation, stop and policy files."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from tensordict.nn import InteractionType, set_interaction_type  # noqa: E402

from agents import mappo, mappo_env, mappo_train  # noqa: E402
from agents.checkpoint import save_atomic  # noqa: E402
from agents.lagrangian import PacedMultipliers  # noqa: E402
from agents.mappo_train import Validation, train  # noqa: E402
from agents.policy_log import compact_frame  # noqa: E402
from agents.rollout import Collector  # noqa: E402
from agents.train import TrainConfig, build_policy  # noqa: E402
from agents.validation import COLUMNS  # noqa: E402
from sagin_bench.env import BatchedEnv, EnvOptions  # noqa: E402
from sagin_bench.env.torchrl_env import GROUP  # noqa: E402
from sagin_bench.evaluate import evaluate  # noqa: E402
from sagin_bench.scenario import scenario_from_dict  # noqa: E402
from tests.conftest import tiny_doc  # noqa: E402

PACED = mappo.MappoConfig(action_format="multidiscrete", mask_votes=True, constraint="paced", demand_bonus=0.0)
SLOTS = 12


def tiny(demand: tuple[float, float] = (4e6, 8e6)):
    """The tiny instance with ``SLOTS`` slots and demands that bind for a while (the multipliers move)."""
    return scenario_from_dict(tiny_doc(slots=SLOTS, gts={"demand_bits": list(demand)}), "tiny")


def test_the_dual_rule_is_the_in_house_default() -> None:
    cfg = TrainConfig()
    assert {"dual_step": cfg.dual_step, "dual_window": cfg.dual_window,
                                      "lagrange_init": cfg.lagrange_init} == mappo_train.PACED_DUAL
    assert PACED.dual == (cfg.dual_step, cfg.dual_window, cfg.lagrange_init)


def test_features_and_reward_equal_the_in_house_collectors() -> None:
    """The same actions in the in-house Collector (paced multipliers) and in MAPPO-Lagrangian's env give, slot by
    slot, the same observation (multiplier features included) and the same reward (M22 plus the demand term)."""
    sc, b = tiny(), 3
    cfg = mappo.MappoConfig(constraint="paced", demand_bonus=0.0)
    options = EnvOptions(ris_mode=cfg.ris_mode, observation=cfg.observation, reward=cfg.reward,
                         reward_scale=cfg.reward_scale, record=False)
    env = BatchedEnv(sc, b, options)
    torch.manual_seed(0)
    collector = Collector(env, build_policy(TrainConfig(), env), PacedMultipliers(*cfg.dual))
    taken = []
    step = env.step
    env.step = lambda action: taken.append(action) or step(action)          # what the Collector plays
    rollout = collector.collect(SLOTS)
    menv = cfg.make_env(sc, 0, b, False, action_format="dict")
    td = menv.reset()
    assert menv.observation_spec[GROUP, "observation"].shape[-1] == env.obs_dim + sc.num_gts
    lam_moved = False
    for t, action in enumerate(taken):
        torch.testing.assert_close(td.get((GROUP, "observation")), rollout.obs[t].float())
        lam_moved |= bool((td.get((GROUP, "observation"))[..., -2:] != math.log1p(cfg.lagrange_init)).any())
        parts = {k: getattr(action, k) for k in ("hor", "ver", "ma", "vote")}
        td.set((GROUP, "action"), TensorDict({**parts, "slot": action.slot.unsqueeze(-1).float()},
                                             batch_size=(b, env.num_uavs)))
        out = menv.step(td)
        torch.testing.assert_close(out.get(("next", GROUP, "reward"))[..., 0], rollout.rewards[t].float())
        td = out.get("next")
    assert lam_moved                                                       # the multipliers did move


@pytest.fixture
def instances(monkeypatch) -> dict[int, object]:
    """Training instances 1000, 1001, ... of a pretend family, each the tiny instance with its own demands."""
    table = {1000 + i: tiny((4e6 * (i + 1), 8e6 / (i + 1))) for i in range(4)}
    make = mappo.MappoConfig.make_env
    monkeypatch.setattr(mappo.MappoConfig, "make_env",
                        lambda self, family, instance, *a, **kw: make(self, table[instance] if family == "pretend"
                                                                      else family, 0, *a, **kw))
    return table


def test_the_multipliers_follow_the_training_instance(instances, monkeypatch) -> None:
    """Each iteration's env restarts its multipliers at lambda_0 on that iteration's instance's demands."""
    seen = []
    original = mappo_env.PacedC2._reset

    def spy(self, tensordict, tensordict_reset):
        out = original(self, tensordict, tensordict_reset)
        seen.append((self.multipliers.demand.clone(), self.multipliers.values.clone()))
        return out

    monkeypatch.setattr(mappo_env.PacedC2, "_reset", spy)
    result = train("pretend", 2 * 2 * SLOTS, 0, 2, 1000, 1, 12, 3e-4, PACED, log=lambda _: None)
    assert len(seen) == 2
    for i, (demand, values) in enumerate(seen):
        np.testing.assert_array_equal(demand.numpy(), instances[1000 + i].gts.demand_bits)
        assert torch.all(values == PACED.lagrange_init)
    np.testing.assert_array_equal(result.env.transform.multipliers.demand.numpy(), instances[1001].gts.demand_bits)


def test_two_seeds_give_different_actions() -> None:
    actions = []
    for seed in (0, 1):
        result = train(tiny(), 2 * SLOTS, seed, 2, 1000, 1, 12, 3e-4, PACED, log=lambda _: None)
        env = PACED.make_env(tiny(), 0, 2, False)
        with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
            actions.append(env.rollout(SLOTS, result.actor, break_when_any_done=True).get((GROUP, "action")))
    assert not torch.equal(actions[0], actions[1])


def test_validation_keeps_the_best_actor_and_stops_after_patience(instances, monkeypatch) -> None:
    """Scores that only get worse after the first validation: the run stops after ``patience`` more validations,
    exports the first validated actor, and its committed log has one row per validation, the best flagged."""
    from agents import validation

    calls = []

    def fake_score(policy, family, chosen, options, seed, play):
        calls.append(list(chosen))
        plans = play(instances[1000], torch.tensor([True, False]))
        assert len(plans) == 2
        n = len(calls)
        return {c: (1.0 / n if "feasible" in c else float(n)) for c in COLUMNS}

    snapshots = []
    monkeypatch.setattr(validation, "validation_score", fake_score)
    original = validation.BestValidated.offer

    def offer(self, score, weights, episode):
        snapshots.append({k: v.clone() for k, v in weights.items()})
        return original(self, score, weights, episode)

    monkeypatch.setattr(validation.BestValidated, "offer", offer)
    result = train("pretend", 100 * 2 * SLOTS, 0, 2, 1000, 1, 12, 3e-4, PACED, log=lambda _: None,
                   validation=Validation(every=1, patience=2, instances=3))
    assert calls == [[100, 101, 102]] * 3 and result.stopped_early and result.best_iteration == 1
    best = {k: v for k, v in result.actor.state_dict().items() if torch.is_tensor(v)}
    assert all(torch.equal(best[k], snapshots[0][k]) for k in snapshots[0])
    assert not all(torch.equal(snapshots[2][k], snapshots[0][k]) for k in snapshots[0])
    log = compact_frame(pd.DataFrame(result.rows), result.best_iteration)
    assert list(log["episode"]) == [1, 2, 3] and list(log["best"]) == [1, 0, 0]
    assert {"explained_variance", "entropy_vote", "multiplier_mean", "multiplier_positive_share",
            *COLUMNS} <= set(log.columns)


def test_a_paced_policy_file_plays_and_a_misfit_is_refused(tmp_path, monkeypatch) -> None:
    """The policy file records its multipliers and its observation size D + K; the solver plays it in the paced env
    (a feasible plan), and the same weights under a config without multipliers are refused in one line."""
    sc = tiny()
    result = train(sc, 2 * SLOTS, 0, 2, 1000, 1, 12, 3e-4, PACED, log=lambda _: None)
    record = mappo.policy_record(result.actor, result.env, PACED)
    assert record["config"]["constraint"] == "paced"
    assert record["obs_dim"] == result.env.core.obs_dim + sc.num_gts
    save_atomic(record, tmp_path / "tiny.pt")
    monkeypatch.setattr(mappo, "POLICY_DIR", tmp_path)
    assert evaluate(sc, mappo.MappoGreedySolver().solve(sc, 0, "quick").plan).other_constraints_met
    save_atomic({**record, "config": {**record["config"], "constraint": "none"}}, tmp_path / "tiny.pt")
    with pytest.raises(mappo.MappoPolicyError, match="obs_dim") as err:
        mappo.MappoSolver().solve(sc, 0, "quick")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("flags", "flag"), [(["--patience", "-1"], "--patience"),
                                             (["--validate-every", "0"], "--patience"),
                                             (["--constraint", "pooled"], "--constraint")])
def test_bad_validation_flags_are_refused_in_one_line(flags, flag, tmp_path, capsys) -> None:
    code = mappo_train.main(["--family", "paper", "--steps", "10", "--out", str(tmp_path / "p.pt"), *flags])
    err = capsys.readouterr().err.strip()
    assert code == 2 and flag in err and "\n" not in err
