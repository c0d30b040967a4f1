"""The six methods as solvers: a trained policy rolled out greedily into a plan that the evaluator scores.

- ``quick`` (and ``smoke``) budget: the committed policy of the scenario's family
  (``agents/checkpoints/FAMILY__METHOD.pt``, trained by ``make retrain``, provenance in the ``.json`` beside it)
  when its sizes fit the instance;
  otherwise a brief training run from the seed (one update of ``BRIEF_COPIES`` copies), noted in
  ``SolveInfo.notes``.
- ``full`` budget: a training run (``FULL``: 1M env-steps at the paper's width, H = 64) from the seed.

Either way the plan is the greedy episode (argmax and the heads' means) of one environment copy, recorded by the
environment (``BatchedEnv.recorded_plan``), so it is feasible (C1, C3..C8) by construction. Execution is
decentralised: each UAV acts on its own observation and its M21 neighbours' messages.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch

from sagin_bench.env import BatchedEnv
from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult

from .checkpoint import load, policy_from_record
from .methods import Method
from .rollout import action_space, greedy_episode
from .train import TrainConfig, Trainer

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
"""The committed quick-budget policies."""
QUICK = TrainConfig(hidden=16, observation="extended", ris_mode="gradient", num_envs=8, steps=60_000)
"""The quick-budget policies' configuration (``make retrain`` trains each family's with it)."""
BRIEF_COPIES = 4
"""Copies of the quick budget's brief training where no committed policy fits: one update of this many copies."""
FULL = TrainConfig(observation="extended", ris_mode="gradient", steps=1_000_000)
"""The full budget's training run (H = 64, 1M env-steps)."""


def checkpoint_path(family: str, method: str) -> Path:
    return CHECKPOINTS / f"{family}__{method}.pt"


def _fits(policy: Method, env: BatchedEnv) -> bool:
    return (policy.num_uavs, policy.obs_dim, policy.space) == (env.num_uavs, env.obs_dim, action_space(env))


class MarlSolver:
    """A method as a ``Solver``; subclasses name the method."""

    name = "marl"
    information: Information = "decentralised"
    family = "marl"

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """Plan one episode on one torch thread (the runner parallelises over jobs; on a loaded 2-core machine two
        threads per job were many times slower than one)."""
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._solve(scenario, seed, budget)
        finally:
            torch.set_num_threads(threads)

    def _solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        start = time.perf_counter()
        env = BatchedEnv(scenario, 1, QUICK.env_options(record=True))
        policy, iterations, notes = None, 0, ""
        if budget != "full":                     # smoke and quick: the committed policy
            path = checkpoint_path(scenario.family, self.name)
            if path.exists():
                policy = policy_from_record(load(path), str(path))
                if _fits(policy, env):
                    notes = f"committed policy {path.name} (see {path.with_suffix('.json').name}), greedy rollout"
                else:
                    policy = None
                    notes = f"{path.name} does not fit this instance's sizes (J, K, Q or observation); "
            else:
                notes = f"no committed policy for family {scenario.family!r}; "
        if policy is None:
            cfg = FULL if budget == "full" else QUICK
            if budget != "full":                     # smoke and quick: one brief update
                cfg = dataclasses.replace(cfg, num_envs=BRIEF_COPIES, steps=cfg.rollout * BRIEF_COPIES)
            cfg = dataclasses.replace(cfg, method=self.name, scenario=scenario.family, instance=scenario.instance,
                                      seed=seed)
            trainer = Trainer(cfg, None, scenario)
            trainer.train()
            policy, iterations = trainer.policy, trainer.env_steps
            notes += f"trained {trainer.env_steps} env-steps from seed {seed} (H = {cfg.hidden}), greedy rollout"
        plan, _ = greedy_episode(policy, env)
        plan = Plan(**{**plan.__dict__, "solver": self.name})
        return SolveResult(plan, SolveInfo(iterations=iterations or None, notes=notes,
                                           wall_time_s=time.perf_counter() - start))


class NeurCommSolver(MarlSolver):
    """NeurComm, the paper's method ("Ours")."""

    name = "neurcomm"


class IA2CSolver(MarlSolver):
    """IA2C: no communication."""

    name = "ia2c"


class ConseNetSolver(MarlSolver):
    """ConseNet: IA2C with neighbourhood consensus of the LSTM and critic after each update."""

    name = "consenet"


class FPrintSolver(MarlSolver):
    """FPrint: neighbours' policy fingerprints."""

    name = "fprint"


class DIALSolver(MarlSolver):
    """DIAL: neighbours' beliefs and the own previous action."""

    name = "dial"


class CommNetSolver(MarlSolver):
    """CommNet: the neighbours' mean belief."""

    name = "commnet"
