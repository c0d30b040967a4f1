"""The batched physics equals a plain NumPy loop transcription of model.md on random inputs."""

import math

import numpy as np
import torch

from sagin_bench.physics.kinematics import HOR_DELTAS_CELLS, VER_DELTAS_LEVELS, apply_moves, fleet_slot_duration_s
from sagin_bench.physics.ris import Reflection
from sagin_bench.physics.scheduling import delivered_bits, scheduled_gt
from sagin_bench.system import SystemModel
from tests.conftest import tiny_scenario


def _rate_reference(sc, centres, ma, phases, served) -> float:
    """M8..M15 for one slot, element by element and UAV by UAV, straight from model.md."""
    radio, ris = sc.radio, sc.ris
    lam, xi = radio.wavelength_m, radio.xi
    r = np.array(ris.position_m)
    w = np.array([*sc.gts.positions_m[served], 0.0])
    j_count, m_count = centres.shape[0], ris.rows * ris.cols

    def response(p: np.ndarray) -> np.ndarray:
        u = (p - r) / np.linalg.norm(p - r)
        out = np.empty(m_count, dtype=complex)
        for m in range(m_count):
            m_r, m_c = divmod(m, ris.cols)
            out[m] = np.exp(-1j * 2 * math.pi / lam * (m_r * ris.row_spacing_m * u[0] + m_c * ris.col_spacing_m * u[1]))
        return math.sqrt(xi) / np.linalg.norm(p - r) * out

    theta = np.zeros(m_count, dtype=complex)
    for j in range(j_count):
        theta += np.exp(1j * phases[j]) / j_count
    g_rg = response(w)
    gain = 0.0
    for j in range(j_count):
        a = centres[j] + np.array([*sc.antenna.offsets_m[ma[j]], 0.0])
        rho = math.hypot(a[0] - w[0], a[1] - w[1])
        elev = math.degrees(math.atan2(a[2], rho))
        p_los = 1.0 / (1.0 + radio.los_a * math.exp(-radio.los_b * (elev - radio.los_a)))
        d = np.linalg.norm(a - w)
        g_ur = response(a)
        h = ris.amplitude * sum(g_rg[m] * theta[m] * g_ur[m] for m in range(m_count))
        gain += p_los * xi / d**2 + (1 - p_los) * abs(h) ** 2
    snr = gain * sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    return radio.bandwidth_hz * math.log2(1 + snr)


def test_served_rate_equals_loop_reference() -> None:
    sc = tiny_scenario(ris={"rows": 3, "cols": 4}, antenna={"offsets_m": [[-0.05, 0.0], [0.0, 0.0], [0.05, 0.02]]},
                       uavs={"count": 3, "start_cells": [[0, 0], [1, 1], [2, 2]], "start_levels": [40, 40, 40]})
    model = SystemModel.build(sc)
    rng = np.random.default_rng(3)
    batch = 5
    centres = np.concatenate([rng.uniform(0, 90, (batch, 3, 2)), rng.uniform(60, 120, (batch, 3, 1))], axis=-1)
    ma = rng.integers(0, 3, (batch, 3))
    phases = rng.uniform(-math.pi, math.pi, (batch, 3, 12))
    served = rng.integers(0, 2, batch)
    fleet = model.uav_links(torch.from_numpy(centres), torch.from_numpy(ma))
    reflection = Reflection.from_phases(torch.from_numpy(phases))
    got = model.served_rate_bps(fleet, reflection, torch.from_numpy(served)).numpy()
    want = [_rate_reference(sc, centres[b], ma[b], phases[b], served[b]) for b in range(batch)]
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_apply_moves_equals_loop_reference() -> None:
    rng = np.random.default_rng(4)
    nx, ny, lo, hi = 6, 4, 2, 5
    cells = np.stack([rng.integers(0, nx, (50, 3)), rng.integers(0, ny, (50, 3))], axis=-1)
    levels = rng.integers(lo, hi + 1, (50, 3))
    hor, ver = rng.integers(0, 5, (50, 3)), rng.integers(0, 3, (50, 3))
    got_c, got_l = apply_moves(torch.from_numpy(cells), torch.from_numpy(levels), torch.from_numpy(hor),
                               torch.from_numpy(ver), nx, ny, lo, hi)
    for b in range(50):
        for j in range(3):
            dx, dy = HOR_DELTAS_CELLS[hor[b, j]]
            x, y = cells[b, j, 0] + dx, cells[b, j, 1] + dy
            want_c = [x, y] if (0 <= x < nx and 0 <= y < ny) else list(cells[b, j])
            h = levels[b, j] + VER_DELTAS_LEVELS[ver[b, j]]
            want_l = h if lo <= h <= hi else levels[b, j]
            assert got_c[b, j].tolist() == want_c
            assert int(got_l[b, j]) == want_l


def test_move_directions_follow_model_axes() -> None:
    start = torch.tensor([[3, 3]])
    level = torch.tensor([4])
    names = {0: [3, 4], 1: [3, 2], 2: [4, 3], 3: [2, 3], 4: [3, 3]}  # north +y, south -y, east +x, west -x, hover
    for hor, want in names.items():
        cells, _ = apply_moves(start, level, torch.tensor([hor]), torch.tensor([2]), 10, 10, 0, 9)
        assert cells[0].tolist() == want


def test_fleet_slot_duration_is_mean_raised_to_kinematic_limit() -> None:
    proposals = torch.tensor([[1.0, 1.2], [2.0, 3.0]], dtype=torch.float64)
    step_h = torch.tensor([[10.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    step_v = torch.tensor([[0.0, 2.0], [2.0, 0.0]], dtype=torch.float64)
    t = fleet_slot_duration_s(proposals, step_h, step_v, vmax_h_mps=5.0, vmax_v_mps=10.0)
    assert t.tolist() == [2.0, 2.5]  # 10 m at 5 m/s needs 2 s > mean 1.1; second: mean 2.5 >= 0.2


def test_scheduling_and_bits_equal_loop_reference() -> None:
    rng = np.random.default_rng(5)
    k = 4
    votes = rng.integers(0, k, (30, 5))
    got = scheduled_gt(torch.from_numpy(votes), k).numpy()
    for n in range(30):
        counts = [int((votes[n] == g).sum()) for g in range(k)]
        assert got[n] == counts.index(max(counts))  # first maximum: the lowest index wins ties
    t = rng.uniform(1, 3, 30)
    r = rng.uniform(1e6, 5e7, 30)
    bits = delivered_bits(torch.from_numpy(t), torch.from_numpy(r), torch.from_numpy(got), k).numpy()
    want = np.zeros(k)
    for n in range(30):
        want[got[n]] += t[n] * r[n]
    np.testing.assert_allclose(bits, want, rtol=1e-12)


def test_tie_goes_to_lowest_index() -> None:
    assert int(scheduled_gt(torch.tensor([2, 1, 2, 1]), 3)) == 1
