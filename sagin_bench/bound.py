"""A certified lower bound on energy per bit (M18) for every feasible plan of a scenario instance.

For any plan that satisfies C3..C6 (see docs/oracle.md for the derivation):

    E = sum_n t[n] sum_j P(v_h,j[n], v_v,j[n])  >=  J * P_min * T,      T = sum_n t[n],
    sum_k b_k = sum_n t[n] r[n]                 <=  r_max * T,

so E / sum_k b_k >= J * P_min / r_max, whatever the trajectory, schedule, durations, MA and phases.

- P_min is the least propulsion power (M6) over the feasible speeds, 0 <= V <= V_max^h, W >= 0 (the climb
  term only adds), found on a fine grid and lowered by the largest possible change of P between grid
  points (|dP/dV| bounded on [0, V_max^h]), so it is a true lower bound.
- r_max bounds the rate (M15) of any GT in any slot: each UAV's term of M14 is at most
  max(P_LoS_max d + (1 - P_LoS_max) c, c) with d = xi / d_min^2 the direct gain at the least possible
  antenna-GT distance, c = (a_RIS M xi / (d_ur,min d_rg))^2 the fully coherent cascade (|theta_bar| <= 1)
  at the least possible antenna-RIS distance, and P_LoS_max = P_LoS(90 deg). The least distances are
  taken over regions that contain every antenna position a feasible plan can reach (``_least_distance_m``),
  so they are the true minima or smaller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .physics.blockage import los_probability
from .physics.energy import propulsion_power_w
from .scenario import Scenario


@dataclass(frozen=True)
class EnergyPerBitBound:
    """The bound and the figures it is made of (SI)."""

    energy_per_bit_j: float
    """J * P_min / r_max, J/bit."""
    min_power_w: float
    """P_min, the least propulsion power of one UAV over feasible speeds, W."""
    max_rate_bps: float
    """r_max, the largest rate any GT can get in any slot, bit/s."""


def min_propulsion_power_w(scenario: Scenario, points: int = 100_001) -> float:
    """A lower bound on M6 over 0 <= V <= V_max^h, W >= 0: the grid minimum less the largest change between points."""
    rotor, vmax = scenario.uavs.rotor.params(), scenario.uavs.vmax_h_mps
    speeds = torch.linspace(0.0, vmax, points, dtype=torch.float64)
    power = propulsion_power_w(speeds, torch.zeros_like(speeds), rotor)
    # |dP/dV| <= 6 P0 V / U^2 + 1.5 d0 rho s G V^2 + P1 V / v0^2 (the induced term falls no faster than that)
    slope = (6 * rotor.P0_w * vmax / rotor.U_tip_mps ** 2 + 1.5 * rotor.d0 * rotor.rho_kg_m3 * rotor.s * rotor.G_m2
             * vmax ** 2 + rotor.P1_w * vmax / rotor.v0_mps ** 2)
    return float(power.min()) - slope * (vmax / (points - 1)) / 2


def _least_distance_m(scenario: Scenario, point: np.ndarray) -> float:
    """A lower bound on the distance from ``point`` (x, y, z metres) to any antenna a feasible plan can place.

    UAV j can only reach cells within N moves (L1) of its start, on the grid, and levels within N of its
    start level, in range; the antenna adds an MA offset. The horizontal distance to that region is at
    least the larger of the distances to the grid-clipped box and to the L1 diamond (both contain it;
    the diamond is a square after a 45-degree rotation), and the vertical part adds in quadrature.
    """
    g, u, n = scenario.grid, scenario.uavs, scenario.num_slots
    best = math.inf
    for (sx, sy), h in zip(u.start_cells, u.start_levels, strict=True):
        z_lo, z_hi = max(h - n, g.level_min) * g.level_m, min(h + n, g.level_max) * g.level_m
        dz = max(z_lo - point[2], point[2] - z_hi, 0.0)
        for ox, oy in scenario.antenna.offsets_m:
            px, py = (point[0] - ox) / g.cell_m, (point[1] - oy) / g.cell_m      # in cells, the offset undone
            box_x = max(max(sx - n, 0) - px, px - min(sx + n, g.nx - 1), 0.0)
            box_y = max(max(sy - n, 0) - py, py - min(sy + n, g.ny - 1), 0.0)
            a, b = (px - sx + py - sy) / math.sqrt(2), (px - sx - py + sy) / math.sqrt(2)
            half = n / math.sqrt(2)
            diamond = math.hypot(max(abs(a) - half, 0.0), max(abs(b) - half, 0.0))
            horizontal = max(math.hypot(box_x, box_y), diamond) * g.cell_m
            best = min(best, math.hypot(horizontal, dz))
    return best


def energy_per_bit_bound(scenario: Scenario) -> EnergyPerBitBound:
    """The certified lower bound on M18 for ``scenario`` (see the module docstring)."""
    sc, radio, ris = scenario, scenario.radio, scenario.ris
    r_pos = np.asarray(ris.position_m)
    d_ur = _least_distance_m(sc, r_pos)
    p_los_max = float(los_probability(torch.tensor(90.0, dtype=torch.float64), radio.los_a, radio.los_b))
    best_gain = 0.0
    for x, y in sc.gts.positions_m:
        gt = np.array([x, y, 0.0])
        direct = radio.xi / _least_distance_m(sc, gt) ** 2
        d_rg = float(np.linalg.norm(gt - r_pos))
        coherent = (ris.amplitude * sc.num_ris_elements * radio.xi / (d_ur * d_rg)) ** 2 if d_ur > 0 else math.inf
        per_uav = max(p_los_max * direct + (1 - p_los_max) * coherent, coherent)
        best_gain = max(best_gain, sc.num_uavs * per_uav)
    snr = best_gain * sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    r_max = radio.bandwidth_hz * math.log2(1 + snr)
    p_min = min_propulsion_power_w(sc)
    return EnergyPerBitBound(sc.num_uavs * p_min / r_max, p_min, r_max)
