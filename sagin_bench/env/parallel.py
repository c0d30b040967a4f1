"""PettingZoo ParallelEnv over the batched core with B = 1 (``sagin_v0``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from pettingzoo import ParallelEnv

from ..plan import Plan
from ..scenario import Scenario
from . import defaults
from .actions import DEFAULT_BINS, DISCRETE_KEYS
from .core import ActionError, Actions, BatchedEnv, EnvOptions, EpisodeOverError
from .infos import graph_infos
from .limits import MAX_ACTION_BINS, check_batch, check_device, check_integer, check_number, resolve_scenario
from .spaces import observation_bounds

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class SaginParallelEnv(ParallelEnv):
    """UAVs with movable antennas and a shared RIS serve ground terminals (GTs) at the least energy per bit.

    ``sagin_bench.sagin_v0.parallel_env(scenario="paper", instance=1000, **options)`` (the defaults of
    ``sagin_bench.env.defaults``: a training instance, ``aligned`` RIS, ``extended`` observation, ``box`` actions);
    version ``sagin_v0``.
    A thin wrapper over ``BatchedEnv`` with one copy: the physics is the evaluator's (``SystemModel``).

    **Agents.** ``uav_0 .. uav_{J-1}``, all acting every slot; the episode is N slots, after which every
    agent terminates (no truncation) and ``agents`` is empty.

    **Actions** (one per agent; ``action_format`` picks the form, ``sagin_bench.env.actions``). ``dict``
    (``gymnasium.spaces.Dict``):

    ======== ============================================ ==========================================
    key      space                                        meaning
    ======== ============================================ ==========================================
    hor      Discrete(5)                                  north, south, east, west, hover (M3)
    ver      Discrete(3)                                  ascend, descend, stay (M3)
    ma       Discrete(Q)                                  movable-antenna position (M8)
    vote     Discrete(K)                                  GT to schedule (M16: plurality, ties low)
    slot     Box(t_min, t_max, (1,), float32)             proposed slot duration, s (M4: fleet mean,
                                                          raised to the kinematic minimum)
    phase    Box(-pi, pi, (P,), float32)                  RIS recommendation: P = M phases (``full``),
                                                          2 slopes rad/element along x, y (``gradient``);
                                                          absent in ``aligned`` (co-phased toward the vote)
    ======== ============================================ ==========================================

    ``box`` (default): one ``Box`` of 4 + 1 + P floats (hor, ver, ma, vote in [0, 1], each selecting
    ``min(floor(x n), n - 1)``; then slot and phase as above). ``multidiscrete``: one ``MultiDiscrete`` of the
    same entries, the continuous ones binned into ``action_bins`` evenly spaced values, bounds included.

    **Observations** (``Box``, float32, finite and tight bounds): own cell x / (n_x - 1), cell y / (n_y - 1),
    (level - h_min) / (h_max - h_min) and slot index n / N, each in [0, 1]; with ``observation="extended"``
    (default) also each GT's position relative to the UAV (divided by the area's side, 2K values, each within
    [(g - side) / side, g / side] for the GT's coordinate g) and each GT's remaining-demand fraction (K values
    in [0, 1]). The local observation depends on nothing but the UAV's own
    state; the extended one adds what the GTs broadcast, and remaining demand reflects every UAV's past
    service, so ``extended`` is not strictly local (a downlink beacon, not a neighbour's message). What
    neighbours share is the agents' business (``infos``).

    **Rewards.** M22, bits delivered in the slot per joule the UAV spent, times ``reward_scale``
    (default 1e-6: Mbit/J). ``reward="demand_aware"`` counts only bits toward the scheduled GT's unmet demand.

    **Infos** per agent, numeric and of fixed shape (``sagin_bench.env.infos``): ``neighbours`` (bool array of
    length J, True at the UAVs within R_comm at the start of the coming slot, M21), ``hop_distances`` (float32
    array of J hop counts, J where unreachable: a finite sentinel above every real hop count), ``slot`` (n).

    **State** (``state()``, ``state_space``): every agent's observation concatenated in agent order, for
    centralised critics; decentralised agents must not use it.

    **Options.** ``scenario`` (family name, family TOML or sagin-scenario/1 JSON path, or a ``Scenario``),
    ``instance``, ``ris_mode`` (full | gradient | aligned), ``observation`` (local | extended), ``reward``
    (paper | demand_aware), ``reward_scale``, ``action_format`` (dict | box | multidiscrete), ``action_bins``,
    ``dtype`` ("float32" | "float64"), ``device``.
    ``reset(seed=...)`` seeds the agents' action and observation spaces (the dynamics are deterministic);
    no reset ``options`` are defined. ``recorded_plan()`` returns the episode as a sagin-plan/1 plan.

    **Version history.** v0: first release; numeric infos, finite observation bounds, no ``phase`` key in
    ``aligned`` mode and the ``action_format`` option added within v0 (before any published result used them).
    """

    metadata = {"name": "sagin_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario = defaults.SCENARIO, instance: int = defaults.INSTANCE,
                 ris_mode: str = defaults.RIS_MODE, observation: str = defaults.OBSERVATION, reward: str = "paper",
                 reward_scale: float = 1e-6, action_format: str = defaults.ACTION_FORMAT,
                 action_bins: int = DEFAULT_BINS, dtype: str = "float32",
                 device: str = "cpu") -> None:
        if not isinstance(dtype, str) or dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {tuple(_DTYPES)}, got {dtype!r}")
        source = "parallel_env"
        check_number(reward_scale, source, "reward_scale")
        check_integer(action_bins, source, "action_bins", 2, MAX_ACTION_BINS)
        dev = check_device(device, source)
        sc = resolve_scenario(scenario, instance, source)
        check_batch(sc, 1, source, ris_mode, observation, dev)
        options = EnvOptions(ris_mode=ris_mode, observation=observation, reward=reward,  # type: ignore[arg-type]
                             reward_scale=reward_scale, action_format=action_format,  # type: ignore[arg-type]
                             action_bins=action_bins)
        self.core = BatchedEnv(sc, 1, options, dtype=_DTYPES[dtype], device=device)
        self.layout = self.core.action_layout
        self.scenario = sc
        self.render_mode = None
        self.possible_agents = [f"uav_{j}" for j in range(sc.num_uavs)]
        self.agents: list[str] = []
        self._started = False
        """Whether ``reset`` was called (a step before it is not "the episode is over")."""
        self._index = {agent: j for j, agent in enumerate(self.possible_agents)}
        self.observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        single = self.observation_spaces[self.possible_agents[0]]
        self.state_space = gym.spaces.Box(np.tile(single.low, sc.num_uavs), np.tile(single.high, sc.num_uavs),
                                          dtype=np.float32)

    def _make_observation_space(self) -> gym.spaces.Box:
        low, high = observation_bounds(self.core)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def _make_action_space(self) -> gym.Space:
        return self.layout.gym_space()

    def observation_space(self, agent: str) -> gym.spaces.Box:
        """The agent's observation space (the same object every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.Space:
        """The agent's action space (the same object every call)."""
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; ``seed`` seeds the spaces, ``options`` is accepted and unused."""
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(seed + i)
                self.observation_spaces[agent].seed(seed + i)
        obs = self.core.reset()
        self.agents = list(self.possible_agents)
        self._started = True
        return self._obs_dict(obs), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Play one slot with every live agent's action."""
        if not self.agents:
            if not self._started:
                raise EpisodeOverError("no episode yet: call reset() before step()")
            raise EpisodeOverError("the episode is over (all agents terminated); call reset()")
        if set(actions) != set(self.agents):
            missing, unknown = set(self.agents) - set(actions), set(actions) - set(self.agents)
            raise ActionError(f"actions needed for every live agent: missing {sorted(missing)}, "
                              f"unknown {sorted(unknown)}")
        result = self.core.step(self._batched(actions))
        obs = self._obs_dict(result.obs)
        rewards = {a: float(result.reward[0, j]) for a, j in self._index.items()}
        done = result.done
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, False)
        infos = self._infos(result.adjacency, result.hops)   # the graph of the coming slot
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state for centralised critics: every agent's observation, in agent order, concatenated."""
        return self.core.observe()[0].reshape(-1).cpu().numpy().astype(np.float32)

    def recorded_plan(self) -> Plan:
        """The episode so far as a sagin-plan/1 ``Plan``."""
        return self.core.recorded_plan(0)

    def close(self) -> None:
        """Nothing to release."""

    # ---- conversions ------------------------------------------------------------------------------

    def _obs_dict(self, obs: torch.Tensor) -> dict[str, np.ndarray]:
        arr = obs[0].cpu().numpy().astype(np.float32)
        return {a: arr[j] for a, j in self._index.items()}

    def _infos(self, adj: torch.Tensor | None = None, hops: torch.Tensor | None = None) -> dict[str, dict]:
        if adj is None or hops is None:
            adj, hops = self.core.graph()
        info = {key: value[0].cpu().numpy() for key, value in graph_infos(adj, hops).items()}
        slot = self.core.slot_index
        return {a: {"neighbours": info["neighbours"][j], "hop_distances": info["hop_distances"][j], "slot": slot}
                for a, j in self._index.items()}

    def _batched(self, actions: dict[str, Any]) -> Actions | torch.Tensor:
        """The agents' actions as the core's: ``Actions`` (dict format) or the ``[1, J, A]`` flat actions."""
        if self.layout.format != "dict":
            return self._flat(actions)
        j_count = len(self.possible_agents)
        ints = {key: np.zeros((1, j_count), dtype=np.int64) for key in DISCRETE_KEYS}
        slot = np.zeros((1, j_count), dtype=np.float64)
        phase = np.zeros((1, j_count, self.core.phase_dim), dtype=np.float64)
        keys = self.layout.dict_keys
        for agent, action in actions.items():
            j = self._index[agent]
            if not isinstance(action, dict) or set(action) != set(keys):
                got = sorted(action) if isinstance(action, dict) else type(action).__name__
                raise ActionError(f"{agent}: action must be a dict with keys {list(keys)}, got {got}")
            space = self.action_spaces[agent]
            for key in ints:
                ints[key][0, j] = _integer(agent, key, action[key], space[key].n)
            slot[0, j] = _floats(agent, "slot", action["slot"], space["slot"])[0]
            if self.core.phase_dim:
                phase[0, j] = _floats(agent, "phase", action["phase"], space["phase"])
        dev, dt = self.core.device, self.core.dtype
        return Actions(**{k: torch.as_tensor(v, device=dev) for k, v in ints.items()},
                       slot=torch.as_tensor(slot, dtype=dt, device=dev),
                       phase=torch.as_tensor(phase, dtype=dt, device=dev))

    def _flat(self, actions: dict[str, Any]) -> torch.Tensor:
        """``box`` / ``multidiscrete``: each agent's vector, checked for kind and shape here and for range by the
        layout's decoder (which names the agent and the entry)."""
        width, box = self.layout.width, self.layout.format == "box"
        flat = np.zeros((1, len(self.possible_agents), width), dtype=np.float64 if box else np.int64)
        for agent, action in actions.items():
            arr = np.asarray(action)
            if arr.shape != (width,) or arr.dtype.kind not in ("fiu" if box else "iu"):
                kind = "a numeric" if box else "an integer"
                raise ActionError(f"{agent}: action must be {kind} array of shape ({width},), got {arr.dtype} "
                                  f"array of shape {arr.shape}")
            if not box and arr.dtype.kind == "u" and int(arr.max()) > np.iinfo(np.int64).max:
                raise ActionError(f"{agent}: action entry {int(arr.max())} outside int64")
            flat[0, self._index[agent]] = arr
        tensor = torch.as_tensor(flat, device=self.core.device)
        return tensor.to(self.core.dtype) if box else tensor


