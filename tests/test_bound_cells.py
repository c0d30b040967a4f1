"""The cell-aware bounds (M25-M27, docs/oracle.md "With cells"): the fleet's split between cells, the energy-per-bit
bound and the least-shortfall bound, never beaten by a random feasible plan, a heuristic or a committed record."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sagin_bench.bound as bound_module
from benchmarks.evaluate_speed import random_walk_plan
from sagin_bench.bound import (
    LP_SAFETY,
    energy_per_bit_bound,
    fractional_bound,
    least_relative_shortfall,
    max_rates_bps,
    slot_energy_minorant,
    slot_energy_vertices,
    split_rate_bps,
    uav_gain_bounds,
)
from sagin_bench.evaluate import evaluate, relative_shortfall
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.scenario.cells import cluster_gts, split_into_cells
from sagin_bench.scenario.family import load_family
from sagin_bench.scenario.generate import make_instance
from sagin_bench.scenario.scaling import member_path
from sagin_bench.solver import load_solver
from tests.test_cells import multi_cell_scenario

ROOT = Path(__file__).resolve().parent.parent


def _with_demands(sc: Scenario, demands: np.ndarray) -> Scenario:
    return sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": [float(d) for d in demands]})})


def test_the_greedy_split_is_the_best_split_of_the_fleet() -> None:
    sc = multi_cell_scenario()                                   # J = 4 UAVs, C = 3 cells
    gains = uav_gain_bounds(sc)
    radio = sc.radio
    factor = sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
    cells = np.asarray(sc.gt_cells)
    best = np.array([[(gains[n].max(axis=0) * factor)[cells == c].max() for c in range(3)] for n in range(4)])
    brute = [max(sum(radio.bandwidth_hz * math.log2(1 + x * s) for x, s in zip(counts, best[n], strict=True))
                 for counts in itertools.product(range(5), repeat=3) if sum(counts) <= 4) for n in range(4)]
    assert split_rate_bps(sc, gains) == pytest.approx(brute, rel=1e-12)


@pytest.mark.parametrize("family", ["paper", "sparse_wide", "dense_gts"])
def test_the_minorant_is_the_interpolation_of_its_vertices(family: str) -> None:
    """The cell-aware LP writes psi by its vertices: their interpolation is the maximum of the lines on
    [t_min, t_max], ends included (``sparse_wide``: a move fits from t* = 2 s, inside the range)."""
    sc = load_scenario(family)
    a, b = slot_energy_minorant(sc)
    durations, energies = slot_energy_vertices(sc)
    u = sc.uavs
    assert durations[0] == u.slot_min_s and durations[-1] == u.slot_max_s and np.all(np.diff(durations) > 0)
    t = np.linspace(u.slot_min_s, u.slot_max_s, 10_007)
    psi = (a[:, None] + b[:, None] * t[None]).max(axis=0)
    np.testing.assert_allclose(np.interp(t, durations, energies), psi, rtol=1e-12)
    assert len(durations) <= len(a) + 1


def test_a_fixed_slot_duration_is_one_vertex_and_random_plans_stay_above_the_bound() -> None:
    sc = multi_cell_scenario()
    sc = sc.model_copy(update={"uavs": sc.uavs.model_copy(update={"slot_min_s": 2.0, "slot_max_s": 2.0})})
    durations, _ = slot_energy_vertices(sc)
    assert durations.tolist() == [2.0]
    bound = energy_per_bit_bound(sc)
    for seed in range(2):
        ev = evaluate(sc, random_walk_plan(sc, seed))
        assert ev.other_constraints_met and ev.energy_per_bit_j >= bound.demand_free_energy_per_bit_j > 0


@pytest.mark.parametrize("index", [1, 2])
def test_the_certified_c2_bound_is_at_most_the_lp_optimum_and_within_its_safety(index: int, monkeypatch) -> None:
    """Clarabel's certificate (weak duality) against HiGHS on the same LP: HiGHS's optimum less ``LP_SAFETY`` is at
    most the certificate, and the certificate at most HiGHS's optimum (plus its tolerance, 1e-9)."""
    sc = two_cell_instances()[index]
    gains = uav_gain_bounds(sc)
    rates, split, demands = max_rates_bps(sc, gains), split_rate_bps(sc, gains), np.asarray(sc.gts.demand_bits)
    certified = fractional_bound(sc, rates, demands, split)
    monkeypatch.setattr(bound_module, "_certified_by_clarabel", lambda *args: None)
    by_highs = fractional_bound(sc, rates, demands, split)
    assert by_highs <= certified <= by_highs / (1 - LP_SAFETY) * (1 + 1e-9)


