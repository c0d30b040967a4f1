"""The batched networked-MDP core: B independent copies of one scenario instance, all UAVs at once.

One ``step`` applies M3 moves, M4 slot durations, M5-M7 energy, M16 / M26 scheduling and M8-M15 / M27
rates (one per cell) through the shared ``SystemModel`` (the evaluator's code), then M22 rewards and the M21 graph of
the next slot. There is no Python loop over environments, UAVs, GTs or RIS elements.

All copies run in lockstep: an episode is exactly N slots, so every copy ends at the same step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
import torch

from ..physics.energy import propulsion_power_w, slot_energy_j
from ..physics.kinematics import apply_moves, fleet_slot_duration_s, step_lengths_m
from ..physics.ris import Reflection, aligned_slopes_rad, linear_phases_rad, wrap_phase_rad
from ..plan import Plan
from ..scenario import Scenario
from ..system import CellSchedule, SystemModel
from .actions import ACTION_FORMATS, ActionError, ActionFormat, ActionLayout, Actions
from .graph import adjacency, hop_distances

RisMode = Literal["full", "gradient", "aligned"]
ObservationMode = Literal["local", "extended"]
RewardMode = Literal["paper", "demand_aware"]
RIS_MODES: tuple[str, ...] = ("full", "gradient", "aligned")
OBSERVATION_MODES: tuple[str, ...] = ("local", "extended")
REWARD_MODES: tuple[str, ...] = ("paper", "demand_aware")
LOCAL_OBS = 4
"""Local observation: own cell x, cell y, level (each normalised to [0, 1]) and the slot index n / N."""


class EpisodeOverError(RuntimeError):
    """``step`` was called after the episode's last slot; call ``reset`` first."""


