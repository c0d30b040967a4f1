"""The reconfigurable intelligent surface: M11 array response, M12 applied phases, M13 cascaded amplitude.

The RIS is a uniform planar array in the horizontal plane with its reference element (m = 0)
at ``r``: M_r elements along x spaced d_r, M_c along y spaced d_c, element m = m_r * M_c + m_c
sits at r + (m_r d_r, m_c d_c, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class RisGeometry:
    """Where the RIS is and how its elements are laid out (SI)."""

    position_m: tuple[float, float, float]
    """Reference element r = (x_R, y_R, z_R), metres."""
    rows: int
    """M_r, elements along x."""
    cols: int
    """M_c, elements along y."""
    row_spacing_m: float
    """d_r, spacing along x, metres."""
    col_spacing_m: float
    """d_c, spacing along y, metres."""

    @property
    def elements(self) -> int:
        """M = M_r * M_c."""
        return self.rows * self.cols


@dataclass(frozen=True)
class ArrayLink:
    """M11 channel between points and the RIS elements, kept in its Kronecker form.

    g[m] = scale * row[m_r] * col[m_c] for m = m_r * M_c + m_c, i.e. g = scale * (row kron col): the
    far-field response of a uniform planar array factors into a row and a column response.
    """

    scale: torch.Tensor
    """``[...]`` real amplitude sqrt(xi) / ||p - r||."""
    row: torch.Tensor
    """``[..., M_r]`` complex row response exp(-i k m_r d_r u_x)."""
    col: torch.Tensor
    """``[..., M_c]`` complex column response exp(-i k m_c d_c u_y)."""

    def dense(self) -> torch.Tensor:
        """The full channel vector ``[..., M]``."""
        return (self.row.unsqueeze(-1) * self.col.unsqueeze(-2)).flatten(-2) * self.scale.unsqueeze(-1)


def ris_link(points_m: torch.Tensor, ris: RisGeometry, wavelength_m: float, xi: float) -> ArrayLink:
    """M11: LoS channel between points and the RIS, g(p) = sqrt(xi) / ||p - r|| * s(p), with

    s(p)[m] = exp(-i (2 pi / lambda) (m_r d_r u_x + m_c d_c u_y)),  u = (p - r) / ||p - r||.

    Used for both hops: g_ur,j = ris_link(a_j), g_rg,k = ris_link(w_k). Only M_r + M_c exponentials
    are evaluated per point; ``ArrayLink.dense`` expands to all M elements.

    Args:
        points_m: ``[..., 3]`` points (UAV antennas or GTs), metres.
        ris: RIS geometry.
        wavelength_m: carrier wavelength lambda, metres.
        xi: channel power gain at the 1 m reference distance (linear).

    Returns:
        The channel ``[...]`` in Kronecker form.
    """
    r = torch.tensor(ris.position_m, dtype=points_m.dtype, device=points_m.device)
    d = points_m - r
    dist = torch.linalg.vector_norm(d, dim=-1)
    u = d / dist.unsqueeze(-1)
    k = 2.0 * math.pi / wavelength_m
    m_r = torch.arange(ris.rows, dtype=points_m.dtype, device=points_m.device)
    m_c = torch.arange(ris.cols, dtype=points_m.dtype, device=points_m.device)
    row = torch.polar(torch.ones_like(m_r), -k * ris.row_spacing_m * u[..., :1] * m_r)
    col = torch.polar(torch.ones_like(m_c), -k * ris.col_spacing_m * u[..., 1:2] * m_c)
    return ArrayLink(math.sqrt(xi) / dist, row, col)


def applied_reflection(phases_rad: torch.Tensor) -> torch.Tensor:
    """M12: the reflection the RIS applies, the average of the UAVs' unit-modulus recommendations.

    theta_bar[m] = (1/J) sum_j exp(i omega_j[m]); its entries may have modulus below 1.

    Args:
        phases_rad: ``[..., J, M]`` recommended phases omega_j, radians.

    Returns:
        ``[..., M]`` complex reflection coefficients.
    """
    return torch.polar(torch.ones_like(phases_rad), phases_rad).mean(dim=-2)


def cascaded_amplitude(g_rg: torch.Tensor, theta_bar: torch.Tensor, g_ur: ArrayLink,
                       amplitude: float) -> torch.Tensor:
    """M13: cascaded UAV-RIS-GT amplitude h_j = a_RIS * sum_m g_rg[m] theta_bar[m] g_ur,j[m].

    Its power gain is |h_j|^2. With g_ur,j = scale_j (row_j kron col_j) the sum is the bilinear form
    scale_j * row_j^T X col_j with X = (g_rg * theta_bar) as an M_r x M_c matrix: one matrix product
    for all UAVs instead of J dense M-vectors.

    Args:
        g_rg: ``[..., M]`` RIS-GT channel of the GT considered (dense).
        theta_bar: ``[..., M]`` applied reflection (M12).
        g_ur: ``[..., J]`` UAV-RIS channels (M11, Kronecker form).
        amplitude: reflection amplitude a_RIS in [0, 1].

    Returns:
        ``[..., J]`` complex amplitudes.
    """
    rows, cols = g_ur.row.shape[-1], g_ur.col.shape[-1]
    x = (g_rg * theta_bar).unflatten(-1, (rows, cols))                    # [..., M_r, M_c]
    x_col = torch.matmul(x, g_ur.col.transpose(-1, -2))                    # [..., M_r, J]
    return amplitude * g_ur.scale * (g_ur.row * x_col.transpose(-1, -2)).sum(dim=-1)


def wrap_phase_rad(phase_rad: torch.Tensor) -> torch.Tensor:
    """Wrap phases into [-pi, pi) (the range C7 requires), exactly, including the edge at +pi."""
    wrapped = torch.remainder(phase_rad + math.pi, 2.0 * math.pi) - math.pi
    return torch.where(wrapped >= math.pi, wrapped - 2.0 * math.pi, wrapped)


def aligned_phases_rad(g_ur: ArrayLink, g_rg: torch.Tensor) -> torch.Tensor:
    """Closed-form alignment of one UAV's recommendation toward one GT (the co-phasing optimum of M13).

    omega[m] = -arg(g_rg[m] g_ur[m]), wrapped into [-pi, pi); with J = 1 it makes every term of M13
    real and positive, so |h| = a_RIS * sum_m |g_rg[m]| |g_ur[m]|.

    Args:
        g_ur: ``[...]`` UAV-RIS channel of the UAV (M11).
        g_rg: ``[..., M]`` RIS-GT channel of the GT it serves (dense).

    Returns:
        ``[..., M]`` phases in radians, in [-pi, pi).
    """
    return wrap_phase_rad(-torch.angle(g_rg * g_ur.dense()))
