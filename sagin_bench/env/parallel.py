"""PettingZoo ParallelEnv over the batched core with B = 1 (``sagin_v0``)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from pettingzoo import ParallelEnv

from ..plan import Plan
from ..scenario import Scenario, load_scenario
from .core import LOCAL_OBS, ActionError, Actions, BatchedEnv, EnvOptions, EpisodeOverError

ACTION_KEYS: tuple[str, ...] = ("hor", "ver", "ma", "vote", "slot", "phase")
_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class SaginParallelEnv(ParallelEnv):
    """UAVs with movable antennas and a shared RIS serve ground terminals (GTs) at the least energy per bit.

    ``sagin_bench.env.parallel_env(scenario="paper", instance=0, **options)``; version ``sagin_v0``.
    A thin wrapper over ``BatchedEnv`` with one copy: the physics is the evaluator's (``SystemModel``).

    **Agents.** ``uav_0 .. uav_{J-1}``, all acting every slot; the episode is N slots, after which every
    agent terminates (no truncation) and ``agents`` is empty.

    **Actions** (``gymnasium.spaces.Dict``, one per agent):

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
                                                          2 slopes rad/element along x, y (``gradient``),
                                                          P = 0 (``aligned``: co-phased toward the vote)
    ======== ============================================ ==========================================

    Moves off the grid or out of the level range become hover / stay (M3); nothing else is clipped:
    an action outside its space raises ``ActionError`` naming the agent and the key.

    **Observations** (``Box``, float32): own cell x / (n_x - 1), cell y / (n_y - 1),
    (level - h_min) / (h_max - h_min) and slot index n / N; with ``observation="extended"`` also each
    GT's position relative to the UAV (divided by the area's side, 2K values) and each GT's
    remaining-demand fraction (K values). The local observation depends on nothing but the UAV's own
    state; the extended one adds what the GTs broadcast, and remaining demand reflects every UAV's past
    service, so ``extended`` is not strictly local (a downlink beacon, not a neighbour's message). What
    neighbours share is the agents' business (``infos``).

    **Rewards.** M22, bits delivered in the slot per joule the UAV spent, times ``reward_scale``
    (default 1e-6: Mbit/J). ``reward="demand_aware"`` counts only bits toward the scheduled GT's unmet demand.

    **Infos** per agent: ``neighbours`` (agent ids within R_comm at the start of the coming slot, M21),
    ``hop_distances`` (float array of J hop counts, inf where unreachable), ``slot`` (n).

    **State** (``state()``, ``state_space``): every agent's observation concatenated in agent order, for
    centralised critics; decentralised agents must not use it.

    **Options.** ``scenario`` (family name, family TOML or sagin-scenario/1 JSON path, or a ``Scenario``),
    ``instance``, ``ris_mode`` (full | gradient | aligned), ``observation`` (local | extended), ``reward``
    (paper | demand_aware), ``reward_scale``, ``dtype`` ("float32" | "float64"), ``device``.
    ``reset(seed=...)`` seeds the agents' action and observation spaces (the dynamics are deterministic);
    no reset ``options`` are defined. ``recorded_plan()`` returns the episode as a sagin-plan/1 plan.

    **Version history.** v0: first release.
    """

    metadata = {"name": "sagin_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario = "paper", instance: int = 0, ris_mode: str = "full",
                 observation: str = "local", reward: str = "paper", reward_scale: float = 1e-6,
                 dtype: str = "float32", device: str = "cpu") -> None:
        if dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {tuple(_DTYPES)}, got {dtype!r}")
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, instance)
        options = EnvOptions(ris_mode=ris_mode, observation=observation, reward=reward,  # type: ignore[arg-type]
                             reward_scale=reward_scale)
        self.core = BatchedEnv(sc, 1, options, dtype=_DTYPES[dtype], device=device)
        self.scenario = sc
        self.render_mode = None
        self.possible_agents = [f"uav_{j}" for j in range(sc.num_uavs)]
        self.agents: list[str] = []
        self._index = {agent: j for j, agent in enumerate(self.possible_agents)}
        self.observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        single = self.observation_spaces[self.possible_agents[0]]
        self.state_space = gym.spaces.Box(np.tile(single.low, sc.num_uavs), np.tile(single.high, sc.num_uavs),
                                          dtype=np.float32)

    def _make_observation_space(self) -> gym.spaces.Box:
        k = self.scenario.num_gts
        low = np.zeros(self.core.obs_dim, dtype=np.float32)
        high = np.ones(self.core.obs_dim, dtype=np.float32)
        if self.core.options.observation == "extended":
            low[LOCAL_OBS:LOCAL_OBS + 2 * k] = -np.inf
            high[LOCAL_OBS:LOCAL_OBS + 2 * k] = np.inf
        return gym.spaces.Box(low, high, dtype=np.float32)

    def _make_action_space(self) -> gym.spaces.Dict:
        sc, u = self.scenario, self.scenario.uavs
        return gym.spaces.Dict({
            "hor": gym.spaces.Discrete(5), "ver": gym.spaces.Discrete(3),
            "ma": gym.spaces.Discrete(sc.num_ma_positions), "vote": gym.spaces.Discrete(sc.num_gts),
            "slot": gym.spaces.Box(u.slot_min_s, u.slot_max_s, (1,), dtype=np.float32),
            "phase": gym.spaces.Box(-math.pi, math.pi, (self.core.phase_dim,), dtype=np.float32),
        })

    def observation_space(self, agent: str) -> gym.spaces.Box:
        """The agent's observation space (the same object every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Dict:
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
        return self._obs_dict(obs), self._infos()

    def step(self, actions: dict[str, dict[str, Any]]) -> tuple[dict, dict, dict, dict, dict]:
        """Play one slot with every live agent's action."""
        if not self.agents:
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
        adj_np, hops_np = adj[0].cpu().numpy(), hops[0].cpu().numpy().astype(np.float64)
        slot = self.core.slot_index
        return {a: {"neighbours": [self.possible_agents[i] for i in np.flatnonzero(adj_np[j])],
                    "hop_distances": hops_np[j], "slot": slot} for a, j in self._index.items()}

    def _batched(self, actions: dict[str, dict[str, Any]]) -> Actions:
        j_count = len(self.possible_agents)
        ints = {key: np.zeros((1, j_count), dtype=np.int64) for key in ("hor", "ver", "ma", "vote")}
        slot = np.zeros((1, j_count), dtype=np.float64)
        phase = np.zeros((1, j_count, self.core.phase_dim), dtype=np.float64)
        for agent, action in actions.items():
            j = self._index[agent]
            if not isinstance(action, dict) or set(action) != set(ACTION_KEYS):
                got = sorted(action) if isinstance(action, dict) else type(action).__name__
                raise ActionError(f"{agent}: action must be a dict with keys {list(ACTION_KEYS)}, got {got}")
            space = self.action_spaces[agent]
            for key in ints:
                ints[key][0, j] = _integer(agent, key, action[key], space[key].n)
            slot[0, j] = _floats(agent, "slot", action["slot"], space["slot"])[0]
            phase[0, j] = _floats(agent, "phase", action["phase"], space["phase"])
        dev, dt = self.core.device, self.core.dtype
        return Actions(**{k: torch.as_tensor(v, device=dev) for k, v in ints.items()},
                       slot=torch.as_tensor(slot, dtype=dt, device=dev),
                       phase=torch.as_tensor(phase, dtype=dt, device=dev))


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


def parallel_env(scenario: str | Scenario = "paper", instance: int = 0, **options: Any) -> SaginParallelEnv:
    """The PettingZoo ParallelEnv ``sagin_v0`` on a family instance (see ``SaginParallelEnv``)."""
    return SaginParallelEnv(scenario, instance, **options)
