"""The heuristics family: five real strategies, each played slot by slot through the environment.

Every heuristic is a policy over ``BatchedEnv`` with one copy (float64): the environment applies M3
and M4 exactly and records the plan, so each plan is feasible by construction and the evaluator scores
it like any other. All but ``random`` use centralised information (every UAV's position, the GTs'
positions, delivered bits).

- ``random``: uniformly random valid actions (the floor).
- ``hover``: stay at the start; round-robin votes (with cells, UAV j round-robins over cell j mod C's GTs);
  each cell's common co-phased RIS profile; best MA.
- ``nearest_gt``: each UAV flies to the nearest GT with unmet demand, at the altitude the LoS model
  prefers, and votes for it.
- ``tour``: k-means splits the GTs into one cluster per UAV; each UAV tours its cluster (nearest first),
  staying at a GT until its demand is met; the fleet serves the UAVs' current GTs in TDMA order (with cells,
  the UAVs whose current GT lies in one cell serve that cell's GTs in TDMA order, every cell at once).
- ``patrol``: ``tour``, but at its GT a UAV keeps moving on a one-cell shuttle at the maximum-endurance
  speed (rotary-wing power is lower there than in hover), with the slot sized to that speed.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod

import numpy as np
import torch

from sagin_bench.env import Actions, BatchedEnv, EnvOptions
from sagin_bench.physics.kinematics import HOR_MOVES, VER_MOVES, apply_moves, nearest_cells, step_toward
from sagin_bench.scenario import Scenario
from sagin_bench.solver import Budget, Information, SolveInfo, SolveResult
from sagin_bench.system import SystemModel

from .shared import best_level, best_ma, cruise_speed_mps, fleet_common_slopes

HOVER, STAY = HOR_MOVES.index("hover"), VER_MOVES.index("stay")


def gt_cells(model: SystemModel) -> torch.Tensor:
    """``[K, 2]`` the grid cell nearest to each GT."""
    g = model.scenario.grid
    return nearest_cells(model.gt_m[:, :2], g.nx, g.ny, g.cell_m)


class PolicySolver(ABC):
    """Base: play ``act`` for N slots in a one-copy environment and return the recorded plan."""

    name = "policy"
    information: Information = "centralised"
    family = "heuristic"
    ris_mode = "gradient"
    description = ""

    def solve(self, scenario: Scenario, seed: int, budget: Budget) -> SolveResult:
        start = time.perf_counter()
        plan = self.play(scenario, seed).recorded_plan()
        plan = type(plan)(**{**plan.__dict__, "solver": self.name})
        return SolveResult(plan, SolveInfo(iterations=scenario.num_slots, notes=self.description,
                                           wall_time_s=time.perf_counter() - start))

    def play(self, scenario: Scenario, seed: int) -> BatchedEnv:
        """The one-copy environment (float64) after playing ``act`` for the whole episode."""
        env = BatchedEnv(scenario, 1, EnvOptions(ris_mode=self.ris_mode), dtype=torch.float64)
        rng = np.random.default_rng(seed)
        self.begin(env, rng)
        while not env.done:
            env.step(self.act(env, rng))
        return env

    def begin(self, env: BatchedEnv, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook
        """Prepare the episode (targets, tours); nothing by default."""

    @abstractmethod
    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        """The fleet's decisions for the coming slot."""

    # ---- helpers shared by the strategies ----------------------------------------------------------

    def _actions(self, env: BatchedEnv, hor: torch.Tensor, ver: torch.Tensor, vote: torch.Tensor,
                 slot_s: torch.Tensor) -> Actions:
        """Complete one slot's actions: best MA and each cell's common co-phased profile toward its scheduled
        GT (M26, M27; one cell: the fleet's), evaluated at the positions the moves lead to."""
        model, sc = env.model, env.scenario
        g = sc.grid
        cells, levels = apply_moves(env.cells[0], env.levels[0], hor, ver, g.nx, g.ny, g.level_min, g.level_max)
        centres = model.positions_m(cells, levels)
        schedule = model.schedule(vote)
        ma = torch.zeros_like(vote)
        slopes = torch.zeros(*vote.shape, 2, dtype=model.dtype)
        for cell in range(model.num_cells):          # each cell's voters link to their cell's RIS
            uavs = torch.nonzero(schedule.members[cell]).squeeze(-1)
            if len(uavs):
                view, served = model.cell_view(cell), schedule.served[cell]
                ma[uavs] = best_ma(view, centres[uavs], served)
                slopes[uavs] = fleet_common_slopes(view, view.uav_links(centres[uavs], ma[uavs]), served)
        return Actions(hor=hor[None], ver=ver[None], ma=ma[None], vote=vote[None],
                       slot=slot_s[None].to(torch.float64), phase=slopes[None])


