"""The certified lower bounds on energy per bit are never beaten, by random feasible plans or by any solver."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from benchmarks.evaluate_speed import random_walk_plan
from sagin_bench.bound import (
    energy_per_bit_bound,
    least_distance_m,
    max_rates_bps,
    min_propulsion_power_w,
    slot_energy_minorant,
)
from sagin_bench.evaluate import evaluate
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.scenario import Scenario, family_names, load_scenario
from tests.conftest import families_sharing_plans, solved_plan, solvers_to_check, tiny_scenario


def one_uav_over_its_gt() -> Scenario:
    """One UAV, RIS off, one GT under the start cell at 100 m (one level only)."""
    return tiny_scenario(slots=2, ris={"amplitude": 0.0}, gts={"positions_m": [[0.0, 0.0]], "demand_bits": [1.0]},
                         uavs={"count": 1, "start_cells": [[0, 0]], "start_levels": [50]},
                         grid={"level_min": 50, "level_max": 50})


def test_min_power_is_just_below_the_true_minimum_of_m6() -> None:
    sc = load_scenario("paper")
    p_min = min_propulsion_power_w(sc)
    v = torch.linspace(0, 10, 2001, dtype=torch.float64)
    true_min = float(propulsion_power_w(v, torch.zeros_like(v), sc.uavs.rotor.params()).min())
    assert true_min - 0.01 < p_min <= true_min
    assert true_min == pytest.approx(128.257, abs=1e-3)        # at V_max = 10 m/s (model.md's P(10, 0))


def test_least_distance_by_hand() -> None:
    """UAV 0 starts at cell (0, 0), level 50 (100 m); after n moves it is n cells and n levels away at most."""
    sc = tiny_scenario(slots=4)
    d = least_distance_m(sc, np.array([[30.0, 0.0, 0.0], [0.0, 0.0, 100.0]]))[:, 0]     # UAV 0, [N, 2]
    for n in range(1, 5):
        horizontal = max(30.0 - 10.0 * n, 0.0)
        assert d[n - 1, 0] == pytest.approx(math.hypot(horizontal, 100.0 - 2.0 * n), rel=1e-12)
        assert d[n - 1, 1] == pytest.approx(0.0, abs=1e-12)


def test_rate_bound_by_hand_on_a_tiny_scenario() -> None:
    """One UAV over its GT at 100 m, RIS off: every slot's rate bound is the overhead rate, LoS prob at 90 deg."""
    sc = one_uav_over_its_gt()
    p_los = 1 / (1 + 9.61 * math.exp(-0.16 * (90 - 9.61)))
    rate = 2e6 * math.log2(1 + p_los * 10**0.3 / 100**2 * 0.5 / (2e6 * 10**-19.9))
    np.testing.assert_allclose(max_rates_bps(sc), rate, rtol=1e-12)
    b = energy_per_bit_bound(sc)
    assert b.max_rate_bps == pytest.approx(rate, rel=1e-12)
    # the cheapest slot: a one-cell move (10 m) in the shortest slot (1 s), P(10, 0) = 128.257 W, one bit per
    # rate * t: the bound is P(10, 0) / rate, less the minorant's margin
    p10 = float(propulsion_power_w(torch.tensor(10.0, dtype=torch.float64), torch.tensor(0.0, dtype=torch.float64),
                                   sc.uavs.rotor.params()))
    assert p10 / rate * (1 - 1e-3) < b.energy_per_bit_j <= p10 / rate


@pytest.mark.parametrize("family", ["paper", "sparse_wide"])
def test_slot_energy_minorant_is_below_the_least_slot_energy_and_close_to_it(family: str) -> None:
    """On ``paper`` a move fits every slot (t* = l_s / V_max = t_min); on ``sparse_wide`` t* = 2 s lies inside
    [1, 3] s, where the least slot energy jumps down (hovering gives way to a move): sampled on both sides too."""
    sc = load_scenario(family)
    a, b = slot_energy_minorant(sc)
    u = sc.uavs
    t_star = sc.grid.cell_m / u.vmax_h_mps
    t = np.linspace(u.slot_min_s, u.slot_max_s, 10_007)
    t = np.sort(np.concatenate([t, np.clip(t_star + np.array([-1e-9, -1e-6, 0.0, 1e-9, 1e-6]), u.slot_min_s,
                                                            u.slot_max_s)]))
    rotor = u.rotor.params()
    zero = torch.zeros(len(t), dtype=torch.float64)
    moving = propulsion_power_w(torch.as_tensor(sc.grid.cell_m / t), zero, rotor).numpy()
    hover = propulsion_power_w(zero, zero, rotor).numpy()
    least = sc.num_uavs * t * np.where(sc.grid.cell_m / t <= u.vmax_h_mps, np.minimum(moving, hover), hover)
    psi = (a[:, None] + b[:, None] * t[None]).max(axis=0)
    assert np.all(psi <= least)
    moving = t >= t_star              # before t*, no convex minorant can follow the jump: close after it only
    assert np.all(psi[moving] >= least[moving] * 0.99)


