"""Any TorchRL actor as a solver: played in ``SaginTorchRLEnv`` on the benchmark's instance into a plan.

The actor is a ``TensorDictModule`` (a ``ProbabilisticActor`` or any module) reading the env's keys (``("agents",
"observation")``, and whatever else the env writes: ``"state"``, ``("agents", "info")`` with ``infos=True``) and
writing ``("agents", "action")`` in the env's action format. ``play_actor`` plays one episode of one env copy:
stochastic (tensordict's ``RANDOM`` interaction type: a sample per slot, from ``torch.manual_seed(seed)``) or greedy
(``DETERMINISTIC``: the distribution's ``deterministic_sample``, a categorical's mode, a ``TanhNormal``'s base mean
squashed into the box; seed-independent for an actor that draws nothing else). The env records the episode, so the
plan (sagin-plan/1) meets C1 and C3..C8 by construction (``other_constraints_met``); the evaluator alone scores it.

``ActorSolver`` makes a ``Solver`` of it: a subclass names itself and says which actor to play and in which env
options; ``greedy_variant`` makes its greedy twin. ``BenchmarlSolver`` does this for BenchMARL experiments'
checkpoints (one per family), loaded by ``load_benchmarl_policy``::

    class MyMappo(BenchmarlSolver):
        name = "my_mappo"
        checkpoints = {"dense_gts": "/abs/path/mappo_dense_gts_mlp__.../checkpoints/checkpoint_96000.pt"}

    MyMappoGreedy = greedy_variant(MyMappo)      # registered as my_mappo_greedy

and, in the user's pyproject.toml, ``[project.entry-points."sagin_bench.solvers"]`` ``my_mappo =
"my_package.solvers:MyMappo"`` (and ``my_mappo_greedy``), so ``python -m sagin_bench.run --solvers my_mappo``
scores it beside the committed solvers.
"""

from __future__ import annotations

import abc
import contextlib
import functools
import io
import pickle
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from unittest import mock

import torch

from sagin_bench.errors import InputError
from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult, SolverFamily

from .solver import greedy_variant

__all__ = ["ActorSolver", "BenchmarlPolicy", "BenchmarlSolver", "PolicyFitError", "check_fits", "greedy_variant",
           "load_benchmarl_policy", "play_actor"]


class PolicyFitError(InputError):
    """The policy cannot play the instance: no policy for its family, or one built for other sizes."""


def play_actor(actor: Any, env: Any, seed: int, greedy: bool) -> Plan:
    """One episode of copy 0 of ``env`` (a ``SaginTorchRLEnv`` with ``record=True``) played by ``actor``.

    Args:
        actor: a TensorDictModule on the env's keys writing ``("agents", "action")``.
        env: the environment, reset by the rollout.
        seed: the torch seed of the stochastic episode (set in greedy mode too, for actors that draw anyway).
        greedy: the actor's deterministic action (``InteractionType.DETERMINISTIC``) instead of a sample.

    Returns the recorded plan of copy 0 (its ``solver`` field is the env's; ``ActorSolver`` renames it).
    ``PolicyFitError`` when the actor's ``out_keys`` lack ``("agents", "action")``.
    """
    from tensordict.nn import InteractionType, set_interaction_type

    from sagin_bench.env.torchrl_env import GROUP

    writes = getattr(actor, "out_keys", None)
    if writes is not None and (GROUP, "action") not in [tuple(k) if isinstance(k, (tuple, list)) else k
                                                        for k in writes]:
        raise PolicyFitError(type(actor).__name__, "out_keys", f"the actor writes {list(writes)!s:.80}, not "
                             f"({GROUP!r}, 'action'): the env has no action to play")
    torch.manual_seed(seed)
    mode = InteractionType.DETERMINISTIC if greedy else InteractionType.RANDOM
    with torch.no_grad(), set_interaction_type(mode):
        env.rollout(env.max_steps, actor, break_when_any_done=True)
    return env.recorded_plan(0)


