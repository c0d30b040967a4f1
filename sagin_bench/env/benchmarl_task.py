"""A BenchMARL task for every family: ``SaginTask`` builds ``SaginTorchRLEnv`` with BenchMARL's ``num_envs`` copies.

Needs the ``rl`` extra (benchmarl). BenchMARL's ``on_policy_n_envs_per_worker`` / ``off_policy_n_envs_per_worker``
become the env's batch size B (one vectorised env, no per-copy processes). Actions are the ``box`` format
(BenchMARL takes one continuous tensor per group), so any continuous-action BenchMARL algorithm runs: MAPPO,
IPPO, MASAC, MADDPG, ISAC, IDDPG. The global state (``"state"``) goes to algorithms with a centralised critic.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from sagin_bench.env.benchmarl_task import SaginTask

    Experiment(task=SaginTask("dense_gts"), algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from benchmarl.environments import TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from ..errors import InputError
from ..scenario import load_scenario
from .limits import check_number
from .torchrl_env import GROUP, SaginTorchRLEnv


@dataclasses.dataclass
class SaginTaskConfig:
    """A task's configuration: the instance and the env options (``SaginTorchRLEnv``'s arguments)."""

    instance: int = 1000
    """The family instance trained on (>= 1000 keeps clear of the scored instances 0..4)."""
    scenario: str | None = None
    """A family TOML or sagin-scenario/1 JSON path to use instead of the family named by the task's name."""
    ris_mode: str = "gradient"
    observation: str = "extended"
    reward: str = "paper"
    reward_scale: float = 1e-6
    demand_bonus: float = 0.0
    infos: bool = False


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
        if env.with_infos:
            del spec[GROUP, "info"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        if not env.with_infos:
            return None
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[GROUP, "observation"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite(state=env.full_observation_spec_unbatched["state"].clone())

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "sagin"
