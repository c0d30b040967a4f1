"""The relaxation as one smooth nonconvex NLP in CasADi (Opti stack), solved by IPOPT: the SCA's cross-check.

Same decisions and constraints as the SCA (docs/oracle.md), but no convex bounds: the objective is the
exact energy per bit, M6/M7 on the continuous moves over the bits sum_n share[k, n] r_k[n], and the
rates use M9's LoS probability of the actual elevation (the SCA freezes it). What both freeze: each
UAV's MA offset and the RIS array factor of the fleet's common profile, taken at the warm start.
Demands enter with shortfall slacks under an exact penalty, so an instance whose demands cannot all be
met still solves (least shortfall first, then energy per bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sagin_bench.system import SystemModel

from .relaxation import ContinuousPlan, LinkState, RelaxedScore, link_state, relaxed_score

SHORTFALL_PENALTY = 1e3
"""Weight of the shortfall (as a fraction of the total demand) against energy per bit in uJ/bit."""
_EPS = 1e-9
"""Smoothing of |.|^3 and sqrt at zero, in squared scaled units."""


@dataclass(frozen=True)
class NlpResult:
    """IPOPT's answer as a continuous plan, its exact relaxed score and IPOPT's own report."""

    plan: ContinuousPlan
    score: RelaxedScore
    status: str
    """IPOPT's return status (``Solve_Succeeded``, ``Maximum_Iterations_Exceeded``, ...)."""
    iterations: int
    objective: float
    """IPOPT's objective: energy per bit in uJ/bit plus the shortfall penalty."""
    links: LinkState
    """``link_state`` of ``plan`` (the one ``score`` was computed with; the caller's rounding and schedule reuse it)."""


def solve_nlp(model: SystemModel, start: ContinuousPlan, target_bits: np.ndarray, max_iterations: int = 300,
              time_limit_s: float = 120.0, tolerance: float = 1e-6, hessian: str = "exact",
              options: dict[str, str | float] | None = None) -> NlpResult:
    """Solve the relaxation's NLP from ``start`` so that GT k receives ``target_bits[k]`` where possible.

    ``hessian``: IPOPT's ``exact`` Hessian or ``limited-memory`` (L-BFGS: an iteration about a third of an exact
    one's on ``dense_gts``); ``options``: more IPOPT options (e.g. ``solvers.oracle.WARM_START``).
    """
    sc = model.scenario
    g, fleet, rotor = sc.grid, sc.uavs, model.rotor
    n, j, k = start.slot_s.shape[0], sc.num_uavs, sc.num_gts
    ell = 0.5 * max(g.nx - 1, g.ny - 1) * g.cell_m
    origin = np.array([0.5 * (g.nx - 1) * g.cell_m, 0.5 * (g.ny - 1) * g.cell_m, 0.0])
    links = link_state(model, start.positions_m[1:])

    opti = ca.Opti()
    pos = [opti.variable(n, j) for _ in range(3)]
    t, tau = opti.variable(n), opti.variable(k, n)
    climb, short = opti.variable(n, j), opti.variable(k)
    first = (start.positions_m[0] - origin) / ell
    moves = [p - ca.vertcat(ca.DM(first[None, :, a]), p[:-1, :]) for a, p in enumerate(pos)]
    tt = ca.repmat(t, 1, j)
    lo = (np.array([0.0, 0.0, g.level_min * g.level_m]) - origin) / ell
    hi = (np.array([(g.nx - 1) * g.cell_m, (g.ny - 1) * g.cell_m, g.level_max * g.level_m]) - origin) / ell
    step = g.cell_m / ell
    opti.subject_to(opti.bounded(fleet.slot_min_s, t, fleet.slot_max_s))
    for a in range(3):
        opti.subject_to(opti.bounded(lo[a], ca.vec(pos[a]), hi[a]))
    for sx in (1, -1):
        for sy in (1, -1):
            opti.subject_to(ca.vec(sx * moves[0] + sy * moves[1]) <= step)                  # one cell (L1)
    h2 = moves[0] ** 2 + moves[1] ** 2                                                   # scaled |dq|^2
    opti.subject_to(ca.vec(h2 - (fleet.vmax_h_mps * tt / ell) ** 2) <= 0)               # C3
    opti.subject_to(ca.vec(moves[2] - climb) <= 0)
    opti.subject_to(ca.vec(-moves[2] - climb) <= 0)
    opti.subject_to(ca.vec(climb) <= g.level_m / ell)                                     # one level
    opti.subject_to(ca.vec(climb - fleet.vmax_v_mps * tt / ell) <= 0)                     # C4
    opti.subject_to(ca.vec(tau) >= 0)
    opti.subject_to(ca.vec(ca.sum1(tau).T - t) <= 0)
    opti.subject_to(ca.vec(climb) >= 0)
    opti.subject_to(short >= 0)

    # M6, M7: exact energy of the continuous moves, kJ
    v2 = h2 * ell**2 / tt**2                                                             # V^2, (m/s)^2
    x = v2 / rotor.v0_mps**2
    induced = 1.0 / (ca.sqrt(1.0 + x * x / 4.0) + x / 2.0)                               # no cancellation
    power = (rotor.P0_w * (1.0 + 3.0 * v2 / rotor.U_tip_mps**2)
             + 0.5 * rotor.d0 * rotor.rho_kg_m3 * rotor.s * rotor.G_m2 * (v2 + _EPS) ** 1.5
             + rotor.P1_w * ca.sqrt(induced) + rotor.P2_w_per_mps * climb * ell / tt)
    energy_kj = ca.sum1(ca.sum2(tt * power)) / 1e3

    bits = _bits_mbit(model, links, start, pos, tau, ell, origin)                         # [K] Mbit
    targets = target_bits / 1e6
    opti.subject_to(bits + short >= targets)
    total = float(targets.sum()) or 1.0
    # epigraph scalars keep the Hessian sparse: E / b of the sums directly would couple every variable
    energy_var, bits_var = opti.variable(), opti.variable()
    opti.subject_to(energy_var >= energy_kj)
    opti.subject_to(bits_var <= ca.sum1(bits))
    opti.subject_to(bits_var >= 1e-6 * total)
    objective = energy_var / bits_var * 1e3 + SHORTFALL_PENALTY * ca.sum1(short) / total
    opti.minimize(objective)

    scaled = (start.positions_m[1:] - origin) / ell
    for a in range(3):
        opti.set_initial(pos[a], scaled[..., a])
    opti.set_initial(t, start.slot_s)
    opti.set_initial(tau, start.shares_s)
    opti.set_initial(climb, np.abs(np.diff(start.positions_m[..., 2], axis=0)) / ell)
    score0 = relaxed_score(model, start, links)
    opti.set_initial(short, np.maximum(target_bits - score0.bits, 0.0) / 1e6)
    opti.set_initial(energy_var, score0.energy_j / 1e3)
    opti.set_initial(bits_var, float(score0.bits.sum()) / 1e6)
    opti.solver("ipopt", {"print_time": False}, {"max_iter": max_iterations, "tol": tolerance,
                                                  "hessian_approximation": hessian,
                                                  "max_wall_time": max(time_limit_s, 1.0), "print_level": 0,
                                                  "sb": "yes", **(options or {})})
    try:
        solution = opti.solve()
        value, stats = solution.value, solution.stats()
    except RuntimeError:                    # IPOPT did not converge: keep its last point, report its status
        value, stats = opti.debug.value, opti.stats()
    positions = np.stack([np.asarray(value(p)).reshape(n, j) for p in pos], axis=-1) * ell + origin
    slot = np.clip(np.asarray(value(t)).reshape(n), fleet.slot_min_s, fleet.slot_max_s)
    shares = np.maximum(np.asarray(value(tau)).reshape(k, n), 0.0)
    shares = shares / np.maximum(shares.sum(axis=0) / slot, 1.0)
    plan = ContinuousPlan(np.concatenate([start.positions_m[:1], positions]), slot, shares)
    plan_links = link_state(model, plan.positions_m[1:])
    return NlpResult(plan, relaxed_score(model, plan, plan_links), str(stats.get("return_status", "unknown")),
                     int(stats.get("iter_count", 0)), float(value(objective)), plan_links)