class ActorSolver(abc.ABC):
    """A ``Solver`` that plays a TorchRL actor (``play_actor``) on one env copy of the instance.

    Subclasses set ``name`` and implement ``actor``; ``env_kwargs`` gives the ``SaginTorchRLEnv`` options the actor
    was trained in (default: the env's defaults). ``greedy = True`` (``greedy_variant``) plays its deterministic
    action. Every budget plays the same policy, on one torch thread.
    """

    name: str = ""
    family: SolverFamily = "marl"
    information: Information = "decentralised"
    greedy = False
    policy_source = "library"
    """``SolveInfo.extra["policy_source"]`` (the tables' ``policy`` column, ``sagin_bench.results.POLICY_LABELS``):
    ``library`` (a policy trained outside the project's trainer), or ``trained_family`` when it was trained on the
    family's training instances."""

    def env_kwargs(self, scenario: Scenario) -> dict[str, Any]:
        """``SaginTorchRLEnv`` keyword arguments the actor acts in (not ``num_envs`` or ``record``)."""
        return {}

    @abc.abstractmethod
    def actor(self, scenario: Scenario, env: Any) -> Any:
        """The actor to play on ``env`` (built with ``env_kwargs(scenario)``); raise ``PolicyFitError`` when there
        is none for the instance."""

    def describe(self, scenario: Scenario) -> str:
        """Where the policy comes from, for ``SolveInfo.notes``."""
        return f"TorchRL actor of {type(self).__name__}"

    def make_env(self, scenario: Scenario) -> Any:
        """The one-copy recording env the actor plays in (default a ``SaginTorchRLEnv`` with ``env_kwargs``)."""
        from sagin_bench.env.torchrl_env import SaginTorchRLEnv

        return SaginTorchRLEnv(scenario, num_envs=1, **{**self.env_kwargs(scenario), "record": True})

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            start = time.perf_counter()
            env = self.make_env(scenario)
            plan = play_actor(self.actor(scenario, env), env, seed, self.greedy)
        finally:
            torch.set_num_threads(threads)
        how = "greedy (the actor's deterministic action)" if self.greedy else f"stochastic, torch seed {seed}"
        return SolveResult(Plan(**{**plan.__dict__, "solver": self.name}),
                           SolveInfo(notes=f"{self.describe(scenario)}, {how}", wall_time_s=time.perf_counter() - start,
                                     extra={"policy_source": self.policy_source}))


# ---- BenchMARL ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchmarlPolicy:
    """A BenchMARL experiment's policy, rebuilt from its checkpoint."""

    actor: Any
    """The experiment's collection policy (``Experiment.policy``, what BenchMARL's own evaluation plays)."""
    env_kwargs: dict[str, Any]
    """The ``SaginTorchRLEnv`` options of its ``SaginTask`` (the task's config without ``instance`` and
    ``scenario``, in the ``box`` action format)."""
    observation_spec: Any
    """``[J, D]`` the unbatched ``("agents", "observation")`` spec it was trained on."""
    action_spec: Any
    """``[J, A]`` the unbatched ``("agents", "action")`` spec (its bounds are in the actor's TanhNormal)."""
    task_name: str


_RELOAD_PATCH = {"loggers": [], "create_json": False, "render": False, "evaluation": False, "checkpoint_at_end": False,
                 "checkpoint_interval": 0, "on_policy_n_envs_per_worker": 1, "off_policy_n_envs_per_worker": 1,
                 "evaluation_episodes": 1, "sampling_device": "cpu", "train_device": "cpu", "buffer_device": "cpu",
                 "restore_map_location": "cpu"}
"""What reloading for play changes in the experiment's config: no logs, files or evaluation, one env copy, CPU."""


