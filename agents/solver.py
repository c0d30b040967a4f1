"""The six methods as solvers: a trained policy played in the environment into a plan that the evaluator scores.

- ``quick`` (and ``smoke``) budget: the committed family policy (``agents/checkpoints/FAMILY__METHOD.pt``, trained
  by ``make retrain`` on fresh instances >= 1000 of the family, never the scored ones; provenance in the ``.json``
  beside it). Without a committed policy that fits the instance's sizes the solve raises ``NoPolicyError``, which
  the runner records as a failed record saying so: an untrained network is never scored.
  ``SolveInfo.extra["policy_source"]`` is ``trained_family``.
- ``full`` budget: a training run on the instance itself (``FULL``: 1M env-steps at the paper's width, H = 64) from
  the seed; ``policy_source`` ``trained_instance``.

A size-free policy (``agents.tokens``: GT tokens, every weight shared) plays any instance with its Q, slot bounds and
RIS mode, whatever J and K; a size-specific one only its own sizes. A state-augmented policy (``dual`` in its file)
runs the paced multipliers' dual dynamics while it plays (``agents.lagrangian.PacedMultipliers``).

The plan is one episode of one environment copy, recorded by the environment (``BatchedEnv.recorded_plan``), so it
is feasible (C1, C3..C8) by construction: drawn from the stochastic policy with the job's seed (on-policy methods
are evaluated that way, reference-work of the six methods), or greedy (argmax) with ``greedy=True``. Execution is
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
from sagin_bench.scenario.scaling import SIZES, family_name
from sagin_bench.scenario.splits import TRAINING_FIRST
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult

from .checkpoint import check_policy_fields, load, policy_from_record
from .methods import Method
from .rollout import action_space, play_episode
from .train import TrainConfig, Trainer

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
"""The committed family policies."""
TIMED_CRITIC = {"critic_time": 1, "lr_critic": 0.1}
"""The critic reads the slot's time and learns at 0.1 (the paper's critic at 3e-3 explained none of its targets'
variance in 150-600 updates; this one 0.6-0.9 on ``fixed_antenna``, docs/marl_c2.md)."""
QUICK = TrainConfig(hidden=32, alpha=0.0, num_envs=32, train_instances="fresh", instance=100, steps=240_000,
                    eval_every=10, **TIMED_CRITIC)
"""The family policies' configuration (``make retrain``, which sets the steps per family): H = 32, alpha = 0 (each
UAV's own M22 reward: its own energy is credited to it, and no M23 incentive to cluster), fresh instances >= 1000
every episode, greedy evaluation on validation instance 100 (never tabulated), aligned RIS, extended observation,
shared weights, GT-scored heads, C2 multipliers, the timed critic. Each committed policy's provenance keeps the
configuration it was trained with."""
FULL = TrainConfig(steps=1_000_000, eval_every=10, **TIMED_CRITIC)
"""The full budget's training run on the instance (H = 64, 1M env-steps)."""


class NoPolicyError(RuntimeError):
    """No committed policy fits the instance at the quick or smoke budget (the runner records a failed record)."""


class TrainedInstanceError(RuntimeError):
    """A learned solver was asked to score an instance its policy trained on (the runner records a failed record)."""


TrainedSpan = tuple[int, int | None]
"""The instances a policy trained on: ``(first, last)``, inclusive, ``last`` None for every instance from ``first``."""


def trained_span(meta: dict[str, object]) -> TrainedSpan:
    """The training instances a committed policy's metadata names: ``train_instances`` ``fresh`` is the training
    set (a fresh instance >= ``TRAINING_FIRST`` per episode), ``fixed`` the one ``instance``; metadata without
    ``train_instances`` (older files) counts as the training set."""
    instance = meta.get("instance")
    if meta.get("train_instances") == "fixed" and isinstance(instance, int):
        return instance, instance
    return TRAINING_FIRST, None


def refuse_trained_instance(span: TrainedSpan, scenario: Scenario, policy: str) -> None:
    """Raise ``TrainedInstanceError`` when ``scenario``'s instance lies in ``span``: a policy is never scored on an
    instance it trained on."""
    first, last = span
    i = scenario.instance
    if first <= i and (last is None or i <= last):
        trained = f"{first} and up" if last is None else (f"{first}" if first == last else f"{first}-{last}")
        raise TrainedInstanceError(f"{policy} trained on {scenario.family} instances {trained}: instance {i} is one "
                                   "of them; score it on the test or validation instances "
                                   "(sagin_bench/scenario/splits.py)")


def checkpoint_path(family: str, method: str) -> Path:
    return CHECKPOINTS / f"{family}__{method}.pt"