def _bits_mbit(model: SystemModel, links: LinkState, start: ContinuousPlan, pos: list, tau, ell: float,
               origin: np.ndarray):
    """``[K]`` Mbit delivered, sum_n share[k, n] r_k[n] with M9..M15 as CasADi expressions of the positions.

    The MA offsets and array factors are the warm start's (``links``); P_LoS follows the elevation.
    """
    sc = model.scenario
    radio = sc.radio
    gamma = sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    offset = links.antenna_m - start.positions_m[1:, None]                               # [N, K, J, 3]
    cascade = links.cascaded_power * links.ris_distance_m**2                              # |h|^2 v, frozen
    ris = np.asarray(model.ris.position_m)
    gts = model.gt_m.numpy()
    rows = []
    for gt in range(sc.num_gts):
        ant = [pos[a] * ell + ca.DM(origin[a] + offset[:, gt, :, a]) for a in range(3)]   # [N, J] metres
        rho2 = (ant[0] - gts[gt, 0]) ** 2 + (ant[1] - gts[gt, 1]) ** 2
        d2 = rho2 + ant[2] ** 2
        theta = ca.atan2(ant[2], ca.sqrt(rho2 + _EPS)) * (180.0 / math.pi)              # M9, degrees
        p_los = 1.0 / (1.0 + radio.los_a * ca.exp(-radio.los_b * (theta - radio.los_a)))
        v = (ant[0] - ris[0]) ** 2 + (ant[1] - ris[1]) ** 2 + (ant[2] - ris[2]) ** 2
        gain = ca.sum2(p_los * radio.xi / d2 + (1.0 - p_los) * ca.DM(cascade[:, gt, :]) / v)   # M10, M13, M14
        rate = radio.bandwidth_hz * ca.log1p(gamma * gain) / math.log(2.0) / 1e6              # M15, Mbit/s
        rows.append(ca.dot(tau[gt, :].T, rate))
    return ca.vertcat(*rows)
