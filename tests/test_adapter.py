"""agents.adapter: any TorchRL actor and a BenchMARL checkpoint played into plans; the BenchMARL task's metrics."""

import contextlib
import io
import json
import math
import os
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("benchmarl")

from tensordict.nn import NormalParamExtractor, TensorDictModule  # noqa: E402
from torch import nn  # noqa: E402
from torchrl.envs import TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402
from torchrl.modules import ProbabilisticActor, TanhNormal  # noqa: E402

from agents.adapter import ActorSolver, BenchmarlSolver, PolicyFitError, greedy_variant, load_benchmarl_policy  # noqa: E402
from sagin_bench.env.benchmarl_task import METRICS, EpisodeMetrics, SaginTask  # noqa: E402
from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv  # noqa: E402
from sagin_bench.evaluate import evaluate  # noqa: E402
from sagin_bench.plan import Plan  # noqa: E402
from sagin_bench.scenario import scenario_from_dict  # noqa: E402
from tests.conftest import tiny_doc  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "marl.md"
SLOTS = 6


def _tiny(**updates):
    return scenario_from_dict(tiny_doc(slots=SLOTS, **updates), "tiny")


def _same(a: Plan, b: Plan) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("cells", "levels", "slot_s", "ma", "votes",
                                                                         "phases"))


class PlainActor(ActorSolver):
    """A TorchRL actor written from scratch: one linear layer to a TanhNormal on the box action."""

    name = "plain_actor"

    def env_kwargs(self, scenario):
        return {"ris_mode": "aligned", "action_format": "box"}

    def actor(self, scenario, env):
        spec = env.full_action_spec_unbatched[GROUP, "action"]
        torch.manual_seed(1234)                         # the same weights in every solve
        net = nn.Sequential(nn.Linear(env.core.obs_dim, 2 * spec.shape[-1]), NormalParamExtractor())
        module = TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
        return ProbabilisticActor(module, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                                  distribution_class=TanhNormal,
                                  distribution_kwargs={"low": spec.space.low, "high": spec.space.high})


def test_a_plain_actor_plays_stochastic_by_seed_and_greedy_independent_of_it() -> None:
    sc = _tiny()
    stochastic = [PlainActor().solve(sc, seed, "quick") for seed in (0, 1, 0)]
    greedy_cls = greedy_variant(PlainActor)
    greedy = [greedy_cls().solve(sc, seed, "quick") for seed in (0, 1)]
    assert not _same(stochastic[0].plan, stochastic[1].plan)          # two seeds draw different episodes
    assert _same(stochastic[0].plan, stochastic[2].plan)              # a seed repeats its episode
    assert _same(greedy[0].plan, greedy[1].plan)                      # the mode does not depend on the seed
    assert not _same(greedy[0].plan, stochastic[0].plan)
    for result, name in ((stochastic[0], "plain_actor"), (greedy[0], "plain_actor_greedy")):
        assert result.plan.solver == name and result.info.extra["policy_source"] == "library"
        assert evaluate(sc, result.plan).other_constraints_met
    assert "greedy" in greedy[0].info.notes and "torch seed 1" in stochastic[1].info.notes


def test_episode_metrics_are_the_evaluators_scores_and_log_info_averages_finished_episodes() -> None:
    sc = _tiny(gts={"demand_bits": [1.0e5, 4.0e7]})       # a demand some copies meet and some do not
    env = TransformedEnv(SaginTorchRLEnv(sc, num_envs=6, ris_mode="aligned", dtype=torch.float64), EpisodeMetrics())
    check_env_specs(env, seed=0)
    torch.manual_seed(0)
    td = env.rollout(env.max_steps, break_when_any_done=True)
    final = td[:, -1]["next", METRICS]
    scores = [evaluate(sc, env.base_env.recorded_plan(i)) for i in range(6)]
    np.testing.assert_allclose(final["energy_per_bit_uj"][:, 0].numpy(),
                               [s.energy_per_bit_j * 1e6 for s in scores], rtol=1e-5)
    np.testing.assert_allclose(final["c2_satisfied_share"][:, 0].numpy(), [s.c2_satisfied_fraction for s in scores])
    feasible = [float(s.c2_satisfied_fraction == 1.0) for s in scores]
    assert 0 < sum(feasible) < 6, "the test's demands must split the copies"
    np.testing.assert_allclose(final["c2_feasible"][:, 0].numpy(), feasible)
    logged = SaginTask.log_info(td)
    assert logged["collection/sagin/energy_per_bit_uj"] == pytest.approx(
        np.mean([s.energy_per_bit_j * 1e6 for s in scores]), rel=1e-5)
    assert logged["collection/sagin/c2_satisfied_share"] == pytest.approx(
        np.mean([s.c2_satisfied_fraction for s in scores]))
    assert logged["collection/sagin/c2_feasible_share"] == pytest.approx(np.mean(feasible))
    assert SaginTask.log_info(td[:, :-1]) == {}                     # no episode ended: nothing logged