def test_split_into_cells_keeps_every_cell_populated_and_its_ris_out_of_reach() -> None:
    sc = load_scenario("dense_gts", 0)
    labels = cluster_gts(np.asarray(sc.gts.positions_m), 6)
    assert sorted(set(labels.tolist())) == list(range(6))
    split = split_into_cells(sc, 6)                               # validated: every RIS off the reachable points
    assert split.num_cells == 6 and split.ris_positions_m[0] == list(split.ris.position_m)
    assert split.gts == sc.gts and split.uavs == sc.uavs


def two_cell_instances() -> list[Scenario]:
    return [multi_cell_scenario(), split_into_cells(load_scenario("dense_gts", 0), 2),
            split_into_cells(load_scenario("swarm", 1), 4)]


@pytest.mark.parametrize("index", [0, 1, 2])
def test_no_random_feasible_plan_or_heuristic_beats_the_cell_bounds(index: int) -> None:
    sc = two_cell_instances()[index]
    bound, floor = energy_per_bit_bound(sc), least_relative_shortfall(sc)
    assert 0 < bound.demand_free_energy_per_bit_j <= bound.energy_per_bit_j < math.inf
    plans = [random_walk_plan(sc, seed) for seed in range(2)]
    plans += [load_solver(name).solve(sc, 0, "smoke").plan for name in ("hover", "tour")]
    for plan in plans:
        ev = evaluate(sc, plan)
        assert ev.other_constraints_met
        assert ev.energy_per_bit_j >= bound.demand_free_energy_per_bit_j
        assert relative_shortfall(ev.bits_per_gt, sc.gts.demand_bits) >= floor
        if ev.c2_feasible:
            assert ev.energy_per_bit_j >= bound.energy_per_bit_j
        met = _with_demands(sc, np.asarray(ev.bits_per_gt) * (1 - 1e-9))    # demands it meets, tightly
        assert ev.energy_per_bit_j >= energy_per_bit_bound(met).energy_per_bit_j
        short = _with_demands(sc, np.asarray(ev.bits_per_gt) * 2.0 + 1.0)   # demands it misses: half or more short
        assert relative_shortfall(ev.bits_per_gt, short.gts.demand_bits) >= least_relative_shortfall(short)
    hopeless = _with_demands(sc, np.full(sc.num_gts, 1e15))                 # far beyond any fleet: nearly all short
    assert 0.99 < least_relative_shortfall(hopeless) <= 1.0


def test_cells_lift_the_one_cell_ceiling() -> None:
    """The same fleet and GTs, split into 2 cells: more bits per slot, so a lower energy-per-bit bound."""
    sc = load_scenario("dense_gts", 0)
    assert energy_per_bit_bound(split_into_cells(sc, 2)).energy_per_bit_j < energy_per_bit_bound(sc).energy_per_bit_j


def one_cell_member(uavs: int, instance: int) -> Scenario:
    """The scaling member's instance as the committed records scored it, before issue 36: one cell and demands in
    [144, 234] Mbit (the same draws: only the cells and the demand range changed)."""
    family = load_family(str(member_path(uavs)))
    demand = family.spec.gts.demand.model_copy(update={"low_bits": 1.44e8, "high_bits": 2.34e8})
    spec = family.spec.model_copy(update={"cells": None,
                                          "gts": family.spec.gts.model_copy(update={"demand": demand})})
    return make_instance(dataclasses.replace(family, spec=spec), instance)


def test_no_committed_scaling_record_is_below_the_least_shortfall_bound() -> None:
    """The one-cell scaling members where C2 cannot be met (J = 32, 64; the records predate the series' cells):
    every committed record's mean relative shortfall is at least the bound, and the bound is positive there."""
    records = pd.read_parquet(ROOT / "results" / "scaling" / "records.parquet")
    for uavs in (32, 64):
        rows = records[(records["family"] == f"scale_j{uavs}") & (records["status"] == "ok")
                       & (records["instance"] == records["instance"].min())]
        assert len(rows) > 0
        floor = least_relative_shortfall(one_cell_member(uavs, int(rows["instance"].iloc[0])))
        assert 0 < floor <= rows["c2_relative_shortfall"].min(), (uavs, floor)
