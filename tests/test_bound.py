"""The certified lower bound on energy per bit is never beaten, by random feasible plans or by any solver."""

import math

import numpy as np
import pytest
import torch

from benchmarks.evaluate_speed import random_walk_plan
from sagin_bench.bound import energy_per_bit_bound, min_propulsion_power_w
from sagin_bench.evaluate import evaluate
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.scenario import family_names, load_scenario
from tests.conftest import solved_plan, solvers_to_check, tiny_scenario


def test_min_power_is_just_below_the_true_minimum_of_m6() -> None:
    sc = load_scenario("paper")
    p_min = min_propulsion_power_w(sc)
    v = torch.linspace(0, 10, 2001, dtype=torch.float64)
    true_min = float(propulsion_power_w(v, torch.zeros_like(v), sc.uavs.rotor.params()).min())
    assert true_min - 0.01 < p_min <= true_min
    assert true_min == pytest.approx(128.257, abs=1e-3)        # at V_max = 10 m/s (model.md's P(10, 0))


def test_bound_by_hand_on_a_tiny_scenario() -> None:
    """One UAV, RIS off, GT under the start cell at 100 m: r_max is the overhead rate, LoS prob at 90 deg."""
    sc = tiny_scenario(slots=2, ris={"amplitude": 0.0}, gts={"positions_m": [[0.0, 0.0]], "demand_bits": [1.0]},
                       uavs={"count": 1, "start_cells": [[0, 0]], "start_levels": [50]},
                       grid={"level_min": 50, "level_max": 50})
    p_los = 1 / (1 + 9.61 * math.exp(-0.16 * (90 - 9.61)))
    rate = 2e6 * math.log2(1 + p_los * 10**0.3 / 100**2 * 0.5 / (2e6 * 10**-19.9))
    b = energy_per_bit_bound(sc)
    assert b.max_rate_bps == pytest.approx(rate, rel=1e-12)
    assert b.energy_per_bit_j == pytest.approx(b.min_power_w / rate, rel=1e-12)


@pytest.mark.parametrize("family", family_names())
def test_no_plan_beats_the_bound(family: str) -> None:
    for instance in (0, 1):
        sc = load_scenario(family, instance)
        bound = energy_per_bit_bound(sc).energy_per_bit_j
        assert 0 < bound < math.inf
        for seed in range(3):
            plan = random_walk_plan(sc, seed)
            plan.slot_s[:] = np.random.default_rng(seed).uniform(sc.uavs.slot_min_s, sc.uavs.slot_max_s,
                                                                 sc.num_slots)
            ev = evaluate(sc, plan)
            if ev.feasible:
                assert ev.energy_per_bit_j >= bound
    for name in solvers_to_check(family):       # every solver's plan on instance 1 (shared with test_solvers)
        ev = evaluate(load_scenario(family, 1), solved_plan(family, 1, name))
        assert ev.energy_per_bit_j >= energy_per_bit_bound(load_scenario(family, 1)).energy_per_bit_j, name