def load_benchmarl_policy(checkpoint: str | Path) -> BenchmarlPolicy:
    """The policy of a BenchMARL experiment on a ``SaginTask`` from one of its checkpoints.

    ``checkpoint`` is a ``checkpoints/checkpoint_FRAMES.pt`` in the experiment's folder (``config.pkl`` one level
    above, as BenchMARL writes them with ``checkpoint_interval`` or ``checkpoint_at_end``). The experiment is rebuilt
    by BenchMARL's ``Experiment.reload_from_file`` with ``_RELOAD_PATCH``, in a temporary folder, so the run's own
    folder is left as it is; ``config.pkl`` is unpickled by ``_ConfigUnpickler`` (``TRUSTED_CONFIG_PACKAGES``), the
    checkpoint by ``torch.load`` (weights only, torch's default). Loaded once per process and file version (cached).
    ``PolicyFitError`` for a missing file, a ``config.pkl`` naming anything untrusted, or another task than
    ``SaginTask``.
    """
    path = Path(checkpoint).resolve()
    if not path.is_file():
        raise PolicyFitError(str(checkpoint), "<file>", "no such BenchMARL checkpoint")
    if not (path.parent.parent / "config.pkl").is_file():
        raise PolicyFitError(str(checkpoint), "config.pkl", "not in a BenchMARL experiment folder "
                                                            "(expected EXPERIMENT/checkpoints/checkpoint_N.pt)")
    return _load_benchmarl_policy(str(path), path.stat().st_mtime_ns)


TRUSTED_CONFIG_PACKAGES = ("benchmarl", "sagin_bench", "torch.nn.modules")
"""What a BenchMARL ``config.pkl`` may name: classes (never functions) of these packages (BenchMARL's configs and
tasks, ``SaginTask``, callbacks, torch layer and activation classes), ``_TRUSTED_GLOBALS``, and ``Experiment``
only as ``_DetachedExperiment``."""
_TRUSTED_GLOBALS = frozenset({*(("builtins", n) for n in ("dict", "list", "tuple", "set", "frozenset", "int",
                                                             "float", "complex", "bool", "str", "bytes", "slice")),
                              ("collections", "OrderedDict"), ("collections", "deque"), ("copyreg", "_reconstructor"),
                              ("pathlib", "PosixPath"), ("pathlib", "PurePosixPath")})
_EXPERIMENT = ("benchmarl.experiment.experiment", "Experiment")


class _DetachedExperiment:
    """What a pickled callback's ``experiment`` (BenchMARL pickles its callbacks with the experiment attached)
    unpickles as: its attributes and nothing run (no ``Experiment.__init__``); the reloaded experiment replaces it."""