def _tiny_experiment(tmp_path: Path):
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(tiny_doc(slots=SLOTS)))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters, cfg.max_n_frames = 2, None
    cfg.on_policy_n_envs_per_worker, cfg.on_policy_collected_frames_per_batch = 8, 8 * SLOTS
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 2, 24
    cfg.loggers, cfg.create_json, cfg.evaluation, cfg.render, cfg.checkpoint_at_end = ["csv"], False, False, False, True
    cfg.save_folder, cfg.sampling_device, cfg.train_device = str(tmp_path), "cpu", "cpu"
    task = SaginTask("tiny", {"scenario": str(scenario), "instance": 0, "ris_mode": "aligned"})
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    experiment.run()
    return experiment


def test_a_benchmarl_checkpoint_plays_into_scored_plans(tmp_path: Path) -> None:
    experiment = _tiny_experiment(tmp_path)
    checkpoint = experiment.folder_name / "checkpoints" / f"checkpoint_{experiment.total_frames}.pt"
    for metric in ("energy_per_bit_uj", "c2_satisfied_share", "c2_feasible_share"):
        rows = next(experiment.folder_name.rglob(f"collection_sagin_{metric}.csv")).read_text().split()
        assert len(rows) == 2 and all(math.isfinite(float(r.split(",")[1])) for r in rows)

    policy = load_benchmarl_policy(checkpoint)
    trained = dict(experiment.policy.named_parameters())
    assert all(torch.equal(p, trained[k]) for k, p in policy.actor.named_parameters())
    assert policy.env_kwargs["ris_mode"] == "aligned" and policy.env_kwargs["action_format"] == "box"

    class Mine(BenchmarlSolver):
        name = "mine"
        checkpoints = {"tiny": checkpoint}

    sc = _tiny()
    stochastic = [Mine().solve(sc, seed, "quick").plan for seed in (0, 1)]
    greedy = [greedy_variant(Mine)().solve(sc, seed, "quick").plan for seed in (0, 1)]
    assert not _same(*stochastic) and _same(*greedy)
    for plan in (*stochastic, *greedy):
        score = evaluate(sc, plan)
        assert score.other_constraints_met and score.energy_per_bit_j > 0

    with pytest.raises(PolicyFitError, match="no BenchMARL checkpoint for family 'other'"):
        Mine().solve(scenario_from_dict(tiny_doc(slots=SLOTS, family="other"), "other"), 0, "quick")
    three_gts = _tiny(gts={"positions_m": [[0.0, 0.0], [50.0, 50.0], [90.0, 10.0]],
                           "demand_bits": [1.0e6, 2.0e6, 1.0e6]})
    with pytest.raises(PolicyFitError, match="observation"):
        Mine().solve(three_gts, 0, "quick")
    longer_slots = _tiny(uavs={"slot_max_s": 2.0})
    with pytest.raises(PolicyFitError, match="action"):
        Mine().solve(longer_slots, 0, "quick")
    with pytest.raises(PolicyFitError, match="no such BenchMARL checkpoint"):
        load_benchmarl_policy(tmp_path / "missing.pt")


