"""The mappo solver: a committed TorchRL MAPPO policy played with the job's seed; no fitting policy is an error."""

from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")

from agents import mappo  # noqa: E402
from agents.checkpoint import load, save_atomic  # noqa: E402
from agents.mappo_train import train  # noqa: E402
from sagin_bench.evaluate import evaluate  # noqa: E402
from sagin_bench.job import run_job  # noqa: E402
from sagin_bench.results import Job  # noqa: E402
from sagin_bench.scenario import scenario_from_dict  # noqa: E402
from tests.conftest import tiny_doc  # noqa: E402


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A MAPPO policy trained for two iterations on a tiny family, saved as the committed files are."""
    folder = tmp_path_factory.mktemp("mappo")
    doc = tiny_doc(slots=6)
    cfg = mappo.MappoConfig()
    result = train(scenario_from_dict(doc, "tiny"), 2 * 4 * 6, 0, 4, 1000, 1, 12, 3e-4, cfg,
                   log=lambda _: None)
    actor, env, last = result.actor, result.env, result.last
    save_atomic(mappo.policy_record(actor, env, cfg), folder / "tiny.pt")
    assert last["iteration"] == 2 and 0 <= last["c2_met_share"] <= 1
    assert set(last["entropy"]) == {"hor", "ver", "ma", "vote", "slot"}
    return folder, doc


def test_plays_the_committed_policy_with_the_jobs_seed(tiny_policy, monkeypatch) -> None:
    folder, doc = tiny_policy
    monkeypatch.setattr(mappo, "POLICY_DIR", folder)
    sc = scenario_from_dict(doc, "tiny")
    solver = mappo.MappoSolver()
    assert (solver.name, solver.family) == ("mappo", "marl")
    first, again, other = (solver.solve(sc, seed, "quick") for seed in (0, 0, 1))
    assert first.info.extra["policy_source"] == "library" and first.plan.solver == "mappo"
    assert evaluate(sc, first.plan).other_constraints_met
    np.testing.assert_array_equal(first.plan.slot_s, again.plan.slot_s)
    assert not np.array_equal(first.plan.slot_s, other.plan.slot_s)          # stochastic: the seed matters
    floats = [v for v in load(folder / "tiny.pt")["weights"].values() if torch.is_tensor(v) and v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)


def test_no_fitting_policy_is_an_error(tiny_policy, monkeypatch) -> None:
    folder, doc = tiny_policy
    monkeypatch.setattr(mappo, "POLICY_DIR", folder)
    three = scenario_from_dict(tiny_doc(slots=6, uavs={"count": 3, "start_cells": [[0, 0], [5, 5], [9, 9]],
                                                        "start_levels": [50] * 3}), "tiny")
    with pytest.raises(mappo.MappoPolicyError, match="num_uavs: the policy has 2, the instance needs 3"):
        mappo.MappoSolver().solve(three, 0, "quick")
    other = scenario_from_dict({**tiny_doc(slots=6), "family": "nowhere"}, "nowhere")
    with pytest.raises(mappo.MappoPolicyError, match="no committed MAPPO policy for family 'nowhere'"):
        mappo.MappoSolver().solve(other, 0, "smoke")


def test_the_runner_records_a_missing_policy_as_a_failed_record(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(mappo, "POLICY_DIR", tmp_path)
    record = run_job(Job("paper", 0, "mappo", 0, "quick"), False, "test")["record"]
    assert record["status"] == "failed"
    assert "MappoPolicyError" in record["error"] and "no committed MAPPO policy for family 'paper'" in record["error"]


def test_independent_categoricals_against_scipy_by_hand() -> None:
    """The multidiscrete actor's distribution: log-probability and entropy are the sums of the entries' own."""
    import scipy.stats

    torch.manual_seed(0)
    logits = torch.randn(3, 2 + 4, dtype=torch.float64)
    dist = mappo.IndependentCategoricals(logits, (2, 4))
    value = torch.tensor([[0, 3], [1, 0], [1, 2]])
    probs = [torch.softmax(part, -1).numpy() for part in logits.split([2, 4], -1)]
    expected = [np.log(probs[0][i, v[0]]) + np.log(probs[1][i, v[1]]) for i, v in enumerate(value.tolist())]
    np.testing.assert_allclose(dist.log_prob(value).numpy(), expected)
    entropy = scipy.stats.entropy(probs[0], axis=-1) + scipy.stats.entropy(probs[1], axis=-1)
    np.testing.assert_allclose(dist.entropy().numpy(), entropy)
    assert dist.sample((5,)).shape == (5, 3, 2)
    np.testing.assert_array_equal(dist.mode.numpy(), np.stack([p.argmax(-1) for p in probs], -1))


def test_a_multidiscrete_policy_trains_and_plays(tmp_path, monkeypatch) -> None:
    """The categorical actor over the multidiscrete format: two iterations of training log every entry's entropy
    (in (0, log n], 0 for an entry with one choice), and the saved policy plays into a feasible plan through the
    solver."""
    doc = tiny_doc(slots=6)
    cfg = mappo.MappoConfig(action_format="multidiscrete")
    result = train(scenario_from_dict(doc, "tiny"), 2 * 4 * 6, 0, 4, 1000, 1, 12, 3e-4, cfg,
                   log=lambda _: None)
    actor, env, last = result.actor, result.env, result.last
    nvec = env.layout.nvec()
    assert all((e > 0 if n > 1 else e == 0) and e <= np.log(n) + 1e-4
               for e, n in zip(last["entropy"].values(), nvec, strict=True))
    save_atomic(mappo.policy_record(actor, env, cfg), tmp_path / "tiny.pt")
    monkeypatch.setattr(mappo, "POLICY_DIR", tmp_path)
    sc = scenario_from_dict(doc, "tiny")
    assert evaluate(sc, mappo.MappoSolver().solve(sc, 0, "quick").plan).other_constraints_met


@pytest.mark.parametrize("action_format", ["box", "multidiscrete"])
def test_training_collects_sampled_actions_not_the_mode(action_format: str) -> None:
    """On-policy PPO needs sampled actions: two seeds collect different actions, and copies of one instance differ
    (before the fix ``env.rollout`` played the ProbabilisticActor's mode, identical across seeds and copies)."""
    from agents.mappo_train import collect_episode
    from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv

    sc = scenario_from_dict(tiny_doc(slots=6), "tiny")
    cfg = mappo.MappoConfig(action_format=action_format)
    env = SaginTorchRLEnv(sc, 0, num_envs=4, record=False, **cfg.env_kwargs())
    torch.manual_seed(0)
    actor = mappo.build_actor(env, cfg)
    actions = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        actions.append(collect_episode(env, actor).get((GROUP, "action")))
    assert not torch.equal(actions[0], actions[1])
    assert not torch.equal(actions[0][0], actions[0][1])        # the copies explore independently


def test_the_vote_mask_gives_no_probability_to_met_gts() -> None:
    """``VoteMask``: a GT whose remaining demand is 0 gets probability 0 unless every GT's is; other entries and
    other GTs keep their logits."""
    from sagin_bench.env.core import LOCAL_OBS

    nvec, k = (5, 3, 2, 3, 9), 3
    logits = torch.randn(4, sum(nvec))
    obs = torch.zeros(4, LOCAL_OBS + 3 * k)
    obs[:, LOCAL_OBS + 2 * k:] = torch.tensor([[0.5, 0.0, 1.0], [0.0, 0.0, 0.2], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    masked = mappo.VoteMask(lambda _: logits, nvec)(obs)
    vote = mappo.IndependentCategoricals(masked, nvec).parts[3].probs
    assert torch.equal(vote == 0, torch.tensor([[False, True, False], [True, True, False], [False] * 3, [False] * 3]))
    assert torch.allclose(vote[2:], torch.softmax(logits[2:, 10:13], -1))        # all met, or none: untouched
    keep = torch.ones(sum(nvec), dtype=torch.bool)
    keep[10:13] = False
    assert torch.equal(masked[:, keep], logits[:, keep])


def test_value_norm_tracks_the_targets_and_is_the_identity_when_off() -> None:
    from agents.mappo_train import ValueNorm

    torch.manual_seed(0)
    norm = ValueNorm(True, beta=0.5)
    for _ in range(20):
        norm.update(50.0 + 10.0 * torch.randn(4000))
    assert abs(float(norm.mean) - 50.0) < 1.0 and abs(float(norm.var.sqrt()) - 10.0) < 0.5
    assert torch.allclose(norm(torch.tensor([0.0, 1.0])), norm.mean + torch.tensor([0.0, 1.0]) * norm.var.sqrt())
    off = ValueNorm(False)
    off.update(torch.full((5,), 7.0))
    assert torch.equal(off(torch.tensor([2.0])), torch.tensor([2.0])) and float(off.var) == 1.0


def test_greedy_plays_the_categorical_mode_and_stochastic_samples() -> None:
    """The solver's two interaction types on the masked categorical actor: greedy (``DETERMINISTIC``) is each entry's
    argmax, for every seed; stochastic (``RANDOM``) draws, so two seeds differ and a seed repeats."""
    from tensordict.nn import InteractionType, set_interaction_type

    from agents.adapter import play_actor
    from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv

    sc = scenario_from_dict(tiny_doc(slots=6), "tiny")
    cfg = mappo.MappoConfig(action_format="multidiscrete", mask_votes=True)
    env = SaginTorchRLEnv(sc, num_envs=1, record=True, **cfg.env_kwargs())
    torch.manual_seed(0)
    actor = mappo.build_actor(env, cfg)
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        td = actor(env.reset())
    nvec = tuple(int(n) for n in env.layout.nvec())
    parts = td.get((GROUP, "logits")).split(list(nvec), dim=-1)
    assert torch.equal(td.get((GROUP, "action")), torch.stack([p.argmax(-1) for p in parts], dim=-1))

    def decisions(seed: int, greedy: bool) -> np.ndarray:
        plan = play_actor(actor, env, seed, greedy)
        return np.concatenate([plan.cells.ravel(), plan.slot_s, plan.ma.ravel(), plan.votes.ravel()])

    greedy = [decisions(seed, True) for seed in (0, 1)]
    sampled = [decisions(seed, False) for seed in (0, 1, 0)]
    np.testing.assert_array_equal(greedy[0], greedy[1])
    np.testing.assert_array_equal(sampled[0], sampled[2])
    assert not np.array_equal(sampled[0], sampled[1])


@pytest.mark.parametrize(("flags", "want"), [([], ("multidiscrete", True, True, "paced", 0.0)),
                                             (["--action-format", "box", "--no-value-norm"],
                                              ("box", False, False, "paced", 0.0)),
                                             (["--no-mask-votes", "--constraint", "none"],
                                              ("multidiscrete", False, True, "none", 4.0))])
def test_the_trainers_defaults_are_the_recipe(flags, want, tmp_path, monkeypatch) -> None:
    """``python -m agents.mappo_train`` trains the recipe of docs/marl.md unless told otherwise: masked categoricals
    over the multidiscrete format, value normalisation, ``RECIPE``'s epochs, minibatch and learning rate, the paced
    multipliers (no demand-share bonus beside them) and ``Validation``'s defaults."""
    from agents import mappo_train

    seen = {}

    def record(family, steps, seed, num_envs, first_instance, epochs, minibatch, lr, cfg, log, entropy, value_norm,
               validation):
        seen.update(cfg=cfg, value_norm=value_norm, recipe={"epochs": epochs, "minibatch": minibatch, "lr": lr},
                    validation=validation)
        raise RuntimeError("recorded")

    monkeypatch.setattr(mappo_train, "train", record)
    with pytest.raises(RuntimeError, match="recorded"):
        mappo_train.main(["--family", "paper", "--steps", "10", "--out", str(tmp_path / "p.pt"), *flags])
    assert (seen["cfg"].action_format, seen["cfg"].mask_votes, seen["value_norm"], seen["cfg"].constraint,
            seen["cfg"].demand_bonus) == want
    assert seen["recipe"] == mappo_train.RECIPE
    assert seen["validation"] == mappo_train.Validation()
