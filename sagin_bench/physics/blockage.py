"""M9: probabilistic blockage of the direct UAV-GT link (Al-Hourani, Kandeepan and Lardner 2014)."""

from __future__ import annotations

import math

import torch

from .geometry import norm


def elevation_deg(height_m: torch.Tensor, horizontal_m: torch.Tensor) -> torch.Tensor:
    """M9: elevation angle of a UAV seen from a GT, in DEGREES.

    theta = atan2(H, rho) * 180 / pi, rho the horizontal distance between antenna and GT.

    Args:
        height_m: ``[...]`` antenna height H above the (flat) ground, metres.
        horizontal_m: ``[...]`` horizontal distance rho, metres.

    Returns:
        ``[...]`` elevation in degrees, in [0, 90] for H >= 0.
    """
    return torch.atan2(height_m, horizontal_m) * (180.0 / math.pi)


def los_probability(elevation_deg_: torch.Tensor, a: float, b: float) -> torch.Tensor:
    """M9: probability that the direct link is line-of-sight, P_LoS = 1 / (1 + a exp(-b (theta - a))).

    The blockage probability is p = 1 - P_LoS. The constants a, b are fitted to theta in degrees
    (suburban 4.88 / 0.43, urban 9.61 / 0.16, high-rise urban 27.23 / 0.08).

    Args:
        elevation_deg_: ``[...]`` elevation theta, degrees.
        a, b: environment constants (dimensionless, 1/degree).

    Returns:
        ``[...]`` P_LoS in (0, 1).
    """
    return torch.sigmoid(b * (elevation_deg_ - a) - math.log(a))


def direct_link_geometry(antenna_m: torch.Tensor, gt_m: torch.Tensor, a: float, b: float) -> tuple[torch.Tensor,
                                                                                                  torch.Tensor]:
    """M9 for antennas seen from GTs: (P_LoS, the antenna-GT distance in metres), each ``[...]``.

    Args:
        antenna_m: ``[..., 3]`` antenna positions (their height is above the flat ground).
        gt_m: ``[..., 3]`` GT positions on the ground (broadcast against ``antenna_m``).
        a, b: environment constants of ``los_probability``.
    """
    delta = antenna_m - gt_m
    horizontal = norm(delta[..., :2])
    return los_probability(elevation_deg(antenna_m[..., 2], horizontal), a, b), norm(delta)
