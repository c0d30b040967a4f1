"""A TorchRL environment over ``BatchedEnv``: B copies of one instance as one env of batch size [B].

Needs the ``rl`` extra (``pip install 'sagin-bench[rl]'``: torchrl, tensordict); the rest of
``sagin_bench.env`` does not import this module, so the core works without TorchRL.

    from sagin_bench.env.torchrl_env import SaginTorchRLEnv
    env = SaginTorchRLEnv("paper", instance=1000, num_envs=64)   # aligned RIS, extended obs, box actions
    td = env.rollout(env.max_steps, policy)          # one episode of every copy; env.recorded_plan(i)

Keys (one agent group, ``agents``, of the J UAVs; leading dims [B, J]):

- ``("agents", "observation")`` ``[B, J, D]`` float32, bounded by ``spaces.observation_bounds``;
- ``("agents", "action")``: ``box`` ``[B, J, A]`` float32 (default), ``multidiscrete`` ``[B, J, A]`` int64,
  ``dict`` a composite of ``hor``, ``ver``, ``ma``, ``vote`` (``[B, J]`` int64), ``slot`` ``[B, J, 1]`` and
  ``phase`` ``[B, J, P]`` (not in ``aligned``). Other entries written beside the action (a distribution's
  ``*_log_prob``) are ignored;
- ``("agents", "reward")`` ``[B, J, 1]``: M22 per UAV, times ``reward_scale``; with ``demand_bonus`` w > 0 every
  UAV also gets w times the share of the demand (C2) delivered in the slot toward the scheduled GT's unmet demand
  (``min(bits, unmet) / demand``), so an episode's bonus adds up to at most w K and is paid only for serving GTs
  whose demand is not met yet (reward shaping for training; the plan is scored by the evaluator alone);
- ``("agents", "info")`` (with ``infos=True``): ``neighbours`` ``[B, J, J]`` bool and ``hop_distances``
  ``[B, J, J]`` float32 (J where unreachable), of the coming slot (``sagin_bench.env.infos``);
- ``"state"`` ``[B, J * D]``: every UAV's observation in UAV order, for centralised critics;
- ``"done"``, ``"terminated"`` ``[B, 1]`` bool: True after slot N in every copy at once (no truncation).

Every copy runs in lockstep, so a reset always resets them all; a partial ``_reset`` mask is refused.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, MultiCategorical, Unbounded
from torchrl.envs import EnvBase

from ..plan import Plan
from ..scenario import Scenario
from . import defaults
from .actions import DEFAULT_BINS, DISCRETE_KEYS
from .core import Actions, BatchedEnv, EnvOptions
from .infos import graph_infos, unreachable_hops
from .limits import MAX_ACTION_BINS, check_batch, check_device, check_integer, check_number, resolve_scenario
from .spaces import observation_bounds

GROUP = "agents"
"""The one agent group's key."""