class RandomSolver(PolicySolver):
    """Uniformly random valid actions, including uniformly random phases (``full`` RIS mode)."""

    name = "random"
    information: Information = "decentralised"
    ris_mode = "full"
    description = "uniformly random valid actions"

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        sc, j = env.scenario, env.num_uavs
        u = sc.uavs

        def ints(high: int) -> torch.Tensor:
            return torch.from_numpy(rng.integers(0, high, (1, j)))

        return Actions(hor=ints(5), ver=ints(3), ma=ints(sc.num_ma_positions), vote=ints(sc.num_gts),
                       slot=torch.from_numpy(rng.uniform(u.slot_min_s, u.slot_max_s, (1, j))),
                       phase=torch.from_numpy(rng.uniform(-math.pi, math.pi, (1, j, env.phase_dim))))


class HoverSolver(PolicySolver):
    """Stay at the start; all UAVs vote GT n mod K in slot n; longest slots; common co-phasing; best MA."""

    name = "hover"
    description = "hover at the start, round-robin votes, aligned phases, best MA"
    seeded = False
    """Draws nothing from its ``rng``: one run per instance (``sagin_bench.solver.Solver``)."""

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        j, gt_cells = env.num_uavs, env.model.gt_cells
        own = [torch.nonzero(gt_cells == uav % env.model.num_cells).squeeze(-1) for uav in range(j)]
        vote = torch.stack([gts[env.slot_index % len(gts)] for gts in own])
        slot = torch.full((j,), env.scenario.uavs.slot_max_s)
        return self._actions(env, torch.full((j,), HOVER), torch.full((j,), STAY), vote, slot)


def _unmet(env: BatchedEnv) -> torch.Tensor:
    """``[K]`` True for GTs whose demand is not yet met (centralised knowledge of delivered bits)."""
    return env.remaining_demand_fraction()[0] > 0


def _proposals(env: BatchedEnv, hor: torch.Tensor) -> torch.Tensor:
    """Slot proposals: the shortest slot while any UAV travels, the longest when the whole fleet serves."""
    u = env.scenario.uavs
    moving = bool((hor != HOVER).any())
    return torch.full(hor.shape, u.slot_min_s if moving else u.slot_max_s, dtype=torch.float64)


class NearestGtSolver(PolicySolver):
    """Each UAV flies to the nearest GT with unmet demand, at the LoS-preferred altitude, and votes for it."""

    name = "nearest_gt"
    description = "each UAV flies to and serves the nearest GT with unmet demand"
    seeded = False
    """Draws nothing from its ``rng``: one run per instance."""

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        model = env.model
        pos = env.positions_m()[0]
        unmet = _unmet(env)
        if not bool(unmet.any()):
            unmet = torch.ones_like(unmet)
        dist = torch.cdist(pos[:, :2], model.gt_m[:, :2])
        dist = torch.where(unmet, dist, torch.inf)
        target = dist.argmin(dim=-1)                                                   # [J]
        cells = gt_cells(model)[target]
        level = best_level(model, dist.gather(1, target[:, None]).squeeze(1).clamp_max(1e9))
        hor, ver = step_toward(env.cells[0], env.levels[0], cells, level)
        return self._actions(env, hor, ver, target, _proposals(env, hor))


def _kmeans(points: np.ndarray, k: int, rng: np.random.Generator, iterations: int = 50) -> np.ndarray:
    """Lloyd's k-means on ``[K, 2]`` points (k-means++ seeding); returns each point's cluster."""
    centres = [points[rng.integers(len(points))]]
    for _ in range(1, k):
        d2 = np.min([((points - c) ** 2).sum(axis=1) for c in centres], axis=0)
        centres.append(points[rng.choice(len(points), p=d2 / d2.sum()) if d2.sum() > 0 else rng.integers(len(points))])
    centres_arr = np.array(centres)
    labels = np.zeros(len(points), dtype=int)
    for _ in range(iterations):
        labels = ((points[:, None, :] - centres_arr[None]) ** 2).sum(-1).argmin(axis=1)
        moved = np.array([points[labels == c].mean(axis=0) if (labels == c).any() else centres_arr[c]
                          for c in range(k)])
        if np.allclose(moved, centres_arr):
            break
        centres_arr = moved
    return labels


