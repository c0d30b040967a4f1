"""Pieces every heuristic (and the oracle's rounding) uses, written once on top of the shared physics.

- ``fleet_common_slopes``: closed-form RIS co-phasing for the fleet's common recommendation.
- ``best_ma``: the MA position of each UAV, by enumerating the Q positions.
- ``best_level``: the altitude that maximises the expected direct-link gain (M9, M10).
- ``cruise_speed_mps``: the speed of least propulsion power (M6), the maximum-endurance speed.
"""

from __future__ import annotations

import torch

from sagin_bench.physics.blockage import direct_link_geometry, elevation_deg, los_probability
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.physics.link import direct_gain
from sagin_bench.physics.ris import Reflection, aligned_slopes_rad, wrap_phase_rad
from sagin_bench.system import SystemModel, UavLinks


def fleet_common_slopes(model: SystemModel, fleet: UavLinks, served: torch.Tensor) -> torch.Tensor:
    """Closed-form co-phasing for the fleet's common recommendation toward the served GT.

    If every UAV recommends the same phases, the applied reflection (M12) has unit modulus; the profile
    chosen is the one co-phased (``aligned_slopes_rad``) for the UAV whose cascaded link counts most in
    M14, the largest p_j |h_j|^2 when aligned, i.e. the largest p_j / d_ur,j^2.

    Args:
        model: the instance.
        fleet: ``[..., J]`` antennas and UAV-RIS links.
        served: ``[...]`` served GT.

    Returns:
        ``[..., J, 2]`` slopes in [-pi, pi), the same for every UAV.
    """
    g_rg = model.g_rg.select(served.unsqueeze(-1))
    own = aligned_slopes_rad(fleet.g_ur, g_rg)                                        # [..., J, 2]
    link = model.served_link(fleet, Reflection.from_slopes(own), served)
    weight = (1.0 - link.p_los) * fleet.g_ur.scale.square()
    best = weight.argmax(dim=-1, keepdim=True)                                         # [..., 1]
    chosen = own.gather(-2, best.unsqueeze(-1).expand(*best.shape, 2))                # [..., 1, 2]
    # element indices are integers, so slopes modulo 2 pi give the same profile: wrap into [-pi, pi)
    return wrap_phase_rad(chosen).expand_as(own).clone()


def best_ma(model: SystemModel, centres_m: torch.Tensor, served: torch.Tensor) -> torch.Tensor:
    """Per UAV, the MA position (of the Q) that maximises its own expected gain to the served GT.

    The gain is the UAV's term of M14 with its recommendation co-phased to the GT:
    P_LoS xi / d^2 + (1 - P_LoS) (a_RIS M |g_ur| |g_rg|)^2.

    Args:
        model: the instance.
        centres_m: ``[..., J, 3]`` UAV centres at the end of the slot.
        served: ``[...]`` served GT.

    Returns:
        ``[..., J]`` MA indices.
    """
    q = model.ma_offsets_m.shape[0]
    batch = centres_m.shape[:-1]                                                      # (..., J)
    ma = torch.arange(q).view(q, *([1] * len(batch))).expand(q, *batch)
    fleet = model.uav_links(centres_m.unsqueeze(0).expand(q, *centres_m.shape), ma)
    served_q = served.unsqueeze(0).expand(q, *served.shape)
    sc = model.scenario
    # only M9's geometry and the channels' moduli enter: no reflection and no cascade (M13) per offset
    p_los, distance = direct_link_geometry(fleet.antenna_m, model.gt_m[served_q].unsqueeze(-2), sc.radio.los_a,
                                           sc.radio.los_b)
    coherent = (sc.ris.amplitude * sc.num_ris_elements * fleet.g_ur.scale
                * model.g_rg.scale[served_q].unsqueeze(-1)).square()
    gain = direct_gain(p_los, distance, sc.radio.xi) + (1.0 - p_los) * coherent
    return gain.argmax(dim=0)


def best_level(model: SystemModel, horizontal_m: torch.Tensor) -> torch.Tensor:
    """The level maximising the expected direct gain P_LoS(theta) xi / d^2 at each horizontal distance (M9, M10).

    Args:
        model: the instance.
        horizontal_m: ``[...]`` horizontal distance to the GT, metres.

    Returns:
        ``[...]`` integer levels in [h_min, h_max].
    """
    g, radio = model.scenario.grid, model.scenario.radio
    levels = torch.arange(g.level_min, g.level_max + 1, dtype=model.dtype)
    height = levels * g.level_m                                                       # [L]
    rho = horizontal_m.unsqueeze(-1).to(model.dtype)
    p_los = los_probability(elevation_deg(height, rho), radio.los_a, radio.los_b)
    gain = direct_gain(p_los, torch.sqrt(height * height + rho * rho), radio.xi)
    return (gain.argmax(dim=-1) + g.level_min).long()


def cruise_speed_mps(model: SystemModel) -> float:
    """The horizontal speed in [0, V_max^h] of least propulsion power P(V, 0) (M6), to 0.01 m/s."""
    vmax = model.scenario.uavs.vmax_h_mps
    speeds = torch.linspace(0.0, vmax, int(vmax * 100) + 1, dtype=torch.float64)
    power = propulsion_power_w(speeds, torch.zeros_like(speeds), model.rotor)
    return float(speeds[power.argmin()])
