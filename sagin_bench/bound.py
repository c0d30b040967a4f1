"""Certified lower bounds on energy per bit (M18) for the plans of a scenario instance (docs/oracle.md).

Two bounds, the second at least the first:

- ``demand_free``: for every plan that satisfies C3..C6 (C2 met or not),
      EPB >= min over t, tau of  sum_n psi(t[n]) / sum_n sum_k tau_k[n] rbar_k[n],
  with psi(t) <= J t min(P(0, 0), P(l_s / t, 0)) the energy of a slot of duration t (a move is one cell or
  none, M3, M5, M6), rbar_k[n] >= the rate GT k can get at the end of slot n from any position the fleet can
  reach in n moves (M8..M15), tau_k[n] >= 0, sum_k tau_k[n] <= t[n] in [t_min, t_max] (R5 of the relaxation).
- ``c2``: the same program with every demand met, sum_n tau_k[n] rbar_k[n] >= D_k (C2): a bound for every
  C2-feasible plan. This is ``energy_per_bit_j``, the runner's gap column.

psi is a convex piecewise-linear minorant, so each program is a linear-fractional program; the
Charnes-Cooper substitution makes it one LP, solved to global optimality by HiGHS (``scipy.optimize.linprog``);
with cells the C2 LP by Clarabel, its value certified by weak duality (``_certified_by_clarabel``).

With cells (M25-M27) the airtime row is one per cell and slot, and each slot's bits are capped by the fleet's
best split between the cells (``split_rate_bps``); with one cell the LP is the one above, row for row.
``least_relative_shortfall`` bounds the mean relative shortfall (M19) over the same rows.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.optimize as so
import scipy.sparse as sps
import torch

from .physics.blockage import elevation_deg, los_probability
from .physics.energy import propulsion_power_w
from .scenario import Scenario
from .scenario.model import Grid

LP_SAFETY = 1e-6
"""Relative amount taken off the LP's optimum: room for HiGHS's feasibility and optimality tolerances."""
SHORTFALL_SAFETY = 1e-6
"""Absolute amount taken off the least-shortfall LP's optimum (a mean of fractions in [0, 1]), for its tolerances."""
DURATION_POINTS = 2001
"""Slot durations at which the slot energy is sampled for its convex minorant."""
CHUNK_ELEMENTS = 1 << 17
"""Elements of the reachable-distance temporaries at a time (1 MiB of float64: they stay in the cache; the whole
[N, J, P] at once, 53 MB each at J = 128, made the bound's geometry 2-3 x slower)."""
MINORANT_LINES = 48
"""Edges of the lower hull whose lines are kept (each line supports the convex hull, so any subset stays below)."""


@dataclass(frozen=True)
class EnergyPerBitBound:
    """The bounds and the figures they are made of (SI)."""

    energy_per_bit_j: float
    """The bound for every C2-feasible plan (``c2``), J/bit; the demand-free bound where no plan can meet C2
    even in the bound's model (``demands_meetable`` false)."""
    demand_free_energy_per_bit_j: float
    """The bound for every plan that satisfies C3..C6, C2 met or not, J/bit."""
    min_power_w: float
    """P_min, a lower bound on the propulsion power of one UAV at any feasible speed, W."""
    max_rate_bps: float
    """The largest rate any GT can get in any slot, bit/s."""
    demands_meetable: bool
    """Whether the bound's model can meet every demand (if not, no plan meets C2)."""


def min_propulsion_power_w(scenario: Scenario, points: int = 100_001) -> float:
    """A lower bound on M6 over 0 <= V <= V_max^h, W >= 0: the grid minimum less the largest change between points."""
    rotor, vmax = scenario.uavs.rotor.params(), scenario.uavs.vmax_h_mps
    speeds = torch.linspace(0.0, vmax, points, dtype=torch.float64)
    power = propulsion_power_w(speeds, torch.zeros_like(speeds), rotor)
    return float(power.min()) - _power_slope_w_per_mps(scenario) * (vmax / (points - 1)) / 2


def _power_slope_w_per_mps(scenario: Scenario) -> float:
    """An upper bound on |dP/dV| (M6, W = 0) on [0, V_max^h]: 6 P0 V / U^2 + 1.5 d0 rho s G V^2 + P1 V / v0^2
    at V_max (the induced term falls no faster than P1 V / (2 v0^2))."""
    rotor, vmax = scenario.uavs.rotor.params(), scenario.uavs.vmax_h_mps
    return (6 * rotor.P0_w * vmax / rotor.U_tip_mps ** 2 + 1.5 * rotor.d0 * rotor.rho_kg_m3 * rotor.s * rotor.G_m2
            * vmax ** 2 + rotor.P1_w * vmax / rotor.v0_mps ** 2)


