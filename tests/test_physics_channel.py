"""M9..M15 against independent figures: hand-computed Al-Hourani values, the aligned closed form,
the exact path-length difference of a distant point."""

import math

import numpy as np
import pytest
import torch

from sagin_bench.physics.blockage import elevation_deg, los_probability
from sagin_bench.physics.link import direct_gain, gt_gain, rate_bps
from sagin_bench.physics.ris import (
    Reflection,
    RisGeometry,
    aligned_slopes_rad,
    cascaded_amplitude,
    linear_phases_rad,
    ris_link,
    wrap_phase_rad,
)

F64 = torch.float64


@pytest.mark.parametrize(("height", "horizontal", "degrees"), [(100.0, 100.0, 45.0), (100.0, 0.0, 90.0),
                                                               (1.0, math.sqrt(3.0), 30.0)])
def test_elevation_is_in_degrees_from_the_horizontal_distance(height: float, horizontal: float, degrees: float) -> None:
    got = elevation_deg(torch.tensor(height, dtype=F64), torch.tensor(horizontal, dtype=F64))
    assert float(got) == pytest.approx(degrees, abs=1e-12)


# P_LoS = 1 / (1 + a exp(-b (theta - a))), evaluated by hand (a = 9.61, b = 0.16 urban; 27.23, 0.08 high-rise)
@pytest.mark.parametrize(("theta", "a", "b", "p_los"), [
    (90.0, 9.61, 0.16, 0.999975), (45.0, 9.61, 0.16, 0.967692), (30.0, 9.61, 0.16, 0.730979),
    (9.61, 9.61, 0.16, 1 / 10.61), (0.0, 9.61, 0.16, 0.0218726),
    (90.0, 27.23, 0.08, 0.847778), (45.0, 27.23, 0.08, 0.132077), (27.23, 27.23, 0.08, 1 / 28.23),
])
def test_al_hourani_values(theta: float, a: float, b: float, p_los: float) -> None:
    assert float(los_probability(torch.tensor(theta, dtype=F64), a, b)) == pytest.approx(p_los, abs=2e-6)


def test_direct_gain_and_rate_by_hand() -> None:
    # 100 m straight up, LoS prob 0.999975, xi = 10^0.3: g = 0.999975 * 1.99526 / 1e4
    p = torch.tensor(0.999975, dtype=F64)
    g = direct_gain(p, torch.tensor(100.0, dtype=F64), 10**0.3)
    assert float(g) == pytest.approx(1.995213e-4, rel=1e-5)
    # SNR = g * 0.5 / (2e6 * 10^-19.9) = 3.9614e9 -> r = 2e6 * log2(1 + SNR) = 63.769 Mbit/s
    r = rate_bps(g, 0.5, 2e6, 10**-19.9)
    assert float(r) == pytest.approx(2e6 * math.log2(1 + 1.995213e-4 * 0.5 / (2e6 * 10**-19.9)), rel=1e-6)
    assert float(r) / 1e6 == pytest.approx(63.77, abs=0.01)


RIS = RisGeometry((3.0, -2.0, 40.0), rows=16, cols=16, row_spacing_m=0.05, col_spacing_m=0.05)


def test_aligned_cascaded_power_equals_closed_form() -> None:
    uav = torch.tensor([[120.0, 80.0, 90.0]], dtype=F64)       # J = 1
    gt = torch.tensor([-60.0, 150.0, 0.0], dtype=F64)
    xi, amp, lam = (0.1 / (4 * math.pi)) ** 2, 0.8, 0.1
    g_ur = ris_link(uav, RIS, lam, xi)
    g_rg = ris_link(gt, RIS, lam, xi)
    slopes = aligned_slopes_rad(g_ur, g_rg)                     # [1, 2]
    r = torch.tensor(RIS.position_m, dtype=F64)
    d_ur, d_rg = float(torch.linalg.norm(uav[0] - r)), float(torch.linalg.norm(gt - r))
    expected = (amp * xi * RIS.elements / (d_ur * d_rg)) ** 2
    for reflection in (Reflection.from_slopes(slopes), Reflection.from_phases(linear_phases_rad(slopes, RIS))):
        h = cascaded_amplitude(g_rg, reflection, g_ur, amp)
        assert float(h.abs().square()) == pytest.approx(expected, rel=1e-10)
    # and other phases do worse: random ones give far less
    rand = torch.rand(1, 256, dtype=F64) * 2 * math.pi - math.pi
    h_rand = cascaded_amplitude(g_rg, Reflection.from_phases(rand), g_ur, amp)
    assert float(h_rand.abs().square()) < 0.2 * expected


def test_aligned_slopes_are_minus_the_phase_of_the_cascaded_product() -> None:
    uav = torch.tensor([40.0, -30.0, 70.0], dtype=F64)
    gt = torch.tensor([10.0, 20.0, 0.0], dtype=F64)
    g = ris_link(uav, RIS, 0.1, 1.0).dense() * ris_link(gt, RIS, 0.1, 1.0).dense()
    phases = linear_phases_rad(aligned_slopes_rad(ris_link(uav, RIS, 0.1, 1.0), ris_link(gt, RIS, 0.1, 1.0)), RIS)
    assert bool(((phases >= -math.pi) & (phases < math.pi)).all())
    residual = torch.angle(g * torch.polar(torch.ones_like(phases), phases))
    assert float(residual.abs().max()) < 1e-9