def test_rate_bound_takes_the_steepest_reachable_elevation() -> None:
    """The GT 50 m east of the UAV's start, at 100 m (one level): after n moves the antenna is at least 50 - 10 n m
    away horizontally, so slot n's LoS probability is M9's at atan2(100, 50 - 10 n), not at 90 degrees."""
    sc = tiny_scenario(slots=3, ris={"amplitude": 0.0}, gts={"positions_m": [[50.0, 0.0]], "demand_bits": [1.0]},
                       uavs={"count": 1, "start_cells": [[0, 0]], "start_levels": [50]},
                       grid={"level_min": 50, "level_max": 50})
    rates = max_rates_bps(sc)[0]
    for n in (1, 2, 3):
        rho = 50.0 - 10.0 * n
        p_los = 1 / (1 + 9.61 * math.exp(-0.16 * (math.degrees(math.atan2(100.0, rho)) - 9.61)))
        rate = 2e6 * math.log2(1 + p_los * 10**0.3 / (rho**2 + 100.0**2) * 0.5 / (2e6 * 10**-19.9))
        assert rates[n - 1] == pytest.approx(rate, rel=1e-12)


@pytest.fixture(scope="module")
def committed_c2_feasible() -> pd.DataFrame:
    """The committed records (results/records.parquet) of the plans that met every constraint, C2 included."""
    records = pd.read_parquet(Path(__file__).parents[1] / "results" / "records.parquet")
    return records[(records["status"] == "ok") & records["feasible"] & (records["c2_satisfied_fraction"] == 1.0)]


def test_every_committed_family_is_checked_against_the_bound(committed_c2_feasible: pd.DataFrame) -> None:
    """The families of the committed C2-feasible records are those ``test_no_committed_c2_feasible_record_is_below_
    the_bound`` takes one by one: none escapes it."""
    assert set(committed_c2_feasible["family"]) <= set(family_names())


@pytest.mark.parametrize("family", family_names())
def test_no_committed_c2_feasible_record_is_below_the_bound(family: str, committed_c2_feasible: pd.DataFrame) -> None:
    """Every C2-feasible plan the committed records scored on ``family`` costs at least the bound (one test per
    family: ``make test`` spreads the families' bounds over its workers)."""
    met = committed_c2_feasible[committed_c2_feasible["family"] == family]
    assert len(met) > 0
    for instance, rows in met.groupby("instance"):
        bound = energy_per_bit_bound(load_scenario(family, int(instance))).energy_per_bit_j
        cheapest = rows["energy_per_bit_j"].min()
        assert cheapest >= bound, (family, instance, cheapest, bound)


def _with_demands(sc: Scenario, demands: np.ndarray) -> Scenario:
    return sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": [float(d) for d in demands]})})


@pytest.mark.parametrize("family", families_sharing_plans())
def test_no_plan_beats_the_bound(family: str) -> None:
    """Random feasible plans on instances 0 and 1: above the demand-free bound, and above the C2 bound of the
    instance whose demands are what the plan delivered (tight demands that it meets); every solver's plan on
    instance 1 above the demand-free bound, and above the C2 bound where it meets C2."""
    for instance in (0, 1):
        sc = load_scenario(family, instance)
        bound = energy_per_bit_bound(sc)
        assert 0 < bound.demand_free_energy_per_bit_j <= bound.energy_per_bit_j < math.inf
        for seed in range(2):
            plan = random_walk_plan(sc, seed)
            plan.slot_s[:] = np.random.default_rng(seed).uniform(sc.uavs.slot_min_s, sc.uavs.slot_max_s,
                                                                 sc.num_slots)
            ev = evaluate(sc, plan)
            if not ev.other_constraints_met:    # a random walk can break a family's own rules (sparse_wide)
                continue
            assert ev.energy_per_bit_j >= bound.demand_free_energy_per_bit_j
            met = _with_demands(sc, np.asarray(ev.bits_per_gt) * (1 - 1e-9))
            assert ev.energy_per_bit_j >= energy_per_bit_bound(met).energy_per_bit_j
    sc = load_scenario(family, 1)
    bound = energy_per_bit_bound(sc)
    for name in solvers_to_check(family):       # every solver's plan on instance 1 (shared with test_solvers)
        ev = evaluate(sc, solved_plan(family, 1, name))
        assert ev.energy_per_bit_j >= bound.demand_free_energy_per_bit_j, name
        if ev.c2_satisfied_fraction == 1.0:
            assert ev.energy_per_bit_j >= bound.energy_per_bit_j, name
