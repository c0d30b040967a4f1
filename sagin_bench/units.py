"""Unit conversions shared by the scenario layer."""

from __future__ import annotations

import math


def dbm_to_w(dbm: float) -> float:
    """Convert dBm (or dBm/Hz) to W (or W/Hz). Raises ``OverflowError`` beyond float range."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


def free_space_xi(wavelength_m: float) -> float:
    """Free-space channel power gain at 1 m, (lambda / (4 pi))^2 (Friis, isotropic antennas)."""
    return (wavelength_m / (4.0 * math.pi)) ** 2
