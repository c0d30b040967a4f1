"""Rounding: a continuous solution of the relaxation becomes a sagin-plan/1 plan of the discrete model.

The plan is played through the environment (like every heuristic), so C1 and C3..C8 hold by
construction: the environment applies M3's grid moves and raises each slot duration to the kinematic
minimum (M4). Per slot:

- moves: each UAV takes the grid move (of five) and the level move (of three) whose result is nearest to
  its continuous position at the end of the slot, so the discrete path tracks the continuous one;
- slot duration: the relaxed t[n] proposed by every UAV;
- votes: the fleet schedules the GT it owes most, the bits the relaxation delivered to it up to this slot
  (capped at its demand) minus the bits it really received so far; once nothing is owed, the GT with the
  largest relaxed share of the slot. Every UAV votes for it (a plurality, M16). Capping at the demand
  keeps a GT whose demand is small (the relaxation serves it in slivers of many slots) from being starved
  by a GT with a large share in every slot.
- RIS and MA: the fleet's common profile co-phased toward the scheduled GT and the best MA position
  (``PolicySolver._actions``).

This greedy schedule is the warm start of the exact schedule step (``schedule``), which keeps these moves.
"""

from __future__ import annotations

import numpy as np
import torch

from sagin_bench.env import Actions, BatchedEnv
from sagin_bench.physics.kinematics import HOR_MOVES, VER_MOVES, apply_moves
from sagin_bench.scenario import Scenario

from .heuristics import PolicySolver
from .relaxation import ContinuousPlan
from .schedule import Played, play

_PREFER_STILL = 1e-9
"""Metres added to every move but hover / stay, so ties keep the UAV still (less energy)."""


class TrackingPolicy(PolicySolver):
    """Plays the rounding of one continuous plan (not a registered solver)."""

    name = "rounding"

    def __init__(self, continuous: ContinuousPlan, slot_bits: np.ndarray, demand_bits: np.ndarray) -> None:
        self.continuous = continuous
        self.cumulative_bits = np.cumsum(slot_bits, axis=1)                                # [K, N]
        self.demand_bits = demand_bits

    def act(self, env: BatchedEnv, rng: np.random.Generator) -> Actions:
        sc, n = env.scenario, env.slot_index
        g = sc.grid
        target = torch.as_tensor(self.continuous.positions_m[n + 1])                       # [J, 3]
        cells, levels = env.cells[0], env.levels[0]
        j = cells.shape[0]
        hor_options = torch.arange(len(HOR_MOVES)).unsqueeze(-1).expand(-1, j)             # [5, J]
        ver_options = torch.arange(len(VER_MOVES)).unsqueeze(-1).expand(-1, j)             # [3, J]
        stay = torch.full_like(hor_options, VER_MOVES.index("stay"))
        hover = torch.full_like(ver_options, HOR_MOVES.index("hover"))
        moved_cells, _ = apply_moves(cells, levels, hor_options, stay[:len(HOR_MOVES)], g.nx, g.ny,
                                     g.level_min, g.level_max)
        _, moved_levels = apply_moves(cells, levels, hover, ver_options, g.nx, g.ny, g.level_min, g.level_max)
        hor_miss = (moved_cells.to(torch.float64) * g.cell_m - target[:, :2]).norm(dim=-1)   # [5, J]
        hor_miss = hor_miss + _PREFER_STILL * (hor_options != HOR_MOVES.index("hover"))
        ver_miss = (moved_levels.to(torch.float64) * g.level_m - target[:, 2]).abs()        # [3, J]
        ver_miss = ver_miss + _PREFER_STILL * (ver_options != VER_MOVES.index("stay"))
        owed = np.minimum(self.cumulative_bits[:, n], self.demand_bits) - env.bits_per_gt[0].numpy()
        gt = int(np.argmax(owed)) if owed.max() > 0 else int(np.argmax(self.continuous.shares_s[:, n]))
        slot = torch.full((j,), float(self.continuous.slot_s[n]), dtype=torch.float64)
        return self._actions(env, hor_miss.argmin(dim=0), ver_miss.argmin(dim=0), torch.full((j,), gt), slot)


def round_plan(scenario: Scenario, continuous: ContinuousPlan, slot_bits: np.ndarray, solver: str) -> Played:
    """The discrete plan that tracks ``continuous`` (see the module docstring), labelled with ``solver``, as the
    environment played it.

    Args:
        scenario: the instance.
        continuous: the relaxation's solution.
        slot_bits: ``[K, N]`` bits the relaxation delivers to each GT in each slot.
        solver: the plan's ``solver`` field.
    """
    return play(scenario, TrackingPolicy(continuous, slot_bits, np.asarray(scenario.gts.demand_bits,
                                                                           dtype=np.float64)), solver)
