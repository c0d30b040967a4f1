"""The solver registry, the heuristics' shared pieces, and every registered solver's plans."""

import math

import numpy as np
import pytest
import torch

from sagin_bench.evaluate import evaluate
from sagin_bench.job import run_job
from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.physics.kinematics import step_toward
from sagin_bench.physics.ris import Reflection, cascaded_amplitude
from sagin_bench.results import TIMING_COLUMNS, Job
from sagin_bench.scenario import load_scenario
from sagin_bench.solver import Solver, SolverError, available_solvers, load_solver
from sagin_bench.system import SystemModel
from solvers.shared import best_level, best_ma, cruise_speed_mps, fleet_common_slopes

from .conftest import families_sharing_plans, solved_plan, solvers_to_check

HEURISTICS = ["hover", "nearest_gt", "patrol", "random", "tour"]


def test_registry_finds_the_heuristics_through_entry_points() -> None:
    assert set(HEURISTICS) <= set(available_solvers())
    for name in HEURISTICS:
        solver = load_solver(name)
        assert isinstance(solver, Solver) and solver.name == name
        assert solver.information in ("centralised", "decentralised")
    with pytest.raises(SolverError, match="registered: .*hover"):
        load_solver("simulated_annealing")


@pytest.mark.parametrize("family", families_sharing_plans())
def test_every_solver_yields_a_constraint_feasible_plan(family: str) -> None:
    sc = load_scenario(family, 1)
    for name in solvers_to_check(family):
        ev = evaluate(sc, solved_plan(family, 1, name))
        assert ev.other_constraints_met, (name, ev.violations[:3])
        assert ev.energy_per_bit_j is not None and ev.energy_per_bit_j > 0


@pytest.mark.parametrize("solver", ["random", "tour"])
def test_same_seed_gives_an_identical_record(solver: str) -> None:
    job = Job("dense_gts", 0, solver, 3, "quick")
    a, b = run_job(job, False, "test")["record"], run_job(job, False, "test")["record"]
    for timing in TIMING_COLUMNS:
        a.pop(timing), b.pop(timing)
    assert a == b
    other = run_job(Job("dense_gts", 0, solver, 4, "quick"), False, "test")["record"]
    assert other["energy_j"] != a["energy_j"]        # the seed matters: random actions, k-means seeding


@pytest.mark.parametrize("solver", ["hover", "nearest_gt"])
def test_a_heuristic_that_ignores_its_seed_says_so_and_plays_one_plan(solver: str) -> None:
    # ``seeded = False``: the runner runs it once per instance, so the plan must not depend on the seed
    sc = load_scenario("dense_gts", 0)
    plans = [load_solver(solver).solve(sc, seed, "quick").plan for seed in (0, 7)]
    assert load_solver(solver).seeded is False
    for field in ("cells", "levels", "slot_s", "ma", "votes", "phases"):
        assert np.array_equal(getattr(plans[0], field), getattr(plans[1], field)), field


def test_heuristics_beat_random_and_patrol_beats_hover_on_energy_per_bit() -> None:
    sc = load_scenario("dense_gts", 0)
    epb = {n: evaluate(sc, load_solver(n).solve(sc, 0, "quick").plan).energy_per_bit_j for n in HEURISTICS}
    assert epb["patrol"] < epb["tour"] < epb["random"]
    assert epb["patrol"] < 0.8 * epb["hover"]


def test_cruise_speed_is_the_minimum_of_m6() -> None:
    model = SystemModel.build(load_scenario("paper"))
    v = cruise_speed_mps(model)
    p = lambda x: float(propulsion_power_w(torch.tensor(x), torch.tensor(0.0), model.rotor))  # noqa: E731
    assert 0 < v <= 10.0
    assert p(v) < p(0.0) and p(v) <= p(max(v - 0.5, 0.0)) and p(v) <= p(min(v + 0.5, 10.0)) + 1e-9


def test_best_level_overhead_is_the_lowest_and_far_away_rises() -> None:
    model = SystemModel.build(load_scenario("deep_urban"))
    g = model.scenario.grid
    levels = best_level(model, torch.tensor([0.0, 400.0]))
    assert int(levels[0]) == g.level_min
    assert int(levels[1]) > g.level_min      # high-rise blockage: climbing pays at a distance