class SaginTorchRLEnv(EnvBase):
    """``sagin_v0`` as a batched TorchRL env (see the module docstring for its keys).

    Args:
        scenario: family name, family TOML or sagin-scenario/1 JSON path, or a ``Scenario``.
        instance: the family's instance number (ignored for a ``Scenario``; default the first training instance,
            1000: train on >= 1000, ``sagin_bench.scenario.splits``).
        num_envs: B, the copies stepped together.
        ris_mode, observation, reward, reward_scale: as ``EnvOptions`` (defaults ``aligned``, ``extended``:
            ``sagin_bench.env.defaults``).
        action_format: ``box`` (default: one float vector per UAV), ``multidiscrete`` or ``dict``.
        action_bins: values per continuous entry in the ``multidiscrete`` format.
        demand_bonus: w >= 0, the weight of the demand-share bonus (0: the ``reward`` option alone).
        infos: write the next slot's graph under ``("agents", "info")`` (costs a hop-distance computation per
            step).
        record: keep the episode for ``recorded_plan`` (off for training).
        dtype: the physics' float dtype (float64 to compare with the evaluator exactly); what the env returns is
            float32 either way.
        device: torch device of the env and of every tensor it returns.
    """

    batch_locked = True

    @staticmethod
    def check_memory(scenario: Scenario, num_envs: int, env_kwargs: dict[str, Any], key: str = "num_envs") -> None:
        """Refuse, before building it, a batch of ``num_envs`` copies whose memory exceeds this machine's
        (``limits.batch_bytes``); ``key`` names the argument or flag in the message."""
        check_batch(scenario, num_envs, "SaginTorchRLEnv", env_kwargs.get("ris_mode", defaults.RIS_MODE),
                    env_kwargs.get("observation", defaults.OBSERVATION),
                    check_device(env_kwargs.get("device", "cpu"), "SaginTorchRLEnv"), key)

    def __init__(self, scenario: str | Scenario = defaults.SCENARIO, instance: int = defaults.INSTANCE,
                 num_envs: int = 64, ris_mode: str = defaults.RIS_MODE, observation: str = defaults.OBSERVATION,
                 reward: str = "paper", reward_scale: float = 1e-6, action_format: str = defaults.ACTION_FORMAT,
                 action_bins: int = DEFAULT_BINS,
                 demand_bonus: float = 0.0, infos: bool = False, record: bool = True,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> None:
        source = "SaginTorchRLEnv"
        check_number(demand_bonus, source, "demand_bonus")
        check_number(reward_scale, source, "reward_scale")
        check_integer(action_bins, source, "action_bins", 2, MAX_ACTION_BINS)
        dev = check_device(device, source)
        sc = resolve_scenario(scenario, instance, source)
        check_batch(sc, num_envs, source, ris_mode, observation, dev)
        options = EnvOptions(ris_mode=ris_mode, observation=observation, reward=reward,  # type: ignore[arg-type]
                             reward_scale=reward_scale, record=record, action_format=action_format,  # type: ignore[arg-type]
                             action_bins=action_bins)
        core = BatchedEnv(sc, num_envs, options, dtype=dtype, device=device)
        super().__init__(device=core.device, batch_size=torch.Size([num_envs]))
        self.core = core
        self.scenario = sc
        self.layout = core.action_layout
        self.with_infos = infos
        self.demand_bonus = demand_bonus
        self._demand_bits = torch.tensor(sc.gts.demand_bits, dtype=torch.float64, device=core.device)
        self._make_specs()

    # ---- specs ------------------------------------------------------------------------------------

    @property
    def num_uavs(self) -> int:
        """J."""
        return self.core.num_uavs

    @property
    def max_steps(self) -> int:
        """N, the slots of one episode."""
        return self.scenario.num_slots

    def _make_specs(self) -> None:
        b, j, d, dev = self.core.num_envs, self.num_uavs, self.core.obs_dim, self.device
        low, high = (torch.as_tensor(v, device=dev) for v in observation_bounds(self.core))
        agent_obs = {"observation": Bounded(low.expand(b, j, d), high.expand(b, j, d), (b, j, d), dev,
                                            torch.float32)}
        if self.with_infos:
            agent_obs["info"] = Composite(
                neighbours=Categorical(2, (b, j, j), dev, torch.bool),
                hop_distances=Bounded(0.0, unreachable_hops(j), (b, j, j), dev, torch.float32),
                shape=(b, j), device=dev)
        self.observation_spec = Composite(
            {GROUP: Composite(agent_obs, shape=(b, j), device=dev),
             "state": Bounded(low.repeat(j).expand(b, j * d), high.repeat(j).expand(b, j * d), (b, j * d), dev,
                              torch.float32)},
            shape=(b,), device=dev)
        self.action_spec = Composite({GROUP: Composite(action=self._action_leaf(), shape=(b, j), device=dev)},
                                     shape=(b,), device=dev)
        self.reward_spec = Composite({GROUP: Composite(reward=Unbounded((b, j, 1), dev, torch.float32),
                                                       shape=(b, j), device=dev)}, shape=(b,), device=dev)
        self.done_spec = Composite(done=Categorical(2, (b, 1), dev, torch.bool),
                                   terminated=Categorical(2, (b, 1), dev, torch.bool), shape=(b,), device=dev)

    def _action_leaf(self) -> Bounded | MultiCategorical | Composite:
        b, j, a, dev, lay = self.core.num_envs, self.num_uavs, self.layout.width, self.device, self.layout
        if lay.format == "box":
            low, high = (torch.as_tensor(v, device=dev, dtype=torch.float32).expand(b, j, a) for v in lay.flat_bounds())
            return Bounded(low, high, (b, j, a), dev, torch.float32)
        if lay.format == "multidiscrete":
            return MultiCategorical(torch.as_tensor(lay.nvec(), device=dev), (b, j, a), dev, torch.int64)
        low, high = (torch.as_tensor(v, device=dev, dtype=torch.float32) for v in lay.continuous_bounds())
        leaves = {key: Categorical(n, (b, j), dev, torch.int64) for key, n in zip(DISCRETE_KEYS, lay.choices,
                                                                                   strict=True)}
        leaves["slot"] = Bounded(low[:1].expand(b, j, 1), high[:1].expand(b, j, 1), (b, j, 1), dev, torch.float32)
        if lay.phase_dim:
            p = lay.phase_dim
            leaves["phase"] = Bounded(low[1:].expand(b, j, p), high[1:].expand(b, j, p), (b, j, p), dev,
                                      torch.float32)
        return Composite(leaves, shape=(b, j), device=dev)

    # ---- dynamics ---------------------------------------------------------------------------------

    def _observation(self, obs: torch.Tensor, adj: torch.Tensor | None, hops: torch.Tensor | None) -> TensorDict:
        b, j = self.core.num_envs, self.num_uavs
        obs = obs.to(torch.float32)
        agents: dict[str, object] = {"observation": obs}
        if self.with_infos:
            if adj is None or hops is None:
                adj, hops = self.core.graph()
            agents["info"] = TensorDict(graph_infos(adj, hops), batch_size=(b, j), device=self.device)
        return TensorDict({GROUP: TensorDict(agents, batch_size=(b, j), device=self.device),
                           "state": obs.reshape(b, -1)}, batch_size=(b,), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():  # noqa: SIM118 (TensorDict has no `in`)
            mask = tensordict.get("_reset")
            if not bool(mask.all()) and bool(mask.any()):
                raise RuntimeError("the copies run in lockstep: reset all of them or none")
        obs = self.core.reset()
        out = self._observation(obs, None, None)
        done = torch.zeros(self.core.num_envs, 1, dtype=torch.bool, device=self.device)
        out.set("done", done)
        out.set("terminated", done.clone())
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        if self.layout.format == "dict":
            phase = (action.get("phase") if self.layout.phase_dim
                     else action.get("slot").new_zeros(*action.batch_size, 0))
            action = Actions(**{key: action.get(key) for key in DISCRETE_KEYS}, slot=action.get("slot")[..., 0],
                             phase=phase)
        before = self.core.bits_per_gt.clone() if self.demand_bonus else None
        result = self.core.step(action)
        reward = result.reward
        if before is not None:     # the slot's bits per GT (the growth of bits_per_gt), capped at the unmet demand
            unmet = (self._demand_bits - before).clamp_min(0.0)
            share = (torch.minimum(self.core.bits_per_gt - before, unmet) / self._demand_bits.clamp_min(1e-300)).sum(-1)
            reward = reward + self.demand_bonus * share.to(reward.dtype).unsqueeze(-1)
        adj, hops = (result.adjacency, result.hops) if self.with_infos else (None, None)
        out = self._observation(result.obs, adj, hops)
        out.set((GROUP, "reward"), reward.to(torch.float32).unsqueeze(-1))
        done = torch.full((self.core.num_envs, 1), result.done, dtype=torch.bool, device=self.device)
        out.set("done", done)
        out.set("terminated", done.clone())
        return out

    def _set_seed(self, seed: int | None) -> None:
        """The dynamics are deterministic; there is nothing to seed."""

    # ---- the evaluator's view ---------------------------------------------------------------------

    def recorded_plan(self, env: int = 0) -> Plan:
        """Copy ``env``'s episode so far as a sagin-plan/1 ``Plan`` (needs ``record=True``)."""
        return self.core.recorded_plan(env)
