"""M6, M7 against the paper's figures and a plain NumPy transcription of the formula."""

import math

import numpy as np
import pytest
import torch

from sagin_bench.physics.energy import RotorParams, propulsion_power_w, slot_energy_j
from tests.conftest import PAPER_ROTOR

ROTOR = RotorParams(**PAPER_ROTOR)


def test_paper_rotor_constants_follow_their_formulas() -> None:
    assert ROTOR.P0_w == pytest.approx(12 * 30**3 * 0.4**3 * 1.225 * 0.05 * 0.503 / 8, rel=1e-12)
    assert ROTOR.P1_w == pytest.approx(1.1 * 20**1.5 / math.sqrt(2 * 1.225 * 0.503), rel=1e-12)


@pytest.mark.parametrize(("v_h", "expected_w"), [(0.0, 168.484), (10.0, 128.257)])
def test_power_matches_model_md_figures(v_h: float, expected_w: float) -> None:
    power = propulsion_power_w(torch.tensor(v_h, dtype=torch.float64), torch.tensor(0.0, dtype=torch.float64), ROTOR)
    assert float(power) == pytest.approx(expected_w, abs=5e-4)


def test_climb_adds_p2_per_metre_per_second() -> None:
    base = propulsion_power_w(torch.tensor(0.0), torch.tensor(0.0), ROTOR)
    climb = propulsion_power_w(torch.tensor(0.0), torch.tensor(2.0), ROTOR)
    assert float(climb - base) == pytest.approx(2 * 11.46, rel=1e-6)


def _power_reference(v: float, w: float) -> float:
    """M6 exactly as written in model.md, one scalar at a time."""
    r = PAPER_ROTOR
    return (r["P0_w"] * (1 + 3 * v**2 / r["U_tip_mps"] ** 2)
            + 0.5 * r["d0"] * r["rho_kg_m3"] * r["s"] * r["G_m2"] * v**3
            + r["P1_w"] * math.sqrt(math.sqrt(1 + v**4 / (4 * r["v0_mps"] ** 4)) - v**2 / (2 * r["v0_mps"] ** 2))
            + r["P2_w_per_mps"] * w)


def test_batched_power_equals_scalar_loop() -> None:
    rng = np.random.default_rng(1)
    v = rng.uniform(0, 30, size=(4, 7))
    w = rng.uniform(0, 10, size=(4, 7))
    got = propulsion_power_w(torch.from_numpy(v), torch.from_numpy(w), ROTOR).numpy()
    want = np.array([[_power_reference(v[i, j], w[i, j]) for j in range(7)] for i in range(4)])
    np.testing.assert_allclose(got, want, rtol=1e-11)


def test_minimum_power_lies_between_hover_and_max_speed() -> None:
    """The rotary-wing curve dips below hover power at moderate speed (max-endurance speed)."""
    v = torch.linspace(0, 30, 301, dtype=torch.float64)
    p = propulsion_power_w(v, torch.zeros_like(v), ROTOR)
    v_best = float(v[p.argmin()])
    assert 5.0 < v_best < 15.0
    assert float(p.min()) < float(p[0])


def test_slot_energy_is_duration_times_power() -> None:
    assert float(slot_energy_j(torch.tensor(2.5), torch.tensor(100.0))) == 250.0
