"""The TorchRL bridge: PettingZooWrapper over sagin_v0, the vectorised SaginTorchRLEnv, a BenchMARL MAPPO iteration."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")

from torchrl.envs import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from sagin_bench.env import parallel_env  # noqa: E402
from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv  # noqa: E402
from sagin_bench.evaluate import evaluate  # noqa: E402
from sagin_bench.scenario import family_names  # noqa: E402
from tests.conftest import tiny_doc  # noqa: E402


@pytest.mark.parametrize(("mode", "action_format"), [("full", "dict"), ("aligned", "dict"), ("gradient", "box"),
                                                     ("aligned", "multidiscrete")])
def test_pettingzoo_wrapper_passes_check_env_specs(mode: str, action_format: str) -> None:
    env = PettingZooWrapper(env=parallel_env("paper", 0, ris_mode=mode, action_format=action_format))
    check_env_specs(env, seed=0)


@pytest.mark.parametrize("family", family_names())
@pytest.mark.parametrize("mode", ["full", "gradient", "aligned"])
def test_vectorised_env_passes_check_env_specs(family: str, mode: str) -> None:
    check_env_specs(SaginTorchRLEnv(family, 0, num_envs=3, ris_mode=mode, infos=True), seed=0)


@pytest.mark.parametrize("action_format", ["dict", "multidiscrete"])
def test_other_action_formats_pass_check_env_specs(action_format: str) -> None:
    check_env_specs(SaginTorchRLEnv("dense_gts", 0, num_envs=2, ris_mode="full", action_format=action_format), seed=0)


@pytest.mark.parametrize(("mode", "action_format"), [("full", "dict"), ("gradient", "box"),
                                                     ("aligned", "multidiscrete")])
def test_rollout_plan_scores_equal_to_the_env_totals(mode: str, action_format: str) -> None:
    env = SaginTorchRLEnv("dense_gts", 0, num_envs=3, ris_mode=mode, action_format=action_format,
                          dtype=torch.float64)
    torch.manual_seed(0)
    td = env.rollout(env.max_steps + 5, break_when_any_done=True)       # random actions from the spec
    assert td.shape == (3, env.max_steps) and bool(td["next", "done"][:, -1].all())
    for copy in range(3):
        ev = evaluate(env.scenario, env.recorded_plan(copy))
        assert ev.other_constraints_met, ev.violations[:3]
        np.testing.assert_allclose(ev.energy_per_uav_j, env.core.energy_per_uav_j[copy].numpy(), rtol=1e-9)
        np.testing.assert_allclose(ev.bits_per_gt, env.core.bits_per_gt[copy].numpy(), rtol=1e-9, atol=1e-6)
    rewards = td["next", GROUP, "reward"]
    assert rewards.shape == (3, env.max_steps, env.num_uavs, 1) and bool(torch.isfinite(rewards).all())
    state = td["state"]
    assert torch.equal(state, td[GROUP, "observation"].flatten(-2))


def test_partial_reset_is_refused_and_demand_bonus_pays_only_unmet_demand() -> None:
    env = SaginTorchRLEnv("paper", 0, num_envs=2, demand_bonus=1.0, record=False)
    td = env.reset()
    with pytest.raises(RuntimeError, match="lockstep"):
        env.reset(td.set("_reset", torch.tensor([[True], [False]])))
    plain = SaginTorchRLEnv("paper", 0, num_envs=2, record=False)
    plain.reset()
    torch.manual_seed(0)
    total_bonus = 0.0
    for _ in range(env.max_steps):
        action = env.full_action_spec.rand()
        bonus = (env.step(action.clone())["next", GROUP, "reward"] - plain.step(action)["next", GROUP, "reward"])
        assert bool((bonus >= -1e-6).all())
        total_bonus += bonus[0, 0, 0].item()
    # the bonus adds up to the share of each GT's demand met, at most 1 per GT
    demand = torch.tensor(env.scenario.gts.demand_bits, dtype=torch.float64)
    met = (env.core.bits_per_gt[0].clamp(max=demand) / demand).sum().item()
    assert total_bonus == pytest.approx(met, rel=1e-4)


def test_benchmarl_mappo_runs_one_iteration_on_a_tiny_family(tmp_path: Path) -> None:
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from sagin_bench.env.benchmarl_task import SaginTask

    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(tiny_doc(slots=6)))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters, cfg.max_n_frames = 1, None
    cfg.on_policy_n_envs_per_worker, cfg.on_policy_collected_frames_per_batch = 8, 48
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 1, 24
    cfg.loggers, cfg.create_json, cfg.evaluation, cfg.render, cfg.checkpoint_at_end = [], False, False, False, False
    cfg.save_folder, cfg.sampling_device, cfg.train_device = str(tmp_path), "cpu", "cpu"
    task = SaginTask("tiny", {"scenario": str(scenario), "instance": 0, "infos": True})
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    before = [p.detach().clone() for p in experiment.policy.parameters()]
    experiment.run()
    assert experiment.n_iters_performed == 1 and experiment.total_frames == 48
    assert any(not torch.equal(a, b) for a, b in zip(before, experiment.policy.parameters(), strict=True))
