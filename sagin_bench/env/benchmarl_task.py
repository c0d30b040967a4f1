"""A BenchMARL task for every family: ``SaginTask`` builds ``SaginTorchRLEnv`` with BenchMARL's ``num_envs`` copies.

Needs the ``rl`` extra (benchmarl). BenchMARL's ``on_policy_n_envs_per_worker`` / ``off_policy_n_envs_per_worker``
become the env's batch size B (one vectorised env, no per-copy processes). Actions are the ``box`` format
(BenchMARL takes one continuous tensor per group), so any continuous-action BenchMARL algorithm runs: MAPPO,
IPPO, MASAC, MADDPG, ISAC, IDDPG. The global state (``"state"``) goes to algorithms with a centralised critic.

The benchmark's metrics are logged with every collected batch (``SaginTask.log_info``, BenchMARL's per-task hook)
as ``collection/sagin/...``, means over the episodes that ended in the batch (nothing when none did): the energy
per bit ``energy_per_bit_uj`` (M18, µJ/bit), the C2-satisfied share of GTs ``c2_satisfied_share`` (M19) and the
share of C2-feasible episodes ``c2_feasible_share``. The ``EpisodeMetrics`` transform (``get_env_transforms``)
writes them, episode so far, under ``METRICS`` after every step. They are the training episodes' (sampled
actions); the evaluator scores a plan the same way. ``EvaluationMetrics``, a BenchMARL callback, logs the same
for the evaluation episodes as ``eval/sagin/...``.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from sagin_bench.env.benchmarl_task import SaginTask

    Experiment(task=SaginTask("dense_gts"), algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import torch
from benchmarl.environments import TaskClass
from benchmarl.experiment.callback import Callback
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, Transform

from ..errors import InputError
from ..scenario import load_scenario
from . import defaults
from .limits import check_number
from .torchrl_env import GROUP, SaginTorchRLEnv

METRICS = "sagin"
"""The top-level key of ``EpisodeMetrics``' entries (and the ``collection/sagin/...`` names they are logged as)."""
METRIC_NAMES = ("energy_per_bit_uj", "c2_satisfied_share", "c2_feasible")
"""``[B, 1]`` float32 each, of the episode so far: fleet energy / delivered bits (M18, µJ/bit; inf before the
first bit), the share of GTs whose demand is met (M19) and 1.0 when every GT's is (C2), else 0.0."""


@dataclasses.dataclass
class SaginTaskConfig:
    """A task's configuration: the instance and the env options (``SaginTorchRLEnv``'s arguments)."""

    instance: int = defaults.INSTANCE
    """The family instance trained on (the first training instance, ``sagin_bench.env.defaults``)."""
    scenario: str | None = None
    """A family TOML or sagin-scenario/1 JSON path to use instead of the family named by the task's name."""
    ris_mode: str = defaults.RIS_MODE
    observation: str = defaults.OBSERVATION
    reward: str = "paper"
    reward_scale: float = 1e-6
    demand_bonus: float = 0.0
    infos: bool = False