def _fits(policy: Method, env: BatchedEnv) -> bool:
    """Whether ``policy`` can play ``env``: the same sizes, or for a size-free policy the same MA positions Q, slot
    bounds and RIS mode (any J, K and grid)."""
    s = policy.space
    space = action_space(env, s.mask_votes, s.slot_choices, s.gt_heads, s.size_free)
    if s.size_free:
        keep = ("num_gts", "grid_span")
        return dataclasses.replace(s, **{k: getattr(space, k) for k in keep}) == space
    extra = env.scenario.num_gts if policy.dual else 0
    return (policy.num_uavs, policy.obs_dim, s) == (env.num_uavs, env.obs_dim + extra, space)


GREEDY_SUFFIX = "_greedy"
"""Registry names ending in this play the policy's argmax (``greedy_variant``)."""
FREE_SUFFIX = "_free"
"""Registry names ending in this (before ``GREEDY_SUFFIX``) play one size-free policy at every size."""
FREE_FAMILY = "scale_free"
"""The size-free scaling policy's file stem: ``agents/checkpoints/scale_free__METHOD.pt`` (``make scaling``)."""


def greedy_variant(cls: type) -> type:
    """The greedy twin of a policy solver class: registered as ``cls.name + GREEDY_SUFFIX``, it plays the same
    committed policy's argmax action, so the tables show both ways of playing a policy side by side. The
    environment draws nothing, so a greedy episode of a committed policy does not depend on the seed: the twin is
    unseeded, one run per instance with the sweep's first seed. At the ``full`` budget that one run repeats the
    stochastic solver's training from that seed."""
    return type(cls.__name__.removesuffix("Solver") + "GreedySolver", (cls,),
                {"name": cls.name + GREEDY_SUFFIX, "greedy": True, "seeded": False, "__module__": cls.__module__,
                 "__doc__": f"``{cls.__name__}``'s policy played greedily (argmax)."})


class MarlSolver:
    """A method as a ``Solver``; subclasses name the method, ``greedy_variant`` makes its greedy twin.

    Args:
        greedy: play the argmax action instead of drawing from the policy with the job's seed (default: the
            class's ``greedy``).
    """

    name = "marl"
    family = "marl"
    information: Information = "decentralised"
    greedy = False
    seeded = True
    """The seed draws the episode (and the ``full`` budget's training)."""
    trains_on_instance = True
    """At the ``full`` budget: train on the instance (True), or play the committed policy as at the others."""
    policy_family: str | None = None
    """The committed policy's family stem (``FAMILY__METHOD.pt``); None: the instance's family."""
    trained_by = "make retrain"
    """The command that trains the committed policy (named when it is missing)."""

    def __init__(self, greedy: bool | None = None) -> None:
        if greedy is not None:
            self.greedy = greedy

    @property
    def method(self) -> str:
        """The method (``agents.methods.METHODS``) whose policy this solver plays (its ``policy_stem`` unless a
        subclass says otherwise)."""
        return self.policy_stem()

    @classmethod
    def policy_stem(cls) -> str:
        """The committed policy's file stem after ``FAMILY__``: the solver's name without ``_greedy`` and
        ``_free`` (``neurcomm_bc`` plays ``FAMILY__neurcomm_bc.pt``, ``neurcomm_free`` ``scale_free__neurcomm.pt``)."""
        return cls.name.removesuffix(GREEDY_SUFFIX).removesuffix(FREE_SUFFIX)

    @classmethod
    def plays_family(cls, family: str) -> bool:
        """Whether a committed policy of this solver exists for ``family``: the runner's default selection (and
        the every-solver tests) run it only there."""
        return checkpoint_path(cls.policy_family or family, cls.policy_stem()).exists()

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """Plan one episode on one torch thread (the runner parallelises over jobs; on a loaded 2-core machine two
        threads per job were many times slower than one).

        Raises:
            NoPolicyError: quick or smoke budget and no committed policy fits the instance.
            TrainedInstanceError: quick or smoke budget and the committed policy trained on the instance.
        """
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.random.fork_rng():
                return self._solve(scenario, seed, budget)
        finally:
            torch.set_num_threads(threads)

    def _committed(self, scenario: Scenario, env: BatchedEnv) -> tuple[Method, str]:
        path = checkpoint_path(self.policy_family or scenario.family, self.policy_stem())
        if not path.exists():
            raise NoPolicyError(f"no committed {self.policy_stem()} policy for family {scenario.family!r} "
                                f"({path.name}; {self.trained_by} trains it); an untrained network is not scored")
        record = load(path)
        check_policy_fields(record, str(path))
        refuse_trained_instance(trained_span(record.get("meta", {})), scenario, f"policy {path.name}")
        extra = env.scenario.num_gts if record.get("dual") else 0
        sized = not record.get("size_free", False)
        if sized and (record["num_uavs"], record["obs_dim"]) != (env.num_uavs, env.obs_dim + extra):   # before building
            raise NoPolicyError(f"{path.name} does not fit instance {scenario.instance}: it is for "
                                f"{record['num_uavs']} UAVs and {record['obs_dim']} observation entries, the instance "
                                f"has {env.num_uavs} and {env.obs_dim + extra}; an untrained network is not scored")
        policy = policy_from_record(record, str(path))
        if not _fits(policy, env):
            raise NoPolicyError(f"{path.name} does not fit instance {scenario.instance}'s sizes (J, K, Q, "
                                "observation or slot bounds; a size-free policy: Q, slot bounds or RIS mode); an "
                                "untrained network is not scored")
        return policy, f"committed family policy {path.name} (see {path.with_suffix('.json').name})"

    def _solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        start = time.perf_counter()
        cfg = FULL if budget == "full" and self.trains_on_instance else QUICK
        env = BatchedEnv(scenario, 1, cfg.env_options(record=True))
        iterations = 0
        if budget == "full" and self.trains_on_instance:
            cfg = dataclasses.replace(cfg, method=self.method, scenario=scenario.family, instance=scenario.instance,
                                      seed=seed)
            trainer = Trainer(cfg, None, scenario)
            trainer.train()
            policy, iterations, source = trainer.policy, trainer.env_steps, "trained_instance"
            notes = f"trained {trainer.env_steps} env-steps on this instance from seed {seed} (H = {cfg.hidden})"
        else:
            (policy, notes), source = self._committed(scenario, env), "trained_family"
        torch.manual_seed(seed)
        plan, _ = play_episode(policy, env, greedy=self.greedy)
        notes += ", greedy episode" if self.greedy else f", episode drawn from the policy with seed {seed}"
        plan = Plan(**{**plan.__dict__, "solver": self.name})
        return SolveResult(plan, SolveInfo(iterations=iterations or None, notes=notes,
                                           wall_time_s=time.perf_counter() - start,
                                           extra={"policy_source": source}))