@dataclass(frozen=True)
class EnvOptions:
    """What the environment exposes and rewards; the physics is the same in every combination."""

    ris_mode: RisMode = "full"
    """``full``: M phases per UAV (the paper's); ``gradient``: two phase slopes per UAV defining a linear
    phase across the array; ``aligned``: the environment co-phases each UAV toward the GT it votes for."""
    observation: ObservationMode = "local"
    """``local``: own cell, level, slot index; ``extended`` adds every GT's relative position and remaining-demand
    fraction."""
    reward: RewardMode = "paper"
    """``paper``: M22, bits delivered in the slot per joule the UAV spent; ``demand_aware``: only bits toward the
    scheduled GT's unmet demand count."""
    reward_scale: float = 1e-6
    """Multiplies M22: the default reports rewards in Mbit per joule (paper figures are O(0.1 .. 1))."""
    record: bool = True
    """Keep every decision of the episode so it can be returned as a plan (``recorded_plan``)."""
    action_format: ActionFormat = "dict"
    """How a flat action passed to ``step`` is read (``sagin_bench.env.actions``): ``dict`` (``step`` takes
    ``Actions``), ``box`` (one float vector per UAV) or ``multidiscrete`` (one integer vector per UAV)."""
    action_bins: int = 9
    """Values per continuous entry in the ``multidiscrete`` format."""

    def __post_init__(self) -> None:
        for name, allowed in (("ris_mode", RIS_MODES), ("observation", OBSERVATION_MODES),
                              ("reward", REWARD_MODES), ("action_format", ACTION_FORMATS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.action_bins < 2:
            raise ValueError(f"action_bins must be >= 2, got {self.action_bins}")
        if not (math.isfinite(self.reward_scale) and self.reward_scale > 0):
            raise ValueError(f"reward_scale must be a positive number, got {self.reward_scale}")


@dataclass(frozen=True)
class StepResult:
    """What one ``step`` returns. The communication graphs (M21) are computed on first access.

    Two graphs matter: the one the slot was played under (``slot_adjacency``, ``slot_hops``; positions
    at the slot's start), which M23 and M24 pair with this slot's ``reward``, and the one of the next
    slot (``adjacency``, ``hops``), over which the agents exchange messages before their next action.
    """

    obs: torch.Tensor
    """``[B, J, D]`` observations for the next slot."""
    reward: torch.Tensor
    """``[B, J]`` local rewards R_j[n] (M22, scaled) of the slot just played."""
    done: bool
    """True after slot N: the episode is over for every copy."""
    bits: torch.Tensor
    """``[B]`` bits delivered in the slot (M17)."""
    energy_j: torch.Tensor
    """``[B, J]`` energy each UAV spent in the slot (M7)."""
    slot_positions_m: torch.Tensor
    """``[B, J, 3]`` UAV centres at the start of the slot just played, q[n-1]."""
    next_positions_m: torch.Tensor
    """``[B, J, 3]`` UAV centres at its end, the start of the next slot, q[n]."""
    comm_radius_m: float
    """R_comm of M21."""

    @functools.cached_property
    def slot_adjacency(self) -> torch.Tensor:
        """``[B, J, J]`` M21 graph of the slot just played (pairs with ``reward`` in M23)."""
        return adjacency(self.slot_positions_m, self.comm_radius_m)

    @functools.cached_property
    def slot_hops(self) -> torch.Tensor:
        """``[B, J, J]`` hop distances of the slot just played, +inf where disconnected (M23, M24)."""
        return hop_distances(self.slot_adjacency)

    @functools.cached_property
    def adjacency(self) -> torch.Tensor:
        """``[B, J, J]`` M21 graph of the next slot: who can message whom before the next action."""
        return adjacency(self.next_positions_m, self.comm_radius_m)

    @functools.cached_property
    def hops(self) -> torch.Tensor:
        """``[B, J, J]`` hop distances of the next slot's graph, +inf where disconnected."""
        return hop_distances(self.adjacency)


_INT_KEYS = ("hor", "ver", "ma", "vote")


class BatchedEnv:
    """B copies of one scenario instance stepped together (torch, CPU or GPU).

    Args:
        scenario: the instance.
        num_envs: B.
        options: RIS mode, observation, reward and recording options.
        dtype: float32 (default, for training) or float64 (for exact comparison with the evaluator).
        device: torch device.
    """

    def __init__(self, scenario: Scenario, num_envs: int = 1, options: EnvOptions | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        self.scenario = scenario
        self.num_envs = num_envs
        self.options = options or EnvOptions()
        self.dtype = dtype
        self.device = torch.empty(0, device=device).device   # "cuda" -> "cuda:0", as tensors report it
        self.model = SystemModel.build(scenario, dtype=dtype, device=self.device)
        g = scenario.grid
        self._start_cells = torch.tensor(scenario.uavs.start_cells, device=self.device)
        self._start_levels = torch.tensor(scenario.uavs.start_levels, device=self.device)
        self._demand = torch.tensor(scenario.gts.demand_bits, dtype=torch.float64, device=self.device)
        self._obs_scale = torch.tensor([max(g.nx - 1, 1), max(g.ny - 1, 1)], dtype=dtype, device=self.device)
        self._area_m = self._obs_scale * g.cell_m
        self.slot_index = 0
        self._record: dict[str, list[torch.Tensor]] = {}
        self.reset()

    # ---- sizes and spaces -------------------------------------------------------------------------

    @property
    def num_uavs(self) -> int:
        """J."""
        return self.scenario.num_uavs

    @property
    def phase_dim(self) -> int:
        """P, the length of each UAV's RIS recommendation in this RIS mode."""
        return {"full": self.scenario.num_ris_elements, "gradient": 2, "aligned": 0}[self.options.ris_mode]

    @functools.cached_property
    def action_layout(self) -> ActionLayout:
        """The ``ActionLayout`` of ``options.action_format`` and ``action_bins``: spaces, and flat actions to and from
        ``Actions``."""
        sc = self.scenario
        return ActionLayout(self.options.action_format, (5, 3, sc.num_ma_positions, sc.num_gts),
                            (sc.uavs.slot_min_s, sc.uavs.slot_max_s), self.phase_dim, self.options.action_bins)

    @property
    def obs_dim(self) -> int:
        """D, the length of each UAV's observation."""
        sc = self.scenario
        per_gt = 3 + (sc.num_cells > 1)          # with cells (M25), each GT's cell too
        extra = per_gt * sc.num_gts if self.options.observation == "extended" else 0
        return LOCAL_OBS + extra

    # ---- episode ----------------------------------------------------------------------------------

    def reset(self) -> torch.Tensor:
        """Start a new episode in every copy; returns the observations ``[B, J, D]``."""
        b, j = self.num_envs, self.num_uavs
        self.cells = self._start_cells.expand(b, j, 2).clone()
        self.levels = self._start_levels.expand(b, j).clone()
        self.slot_index = 0
        self.bits_per_gt = torch.zeros(b, self.scenario.num_gts, dtype=torch.float64, device=self.device)
        self.energy_per_uav_j = torch.zeros(b, j, dtype=torch.float64, device=self.device)
        self._record = {"cells": [self.cells], "levels": [self.levels], "slot_s": [], "ma": [], "votes": [],
                        "phases": []}
        return self.observe()

    @property
    def done(self) -> bool:
        """True once slot N has been played."""
        return self.slot_index >= self.scenario.num_slots

    def positions_m(self) -> torch.Tensor:
        """``[B, J, 3]`` current UAV centres, metres."""
        return self.model.positions_m(self.cells, self.levels)

    def graph(self) -> tuple[torch.Tensor, torch.Tensor]:
        """M21 adjacency and hop distances ``[B, J, J]`` of the current slot (positions at its start)."""
        adj = adjacency(self.positions_m(), self.scenario.comm_radius_m)
        return adj, hop_distances(adj)

    def observe(self) -> torch.Tensor:
        """``[B, J, D]`` observations: local state, and with ``extended`` the GTs' relative positions and
        remaining-demand fractions (broadcast by the GTs, the same for every UAV), and with C > 1 cells each GT's
        cell c(k) / (C - 1) (M25)."""
        g = self.scenario.grid
        b, j = self.num_envs, self.num_uavs
        cell = self.cells.to(self.dtype) / self._obs_scale
        level = (self.levels.to(self.dtype) - g.level_min) / max(g.level_max - g.level_min, 1)
        slot = torch.full((b, j, 1), self.slot_index / self.scenario.num_slots, dtype=self.dtype, device=self.device)
        parts = [cell, level.unsqueeze(-1), slot]
        if self.options.observation == "extended":
            rel = (self.model.gt_m[:, :2] - self.positions_m()[..., None, :2]) / self._area_m     # [B, J, K, 2]
            remaining = self.remaining_demand_fraction().to(self.dtype)                           # [B, K]
            parts += [rel.flatten(-2), remaining.unsqueeze(1).expand(b, j, -1)]
            if self.model.num_cells > 1:
                cell = self.model.gt_cells.to(self.dtype) / (self.model.num_cells - 1)            # [K] in [0, 1]
                parts.append(cell.expand(b, j, -1))
        return torch.cat(parts, dim=-1)

    def remaining_demand_fraction(self) -> torch.Tensor:
        """``[B, K]`` share of each GT's demand still unmet, in [0, 1] (0 for a GT with no demand)."""
        unmet = (self._demand - self.bits_per_gt).clamp_min(0.0)
        return torch.where(self._demand > 0, unmet / self._demand.clamp_min(1e-300), torch.zeros_like(unmet))

    # ---- one slot ---------------------------------------------------------------------------------

    def step(self, actions: Actions | torch.Tensor) -> StepResult:
        """Play one slot in every copy. ``actions``: ``Actions``, or with ``action_format`` ``box`` or
        ``multidiscrete`` also the ``[B, J, A]`` flat actions of that format (``action_layout``).
        Raises ``ActionError`` on bad actions, ``EpisodeOverError`` after slot N."""
        if self.done:
            raise EpisodeOverError(f"the episode ended after slot {self.scenario.num_slots}; call reset()")
        if isinstance(actions, torch.Tensor):
            actions = self.action_layout.decode(actions, self.dtype)
        self.validate(actions)
        sc, model = self.scenario, self.model
        g, u = sc.grid, sc.uavs
        prev = self.positions_m()
        cells, levels = apply_moves(self.cells, self.levels, actions.hor, actions.ver,
                                    g.nx, g.ny, g.level_min, g.level_max)                     # M3
        pos = model.positions_m(cells, levels)
        step_h, step_v = step_lengths_m(prev, pos)
        t = fleet_slot_duration_s(actions.slot.to(self.dtype), step_h, step_v,
                                  u.vmax_h_mps, u.vmax_v_mps)                                   # M4  [B]
        v_h, v_v = step_h / t.unsqueeze(-1), step_v / t.unsqueeze(-1)                           # M5
        energy = slot_energy_j(t.unsqueeze(-1), propulsion_power_w(v_h, v_v, model.rotor))      # M6, M7 [B, J]
        schedule = model.schedule(actions.vote)                                                # M16, M26 [B, C]
        served = schedule.served
        reflection, phases = self._reflection(actions, pos, schedule)                          # M12, M27
        rate = model.cell_rates_bps(pos, actions.ma, schedule, reflection)                     # M8-M15 [B, C]
        cell_bits = (t.unsqueeze(-1) * rate).to(torch.float64)                                  # M17 [B, C]
        bits = cell_bits.sum(dim=-1)                                                            # [B]
        remaining = (self._demand - self.bits_per_gt).clamp_min(0.0).gather(1, served)
        counted = bits if self.options.reward == "paper" else torch.minimum(cell_bits, remaining).sum(dim=-1)
        reward = (counted.to(self.dtype).unsqueeze(-1) / energy) * self.options.reward_scale    # M22 [B, J]

        self.bits_per_gt.scatter_add_(1, served, cell_bits)
        self.energy_per_uav_j += energy.to(torch.float64)
        self.cells, self.levels = cells, levels
        self.slot_index += 1
        if self.options.record:
            # the fleet mean of proposals within [t_min, t_max] can only leave it by rounding (at most one ulp of
            # the env's dtype, e.g. float32(2.7) > 2.7): the plan keeps the duration inside, as C6 requires
            recorded_t = t.to(torch.float64).clamp(u.slot_min_s, u.slot_max_s)
            for key, value in (("cells", cells), ("levels", levels), ("slot_s", recorded_t), ("ma", actions.ma.clone()),
                               ("votes", actions.vote.clone()), ("phases", phases)):
                self._record[key].append(value)
        return StepResult(self.observe(), reward, self.done, bits, energy, prev, pos, sc.comm_radius_m)

    def _reflection(self, actions: Actions, pos: torch.Tensor, schedule: CellSchedule) -> tuple[Reflection,
                                                                                                torch.Tensor]:
        """M12 in the RIS mode's form (per cell, M27), and the compact recommendation to record (phases or slopes)."""
        mode = self.options.ris_mode
        if mode == "full":
            phases = actions.phase.to(self.dtype)
            recorded = phases.clone() if self.options.record else phases   # wrapped into [-pi, pi) on export
            return Reflection.from_phases(phases, schedule.weights), recorded
        if mode == "gradient":
            slopes = actions.phase.to(self.dtype, copy=True)  # recorded: must not alias the caller's tensor
        else:   # each UAV co-phases toward the GT it votes for, from its own antenna, through that GT's cell's RIS
            own_cell = None if self.model.num_cells == 1 else self.model.gt_cells[actions.vote]
            fleet = self.model.uav_links(pos, actions.ma, own_cell)                          # M8, M11
            slopes = aligned_slopes_rad(fleet.g_ur, self.model.g_rg.select(actions.vote))
        return Reflection.from_slopes(slopes, schedule.weights), slopes

    # ---- input checks -----------------------------------------------------------------------------

    def validate(self, actions: Actions) -> None:
        """Refuse actions of the wrong shape, dtype or range, naming the key, copy and UAV of the first bad entry."""
        b, j = self.num_envs, self.num_uavs
        sc = self.scenario
        limits = {"hor": 5, "ver": 3, "ma": sc.num_ma_positions, "vote": sc.num_gts}
        for f in fields(Actions):
            value = getattr(actions, f.name)
            shape = (b, j, self.phase_dim) if f.name == "phase" else (b, j)
            if not isinstance(value, torch.Tensor):
                raise ActionError(f"{f.name}: must be a torch.Tensor, got {type(value).__name__}")
            if tuple(value.shape) != shape:
                raise ActionError(f"{f.name}: shape {tuple(value.shape)}, expected {shape}")
            if value.device != self.device:
                raise ActionError(f"{f.name}: on {value.device}, expected {self.device}")
            allowed = (torch.int64,) if f.name in _INT_KEYS else (torch.float32, torch.float64)
            if value.dtype not in allowed:
                names = " or ".join(str(d) for d in allowed)
                raise ActionError(f"{f.name}: dtype {value.dtype}, expected {names}")
        for key, limit in limits.items():
            value = getattr(actions, key)
            _check_range(key, value, value.new_tensor(0), value.new_tensor(limit - 1))
        u = sc.uavs   # bounds rounded to the action's dtype: exactly the gymnasium Box's float32 bounds
        _check_range("slot", actions.slot, actions.slot.new_tensor(u.slot_min_s), actions.slot.new_tensor(u.slot_max_s))
        if self.phase_dim:
            bound = actions.phase.new_tensor(math.pi)
            _check_range("phase", actions.phase, -bound, bound)

    # ---- the episode as a plan --------------------------------------------------------------------

    def recorded_plan(self, env: int = 0) -> Plan:
        """The episode of copy ``env`` so far as a sagin-plan/1 ``Plan`` (float64 on the CPU)."""
        if not self.options.record:
            raise RuntimeError("this environment was built with record=False")
        if not 0 <= env < self.num_envs:
            raise IndexError(f"env must be in 0..{self.num_envs - 1}, got {env}")
        rec = self._record
        if not rec["slot_s"]:
            raise RuntimeError("no slot has been played yet")

        def stack(key: str) -> np.ndarray:
            return torch.stack([v[env] for v in rec[key]]).cpu().numpy()

        recs = torch.stack([v[env] for v in rec["phases"]]).to(torch.float64)
        # +pi (allowed in an action) and -pi are the same angle; the plan holds [-pi, pi) as C7 requires
        phases = wrap_phase_rad(recs) if self.options.ris_mode == "full" else linear_phases_rad(recs, self.model.ris)
        return Plan(cells=stack("cells").astype(np.int64), levels=stack("levels").astype(np.int64),
                    slot_s=stack("slot_s").astype(np.float64), ma=stack("ma").astype(np.int64),
                    votes=stack("votes").astype(np.int64), phases=phases.cpu().numpy(),
                    solver="sagin_bench.env",
                    meta={"family": self.scenario.family, "instance": self.scenario.instance,
                          "ris_mode": self.options.ris_mode, "env": env})


def _check_range(key: str, value: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> None:
    """Refuse values outside [low, high] or NaN; one pass (min and max) unless something is wrong."""
    if value.numel() == 0:
        return
    smallest, largest = torch.aminmax(value)
    if bool((smallest >= low) & (largest <= high)):     # NaN fails both comparisons
        return
    idx = [int(i) for i in torch.nonzero(~((value >= low) & (value <= high)))[0]]
    raise ActionError(f"uav_{idx[1]}: {key}: {value[tuple(idx)].item()!r} outside "
                      f"[{low.item():.6g}, {high.item():.6g}] (copy {idx[0]})")