def slot_energy_minorant(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Lines (intercept a_m J, slope b_m W) whose maximum psi(t) = max_m (a_m + b_m t) is convex and at most the
    least energy J t P(V, W) a slot of duration t in [t_min, t_max] can cost the fleet.

    In a slot every UAV moves one cell or none (M3), so V = l_s / t or 0 (and 0 if l_s / t > V_max^h, C3), and
    W only adds (M6): f(t) = J t P(0, 0) on [t_min, t*) and J t min(P(0, 0), P(l_s / t, 0)) on [t*, t_max],
    t* = l_s / V_max^h. f jumps down at t* (where a move becomes allowed), so it is not Lipschitz; each piece is,
    with constant L (``_duration_slope``). Each piece is sampled at ``DURATION_POINTS`` durations, its closed
    ends included (piece 1 at t* by its left limit J t* P(0, 0)), and every sample lowered by L h / 2 (h that
    piece's spacing). On a segment [t_i, t_i+1] of one piece, the chord of the lowered samples is at most f:
    f(t) >= f(t_i) - L (t - t_i) and f(t) >= f(t_i+1) - L (t_i+1 - t), and their chord weights give
    f(t) >= chord(t) + L h / 2 - 2 L (t - t_i)(t_i+1 - t) / h >= chord(t). At t* the smaller of the two lowered
    samples is kept (the other lies above it). The lower convex hull of the samples is below every such chord,
    hence below f on [t_min, t_max]. The line J P_min t (the speed-free bound) is added: it is below f too.
    """
    u, g, j = scenario.uavs, scenario.grid, scenario.num_uavs
    rotor = u.rotor.params()
    hover = float(propulsion_power_w(torch.zeros(1, dtype=torch.float64), torch.zeros(1, dtype=torch.float64),
                                     rotor)[0])
    slope = _duration_slope(scenario)
    t_star = g.cell_m / u.vmax_h_mps
    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    if t_star > u.slot_min_s:                                   # piece 1: no move fits, hover
        t = np.linspace(u.slot_min_s, min(t_star, u.slot_max_s), DURATION_POINTS)
        times.append(t)
        values.append(j * t * hover - slope * _spacing(t) / 2)
    if t_star <= u.slot_max_s:                                  # piece 2: hover or move one cell
        t = np.linspace(max(t_star, u.slot_min_s), u.slot_max_s, DURATION_POINTS)
        moving = propulsion_power_w(torch.as_tensor(np.minimum(g.cell_m / t, u.vmax_h_mps)),
                                    torch.zeros(len(t), dtype=torch.float64), rotor).numpy()
        times.append(t)
        values.append(j * t * np.minimum(moving, hover) - slope * _spacing(t) / 2)
    t_all, v_all = np.concatenate(times), np.concatenate(values)
    order = np.lexsort((v_all, t_all))                          # by duration, then value
    first = np.r_[True, np.diff(t_all[order]) > 0]               # one sample per duration: the smaller at t*
    t, lowered = t_all[order][first], v_all[order][first]
    hull = _lower_hull(t, lowered)
    a = lowered[hull[:-1]] - (lowered[hull[1:]] - lowered[hull[:-1]]) / (t[hull[1:]] - t[hull[:-1]]) * t[hull[:-1]]
    b = (lowered[hull[1:]] - lowered[hull[:-1]]) / (t[hull[1:]] - t[hull[:-1]])
    if len(hull) == 1:
        a, b = np.array([lowered[0]]), np.array([0.0])
    keep = np.unique(np.linspace(0, len(a) - 1, min(len(a), MINORANT_LINES)).round().astype(int))
    a, b = a[keep], b[keep]                  # some edges' lines: their maximum is still below the hull
    p_min = min_propulsion_power_w(scenario)
    return np.append(a, 0.0), np.append(b, j * p_min)


def _spacing(t: np.ndarray) -> float:
    """The spacing of the uniform samples ``t`` (0 for a single one)."""
    return float(t[1] - t[0]) if len(t) > 1 else 0.0


def _duration_slope(scenario: Scenario) -> float:
    """An upper bound on |d/dt (J t P(l_s / t, 0))| = J |P(V) - V P'(V)| and on J P(0, 0), over feasible speeds."""
    u, j = scenario.uavs, scenario.num_uavs
    speeds = torch.linspace(0.0, u.vmax_h_mps, 1001, dtype=torch.float64)
    p_max = float(propulsion_power_w(speeds, torch.zeros_like(speeds), u.rotor.params()).max())
    return j * (p_max + u.vmax_h_mps * _power_slope_w_per_mps(scenario))


def _lower_hull(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the lower convex hull of the points (x increasing), left to right (Andrew's monotone chain)."""
    hull: list[int] = []
    for i in range(len(x)):
        while len(hull) >= 2:
            o, a = hull[-2], hull[-1]
            if (x[a] - x[o]) * (y[i] - y[o]) - (y[a] - y[o]) * (x[i] - x[o]) <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    return np.asarray(hull)


def reachable_geometry_m(scenario: Scenario, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower bounds on where UAV j's antenna can be at the end of slot n (n = 1..N), seen from each point
    (``[P, 3]``, metres): (``[N, J, P]`` least horizontal distance, ``[N, J]`` lowest and highest centre height).

    After n moves UAV j's centre lies within the L1 diamond of radius n cells around its start cell, on the
    grid, and within n levels of its start level, in range (M1..M3); the antenna adds one of the MA offsets
    (M8) and is at the centre's height. The horizontal distance to that region is at least the larger of the
    distances to the grid-clipped box and to the diamond (a square after a 45-degree rotation; both contain it);
    the least over the Q offsets is taken.
    """
    g, u, n_slots = scenario.grid, scenario.uavs, scenario.num_slots
    n = np.arange(1, n_slots + 1, dtype=np.float64)[:, None, None]                       # [N, 1, 1] moves
    start = np.asarray(u.start_cells, dtype=np.float64)                                  # [J, 2] cells
    level = np.asarray(u.start_levels, dtype=np.float64)[None, :]                        # [1, J]
    offsets = np.asarray(scenario.antenna.offsets_m, dtype=np.float64)                   # [Q, 2]
    pts = np.asarray(points_m, dtype=np.float64)
    horizontal = np.empty((n_slots, len(start), len(pts)))                               # [N, J, P]
    chunk = max(1, CHUNK_ELEMENTS // (n_slots * max(len(pts), 1)))
    for first in range(0, len(start), chunk):    # a few UAVs at a time: temporaries that stay in the cache
        part = slice(first, first + chunk)
        horizontal[:, part] = np.sqrt(_least_horizontal_sq_cells(g, n, start[part], offsets, pts)) * g.cell_m
    slots = n[:, :, 0]                                                                   # [N, 1]
    z_lo = np.maximum(level - slots, g.level_min) * g.level_m
    z_hi = np.minimum(level + slots, g.level_max) * g.level_m
    return horizontal, z_lo, z_hi


def _least_horizontal_sq_cells(g: Grid, n: np.ndarray, start: np.ndarray, offsets: np.ndarray,
                               pts: np.ndarray) -> np.ndarray:
    """``[N, J', P]`` the square of ``reachable_geometry_m``'s least horizontal distance, in cells^2, for the UAVs
    starting at ``start`` (``[J', 2]`` cells) after ``n`` (``[N, 1, 1]``) moves, from the points ``pts``
    (``[P, >= 2]`` metres), least over the MA ``offsets`` (``[Q, 2]`` metres). Squares (x^2 + y^2, not hypot: 3 x
    faster, within one rounding of it) because the gains need d^2."""
    sx, sy = start[None, :, 0, None], start[None, :, 1, None]                            # [1, J', 1] each
    x_lo, x_hi = np.maximum(sx - n, 0.0), np.minimum(sx + n, g.nx - 1)                   # [N, J', 1] the box
    y_lo, y_hi = np.maximum(sy - n, 0.0), np.minimum(sy + n, g.ny - 1)
    half = n / math.sqrt(2)
    least = np.full((n.shape[0], len(start), len(pts)), np.inf)
    box_x: dict[float, np.ndarray] = {}      # the box's squared x gap by the offset's x (offsets on a grid share)
    box_y: dict[float, np.ndarray] = {}
    for offset in offsets:                   # one MA offset at a time: [N, J', P] temporaries, not [N, J', Q, P]
        px, py = ((pts[:, :2] - offset) / g.cell_m).T[:, None, None, :]                  # [1, 1, P] cells each
        if offset[0] not in box_x:
            box_x[offset[0]] = np.square(np.maximum(np.maximum(x_lo - px, px - x_hi), 0.0))
        if offset[1] not in box_y:
            box_y[offset[1]] = np.square(np.maximum(np.maximum(y_lo - py, py - y_hi), 0.0))
        a, b = np.abs((px - sx + py - sy) / math.sqrt(2)), np.abs((px - sx - py + sy) / math.sqrt(2))
        diamond = np.square(np.maximum(a - half, 0.0))
        diamond += np.square(np.maximum(b - half, 0.0))
        np.minimum(least, np.maximum(box_x[offset[0]] + box_y[offset[1]], diamond, out=diamond), out=least)
    return least


def least_distance_m(scenario: Scenario, points_m: np.ndarray) -> np.ndarray:
    """``[N, J, P]`` a lower bound on the distance from each point (``[P, 3]``, metres) to UAV j's antenna at the
    end of slot n (n = 1..N): the least horizontal distance (``reachable_geometry_m``) and the least vertical gap
    to the reachable heights, in quadrature (the vertical gap does not depend on the MA offset)."""
    horizontal, z_lo, z_hi = reachable_geometry_m(scenario, points_m)
    z = np.asarray(points_m, dtype=np.float64)[None, None, :, 2]
    dz = np.maximum(np.maximum(z_lo[..., None] - z, z - z_hi[..., None]), 0.0)
    return np.hypot(horizontal, dz)


def max_rates_bps(scenario: Scenario, gains: np.ndarray | None = None) -> np.ndarray:
    """``[K, N]`` rbar_k[n] >= the rate (M15) GT k can get at the end of slot n from any reachable fleet position.

    M14's per-UAV term (1 - p) xi / d^2 + p |h|^2 is linear in p, with 1 - p = P_LoS(theta) (M9), so it is at
    most max(P D + (1 - P) C, C) for any P >= P_LoS, D >= xi / d^2 and C >= |h|^2. P: M9 grows with the
    elevation theta = atan2(H, rho), which grows with the antenna height H and falls with the horizontal
    distance rho, so P = P_LoS(atan2(H_max, rho_min)) with the highest reachable height and the least reachable
    horizontal distance by slot n (``reachable_geometry_m``; the steepest elevation the UAV can reach then).
    D = xi / d_min^2 at the least antenna-GT distance and C = (a_RIS M xi / (d_ur,min d_rg))^2 (|theta_bar| <= 1,
    M12, M13) at the least antenna-RIS distance, over the same reachable positions (``least_distance_m``).
    ``gains``: the per-UAV bounds (``uav_gain_bounds``) when already computed.
    """
    sc, radio = scenario, scenario.radio
    gains = uav_gain_bounds(sc) if gains is None else gains
    snr = gains.sum(axis=1) * sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    return (radio.bandwidth_hz * np.log2(1 + snr)).T


def uav_gain_bounds(scenario: Scenario) -> np.ndarray:
    """``[N, J, K]`` an upper bound on UAV j's term of M14 for GT k at the end of slot n (linear gain): the
    per-UAV bound of ``max_rates_bps``, with the cascaded path through the RIS of GT k's cell (M25, M27; the one
    RIS without cells). Computed a few slots at a time (``CHUNK_ELEMENTS``): the same values, element for element,
    as over all slots at once, with temporaries that stay in the cache."""
    sc, g = scenario, scenario.grid
    n_slots, j = sc.num_slots, sc.num_uavs
    points = np.concatenate([np.asarray(sc.gts.positions_m, dtype=np.float64), np.zeros((sc.num_gts, 1))], axis=1)
    points = np.concatenate([points, np.asarray(sc.ris_positions_m, dtype=np.float64)])   # [K + C, 3]: GTs, RISs
    start = np.asarray(sc.uavs.start_cells, dtype=np.float64)                            # [J, 2] cells
    level = np.asarray(sc.uavs.start_levels, dtype=np.float64)[None, :]                  # [1, J]
    offsets = np.asarray(sc.antenna.offsets_m, dtype=np.float64)                         # [Q, 2]
    gains = np.empty((n_slots, j, sc.num_gts))
    per = max(1, CHUNK_ELEMENTS // (j * len(points)))                                    # slots per chunk
    for first in range(0, n_slots, per):
        n = np.arange(first + 1, min(first + per, n_slots) + 1, dtype=np.float64)[:, None, None]   # [N', 1, 1]
        squared = _least_horizontal_sq_cells(g, n, start, offsets, points) * g.cell_m ** 2   # [N', J, K + C] m^2
        z_lo = np.maximum(level - n[:, :, 0], g.level_min) * g.level_m                   # [N', J]
        z_hi = np.minimum(level + n[:, :, 0], g.level_max) * g.level_m
        gains[first:first + len(n)] = _gains_from_geometry(sc, points, squared, z_lo, z_hi)
    return gains


def _gains_from_geometry(sc: Scenario, points: np.ndarray, squared: np.ndarray, z_lo: np.ndarray,
                         z_hi: np.ndarray) -> np.ndarray:
    """``[N', J, K]`` ``uav_gain_bounds`` for N' slots from their reachable geometry: ``squared`` the
    ``[N', J, K + C]`` square of the least horizontal distance (``reachable_geometry_m``), m^2, to ``points`` (the
    GTs, then the RISs, ``[K + C, 3]`` m); ``[N', J]`` the lowest and highest heights, m."""
    radio, ris = sc.radio, sc.ris
    k, own = sc.num_gts, np.asarray(sc.gt_cells)
    gts, r_pos = points[:k], points[k:]
    z = points[None, None, :, 2]
    d2 = squared + np.square(np.maximum(np.maximum(z_lo[..., None] - z, z - z_hi[..., None]), 0.0))  # [N', J, K+C]
    d2_gt = d2[..., :k]                                                                  # least distance^2, m^2
    d2_ur = d2[..., -1:] if sc.num_cells == 1 else d2[..., k + own]                      # [N', J, 1 or K]
    d_rg = np.linalg.norm(gts - r_pos[own], axis=1)                                      # [K]
    steepest = elevation_deg(torch.as_tensor(z_hi[..., None]), torch.as_tensor(np.sqrt(squared[..., :k])))  # deg
    p_los_max = los_probability(steepest, radio.los_a, radio.los_b).numpy()              # [N', J, K]
    with np.errstate(divide="ignore"):
        direct = radio.xi / d2_gt
        coherent = (ris.amplitude * sc.num_ris_elements * radio.xi) ** 2 / (d2_ur * d_rg ** 2)
    if ris.amplitude * sc.num_ris_elements == 0:
        coherent = np.zeros_like(coherent)
    return np.maximum(p_los_max * direct + (1 - p_los_max) * coherent, coherent)          # [N', J, K]


def split_rate_bps(scenario: Scenario, gains: np.ndarray) -> np.ndarray:
    """``[N]`` R[n] >= the bits per second the whole fleet can deliver in slot n over all cells (M26, M27).

    Cell c's scheduled GT gets at most B log2(1 + |S_c| s_c[n]) with s_c[n] the largest per-UAV SNR bound of any of
    its GTs (M14 over |S_c| UAVs, M15), and the voter sets are disjoint (sum_c |S_c| <= J). The largest sum over the
    counts is found greedily, one UAV at a time to the cell that gains most: each cell's rate is concave in its
    count, so the greedy allocation is optimal (a separable concave resource allocation).

    Args:
        scenario: the instance.
        gains: ``[N, J, K]`` per-UAV gain bounds (``uav_gain_bounds``).
    """
    radio, n = scenario.radio, gains.shape[0]
    factor = scenario.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    best = gains.max(axis=1) * factor                                                    # [N, K]
    snr = np.zeros((n, scenario.num_cells))
    np.maximum.at(snr, (slice(None), np.asarray(scenario.gt_cells)), best)               # [N, C]
    count = np.zeros_like(snr)
    rows = np.arange(n)
    for _ in range(scenario.num_uavs):
        gain = np.log2(1 + (count + 1) * snr) - np.log2(1 + count * snr)
        count[rows, gain.argmax(axis=1)] += 1
    return radio.bandwidth_hz * np.log2(1 + count * snr).sum(axis=1)


def best_in_cell(scenario: Scenario, rates_bps: np.ndarray) -> np.ndarray:
    """``rates_bps`` (``[K, N]``) with every GT's rate set to 0 except the fastest of its cell in each slot (ties: the
    lowest index). Without demand rows this leaves the LP's optimum unchanged: moving a GT's bits in slot n to its
    cell's fastest GT keeps the bits and the split row and shortens the airtime (its rate is at least as high)."""
    cells = np.asarray(scenario.gt_cells)
    in_cell = cells[None, :, None] == np.arange(scenario.num_cells)[:, None, None]             # [C, K, 1]
    fastest = np.where(in_cell, rates_bps[None], -np.inf).argmax(axis=1)                       # [C, N] first max
    slots = np.arange(rates_bps.shape[1])
    out = np.zeros_like(rates_bps)
    out[fastest, slots] = rates_bps[fastest, slots]
    return out


def airtime_rows(scenario: Scenario, rates_bps: np.ndarray, split_bps: np.ndarray | None,
                 columns: int) -> sps.csr_matrix:
    """The rows ``A x <= 0`` on tau (``[K N]``, k-major, columns 0..KN-1) and t (``[N]``, the next N columns) that
    every plan satisfies: sum over cell c's GTs of tau_k[n] <= t_n, one row per cell and slot (C1, M26: one cell,
    one row per slot); with ``split_bps`` also sum_k rbar_k[n] tau_k[n] <= R[n] t_n (the UAVs split between cells,
    ``split_rate_bps``). ``rates_bps``: ``[K, N]`` rbar; ``columns``: the LP's width."""
    k, n = rates_bps.shape
    it, slots = k * n, np.arange(n)
    tau_cols = np.arange(k * n)
    grid = np.arange(scenario.num_cells * n)
    cell_row = np.asarray(scenario.gt_cells)[tau_cols // n] * n + tau_cols % n
    blocks = [sps.csr_matrix((np.concatenate([np.ones(k * n), -np.ones(len(grid))]),
                              (np.concatenate([cell_row, grid]), np.concatenate([tau_cols, it + grid % n]))),
                             shape=(len(grid), columns))]
    if split_bps is not None:
        r = rates_bps / 1e6
        blocks.append(sps.csr_matrix((np.concatenate([r.reshape(-1), -split_bps / 1e6]),
                                      (np.concatenate([tau_cols % n, slots]), np.concatenate([tau_cols, it + slots]))),
                                     shape=(n, columns)))
    return sps.vstack(blocks, format="csr")


def slot_energy_vertices(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Durations T_i (s, increasing, t_min and t_max included) and energies psi(T_i) (J) at the vertices of psi =
    max_m (a_m + b_m t) (``slot_energy_minorant``) on [t_min, t_max]: between two neighbours one line is the
    maximum, so psi is their linear interpolation there and s psi(t / s) = min sum_i psi(T_i) w_i over w >= 0 with
    sum_i w_i = s and sum_i T_i w_i = t (s > 0, t / s in [t_min, t_max])."""
    a, b = slot_energy_minorant(scenario)
    lo, hi = scenario.uavs.slot_min_s, scenario.uavs.slot_max_s
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = (a[:, None] - a[None, :]) / (b[None, :] - b[:, None])                 # where lines i, j meet
    inside = crossing[np.isfinite(crossing) & (crossing > lo) & (crossing < hi)]
    points = np.unique(np.concatenate([[lo, hi], inside]))                               # one point if t_min = t_max
    middle = (points[1:] + points[:-1]) / 2
    top = (a[None, :] + b[None, :] * middle[:, None]).argmax(axis=1)                     # the maximum between points
    vertices = points[np.r_[True, top[1:] != top[:-1], True]] if len(points) > 1 else points   # where it changes
    return vertices, (a[None, :] + b[None, :] * vertices[:, None]).max(axis=1)


def _slot_energy_by_lines(scenario: Scenario, n: int, first: int,
                          columns: int) -> tuple[sps.csr_matrix, sps.csr_matrix, np.ndarray, list]:
    """psi by its lines (``slot_energy_minorant``): e_n (columns ``first`` ..) >= a_m s + b_m t_n, one row per slot
    and line, with t_min s <= t_n <= t_max s (t_n: the N columns before ``first``; s: the last of ``columns``).
    Returns the rows ``<= 0``, the rows ``= 0`` (none), the cost and the bounds of the N e columns."""
    u = scenario.uavs
    a, b = slot_energy_minorant(scenario)
    m, it, js, slots = len(a), first - n, columns - 1, np.arange(n)
    rows, slot_of = np.arange(n * m), np.repeat(slots, m)
    lines = sps.csr_matrix((np.concatenate([np.tile(a, n), np.tile(b, n), -np.ones(n * m)]),
                            (np.concatenate([rows, rows, rows]),
                             np.concatenate([np.full(n * m, js), it + slot_of, first + slot_of]))),
                           shape=(n * m, columns))
    shortest = sps.csr_matrix((np.concatenate([np.full(n, u.slot_min_s), -np.ones(n)]),
                               (np.concatenate([slots, slots]), np.concatenate([np.full(n, js), it + slots]))),
                              shape=(n, columns))
    longest = sps.csr_matrix((np.concatenate([np.ones(n), np.full(n, -u.slot_max_s)]),
                              (np.concatenate([slots, slots]), np.concatenate([it + slots, np.full(n, js)]))),
                             shape=(n, columns))
    return (sps.vstack([lines, shortest, longest], format="csr"), sps.csr_matrix((0, columns)), np.ones(n),
            [(None, None)] * n)


def _slot_energy_by_vertices(durations: np.ndarray, energies: np.ndarray, n: int, first: int,
                             columns: int) -> tuple[sps.csr_matrix, sps.csr_matrix, np.ndarray, list]:
    """psi by its P vertices (``slot_energy_vertices``: ``durations`` s, ``energies`` J): weights w_ni >= 0 (columns
    ``first`` .., slot-major) with sum_i w_ni = s and sum_i T_i w_ni = t_n cost sum_i psi(T_i) w_ni, the least e_n
    of the lines' rows (the durations' rows are implied). Same returns as ``_slot_energy_by_lines``, for the N P
    w columns."""
    p, it, js, slots = len(durations), first - n, columns - 1, np.arange(n)
    weights, slot_of = first + np.arange(n * p), np.repeat(slots, p)
    total = sps.csr_matrix((np.concatenate([np.ones(n * p), -np.ones(n)]),
                            (np.concatenate([slot_of, slots]), np.concatenate([weights, np.full(n, js)]))),
                           shape=(n, columns))
    mean = sps.csr_matrix((np.concatenate([np.ones(n), -np.tile(durations, n)]),
                           (np.concatenate([slots, slot_of]), np.concatenate([it + slots, weights]))),
                          shape=(n, columns))
    return (sps.csr_matrix((0, columns)), sps.vstack([total, mean], format="csr"), np.tile(energies, n),
            [(0, None)] * (n * p))


def _linprog(cells: bool, cost: np.ndarray, **lp: object) -> so.OptimizeResult:
    """``scipy.optimize.linprog`` by HiGHS: dual simplex for one cell; with cells its interior-point method, several
    times faster there, without the crossover to a vertex (22 % faster again at J = 128; the optimum moves by 1e-8
    relative, inside ``LP_SAFETY``). scipy passes ``run_crossover`` to HiGHS verbatim and warns that it does not
    know it: that warning is silenced."""
    if not cells:
        return so.linprog(cost, method="highs", **lp)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Unrecognized options", category=so.OptimizeWarning)
        return so.linprog(cost, method="highs-ipm", options={"run_crossover": "off"}, **lp)


def _certified_by_clarabel(cost: np.ndarray, a_ub: sps.csr_matrix, equality: sps.csr_matrix, b_eq: np.ndarray,
                           upper: np.ndarray) -> float | None:
    """A lower bound on min cost x over x >= 0, ``a_ub`` x <= 0, ``equality`` x = ``b_eq``, certified by weak duality.

    Clarabel's interior point (twice as fast as HiGHS's on the C2 LP at J = 128) gives multipliers y (equality)
    and u >= 0 (``a_ub``, clipped at 0); every feasible x lies in 0 <= x <= ``upper``, so
    cost x >= -b_eq y + sum_j min(0, (cost + equality' y + a_ub' u)_j) upper_j for any such y, u. The sum's
    worst-case rounding is taken off (gamma = (columns + 8) machine epsilons on the magnitudes of its terms).
    None where Clarabel does not solve it (infeasible included), or the certificate is more than ``LP_SAFETY``
    below its own optimum: the caller then asks HiGHS."""
    nv, m = len(cost), equality.shape[0]
    scale = float(np.abs(cost).max()) or 1.0                 # cost entries at most 1: fewer interior-point steps
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solution = clarabel.DefaultSolver(
        sps.csc_matrix((nv, nv)), cost / scale, sps.vstack([equality, a_ub, -sps.identity(nv)], format="csc"),
        np.concatenate([b_eq, np.zeros(a_ub.shape[0] + nv)]),
        [clarabel.ZeroConeT(m), clarabel.NonnegativeConeT(a_ub.shape[0] + nv)], settings).solve()
    if solution.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
        return None
    z = np.asarray(solution.z)
    y, u = z[:m], np.maximum(z[m:m + a_ub.shape[0]], 0.0)
    reduced = cost / scale + equality.T @ y + a_ub.T @ u
    magnitude = np.abs(cost / scale) + abs(equality).T @ np.abs(y) + abs(a_ub).T @ u   # of each reduced cost's terms
    below = reduced < 0
    if not np.isfinite(upper).all():
        return None
    rounding = (nv + 8) * np.finfo(np.float64).eps * (float(np.abs(b_eq) @ np.abs(y)) + float(upper @ magnitude))
    certified = (-float(b_eq @ y) + float(reduced[below] @ upper[below]) - float(rounding)) * scale
    return certified if certified >= solution.obj_val * scale * (1 - LP_SAFETY) else None


def fractional_bound(scenario: Scenario, rates_bps: np.ndarray, demand_bits: np.ndarray | None,
                     split_bps: np.ndarray | None = None) -> float:
    """min sum_n psi(t[n]) / sum_{k,n} tau_k[n] rbar_k[n] over t[n] in [t_min, t_max], tau >= 0, the airtime rows
    (``airtime_rows``: sum_k tau_k[n] <= t[n] per cell, and with ``split_bps`` the cells' split of the fleet) and
    (if ``demand_bits`` is given) sum_n tau_k[n] rbar_k[n] >= D_k, J/bit.

    Charnes-Cooper: with s = Q / (the bits) and every variable multiplied by s, the ratio times Q becomes the LP
    min sum_n e_n  s.t.  sum rbar tau = Q, e_n >= a_m s + b_m t_n, t_min s <= t_n <= t_max s,
    the airtime rows, sum_n rbar_k[n] tau_k[n] >= D_k s, s >= 0; its optimum is Q times the ratio's global
    minimum. Q = 1 Mbit, or with cells and demands their total (s near 1: 15 % fewer interior-point iterations
    at J = 128). With cells e_n and its rows are written by psi's vertices (``_slot_energy_by_vertices``: 200
    rows instead of 5100 at J = 128, the interior-point method twice as fast; the same optimum). With cells and
    demands the value is Clarabel's certificate (``_certified_by_clarabel``: a lower bound by weak duality, no
    ``LP_SAFETY`` taken off); otherwise, or where it fails, HiGHS's optimum less ``LP_SAFETY``.
    Returns inf when the demands cannot be met (the LP is infeasible).
    """
    k, n = rates_bps.shape
    cells = split_bps is not None
    r = rates_bps / 1e6                                                                  # Mbit/s: J/Mbit out
    total = float(np.sum(demand_bits)) / 1e6 if cells and demand_bits is not None else 0.0
    scale = total if total > 0 else 1.0                                                  # Q, Mbit
    # variables: tau [K, N] (k-major), t [N], the slot energy's columns (e [N], or w [N, P] with cells), s
    first = k * n + n
    if cells:
        durations, energies = slot_energy_vertices(scenario)
        nv = first + n * len(durations) + 1
        energy_ub, energy_eq, energy_cost, energy_bounds = _slot_energy_by_vertices(durations, energies, n, first, nv)
    else:
        nv = first + n + 1
        energy_ub, energy_eq, energy_cost, energy_bounds = _slot_energy_by_lines(scenario, n, first, nv)
    js = nv - 1
    blocks = [energy_ub, airtime_rows(scenario, rates_bps, split_bps, nv)]
    tau_cols = np.arange(k * n)
    if demand_bits is not None:                                  # D_k s - sum_n rbar tau <= 0
        gts = np.arange(k)
        blocks.append(sps.csr_matrix((np.concatenate([-r.reshape(-1), np.asarray(demand_bits) / 1e6]),
                                      (np.concatenate([tau_cols // n, gts]), np.concatenate([tau_cols,
                                                                                              np.full(k, js)]))),
                                     shape=(k, nv)))
    a_ub = sps.vstack(blocks, format="csr")
    cost = np.zeros(nv)
    cost[first:js] = energy_cost
    equality = sps.vstack([sps.csr_matrix((r.reshape(-1), (np.zeros(k * n, dtype=int), tau_cols)), shape=(1, nv)),
                           energy_eq], format="csr")
    b_eq = np.r_[scale, np.zeros(energy_eq.shape[0])]
    bounds = [(0, None)] * (k * n + n) + energy_bounds + [(0, None)]
    if demand_bits is None and not (r > 0).all():    # a tau of rate 0 carries no bit, only airtime: dropped (exact)
        keep = np.concatenate([r.reshape(-1) > 0, np.ones(nv - k * n, dtype=bool)])
        a_ub, equality, cost = a_ub[:, keep], equality[:, keep], cost[keep]
        bounds = [b for b, kept in zip(bounds, keep, strict=True) if kept]
    if cells and total > 0:          # every column >= 0, and s <= Q / total = 1 (the demand rows summed)
        t_max = scenario.uavs.slot_max_s
        upper = np.full(nv, 1.0)                             # w_ni <= s <= 1
        upper[:first] = t_max                                # tau_kn <= t_n (airtime row) <= t_max s <= t_max
        certified = _certified_by_clarabel(cost, a_ub, equality, b_eq, upper)
        if certified is not None:                            # a certificate: no allowance for tolerances needed
            return certified / scale / 1e6
    result = _linprog(cells, cost, A_ub=a_ub, b_ub=np.zeros(a_ub.shape[0]), A_eq=equality, b_eq=b_eq, bounds=bounds)
    if result.status == 2:
        return math.inf
    if result.status != 0:
        raise RuntimeError(f"bound LP: {result.message}")
    return float(result.fun) / scale * (1 - LP_SAFETY) / 1e6


def least_relative_shortfall(scenario: Scenario) -> float:
    """A lower bound on the mean relative shortfall (``evaluate.relative_shortfall``, M19) of every plan satisfying
    C3..C6, dimensionless: min (1/K) sum_k sigma_k over tau >= 0, t_n in [t_min, t_max], the airtime rows
    (``airtime_rows``, with the cells' split where C > 1), sigma_k >= 1 - sum_n rbar_k[n] tau_k[n] / D_k and
    0 <= sigma_k <= 1 (sigma_k = 0 where D_k = 0). It is 0 wherever the bound's model can meet every demand.
    """
    gains = uav_gain_bounds(scenario)
    rates = max_rates_bps(scenario, gains)
    split = split_rate_bps(scenario, gains) if scenario.num_cells > 1 else None
    k, n = rates.shape
    isg = k * n + n                                       # columns: tau [K N], t [N], sigma [K]
    nv = isg + k
    demand = np.asarray(scenario.gts.demand_bits, dtype=np.float64) / 1e6                # Mbit
    wanted = demand > 0
    tau_cols = np.arange(k * n)
    gt_of = tau_cols // n
    share = np.where(wanted[gt_of], -(rates / 1e6).reshape(-1) / np.where(wanted, demand, 1.0)[gt_of], 0.0)
    shortfall = sps.csr_matrix((np.concatenate([share, -np.ones(k)]),          # -sum rbar tau / D - sigma <= -1
                                (np.concatenate([gt_of, np.arange(k)]),
                                 np.concatenate([tau_cols, isg + np.arange(k)]))), shape=(k, nv))
    airtime = airtime_rows(scenario, rates, split, nv)
    a_ub = sps.vstack([airtime, shortfall], format="csr")
    b_ub = np.concatenate([np.zeros(airtime.shape[0]), np.where(wanted, -1.0, 0.0)])
    cost = np.zeros(nv)
    cost[isg:] = 1.0 / k
    u = scenario.uavs
    bounds = ([(0, None)] * (k * n) + [(u.slot_min_s, u.slot_max_s)] * n
              + [(0.0, 1.0) if w else (0.0, 0.0) for w in wanted])
    result = _linprog(split is not None, cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds)   # cells: 3 x faster at J = 128
    if result.status != 0:
        raise RuntimeError(f"shortfall bound LP: {result.message}")
    return max(0.0, float(result.fun) - SHORTFALL_SAFETY)


def demand_headroom(scenario: Scenario) -> float:
    """The largest z such that the bound's model can deliver z D_k to every GT k (dimensionless; >= 1 exactly when
    ``energy_per_bit_bound`` finds the demands meetable): max z over tau >= 0 with every slot at t_max (more time only
    adds airtime), the airtime rows (``airtime_rows``, with the cells' split where C > 1) and
    sum_n rbar_k[n] tau_k[n] >= z D_k. No plan meets demands scaled by more than z; ``inf`` without demands."""
    gains = uav_gain_bounds(scenario)
    rates = max_rates_bps(scenario, gains)
    split = split_rate_bps(scenario, gains) if scenario.num_cells > 1 else None
    k, n = rates.shape
    demand = np.asarray(scenario.gts.demand_bits, dtype=np.float64) / 1e6                # Mbit
    if not (demand > 0).any():
        return math.inf
    iz = k * n + n                                        # columns: tau [K N], t [N], z
    tau_cols = np.arange(k * n)
    delivered = sps.csr_matrix((np.concatenate([-(rates / 1e6).reshape(-1), demand]),     # z D_k - sum rbar tau <= 0
                                (np.concatenate([tau_cols // n, np.arange(k)]),
                                 np.concatenate([tau_cols, np.full(k, iz)]))), shape=(k, iz + 1))
    a_ub = sps.vstack([airtime_rows(scenario, rates, split, iz + 1), delivered], format="csr")
    cost = np.zeros(iz + 1)
    cost[iz] = -1.0
    t_max = scenario.uavs.slot_max_s
    bounds = [(0, None)] * (k * n) + [(t_max, t_max)] * n + [(0, None)]
    result = _linprog(split is not None, cost, A_ub=a_ub, b_ub=np.zeros(a_ub.shape[0]), bounds=bounds)
    if result.status != 0:
        raise RuntimeError(f"demand headroom LP: {result.message}")
    return -float(result.fun)


def energy_per_bit_bound(scenario: Scenario) -> EnergyPerBitBound:
    """The certified lower bounds on M18 for ``scenario`` (see the module docstring); with cells (M25-M27) the
    airtime rows are per cell and the fleet's split between cells caps each slot's bits (``split_rate_bps``)."""
    gains = uav_gain_bounds(scenario)
    rates = max_rates_bps(scenario, gains)
    split = split_rate_bps(scenario, gains) if scenario.num_cells > 1 else None
    demands = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
    free = fractional_bound(scenario, best_in_cell(scenario, rates) if split is not None else rates, None, split)
    with_demands = fractional_bound(scenario, rates, demands, split)
    meetable = math.isfinite(with_demands)
    return EnergyPerBitBound(max(with_demands, free) if meetable else free, free,
                             min_propulsion_power_w(scenario), float(rates.max()), meetable)