class _ConfigUnpickler(pickle.Unpickler):
    """Unpickles only what ``TRUSTED_CONFIG_PACKAGES`` and ``_TRUSTED_GLOBALS`` allow: a ``config.pkl`` naming
    anything else (``os.system``, ``builtins.exec``, ...) is refused before it is called."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _TRUSTED_GLOBALS:
            return super().find_class(module, name)
        if (module, name) == _EXPERIMENT:
            return _DetachedExperiment
        if any(module == p or module.startswith(p + ".") for p in TRUSTED_CONFIG_PACKAGES):
            from benchmarl.experiment import Experiment

            try:
                found = super().find_class(module, name)
            except (ImportError, AttributeError):
                found = None
            if isinstance(found, type) and not issubclass(found, Experiment):
                return found
        raise pickle.UnpicklingError(f"it names {module}.{name}, not a class of {', '.join(TRUSTED_CONFIG_PACKAGES)}")


class _TrustedPickle:
    """``pickle`` as BenchMARL's experiment module sees it while a policy is reloaded: ``load`` through
    ``_ConfigUnpickler``, everything else (``dump``) as usual."""

    @staticmethod
    def load(handle: Any) -> Any:
        return _ConfigUnpickler(handle).load()

    def __getattr__(self, name: str) -> Any:
        return getattr(pickle, name)


@functools.lru_cache(maxsize=8)
def _load_benchmarl_policy(path: str, mtime_ns: int) -> BenchmarlPolicy:
    from benchmarl.experiment import Experiment
    from benchmarl.experiment import experiment as experiment_module

    from sagin_bench.env.benchmarl_task import SaginTask
    from sagin_bench.env.torchrl_env import GROUP

    config = Path(path).parent.parent / "config.pkl"
    try:
        with tempfile.TemporaryDirectory() as folder, contextlib.redirect_stdout(io.StringIO()), \
                mock.patch.object(experiment_module, "pickle", _TrustedPickle()):
            experiment = Experiment.reload_from_file(path, experiment_patch={**_RELOAD_PATCH, "save_folder": folder})
    except (pickle.UnpicklingError, EOFError) as err:
        raise PolicyFitError(str(config), "config.pkl", f"refused: {err} (a BenchMARL config may hold only "
                             f"classes of {', '.join(TRUSTED_CONFIG_PACKAGES)})") from None
    if not isinstance(experiment.task, SaginTask):
        raise PolicyFitError(path, "task", f"the experiment's task is {type(experiment.task).__name__}, not SaginTask")
    config = {k: v for k, v in experiment.task.config.items() if k not in ("instance", "scenario")}
    return BenchmarlPolicy(actor=experiment.policy, env_kwargs={**config, "action_format": "box"},
                           observation_spec=experiment.observation_spec[GROUP, "observation"].clone(),
                           action_spec=experiment.action_spec[GROUP, "action"].clone(),
                           task_name=experiment.task.name)


def check_fits(policy: BenchmarlPolicy, env: Any, source: str) -> None:
    """``PolicyFitError`` unless ``env``'s observations have the policy's shape and its actions the same box."""
    from sagin_bench.env.torchrl_env import GROUP

    obs = env.full_observation_spec_unbatched[GROUP, "observation"]
    act = env.full_action_spec_unbatched[GROUP, "action"]
    if obs.shape != policy.observation_spec.shape:
        raise PolicyFitError(source, "observation", f"the policy reads [J, D] = {list(policy.observation_spec.shape)}"
                                                    f", the instance gives {list(obs.shape)}")
    if act.shape != policy.action_spec.shape or not (torch.equal(act.space.low, policy.action_spec.space.low)
                                                     and torch.equal(act.space.high, policy.action_spec.space.high)):
        raise PolicyFitError(source, "action", "the policy's box action (shape or bounds, e.g. the slot duration's) "
                                               "differs from the instance's")


class BenchmarlSolver(ActorSolver):
    """Plays a BenchMARL experiment's checkpoint: ``checkpoints`` maps a family name to its checkpoint file (absolute,
    or relative to the working directory of the run); a family without one fails with ``PolicyFitError``, which the
    runner records as a failed record."""

    checkpoints: Mapping[str, str | Path] = {}

    def checkpoint_for(self, scenario: Scenario) -> Path:
        if scenario.family not in self.checkpoints:
            raise PolicyFitError(type(self).__name__ + ".checkpoints", scenario.family,
                                 f"no BenchMARL checkpoint for family {scenario.family!r}; "
                                 f"has {sorted(self.checkpoints) or 'none'}")
        return Path(self.checkpoints[scenario.family])

    def env_kwargs(self, scenario: Scenario) -> dict[str, Any]:
        return load_benchmarl_policy(self.checkpoint_for(scenario)).env_kwargs

    def actor(self, scenario: Scenario, env: Any) -> Any:
        path = self.checkpoint_for(scenario)
        policy = load_benchmarl_policy(path)
        check_fits(policy, env, str(path))
        return policy.actor

    def describe(self, scenario: Scenario) -> str:
        path = self.checkpoint_for(scenario)
        return f"BenchMARL policy {path.parent.parent.name}/{path.name} (task {load_benchmarl_policy(path).task_name})"
