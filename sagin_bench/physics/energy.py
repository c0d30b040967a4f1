"""Rotary-wing propulsion: M6 power (Zeng, Xu and Zhang 2019) and M7 slot energy."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class RotorParams:
    """Rotor constants of M6 (SI units)."""

    P0_w: float
    """Blade profile power in hover, W."""
    P1_w: float
    """Induced power in hover, W."""
    P2_w_per_mps: float
    """Climb/descent power per unit vertical speed, W / (m/s)."""
    U_tip_mps: float
    """Rotor blade tip speed, m/s."""
    v0_mps: float
    """Mean rotor-induced velocity in hover, m/s."""
    d0: float
    """Fuselage drag ratio (dimensionless)."""
    s: float
    """Rotor solidity (dimensionless)."""
    rho_kg_m3: float
    """Air density, kg/m^3."""
    G_m2: float
    """Rotor disc area, m^2."""


def propulsion_power_w(v_h_mps: torch.Tensor, v_v_mps: torch.Tensor, rotor: RotorParams) -> torch.Tensor:
    """M6: propulsion power of a rotary-wing UAV at horizontal speed V and vertical speed W.

    P(V, W) = P0 (1 + 3 V^2 / U_tip^2) + 0.5 d0 rho s G V^3
              + P1 (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2) + P2 W.

    The induced term is evaluated as P1 / sqrt(sqrt(1 + x^2) + x) with x = V^2 / (2 v0^2), which is
    the same quantity (sqrt(1 + x^2) - x = 1 / (sqrt(1 + x^2) + x)) without cancellation at high V.

    Args:
        v_h_mps: ``[...]`` horizontal speed V >= 0, m/s.
        v_v_mps: ``[...]`` vertical speed W >= 0, m/s (M5 takes the absolute value).
        rotor: rotor constants.

    Returns:
        ``[...]`` power in W.
    """
    r = rotor
    v2 = v_h_mps * v_h_mps
    profile = r.P0_w * (1.0 + 3.0 * v2 / (r.U_tip_mps ** 2))
    parasite = 0.5 * r.d0 * r.rho_kg_m3 * r.s * r.G_m2 * v2 * v_h_mps
    x = v2 / (2.0 * r.v0_mps ** 2)
    induced = r.P1_w * torch.rsqrt(torch.sqrt(1.0 + x * x) + x)
    climb = r.P2_w_per_mps * v_v_mps
    return profile + parasite + induced + climb


def slot_energy_j(slot_s: torch.Tensor, power_w: torch.Tensor) -> torch.Tensor:
    """M7: energy a UAV spends in one slot, e_j[n] = t[n] * P(v_h,j[n], v_v,j[n]).

    Args:
        slot_s: slot duration t[n] in seconds, broadcastable to ``power_w``.
        power_w: ``[...]`` propulsion power, W.

    Returns:
        ``[...]`` energy in J.
    """
    return slot_s * power_w