class TourSolver(PolicySolver):
    """One GT cluster per UAV (k-means), toured nearest-first; the fleet serves arrived UAVs' GTs in TDMA order."""

    name = "tour"
    description = "k-means clusters, one per UAV, toured nearest-first; TDMA over arrived UAVs"

    def begin(self, env: BatchedEnv, rng: np.random.Generator) -> None:
        sc, model = env.scenario, env.model
        gts = np.asarray(sc.gts.positions_m)
        j, k = sc.num_uavs, sc.num_gts
        labels = _kmeans(gts, min(j, k), rng)
        start = env.positions_m()[0, :, :2].numpy()
        self.tours: list[list[int]] = []
        for uav in range(j):
            members = [int(i) for i in np.flatnonzero(labels == uav % min(j, k))]
            order, here = [], start[uav]
            while members:                                         # nearest-neighbour tour of the cluster
                nxt = min(members, key=lambda i: float(np.hypot(*(gts[i] - here))))
                order.append(nxt)
                members.remove(nxt)
                here = gts[nxt]
            self.tours.append(order)
        self.cells = gt_cells(model)

    def current_targets(self, env: BatchedEnv) -> torch.Tensor:
        """``[J]`` each UAV's current GT: the first of its tour whose demand is unmet (else its last)."""
        unmet = _unmet(env)
        return torch.tensor([next((g for g in tour if bool(unmet[g])), tour[-1]) for tour in self.tours])

    def schedule(self, env: BatchedEnv, targets: torch.Tensor, arrived: torch.Tensor) -> torch.Tensor:
        """Each cell's common vote, cast by the UAVs whose current GT lies in it (one cell: the whole fleet's):
        its arrived UAVs' GTs in round-robin order; if none arrived, its unmet GT nearest to one of them."""
        unmet, gt_cells = _unmet(env), env.model.gt_cells
        vote = torch.zeros_like(targets)
        for cell in gt_cells[targets].unique().tolist():
            group = [u for u in range(env.num_uavs) if int(gt_cells[targets[u]]) == cell]
            ready = [u for u in group if bool(arrived[u]) and bool(unmet[targets[u]])]
            if ready:
                gt = int(targets[ready[env.slot_index % len(ready)]])
            else:
                in_cell = gt_cells == cell
                wanted = unmet & in_cell
                dist = torch.cdist(env.positions_m()[0, group, :2], env.model.gt_m[:, :2])
                dist = torch.where(wanted if bool(wanted.any()) else in_cell, dist, torch.inf)
                gt = int(dist.min(dim=0).values.argmin())
            vote[group] = gt
        return vote

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        targets = self.current_targets(env)
        target_cells = self.cells[targets]
        level = torch.full_like(env.levels[0], env.scenario.grid.level_min)   # overhead: the lowest level is best
        hor, ver = step_toward(env.cells[0], env.levels[0], target_cells, level)
        arrived = (env.cells[0] == target_cells).all(dim=-1)
        vote = self.schedule(env, targets, arrived)
        return self._actions(env, hor, ver, vote, _proposals(env, hor))


class PatrolSolver(TourSolver):
    """``tour``, but a UAV at its GT shuttles one cell east and back at the maximum-endurance speed."""

    name = "patrol"
    description = "tour, shuttling over each GT at the maximum-endurance speed instead of hovering"

    def begin(self, env: BatchedEnv, rng: np.random.Generator) -> None:
        super().begin(env, rng)
        u, g = env.scenario.uavs, env.scenario.grid
        speed = cruise_speed_mps(env.model)
        self.cruise_slot_s = min(max(g.cell_m / max(speed, 1e-9), u.slot_min_s), u.slot_max_s)

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        g = env.scenario.grid
        targets = self.current_targets(env)
        target_cells = self.cells[targets]
        cells = env.cells[0]
        level = torch.full_like(env.levels[0], g.level_min)
        hor, ver = step_toward(cells, env.levels[0], target_cells, level)
        at_gt = (cells == target_cells).all(dim=-1)
        beside = (cells[:, 1] == target_cells[:, 1]) & (cells[:, 0] - target_cells[:, 0]).abs().eq(1)
        east_ok = target_cells[:, 0] + 1 < g.nx
        # shuttle: at the GT step to the neighbour cell (east, or west at the grid's edge); beside it, step back
        hor = torch.where(at_gt, torch.where(east_ok, 2, 3), hor)
        hor = torch.where(beside, torch.where(cells[:, 0] > target_cells[:, 0], 3, 2), hor)
        on_station = at_gt | beside
        vote = self.schedule(env, targets, on_station)
        travelling = bool((~on_station).any())
        u = env.scenario.uavs
        slot = torch.full(hor.shape, u.slot_min_s if travelling else self.cruise_slot_s, dtype=torch.float64)
        return self._actions(env, hor, ver, vote, slot)
