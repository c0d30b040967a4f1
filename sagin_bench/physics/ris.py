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
        return _kron(self.row, self.col) * self.scale.unsqueeze(-1)

    def select(self, index: torch.Tensor) -> ArrayLink:
        """The links of the points ``index`` (integer tensor into the leading axis)."""
        return ArrayLink(self.scale[index], self.row[index], self.col[index])


def _kron(row: torch.Tensor, col: torch.Tensor) -> torch.Tensor:
    """``[..., M_r]`` and ``[..., M_c]`` -> ``[..., M]`` with element m = m_r * M_c + m_c."""
    return (row.unsqueeze(-1) * col.unsqueeze(-2)).flatten(-2)


def _unit_from_ris(points_m: torch.Tensor, ris: RisGeometry) -> tuple[torch.Tensor, torch.Tensor]:
    """Distances ``[...]`` and unit vectors ``[..., 3]`` from the reference element r to the points."""
    r = torch.tensor(ris.position_m, dtype=points_m.dtype, device=points_m.device)
    d = points_m - r
    dist = torch.linalg.vector_norm(d, dim=-1)
    return dist, d / dist.unsqueeze(-1)


def _element_index(ris: RisGeometry, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Row indices 0..M_r-1 and column indices 0..M_c-1 as floating tensors on ``like``'s device."""
    return (torch.arange(ris.rows, dtype=like.dtype, device=like.device),
            torch.arange(ris.cols, dtype=like.dtype, device=like.device))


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
    dist, u = _unit_from_ris(points_m, ris)
    k = 2.0 * math.pi / wavelength_m
    m_r, m_c = _element_index(ris, points_m)
    row = torch.polar(torch.ones_like(m_r), -k * ris.row_spacing_m * u[..., :1] * m_r)
    col = torch.polar(torch.ones_like(m_c), -k * ris.col_spacing_m * u[..., 1:2] * m_c)
    return ArrayLink(math.sqrt(xi) / dist, row, col)


def wrap_phase_rad(phase_rad: torch.Tensor) -> torch.Tensor:
    """Wrap phases into [-pi, pi) (the range C7 requires), exactly, including the edge at +pi."""
    wrapped = torch.remainder(phase_rad + math.pi, 2.0 * math.pi) - math.pi
    return torch.where(wrapped >= math.pi, wrapped - 2.0 * math.pi, wrapped)


def linear_phases_rad(slopes_rad: torch.Tensor, ris: RisGeometry) -> torch.Tensor:
    """A linear phase profile across the array, omega[m] = m_r sigma_r + m_c sigma_c, wrapped into [-pi, pi).

    Args:
        slopes_rad: ``[..., 2]`` phase step per element along x (sigma_r) and along y (sigma_c), radians.
        ris: RIS geometry.

    Returns:
        ``[..., M]`` phases, radians, in [-pi, pi).
    """
    m_r, m_c = _element_index(ris, slopes_rad)
    grid = (slopes_rad[..., :1] * m_r).unsqueeze(-1) + (slopes_rad[..., 1:] * m_c).unsqueeze(-2)
    return wrap_phase_rad(grid.flatten(-2))


def aligned_slopes_rad(antenna_m: torch.Tensor, gt_m: torch.Tensor, ris: RisGeometry,
                       wavelength_m: float) -> torch.Tensor:
    """Closed-form co-phasing of one UAV's recommendation toward one GT, as the slopes of a linear profile.

    In the far field (M11) the phase of g_rg[m] g_ur[m] is -k (m_r d_r (u_x + w_x) + m_c d_c (u_y + w_y)),
    u and w the unit vectors from the RIS to the antenna and to the GT, k = 2 pi / lambda. The
    recommendation omega[m] = -arg(g_rg[m] g_ur[m]) is therefore linear, with slopes
    sigma_r = k d_r (u_x + w_x) and sigma_c = k d_c (u_y + w_y); with J = 1 it makes every term of M13 real
    and positive, so |h| = a_RIS * sum_m |g_rg[m]| |g_ur[m]|, the largest possible.

    Args:
        antenna_m: ``[..., 3]`` UAV antenna positions, metres.
        gt_m: ``[..., 3]`` positions of the GTs they align to, metres.
        ris: RIS geometry.
        wavelength_m: wavelength lambda, metres.

    Returns:
        ``[..., 2]`` slopes (sigma_r, sigma_c), radians per element.
    """
    _, u = _unit_from_ris(antenna_m, ris)
    _, w = _unit_from_ris(gt_m, ris)
    k = 2.0 * math.pi / wavelength_m
    return torch.stack([k * ris.row_spacing_m * (u[..., 0] + w[..., 0]),
                        k * ris.col_spacing_m * (u[..., 1] + w[..., 1])], dim=-1)


@dataclass(frozen=True)
class Reflection:
    """M12: the reflection theta_bar = (1/J) sum_j exp(i omega_j) that the RIS applies, in one of two forms.

    ``dense``: theta_bar itself, ``[..., M]``, from arbitrary phases. ``kron``: each UAV's linear profile in
    Kronecker form, exp(i omega_j) = row_j kron col_j with ``rows`` ``[..., J, M_r]`` and ``cols``
    ``[..., J, M_c]``; theta_bar is their mean. Both are the same M12; the second never forms M-vectors.
    """

    dense: torch.Tensor | None = None
    rows: torch.Tensor | None = None
    cols: torch.Tensor | None = None

    @classmethod
    def from_phases(cls, phases_rad: torch.Tensor) -> Reflection:
        """M12 from ``[..., J, M]`` recommended phases (radians)."""
        return cls(dense=torch.polar(torch.ones_like(phases_rad), phases_rad).mean(dim=-2))

    @classmethod
    def from_slopes(cls, slopes_rad: torch.Tensor, ris: RisGeometry) -> Reflection:
        """M12 from ``[..., J, 2]`` linear-profile slopes (see ``linear_phases_rad``)."""
        m_r, m_c = _element_index(ris, slopes_rad)
        rows = torch.polar(torch.ones_like(m_r), slopes_rad[..., :1] * m_r)
        cols = torch.polar(torch.ones_like(m_c), slopes_rad[..., 1:] * m_c)
        return cls(rows=rows, cols=cols)

    def to_dense(self) -> torch.Tensor:
        """theta_bar as ``[..., M]``."""
        if self.dense is not None:
            return self.dense
        assert self.rows is not None and self.cols is not None
        return _kron(self.rows, self.cols).mean(dim=-2)


def cascaded_amplitude(g_rg: ArrayLink, reflection: Reflection, g_ur: ArrayLink, amplitude: float) -> torch.Tensor:
    """M13: cascaded UAV-RIS-GT amplitude h_j = a_RIS * sum_m g_rg[m] theta_bar[m] g_ur,j[m].

    Its power gain is |h_j|^2. With g_ur,j = scale_j (row_j kron col_j) the sum is the bilinear form
    scale_j * row_j^T X col_j, X = (g_rg * theta_bar) as an M_r x M_c matrix: one matrix product for all
    UAVs. When theta_bar is itself a mean of Kronecker products (linear profiles), X is a sum of J
    rank-one matrices and the sum factors further into J^2 products of M_r- and M_c-sums.

    Args:
        g_rg: ``[...]`` RIS-GT channel of the GT considered (M11).
        reflection: the applied reflection (M12), dense ``[..., M]`` or Kronecker ``[..., J, ...]``.
        g_ur: ``[..., J]`` UAV-RIS channels (M11).
        amplitude: reflection amplitude a_RIS in [0, 1].

    Returns:
        ``[..., J]`` complex amplitudes.
    """
    if reflection.dense is not None:
        x = (_kron(g_rg.row, g_rg.col) * reflection.dense).unflatten(-1, (g_ur.row.shape[-1], g_ur.col.shape[-1]))
        bilinear = (g_ur.row * torch.matmul(x, g_ur.col.transpose(-1, -2)).transpose(-1, -2)).sum(dim=-1)
        return (amplitude * g_rg.scale).unsqueeze(-1) * g_ur.scale * bilinear
    assert reflection.rows is not None and reflection.cols is not None
    rows = torch.matmul(g_ur.row * g_rg.row.unsqueeze(-2), reflection.rows.transpose(-1, -2))   # [..., J, J]
    cols = torch.matmul(g_ur.col * g_rg.col.unsqueeze(-2), reflection.cols.transpose(-1, -2))   # [..., J, J]
    scale = amplitude * g_rg.scale / reflection.rows.shape[-2]
    return scale.unsqueeze(-1) * g_ur.scale * (rows * cols).sum(dim=-1)
