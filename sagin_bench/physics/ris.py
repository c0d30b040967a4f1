"""The reconfigurable intelligent surface: M11 array response, M12 applied phases, M13 cascaded amplitude.

The RIS is a uniform planar array in the horizontal plane with its reference element (m = 0)
at ``r``: M_r elements along x spaced d_r, M_c along y spaced d_c, element m = m_r * M_c + m_c
sits at r + (m_r d_r, m_c d_c, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .geometry import norm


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
    """M11 channel between points and the RIS elements, kept as a scale and a linear phase.

    The far-field response of a uniform planar array is linear in the element indices:
    g[m] = scale * exp(i (m_r step_x + m_c step_y)) for m = m_r * M_c + m_c, with
    step = (-k d_r u_x, -k d_c u_y). It factors into a row and a column response (``factors``).
    """

    scale: torch.Tensor
    """``[...]`` real amplitude sqrt(xi) / ||p - r||."""
    step_rad: torch.Tensor
    """``[..., 2]`` phase advance per element along x (rows) and along y (columns), radians."""
    rows: int
    """M_r."""
    cols: int
    """M_c."""

    def factors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Row ``[..., M_r]`` and column ``[..., M_c]`` unit responses; g = scale * (row kron col)."""
        return _linear_factors(self.step_rad, self.rows, self.cols)

    def dense(self) -> torch.Tensor:
        """The full channel vector ``[..., M]``."""
        return _kron(*self.factors()) * self.scale.unsqueeze(-1)

    def select(self, index: torch.Tensor) -> ArrayLink:
        """The links of the points ``index`` (integer tensor into the leading axis)."""
        return ArrayLink(self.scale[index], self.step_rad[index], self.rows, self.cols)


def _linear_factors(step_rad: torch.Tensor, rows: int, cols: int) -> tuple[torch.Tensor, torch.Tensor]:
    """exp(i m_r step_x) ``[..., M_r]`` and exp(i m_c step_y) ``[..., M_c]``."""
    m_r = torch.arange(rows, dtype=step_rad.dtype, device=step_rad.device)
    m_c = torch.arange(cols, dtype=step_rad.dtype, device=step_rad.device)
    return (torch.polar(torch.ones_like(m_r), step_rad[..., :1] * m_r),
            torch.polar(torch.ones_like(m_c), step_rad[..., 1:] * m_c))


def _kron(row: torch.Tensor, col: torch.Tensor) -> torch.Tensor:
    """``[..., M_r]`` and ``[..., M_c]`` -> ``[..., M]`` with element m = m_r * M_c + m_c."""
    return (row.unsqueeze(-1) * col.unsqueeze(-2)).flatten(-2)


