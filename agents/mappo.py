"""``mappo``: TorchRL's MAPPO (``ClipPPOLoss``, GAE, a centralised critic) as an off-the-shelf reference solver.

The policy is a parameter-shared ``MultiAgentMLP`` on each UAV's own ``extended`` observation with one of two
TorchRL output distributions (``MappoConfig.action_format``; the RIS is co-phased toward each UAV's vote, the
``aligned`` mode):

- ``multidiscrete`` (what ``agents.mappo_train`` trains by default): one categorical per entry of the
  ``multidiscrete`` action format of ``sagin_bench.env.actions`` (moves, MA, vote, and the slot duration binned
  with t_min among the bins), ``IndependentCategoricals``, with the vote masked (``mask_votes``, ``VoteMask``) for
  the GTs whose demand is met;
- ``box`` (the policies committed before issue 23; files without ``action_format`` are ``box``): TorchRL's standard
  continuous actor, a ``NormalParamExtractor`` and a ``TanhNormal`` over the ``box`` format (the four choices as
  [0, 1] entries binned by the environment, and the slot duration).

Training is ``python -m agents.mappo_train`` (``make mappo-policies``) on the family's training instances (numbers
>= 1000); the committed policies are ``agents/checkpoints/mappo/FAMILY.pt`` (float16) with their provenance in
``FAMILY.json``. docs/marl.md gives the recipe beside BenchMARL's MAPPO defaults and why it departs from them.

The solver plays the committed policy of the scenario's family stochastically (a sample of the distribution
per slot, from ``torch.manual_seed(seed)``; its twin ``mappo_greedy`` plays the distribution's deterministic action,
each categorical's argmax) and returns the episode recorded by the environment. With no policy that fits the
instance it raises ``MappoPolicyError``, which the runner records as a failed record; it never plays an untrained
network, nor a policy on an instance it trained on.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from sagin_bench.env.core import LOCAL_OBS
from sagin_bench.errors import InputError
from sagin_bench.scenario import Scenario
from sagin_bench.scenario.splits import TRAINING_FIRST
from sagin_bench.strictjson import read_json

from .adapter import ActorSolver
from .heads import mask_met_votes
from .lagrangian import PACED_MAX
from .solver import TrainedSpan, greedy_variant, refuse_trained_instance

POLICY_DIR = Path(__file__).resolve().parent / "checkpoints" / "mappo"
"""The committed MAPPO policies, one per family."""
POLICY_FORMAT = "sagin-mappo-policy/1"


@dataclass(frozen=True)
class MappoConfig:
    """The environment options and network sizes a MAPPO policy is built for."""

    ris_mode: str = "aligned"
    observation: str = "extended"
    reward: str = "paper"
    reward_scale: float = 1e-6
    demand_bonus: float = 4.0
    """Weight of the demand-share bonus added to M22 in training (``SaginTorchRLEnv``)."""
    depth: int = 2
    num_cells: int = 64
    scale_floor: float = 0.05
    """Least standard deviation of the TanhNormal's base Normal (``box``): keeps the policy from collapsing onto one
    choice before it has learnt (the first runs' entropies fell below -1.5 nats per entry within 25 iterations)."""
    action_format: str = "box"
    """``box`` (TanhNormal) or ``multidiscrete`` (independent categoricals); policy files without it are ``box``."""
    mask_votes: bool = False
    """``multidiscrete`` only: the vote's categorical gives no probability to a GT whose demand is met (unless every
    GT's is), read from the extended observation's remaining-demand fractions (``VoteMask``); policy files without
    it have no mask."""
    constraint: str = "none"
    """``paced``: MAPPO-Lagrangian, the in-house paced per-GT multipliers in the observation and the reward
    (``agents.mappo_env.PacedC2``, in training and in play); ``none``: neither. Policy files without it are
    ``none``."""
    dual_step: float = 0.5
    """``paced``: eta, the dual step per window (``agents.train.TrainConfig.dual_step``)."""
    dual_window: int = 5
    """``paced``: T0, slots per dual step."""
    lagrange_init: float = 1.0
    """``paced``: lambda_0, every multiplier at an episode's start."""

    @property
    def dual(self) -> tuple[float, int, float] | None:
        """The paced multipliers' (eta, T0, lambda_0), or None without them."""
        return (self.dual_step, self.dual_window, self.lagrange_init) if self.constraint == "paced" else None

    def make_env(self, scenario: Any, instance: int, num_envs: int, record: bool, **overrides: Any) -> Any:
        """The env this configuration trains and plays in (``agents.mappo_env.make_env``), ``overrides`` replacing
        ``env_kwargs`` entries."""
        from .mappo_env import make_env

        return make_env(scenario, instance, num_envs, record, {**self.env_kwargs(), **overrides}, self.dual)

    def play_env(self, scenario: Any) -> Any:
        """The one-copy recording env a policy of this configuration plays a scored episode in (no demand-share
        bonus: the reward does not enter the plan): the solver's, the validation's and the incumbent meeting's."""
        return self.make_env(scenario, 0, 1, True, demand_bonus=0.0)

    def env_kwargs(self) -> dict[str, Any]:
        """``SaginTorchRLEnv`` keyword arguments of this configuration."""
        return {"ris_mode": self.ris_mode, "observation": self.observation, "reward": self.reward,
                "reward_scale": self.reward_scale, "demand_bonus": self.demand_bonus,
                "action_format": self.action_format}


class IndependentCategoricals(torch.distributions.Distribution):
    """One categorical per entry of a ``multidiscrete`` action, independent given the observation.

    Args:
        logits: ``[..., sum(nvec)]`` the entries' unnormalised log-probabilities, concatenated.
        nvec: choices per entry (``ActionLayout.nvec``).

    Samples, modes and ``log_prob``'s argument are ``[..., A]`` int64, A = len(nvec); ``log_prob`` and ``entropy``
    are ``[...]`` sums over the entries.
    """

    arg_constraints: dict = {}

    def __init__(self, logits: torch.Tensor, nvec: tuple[int, ...]) -> None:
        self.parts = [torch.distributions.Categorical(logits=part, validate_args=False)
                      for part in logits.split(list(nvec), dim=-1)]
        super().__init__(logits.shape[:-1], torch.Size([len(nvec)]), validate_args=False)

    def sample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:  # noqa: B008 - torch's signature
        return torch.stack([p.sample(sample_shape) for p in self.parts], dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return torch.stack([p.log_prob(v) for p, v in zip(self.parts, value.unbind(-1), strict=True)]).sum(0)

    def entropy(self) -> torch.Tensor:
        return self.entry_entropies().sum(dim=-1)

    def entry_entropies(self) -> torch.Tensor:
        """``[..., A]`` each entry's entropy, nats."""
        return torch.stack([p.entropy() for p in self.parts], dim=-1)

    @property
    def mode(self) -> torch.Tensor:
        return torch.stack([p.logits.argmax(dim=-1) for p in self.parts], dim=-1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode


class VoteMask(nn.Module):
    """The vote entry's logits masked for every GT whose remaining demand is 0, unless every GT's is
    (``agents.heads.mask_met_votes``, as the in-house heads' ``mask_votes``).

    Args:
        net: observation ``[..., D]`` -> logits ``[..., sum(nvec)]`` (hor, ver, ma, vote, slot, ... concatenated).
        nvec: choices per entry (``ActionLayout.nvec``; the vote is the fourth entry, K choices).

    The observation must be the ``extended`` one: its entries ``LOCAL_OBS + 2K .. LOCAL_OBS + 3K`` are the GTs'
    remaining-demand fractions (``BatchedEnv.observe``).
    """

    def __init__(self, net: nn.Module, nvec: tuple[int, ...]) -> None:
        super().__init__()
        self.net, self.num_gts, self.vote_start = net, nvec[3], sum(nvec[:3])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        logits, k, v = self.net(obs), self.num_gts, self.vote_start
        vote = mask_met_votes(logits[..., v:v + k], obs[..., LOCAL_OBS + 2 * k:LOCAL_OBS + 3 * k])
        return torch.cat([logits[..., :v], vote, logits[..., v + k:]], dim=-1)


class MappoPolicyError(InputError):
    """No committed MAPPO policy fits the instance (missing file or other sizes)."""


def build_actor(env: Any, cfg: MappoConfig) -> Any:
    """The TorchRL ``ProbabilisticActor`` for ``env`` (``cfg.make_env``'s, in ``cfg.action_format``): obs
    ``[B, J, D]`` -> action ``[B, J, A]`` (a TanhNormal on the box bounds, or independent categoricals),
    log-probability at ``("agents", "action_log_prob")``."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

    from sagin_bench.env.torchrl_env import GROUP

    from .mappo_env import observation_size

    spec = env.full_action_spec[GROUP, "action"]

    def mlp(outputs: int) -> nn.Module:
        return MultiAgentMLP(n_agent_inputs=observation_size(env), n_agent_outputs=outputs, n_agents=env.num_uavs,
                             centralized=False, share_params=True, device=env.device, depth=cfg.depth,
                             num_cells=cfg.num_cells, activation_class=nn.Tanh)

    if cfg.mask_votes and (cfg.action_format != "multidiscrete" or cfg.observation != "extended"):
        raise ValueError("mask_votes needs the multidiscrete action format and the extended observation")
    if cfg.action_format == "multidiscrete":
        nvec = tuple(int(n) for n in env.layout.nvec())
        net = VoteMask(mlp(sum(nvec)), nvec) if cfg.mask_votes else mlp(sum(nvec))
        module = TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "logits")])
        return ProbabilisticActor(module, in_keys=[(GROUP, "logits")], out_keys=[(GROUP, "action")], spec=spec,
                                  distribution_class=IndependentCategoricals, distribution_kwargs={"nvec": nvec},
                                  return_log_prob=True, log_prob_key=(GROUP, "action_log_prob"))
    net = nn.Sequential(mlp(2 * spec.shape[-1]), NormalParamExtractor(scale_lb=cfg.scale_floor))
    module = TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    return ProbabilisticActor(module, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                              spec=spec, distribution_class=TanhNormal,
                              distribution_kwargs={"low": spec.space.low[0, 0], "high": spec.space.high[0, 0]},
                              return_log_prob=True, log_prob_key=(GROUP, "action_log_prob"))


def actor_play(actor: Any, cfg: MappoConfig) -> Any:
    """``agents.validation.Play`` of a MAPPO actor: each way's episode in its own one-copy env of ``cfg``
    (``MappoConfig.play_env``), greedy as the actor's deterministic action, else drawn from torch's global
    generator."""
    from tensordict.nn import InteractionType, set_interaction_type

    def play(scenario: Scenario, greedy: torch.Tensor) -> list[Any]:
        plans = []
        for way_greedy in greedy.tolist():
            env = cfg.play_env(scenario)
            mode = InteractionType.DETERMINISTIC if way_greedy else InteractionType.RANDOM
            with torch.no_grad(), set_interaction_type(mode):
                env.rollout(env.max_steps, actor, break_when_any_done=True)
            plans.append(env.recorded_plan(0))
        return plans

    return play


def policy_path(family: str) -> Path:
    return POLICY_DIR / f"{family}.pt"


def _half(state: dict[str, Any]) -> dict[str, Any]:
    """A state dict with its floating tensors in float16, on the CPU (how policy files store weights)."""
    return {k: v.detach().to(torch.float16).cpu() if torch.is_tensor(v) and v.is_floating_point() else v
            for k, v in state.items()}


def policy_record(actor: Any, env: Any, cfg: MappoConfig) -> dict[str, Any]:
    """A policy file's content: the actor's weights in float16 and the sizes and options they were built for
    (``obs_dim`` the size the actor reads: D + K for a state-augmented policy, ``config.constraint`` paced)."""
    from .mappo_env import observation_size

    return {"format": POLICY_FORMAT, "config": asdict(cfg), "num_uavs": env.num_uavs, "obs_dim": observation_size(env),
            "action_width": env.layout.width, "weights": _half(actor.state_dict())}


RECORD_KEYS = ("format", "config", "num_uavs", "obs_dim", "action_width", "weights")
CONFIG_CHOICES = {"ris_mode": ("full", "gradient", "aligned"), "observation": ("local", "extended"),
                  "reward": ("paper", "demand_aware"), "action_format": ("box", "multidiscrete"),
                  "constraint": ("none", "paced")}
OPTIONAL_CONFIG = ("action_format", "mask_votes", "constraint", "dual_step", "dual_window", "lagrange_init")
"""Config fields later than the first policy files: missing means their default (``box``, no mask, no
multipliers)."""
CONFIG_RANGES = {"depth": (1, 16), "num_cells": (1, 4096), "dual_window": (1, 10_000),
                 "lagrange_init": (0.0, PACED_MAX)}
"""Network sizes a policy file may ask for (beyond them its weights could not be a committed policy's)."""


def policy_config(record: object, source: str) -> MappoConfig:
    """The ``MappoConfig`` of a policy file, checked key by key before anything is built: the file's keys
    (``RECORD_KEYS``, no other), the config's fields (each of its default's type; ``OPTIONAL_CONFIG`` may be
    missing in older files, meaning their defaults), choices and sizes. Else a ``MappoPolicyError`` naming the key."""
    from .checkpoint import kind_name

    if not isinstance(record, dict):
        raise MappoPolicyError(source, "<file>", "not a policy dictionary")
    if record.get("format") != POLICY_FORMAT:
        raise MappoPolicyError(source, "format", f"expected {POLICY_FORMAT}, got {record.get('format')!r:.60}")
    for key in RECORD_KEYS:
        if key not in record:
            raise MappoPolicyError(source, key, "missing key")
    for key in record:
        if key not in RECORD_KEYS:
            raise MappoPolicyError(source, str(key)[:60], "unknown key")
    config = record["config"]
    if not isinstance(config, dict):
        raise MappoPolicyError(source, "config", f"must be a table (got {type(config).__name__})")
    defaults = asdict(MappoConfig())
    for key, value in config.items():
        if key not in defaults:
            raise MappoPolicyError(source, f"config.{str(key)[:60]}", "unknown key")
        want = (int, float) if type(defaults[key]) is float else type(defaults[key])
        if isinstance(value, bool) != (want is bool) or not isinstance(value, want):
            raise MappoPolicyError(source, f"config.{key}", f"must be {kind_name(type(defaults[key]))} "
                                   f"(got {value!r:.40})")
        if key in CONFIG_CHOICES and value not in CONFIG_CHOICES[key]:
            raise MappoPolicyError(source, f"config.{key}", f"must be one of {', '.join(CONFIG_CHOICES[key])}")
        if key in CONFIG_RANGES and not CONFIG_RANGES[key][0] <= value <= CONFIG_RANGES[key][1]:
            raise MappoPolicyError(source, f"config.{key}", f"{value} is outside {list(CONFIG_RANGES[key])}")
        if isinstance(value, float) and not (math.isfinite(value) and value >= 0):
            raise MappoPolicyError(source, f"config.{key}", f"must be a finite number >= 0 (got {value!r})")
    missing = [k for k in defaults if k not in config and k not in OPTIONAL_CONFIG]
    if missing:
        raise MappoPolicyError(source, f"config.{missing[0]}", "missing key")
    if config.get("mask_votes") and (config.get("action_format") != "multidiscrete"
                                     or config["observation"] != "extended"):
        raise MappoPolicyError(source, "config.mask_votes", "needs the multidiscrete action format and the extended "
                                                            "observation")
    for key in ("num_uavs", "obs_dim", "action_width"):
        if isinstance(record[key], bool) or not isinstance(record[key], int):
            raise MappoPolicyError(source, key, f"must be an integer (got {record[key]!r:.40})")
    if not isinstance(record["weights"], dict):
        raise MappoPolicyError(source, "weights", f"must be a table (got {type(record['weights']).__name__})")
    return MappoConfig(**config)


def load_actor(record: dict[str, Any], env: Any, source: str) -> Any:
    """The actor of a policy file for ``env``; ``MappoPolicyError`` when the file is malformed (``policy_config``),
    its sizes do not fit, or its weights are not, key by key, those of the actor its config builds (``check_like``:
    every key, no other, float16 tensors of the right shapes)."""
    from .checkpoint import CheckpointError, check_like
    from .mappo_env import observation_size

    cfg = policy_config(record, source)
    want = {"num_uavs": env.num_uavs, "obs_dim": observation_size(env), "action_width": env.layout.width}
    for key, value in want.items():
        if record[key] != value:
            raise MappoPolicyError(source, key, f"the policy has {record[key]}, the instance needs {value}")
    actor = build_actor(env, cfg)
    try:
        check_like(record["weights"], _half(actor.state_dict()), source, "weights")
    except CheckpointError as err:
        raise MappoPolicyError(err.source, err.key, err.message) from None
    actor.load_state_dict({k: v.to(torch.float32) if torch.is_tensor(v) and v.is_floating_point() else v
                           for k, v in record["weights"].items()})
    return actor


def mappo_trained_span(path: Path) -> TrainedSpan:
    """The training instances the provenance beside a policy file names (``training_instances``, ``[first, last]``,
    of ``FAMILY.json``: the ``.pt`` does not record them), or the training set (``TRAINING_FIRST`` and up, where
    ``agents.mappo_train`` starts) when there is no such provenance."""
    provenance = path.with_suffix(".json")
    doc = read_json(provenance, InputError) if provenance.exists() else {}
    span = doc.get("training_instances") if isinstance(doc, dict) else None
    if isinstance(span, list) and len(span) == 2 and all(type(v) is int for v in span):
        return span[0], span[1]
    return TRAINING_FIRST, None


class MappoSolver(ActorSolver):
    """TorchRL MAPPO's committed family policy, played stochastically with the job's seed (``MappoGreedySolver``:
    its mode) by ``agents.adapter``."""

    name = "mappo"

    def _record(self, scenario: Scenario) -> dict[str, Any]:
        path = policy_path(scenario.family)
        if not path.exists():
            raise MappoPolicyError(str(path), "<file>", f"no committed MAPPO policy for family {scenario.family!r} "
                                                        "(make mappo-policies)")
        refuse_trained_instance(mappo_trained_span(path), scenario, f"MAPPO policy mappo/{path.name}")
        return _load_record(path)

    def env_kwargs(self, scenario: Scenario) -> dict[str, Any]:
        """The policy's env options; no demand bonus (it shapes training rewards, not the plan)."""
        return {**self._config(scenario).env_kwargs(), "demand_bonus": 0.0}

    def _config(self, scenario: Scenario) -> MappoConfig:
        return policy_config(self._record(scenario), str(policy_path(scenario.family)))

    def make_env(self, scenario: Scenario) -> Any:
        """The policy's env (``MappoConfig.play_env``: with its paced multipliers when it is state-augmented)."""
        return self._config(scenario).play_env(scenario)

    def actor(self, scenario: Scenario, env: Any) -> Any:
        return load_actor(self._record(scenario), env, str(policy_path(scenario.family)))

    def describe(self, scenario: Scenario) -> str:
        path = policy_path(scenario.family)
        return f"TorchRL MAPPO policy {path.name} (see {path.with_suffix('.json').name})"


def _load_record(path: Path) -> dict[str, Any]:
    """A policy file's record (a file torch cannot read: a ``MappoPolicyError``). Read at every use, not cached: a
    file rewritten within the file system's timestamp resolution would otherwise be served stale."""
    from agents.checkpoint import load

    try:
        return load(path)
    except InputError as err:
        raise MappoPolicyError(err.source, err.key, err.message) from None


MappoGreedySolver = greedy_variant(MappoSolver)