class NeurCommSolver(MarlSolver):
    """NeurComm, the paper's method ("Ours")."""

    name = "neurcomm"


class NeurCommBCSolver(NeurCommSolver):
    """NeurComm cloned from the oracle's plans, then RL fine-tuned (``agents.bc``; docs/marl.md, "What
    decentralisation costs"): ``FAMILY__neurcomm_bc.pt`` at every budget."""

    name = "neurcomm_bc"
    trains_on_instance = False

    @property
    def method(self) -> str:
        """The cloned policy is a NeurComm network."""
        return "neurcomm"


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


class NeurCommFreeSolver(NeurCommSolver):
    """NeurComm's one size-free policy of the scaling study (``scale_free__neurcomm.pt``, trained on a mix of the
    series' sizes J <= 16 by ``make scaling``), played at every size: zero-shot at the sizes it did not train on."""

    name = "neurcomm" + FREE_SUFFIX
    policy_family = FREE_FAMILY
    trained_by = "make scaling"

    @classmethod
    def plays_family(cls, family: str) -> bool:
        """By default only on the scaling series' members (it trained on some of them), once its policy exists."""
        return family in {family_name(j) for j in SIZES} and super().plays_family(family)

    def _solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        """The committed size-free policy at every budget but ``full``, which it refuses (``NoPolicyError``): a
        training run on the instance is ``neurcomm``'s full budget, not this policy."""
        if budget == "full":
            raise NoPolicyError(f"{self.name} plays the committed size-free policy ({FREE_FAMILY}__{self.method}.pt); "
                                f"the full budget's training on the instance is {self.method}'s")
        return super()._solve(scenario, seed, budget)


NeurCommGreedySolver = greedy_variant(NeurCommSolver)
NeurCommBCGreedySolver = greedy_variant(NeurCommBCSolver)
NeurCommFreeGreedySolver = greedy_variant(NeurCommFreeSolver)
IA2CGreedySolver = greedy_variant(IA2CSolver)
ConseNetGreedySolver = greedy_variant(ConseNetSolver)
FPrintGreedySolver = greedy_variant(FPrintSolver)
DIALGreedySolver = greedy_variant(DIALSolver)
CommNetGreedySolver = greedy_variant(CommNetSolver)