def _unit_from_ris(points_m: torch.Tensor, ris: RisGeometry,
                   position_m: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Distances ``[...]`` and unit vectors ``[..., 3]`` from the reference element r (``ris.position_m``, or
    ``position_m`` broadcast against the points) to the points."""
    r = torch.tensor(ris.position_m, dtype=points_m.dtype, device=points_m.device) if position_m is None else position_m
    d = points_m - r
    dist = norm(d)
    return dist, d / dist.unsqueeze(-1)


def _element_steps(u: torch.Tensor, ris: RisGeometry, wavelength_m: float) -> torch.Tensor:
    """``[..., 2]`` k d_r u_x and k d_c u_y for unit vectors ``u [..., 3]``."""
    k = 2.0 * math.pi / wavelength_m
    return torch.stack([k * ris.row_spacing_m * u[..., 0], k * ris.col_spacing_m * u[..., 1]], dim=-1)


def ris_link(points_m: torch.Tensor, ris: RisGeometry, wavelength_m: float, xi: float,
             position_m: torch.Tensor | None = None) -> ArrayLink:
    """M11: LoS channel between points and the RIS, g(p) = sqrt(xi) / ||p - r|| * s(p), with

    s(p)[m] = exp(-i (2 pi / lambda) (m_r d_r u_x + m_c d_c u_y)),  u = (p - r) / ||p - r||.

    Used for both hops: g_ur,j = ris_link(a_j), g_rg,k = ris_link(w_k). No exponential is evaluated
    here; ``ArrayLink.factors`` and ``dense`` expand the phase when a dense reflection needs it.

    Args:
        points_m: ``[..., 3]`` points (UAV antennas or GTs), metres.
        ris: RIS geometry.
        wavelength_m: carrier wavelength lambda, metres.
        xi: channel power gain at the 1 m reference distance (linear).
        position_m: ``[..., 3]`` reference elements r to use instead of ``ris.position_m`` (each point's cell's
            RIS, M25), broadcast against ``points_m``; the element grid stays ``ris``'s.

    Returns:
        The channel ``[...]``.
    """
    dist, u = _unit_from_ris(points_m, ris, position_m)
    return ArrayLink(math.sqrt(xi) / dist, -_element_steps(u, ris, wavelength_m), ris.rows, ris.cols)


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
    m_r = torch.arange(ris.rows, dtype=slopes_rad.dtype, device=slopes_rad.device)
    m_c = torch.arange(ris.cols, dtype=slopes_rad.dtype, device=slopes_rad.device)
    grid = (slopes_rad[..., :1] * m_r).unsqueeze(-1) + (slopes_rad[..., 1:] * m_c).unsqueeze(-2)
    return wrap_phase_rad(grid.flatten(-2))


def aligned_slopes_rad(g_ur: ArrayLink, g_rg: ArrayLink) -> torch.Tensor:
    """Closed-form co-phasing of a UAV's recommendation toward a GT, as the slopes of a linear profile.

    In the far field (M11) the phase of g_rg[m] g_ur[m] is linear in the element indices with steps
    step_ur + step_rg, so omega[m] = -arg(g_rg[m] g_ur[m]) is the linear profile with slopes
    -(step_ur + step_rg) = k (d_r (u_x + w_x), d_c (u_y + w_y)), u and w the unit vectors from the RIS to
    the antenna and to the GT. With J = 1 it makes every term of M13 real and positive, so
    |h| = a_RIS * sum_m |g_rg[m]| |g_ur[m]|, the largest possible.

    Args:
        g_ur: ``[...]`` the UAV's channel to the RIS.
        g_rg: ``[...]`` the RIS's channel to the GT it aligns to.

    Returns:
        ``[..., 2]`` slopes (sigma_r, sigma_c), radians per element.
    """
    return -(g_ur.step_rad + g_rg.step_rad)


@dataclass(frozen=True)
class Reflection:
    """M12: the reflection theta_bar = (1/J) sum_j exp(i omega_j) that the RIS applies, in one of two forms.

    ``dense``: theta_bar itself, ``[..., M]``, from arbitrary phases. ``slopes_rad``: every UAV's
    recommendation is a linear profile omega_j[m] = m_r sigma_r,j + m_c sigma_c,j (``linear_phases_rad``),
    ``[..., J, 2]``; theta_bar is the mean of their exponentials. Both are the same M12; the second never
    forms M-vectors. With cells (M27) each cell's RIS averages only its voters' recommendations: ``weights``
    ``[..., C, J]`` (1 / |S_c| for the members of S_c, 0 for the others) and theta_bar is ``[..., C, M]``, the
    slopes ``[..., C, J, 2]``; without weights the plain mean over all J is taken.
    """

    dense: torch.Tensor | None = None
    slopes_rad: torch.Tensor | None = None
    weights: torch.Tensor | None = None
    """``[..., C, J]`` per-cell averaging weights of the slope form, or None for the plain mean."""

    @classmethod
    def from_phases(cls, phases_rad: torch.Tensor, weights: torch.Tensor | None = None) -> Reflection:
        """M12 from ``[..., J, M]`` recommended phases (radians); with ``weights [..., C, J]`` per cell (M27)."""
        if weights is None:
            return cls(dense=torch.complex(torch.cos(phases_rad).mean(dim=-2), torch.sin(phases_rad).mean(dim=-2)))
        w = weights.to(phases_rad.dtype)
        return cls(dense=torch.complex(torch.matmul(w, torch.cos(phases_rad)), torch.matmul(w, torch.sin(phases_rad))))

    @classmethod
    def from_slopes(cls, slopes_rad: torch.Tensor, weights: torch.Tensor | None = None) -> Reflection:
        """M12 from ``[..., J, 2]`` linear-profile slopes (radians per element along x and y); with
        ``weights [..., C, J]`` per cell (M27)."""
        if weights is None:
            return cls(slopes_rad=slopes_rad)
        return cls(slopes_rad=slopes_rad.unsqueeze(-3).expand(*weights.shape, 2), weights=weights.to(slopes_rad.dtype))

    def to_dense(self, ris: RisGeometry) -> torch.Tensor:
        """theta_bar as ``[..., M]`` (``[..., C, M]`` per cell)."""
        if self.dense is not None:
            return self.dense
        assert self.slopes_rad is not None
        profiles = _kron(*_linear_factors(self.slopes_rad, ris.rows, ris.cols))
        if self.weights is None:
            return profiles.mean(dim=-2)
        return (profiles * self.weights.unsqueeze(-1)).sum(dim=-2)


def dirichlet_ratio(phase_rad: torch.Tensor, count: int) -> torch.Tensor:
    """The real part of a geometric series of unit phasors once its phase is taken out:

    sum_{m=0}^{count-1} exp(i m phi) = exp(i (count - 1) phi / 2) * D(phi),
    D(phi) = sin(count phi / 2) / sin(phi / 2) = count * sinc(count x) / sinc(x),  x = phi / (2 pi),

    with numpy's normalised sinc, so D(0) = count needs no special case.

    Args:
        phase_rad: ``[...]`` phase step phi, radians.
        count: number of terms.

    Returns:
        ``[...]`` D(phi), real (it changes sign).
    """
    x = phase_rad * (0.5 / math.pi)
    return count * torch.sinc(count * x) / torch.sinc(x)


def cascaded_amplitude(g_rg: ArrayLink, reflection: Reflection, g_ur: ArrayLink, amplitude: float) -> torch.Tensor:
    """M13: cascaded UAV-RIS-GT amplitude h_j = a_RIS * sum_m g_rg[m] theta_bar[m] g_ur,j[m].

    Its power gain is |h_j|^2. For a dense theta_bar the sum is the bilinear form
    scale_j * row_j^T X col_j, X = (g_rg * theta_bar) as an M_r x M_c matrix: one matrix product for
    all UAVs. When theta_bar is a mean of linear profiles every term is a plane wave across the array,
    so the sum over M elements is, for each pair (UAV j, recommending UAV i), a product of two geometric
    series over M_r and M_c, each in closed form (``dirichlet_ratio``): J^2 real terms, no M-vectors, and
    the series' phases factor into a part of each UAV, so no exponential is taken per pair.

    Args:
        g_rg: ``[...]`` RIS-GT channel of the GT considered (M11).
        reflection: the applied reflection (M12).
        g_ur: ``[..., J]`` UAV-RIS channels (M11).
        amplitude: reflection amplitude a_RIS in [0, 1].

    Returns:
        ``[..., J]`` complex amplitudes.
    """
    scale = (amplitude * g_rg.scale).unsqueeze(-1) * g_ur.scale
    if reflection.dense is not None:
        row, col = g_ur.factors()
        x = (_kron(*g_rg.factors()) * reflection.dense).unflatten(-1, (g_ur.rows, g_ur.cols))
        return scale * (row * torch.matmul(x, col.transpose(-1, -2)).transpose(-1, -2)).sum(dim=-1)
    assert reflection.slopes_rad is not None
    # phase step of the pair (UAV j, recommending UAV i) along each axis: sigma_i + step_ur,j + step_rg
    rec, own = reflection.slopes_rad, g_ur.step_rad + g_rg.step_rad.unsqueeze(-2)       # [..., J, 2] each
    ratio = (dirichlet_ratio(rec[..., 0].unsqueeze(-2) + own[..., 0].unsqueeze(-1), g_ur.rows)
             * dirichlet_ratio(rec[..., 1].unsqueeze(-2) + own[..., 1].unsqueeze(-1), g_ur.cols))  # [..., J, J_rec]
    # the series' phase (count - 1) phi / 2 splits into a part of i and a part of j: no per-pair exponential
    half_counts = torch.tensor([(g_ur.rows - 1) / 2, (g_ur.cols - 1) / 2], dtype=rec.dtype, device=rec.device)
    rec_angle, own_angle = (rec * half_counts).sum(-1), (own * half_counts).sum(-1)       # [..., J]
    rec_cos, rec_sin = torch.cos(rec_angle), torch.sin(rec_angle)
    if reflection.weights is not None:                  # M27: the cell's mean over its voters only
        rec_cos, rec_sin = rec_cos * reflection.weights, rec_sin * reflection.weights
    real = torch.matmul(ratio, rec_cos.unsqueeze(-1)).squeeze(-1)
    imag = torch.matmul(ratio, rec_sin.unsqueeze(-1)).squeeze(-1)
    real, imag = (real * torch.cos(own_angle) - imag * torch.sin(own_angle),
                  real * torch.sin(own_angle) + imag * torch.cos(own_angle))
    if reflection.weights is None:
        scale = scale / rec.shape[-2]
    return scale * torch.complex(real, imag)