def test_kronecker_and_dense_reflections_give_the_same_cascade() -> None:
    gen = torch.Generator().manual_seed(7)
    ris = RisGeometry((0.0, 0.0, 30.0), rows=5, cols=3, row_spacing_m=0.05, col_spacing_m=0.05)
    uavs = torch.rand(4, 3, 3, generator=gen, dtype=F64) * 100 + torch.tensor([0.0, 0.0, 40.0], dtype=F64)
    gts = torch.rand(4, 3, generator=gen, dtype=F64) * 100 * torch.tensor([1.0, 1.0, 0.0], dtype=F64)
    slopes = (torch.rand(4, 3, 2, generator=gen, dtype=F64) * 2 - 1) * math.pi
    g_ur, g_rg = ris_link(uavs, ris, 0.1, 2.0), ris_link(gts, ris, 0.1, 2.0)
    kron = cascaded_amplitude(g_rg, Reflection.from_slopes(slopes), g_ur, 0.7)
    dense = cascaded_amplitude(g_rg, Reflection.from_phases(linear_phases_rad(slopes, ris)), g_ur, 0.7)
    assert torch.allclose(kron, dense, rtol=1e-12, atol=0)
    # and the plain sum of M13 over elements
    theta = Reflection.from_slopes(slopes).to_dense(ris)
    plain = 0.7 * (g_rg.dense().unsqueeze(-2) * theta.unsqueeze(-2) * g_ur.dense()).sum(-1)
    assert torch.allclose(kron, plain, rtol=1e-12, atol=0)


def test_steering_phase_matches_exact_path_difference_of_a_distant_point() -> None:
    """Far field: phase of element m relative to m = 0 is k (||p - r_m|| - ||p - r||) for a distant p."""
    lam = 0.1
    k = 2 * math.pi / lam
    m_r, m_c = np.divmod(np.arange(RIS.elements), RIS.cols)     # element m = m_r * M_c + m_c
    offsets = np.stack([m_r * RIS.row_spacing_m, m_c * RIS.col_spacing_m], axis=1)
    r = np.array(RIS.position_m)
    for direction in ([0.3, -0.5, 0.81], [-0.9, 0.1, 0.42], [0.0, 0.0, 1.0]):
        u = np.array(direction) / np.linalg.norm(direction)
        p = r + 1e5 * u                                    # 100 km away: far-field error ~ 2e-4 rad
        link = ris_link(torch.tensor(p), RIS, lam, xi=1.0)
        s = (link.dense() / link.scale).numpy()
        assert float(link.scale) == pytest.approx(1e-5)
        elements = r + np.concatenate([offsets, np.zeros((len(offsets), 1))], axis=1)
        path_diff = np.linalg.norm(p - elements, axis=1) - np.linalg.norm(p - r)
        want = np.angle(np.exp(1j * k * path_diff))
        err = np.angle(s * np.exp(-1j * want))
        assert np.abs(err).max() < 1e-3
        assert np.allclose(np.abs(s), 1.0)


def test_dense_reflection_is_the_mean_and_can_lose_modulus() -> None:
    phases = torch.tensor([[[0.0, 0.0], [0.0, math.pi - 1e-15]]], dtype=F64)  # [1 batch, J = 2, M = 2]
    theta = Reflection.from_phases(phases).dense  # two UAVs: element 0 agrees, element 1 opposes
    assert theta.shape == (1, 2)
    assert abs(complex(theta[0, 0]) - 1.0) < 1e-12
    assert abs(theta[0, 1]) < 1e-12


def test_wrap_phase_lands_in_half_open_interval() -> None:
    x = torch.tensor([-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 0.5, -1e-18, 7.0], dtype=F64)
    w = wrap_phase_rad(x)
    assert bool(((w >= -math.pi) & (w < math.pi)).all())
    assert torch.allclose(torch.polar(torch.ones_like(w), w), torch.polar(torch.ones_like(x), x))


def test_gt_gain_sums_direct_and_blocked_cascaded_over_uavs() -> None:
    p_los = torch.tensor([0.9, 0.5], dtype=F64)
    dist = torch.tensor([100.0, 200.0], dtype=F64)
    h = torch.tensor([1e-4 + 1e-4j, 2e-4j], dtype=torch.complex128)
    xi = 2.0
    want = 0.9 * 2 / 1e4 + 0.1 * 2e-8 + 0.5 * 2 / 4e4 + 0.5 * 4e-8
    assert float(gt_gain(p_los, dist, h, xi)) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("count", [1, 2, 16, 64])
def test_dirichlet_ratio_equals_the_plain_series(count: int) -> None:
    from sagin_bench.physics.ris import dirichlet_ratio

    phi = torch.tensor([0.0, 1e-9, -1e-9, 0.3, -2.0, math.pi, -math.pi, 2 * math.pi, 6 * math.pi + 1e-7, 10.0],
                       dtype=F64)
    m = torch.arange(count, dtype=F64)
    plain = torch.polar(torch.ones_like(phi.unsqueeze(-1) * m), phi.unsqueeze(-1) * m).sum(-1)
    closed = torch.polar(torch.ones_like(phi), (count - 1) * phi / 2) * dirichlet_ratio(phi, count)
    assert torch.allclose(closed, plain, rtol=0, atol=1e-9 * count)