def _integer(agent: str, key: str, value: Any, n: int) -> int:
    arr = np.asarray(value)
    if arr.shape != () or arr.dtype.kind not in "iu":
        raise ActionError(f"{agent}: {key}: must be an integer scalar, got {value!r}")
    number = int(arr)
    if not 0 <= number < n:
        raise ActionError(f"{agent}: {key}: {number} outside [0, {n - 1}]")
    return number


def _floats(agent: str, key: str, value: Any, space: gym.spaces.Box) -> np.ndarray:
    """The value as float64, refused unless it has the Box's shape and lies within its (float32) bounds."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu" or arr.shape != space.shape:
        raise ActionError(f"{agent}: {key}: must be a float array of shape {space.shape}, got "
                          f"{arr.dtype} array of shape {arr.shape}")
    arr = arr.astype(np.float64)
    inside = (arr >= space.low.astype(np.float64)) & (arr <= space.high.astype(np.float64))   # NaN is outside
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise ActionError(f"{agent}: {key}[{i}]: {float(arr[i])!r} outside [{space.low[i]:.6g}, {space.high[i]:.6g}]")
    return arr


def parallel_env(scenario: str | Scenario = defaults.SCENARIO, instance: int = defaults.INSTANCE,
                 **options: Any) -> SaginParallelEnv:
    """The PettingZoo ParallelEnv ``sagin_v0`` on a family instance (see ``SaginParallelEnv``)."""
    return SaginParallelEnv(scenario, instance, **options)