def test_fleet_common_profile_has_unit_modulus_and_cophases_the_chosen_uav() -> None:
    sc = load_scenario("deep_urban", 0)
    model = SystemModel.build(sc, dtype=torch.float64)
    centres = model.positions_m(torch.tensor([[40, 40], [45, 52], [60, 38]]), torch.tensor([40, 45, 50]))
    served = torch.tensor(4)
    fleet = model.uav_links(centres, torch.full((3,), 4))
    slopes = fleet_common_slopes(model, fleet, served)
    assert torch.allclose(slopes, slopes[0].expand_as(slopes))
    theta = Reflection.from_slopes(slopes).to_dense(model.ris)
    assert torch.allclose(theta.abs(), torch.ones_like(theta.abs()))
    h = cascaded_amplitude(model.g_rg.select(served), Reflection.from_slopes(slopes), fleet.g_ur, 1.0)
    coherent = sc.num_ris_elements * fleet.g_ur.scale * model.g_rg.scale[served]
    assert bool(torch.isclose(h.abs(), coherent).any())    # the chosen UAV gets the co-phased maximum


def _own_gain_by_hand(sc, centre, q, k) -> float:
    """One UAV's M14 term with co-phased phases, from model.md's formulas (plain math)."""
    r = sc.radio
    ax, ay = centre[0] + sc.antenna.offsets_m[q][0], centre[1] + sc.antenna.offsets_m[q][1]
    az = centre[2]
    gx, gy = sc.gts.positions_m[k]
    rho = math.hypot(ax - gx, ay - gy)
    p_los = 1 / (1 + r.los_a * math.exp(-r.los_b * (math.degrees(math.atan2(az, rho)) - r.los_a)))
    rx, ry, rz = sc.ris.position_m
    d_ur = math.dist((ax, ay, az), (rx, ry, rz))
    d_rg = math.dist((gx, gy, 0.0), (rx, ry, rz))
    cascaded = (sc.ris.amplitude * sc.num_ris_elements * r.xi / (d_ur * d_rg)) ** 2
    return p_los * r.xi / (rho * rho + az * az) + (1 - p_los) * cascaded


def test_best_ma_is_the_argmax_of_the_hand_computed_gain() -> None:
    sc = load_scenario("deep_urban", 0)
    model = SystemModel.build(sc, dtype=torch.float64)
    cells = torch.tensor([[44, 47], [51, 50], [30, 62]])
    centres = model.positions_m(cells, torch.tensor([30, 44, 31]))
    for k in (0, 7):
        got = best_ma(model, centres, torch.tensor(k)).tolist()
        want = [max(range(sc.num_ma_positions), key=lambda q, c=c: _own_gain_by_hand(sc, c, q, k))
                for c in centres.tolist()]
        assert got == want
    fixed = SystemModel.build(load_scenario("fixed_antenna"))
    assert best_ma(fixed, centres, torch.tensor(0)).tolist() == [0, 0, 0]


def test_calibrated_demands_bind_on_deep_urban() -> None:
    from solvers.calibrate import calibrate

    report = calibrate("deep_urban", [0, 1])
    assert report["hover_fails_everywhere"] and report["best_partial_instances"] == 2


def test_step_toward_reduces_the_larger_gap_first() -> None:
    hor, ver = step_toward(torch.tensor([[0, 0], [5, 5], [3, 3]]), torch.tensor([30, 40, 35]),
                           torch.tensor([[4, 1], [5, 2], [3, 3]]), torch.tensor([31, 40, 30]))
    assert hor.tolist() == [2, 1, 4] and ver.tolist() == [0, 2, 1]


def test_patrol_keeps_moving_over_its_gt() -> None:
    sc = load_scenario("dense_gts", 0)
    plan = load_solver("patrol").solve(sc, 0, "quick").plan
    moved = np.abs(np.diff(plan.cells, axis=0)).sum(axis=-1) > 0            # [N, J]
    assert moved[-20:].mean() > 0.9                                       # on station it shuttles, never hovers
    assert math.isclose(float(np.median(plan.slot_s[-20:])), 1.0)          # 10 m at the 10 m/s cruise speed