def _snippet(name: str) -> str:
    blocks = re.findall(r"```python\n(# snippet: " + name + r"\n.*?)```", DOCS.read_text(), flags=re.S)
    assert len(blocks) == 1, f"docs/marl.md must hold one python block starting '# snippet: {name}'"
    return blocks[0]


SIZES = 'family, copies, iterations = "dense_gts", 4, 2'
"""The benchmarl snippet's sizes line, which the test replaces by a tiny run."""


@pytest.fixture(scope="module")
def snippet_run(tmp_path_factory):
    """The benchmarl snippet run at a tiny size (2 copies, 1 iteration on ``deep_urban``) in a temporary working
    directory, then the adapter snippet after it: their namespace, the folder and what they printed."""
    code = _snippet("benchmarl")
    assert SIZES in code, "the benchmarl snippet's sizes line changed: update SIZES"
    code = code.replace(SIZES, 'family, copies, iterations = "deep_urban", 2, 1')
    folder = tmp_path_factory.mktemp("snippet")
    namespace: dict = {}
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(io.StringIO()) as out:
        mp.chdir(folder)                                 # the run folder goes to the working directory
        exec(compile(code, "docs/marl.md:benchmarl", "exec"), namespace)
        exec(compile(_snippet("adapter"), "docs/marl.md:adapter", "exec"), namespace)
    return namespace, folder, out.getvalue()


def test_the_benchmarl_and_adapter_snippets_run_at_a_tiny_size(snippet_run) -> None:
    namespace, folder, printed = snippet_run
    experiment = namespace["experiment"]
    assert experiment.n_iters_performed == 1 and experiment.total_frames == 2 * 80
    for logged in ("collection_reward_episode_reward_mean", "collection_sagin_energy_per_bit_uj",  # whole episodes
                   "eval_sagin_energy_per_bit_uj", "eval_sagin_c2_feasible_share"):               # the callback's
        rows = next(folder.rglob(f"{logged}.csv")).read_text().split()
        assert len(rows) == 1 and math.isfinite(float(rows[0].split(",")[1]))
    assert re.search(r"^my_mappo: [0-9.]+ uJ/bit", printed, flags=re.M)
    assert re.search(r"^my_mappo_greedy: [0-9.]+ uJ/bit", printed, flags=re.M)


def test_a_users_benchmarl_policy_gets_runner_rows(snippet_run, tmp_path, monkeypatch) -> None:
    """The docs' recipe: a package declaring the checkpoint's solver and its greedy twin as entry points."""
    from sagin_bench.results import ResultStore
    from sagin_bench.run import main as run_main

    checkpoint = snippet_run[0]["checkpoint"]
    site = tmp_path / "site"
    (site / "my_policies-0.1.dist-info").mkdir(parents=True)
    (site / "my_policies-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: my-policies\n"
                                                                 "Version: 0.1\n")
    (site / "my_policies-0.1.dist-info" / "entry_points.txt").write_text(
        "[sagin_bench.solvers]\nmy_mappo = my_policies:MyMappo\nmy_mappo_greedy = my_policies:MyMappoGreedy\n")
    (site / "my_policies.py").write_text(textwrap.dedent(f"""
        from agents.adapter import BenchmarlSolver, greedy_variant

        class MyMappo(BenchmarlSolver):
            name = "my_mappo"
            checkpoints = {{"deep_urban": {str(checkpoint)!r}}}

        MyMappoGreedy = greedy_variant(MyMappo)
    """))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    assert run_main(["--scenario", "deep_urban", "--instances", "0", "--seeds", "0-1", "--solvers",
                     "my_mappo,my_mappo_greedy", "--out", str(tmp_path / "r"), "--jobs", "1"]) == 0
    df = ResultStore(tmp_path / "r").load()
    assert sorted(df["solver"]) == ["my_mappo", "my_mappo", "my_mappo_greedy"]      # the greedy twin is unseeded
    assert set(df["status"]) == {"ok"} and set(df["solver_family"]) == {"marl"}
    assert set(df["solver_policy_source"]) == {"library"}
    assert df["energy_per_bit_j"].gt(0).all()