class EpisodeMetrics(Transform):
    """Writes ``METRIC_NAMES`` under ``METRICS`` after every reset and step, from the base ``SaginTorchRLEnv``'s
    running totals (``core.energy_per_uav_j``, ``core.bits_per_gt``): at an episode's last step they are the
    episode's, as the evaluator scores its plan."""

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[(METRICS, name) for name in METRIC_NAMES])

    def _metrics(self, out: TensorDictBase) -> TensorDictBase:
        env = self.parent.base_env
        bits, energy = env.core.bits_per_gt, env.core.energy_per_uav_j          # [B, K] bits, [B, J] J
        demand = torch.as_tensor(env.scenario.gts.demand_bits, dtype=bits.dtype, device=bits.device)
        total = bits.sum(-1)
        epb = torch.where(total > 0, energy.sum(-1) / total.clamp_min(1e-300) * 1e6, math.inf)
        met = bits >= demand
        values = {"energy_per_bit_uj": epb, "c2_satisfied_share": met.to(bits.dtype).mean(-1),
                  "c2_feasible": met.all(-1).to(bits.dtype)}
        for name in METRIC_NAMES:
            out.set((METRICS, name), values[name].to(torch.float32).unsqueeze(-1))
        return out

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._metrics(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._metrics(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape, dev = observation_spec.shape, observation_spec.device
        observation_spec[METRICS] = Composite({name: Unbounded((*shape, 1), dev, torch.float32)
                                               for name in METRIC_NAMES}, shape=shape, device=dev)
        return observation_spec


def episode_means(rollouts: list[TensorDictBase], prefix: str) -> dict[str, float]:
    """``PREFIX/sagin/NAME``: means over the episodes that end in ``rollouts`` (tensordicts with ``("next",
    "done")`` and ``EpisodeMetrics``' entries) of the energy per bit (over those that delivered a bit, as the
    tables; NaN if none did), the C2-satisfied share and, as ``c2_feasible_share``, the C2-feasible indicator.
    Empty when no episode ends."""
    final = {name: torch.cat([td.get(("next", METRICS, name))[td.get(("next", "done"))].double() for td in rollouts])
             for name in METRIC_NAMES}
    if not final["c2_feasible"].numel():
        return {}
    epb = final["energy_per_bit_uj"]
    epb = epb[torch.isfinite(epb)]
    return {f"{prefix}/{METRICS}/energy_per_bit_uj": float(epb.mean()) if epb.numel() else math.nan,
            f"{prefix}/{METRICS}/c2_satisfied_share": float(final["c2_satisfied_share"].mean()),
            f"{prefix}/{METRICS}/c2_feasible_share": float(final["c2_feasible"].mean())}


class EvaluationMetrics(Callback):
    """``eval/sagin/...``: ``episode_means`` of BenchMARL's evaluation episodes (deterministic actions by default,
    ``evaluation_deterministic_actions``), logged at each evaluation. Pass ``callbacks=[EvaluationMetrics()]`` to
    ``Experiment``; the collection metrics need nothing (``SaginTask.log_info``)."""

    def on_evaluation_end(self, rollouts: list[TensorDictBase]) -> None:
        means = episode_means(rollouts, "eval")
        if means:
            self.experiment.logger.log(means, step=self.experiment.n_iters_performed)


def check_task_config(name: object, config: object) -> SaginTaskConfig:
    """``SaginTask``'s arguments as a checked ``SaginTaskConfig``: unknown keys, values of the wrong type, and the
    scenario the name (or ``config["scenario"]``) and ``instance`` give are refused with one-line ``InputError``s
    (``load_scenario``'s), before BenchMARL builds anything."""
    source = "SaginTask"
    if not isinstance(name, str):
        raise InputError(source, "name", f"must be a family name (got {type(name).__name__})")
    if config is None:
        config = {}
    if not isinstance(config, dict):
        raise InputError(source, "config", f"must be a dict of SaginTaskConfig fields (got {type(config).__name__})")
    fields = {f.name: f for f in dataclasses.fields(SaginTaskConfig)}
    for key, value in config.items():
        if key not in fields:
            raise InputError(source, f"config.{key}", f"unknown key; known: {', '.join(fields)}")
        default = fields[key].default
        kinds = (str, type(None)) if key == "scenario" else ((int, float) if type(default) is float else type(default))
        if isinstance(value, bool) != isinstance(default, bool) or not isinstance(value, kinds):
            raise InputError(source, f"config.{key}", f"must be of type {type(default).__name__} (got {value!r:.40})")
    cfg = SaginTaskConfig(**config)
    check_number(cfg.reward_scale, source, "config.reward_scale")
    check_number(cfg.demand_bonus, source, "config.demand_bonus")
    load_scenario(cfg.scenario or name, cfg.instance)
    return cfg


class SaginTask(TaskClass):
    """``sagin_v0`` on one family.

    Args:
        name: the family's name (BenchMARL names its run folders after it); ``config["scenario"]`` may give a file.
        config: ``SaginTaskConfig`` fields to override (a dict, as BenchMARL passes it).
    """

    def __init__(self, name: str = "paper", config: dict[str, Any] | None = None) -> None:
        super().__init__(name, dataclasses.asdict(check_task_config(name, config)))

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("sagin tasks have continuous (box) actions in BenchMARL; use a continuous algorithm")
        config = dict(self.config)
        instance = config.pop("instance")
        scenario = config.pop("scenario") or self.name
        return lambda: SaginTorchRLEnv(scenario, instance, num_envs=num_envs, action_format="box", record=False,
                                       device=device, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.max_steps

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {GROUP: [f"uav_{j}" for j in range(env.num_uavs)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[METRICS]
        if env.with_infos:
            del spec[GROUP, "info"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        if not env.with_infos:
            return None
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[METRICS]
        del spec[GROUP, "observation"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite(state=env.full_observation_spec_unbatched["state"].clone())

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        return [EpisodeMetrics()]

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """``collection/sagin/...``: ``episode_means`` of the episodes that ended in ``batch``; empty when none
        did."""
        return episode_means([batch], "collection")

    @staticmethod
    def env_name() -> str:
        return "sagin"
