"""The evaluator on plans worked out by hand, and each constraint broken on purpose."""

import dataclasses
import math

import numpy as np
import pytest

from sagin_bench.errors import PlanError
from sagin_bench.evaluate import evaluate
from sagin_bench.plan import Plan
from tests.conftest import hover_plan, tiny_scenario

B, N0, P, XI = 2e6, 10**-19.9, 0.5, 10**0.3


def _rate(height: float, horizontal: float) -> float:
    """M9, M10, M15 by hand for one UAV with the RIS switched off."""
    elev = math.degrees(math.atan2(height, horizontal))
    p_los = 1 / (1 + 9.61 * math.exp(-0.16 * (elev - 9.61)))
    gain = p_los * XI / (height**2 + horizontal**2)
    return B * math.log2(1 + gain * P / (B * N0))


def one_uav_scenario(**uavs):
    base = {"count": 1, "start_cells": [[0, 0]], "start_levels": [50]}
    return tiny_scenario(slots=2, uavs={**base, **uavs}, ris={"amplitude": 0.0},
                         gts={"positions_m": [[0.0, 0.0]], "demand_bits": [3.0e8]})


def test_hand_worked_plan() -> None:
    sc = one_uav_scenario()
    plan = Plan(cells=np.array([[[0, 0]], [[0, 0]], [[1, 0]]]), levels=np.array([[50], [50], [50]]),
                slot_s=np.array([2.0, 1.0]), ma=np.zeros((2, 1), np.int64), votes=np.zeros((2, 1), np.int64),
                phases=np.zeros((2, 1, 4)))
    ev = evaluate(sc, plan)
    # slot 1: hover 2 s at 168.484 W; slot 2: 10 m east in 1 s, 10 m/s at 128.257 W
    assert ev.energy_j == pytest.approx(2 * 168.484 + 128.257, abs=2e-3)
    # slot 1 overhead at 100 m; slot 2 at 10 m horizontal offset (the rate uses the slot's end position)
    bits = 2 * _rate(100.0, 0.0) + 1 * _rate(100.0, 10.0)
    assert ev.bits_per_gt[0] == pytest.approx(bits, rel=1e-12)
    assert ev.energy_per_bit_j == pytest.approx(ev.energy_j / bits, rel=1e-12)
    assert ev.energy_per_useful_bit_j == pytest.approx(ev.energy_j / min(bits, 3.0e8), rel=1e-12)
    assert ev.c2_satisfied_fraction == 0.0
    assert ev.c2_shortfall_bits == pytest.approx(3.0e8 - bits)
    assert ev.mission_time_s == 3.0
    assert ev.other_constraints_met and ev.violations == []
    assert not ev.c2_feasible and not ev.feasible     # C2 is part of feasible, and no demand is met


def test_bits_count_once_per_gt_and_useful_bits_cap_at_demand() -> None:
    sc = tiny_scenario(gts={"positions_m": [[0.0, 0.0], [50.0, 50.0]], "demand_bits": [1.0, 1e12]})
    ev = evaluate(sc, hover_plan(sc))
    assert ev.bits_per_gt[1] == 0.0  # every vote went to GT 0
    assert ev.energy_per_useful_bit_j == pytest.approx(ev.energy_j / 1.0)
    assert ev.c2_satisfied_fraction == 0.5


def test_no_useful_bits_gives_null_energy_per_useful_bit() -> None:
    sc = tiny_scenario(gts={"positions_m": [[0.0, 0.0], [50.0, 50.0]], "demand_bits": [0.0, 0.0]})
    doc = evaluate(sc, hover_plan(sc)).to_json_dict()
    assert doc["energy_per_useful_bit_j"] is None          # every demand is 0: no bit is useful (M18b undefined)
    assert doc["energy_per_bit_j"] == pytest.approx(doc["energy_j"] / sum(doc["bits_per_gt"]))
    assert doc["c2_satisfied_fraction"] == 1.0 and doc["c2_shortfall_bits"] == 0.0


def _codes(ev):
    return [(v.constraint, v.uav, v.slot) for v in ev.violations]


def test_speed_limits_c3_c4() -> None:
    sc = one_uav_scenario(vmax_h_mps=5.0, vmax_v_mps=1.0)
    plan = Plan(cells=np.array([[[0, 0]], [[1, 0]], [[1, 0]]]), levels=np.array([[50], [50], [51]]),
                slot_s=np.array([1.0, 1.0]), ma=np.zeros((2, 1), np.int64), votes=np.zeros((2, 1), np.int64),
                phases=np.zeros((2, 1, 4)))
    ev = evaluate(sc, plan)
    assert _codes(ev) == [("C3", 0, 1), ("C4", 0, 2)]
    assert ev.violations[0].amount == pytest.approx(5.0)   # 10 m/s against 5 m/s
    assert ev.violations[1].amount == pytest.approx(1.0)   # 2 m/s against 1 m/s
    assert not ev.other_constraints_met and not ev.feasible


def test_grid_level_and_step_rules_c5() -> None:
    sc = tiny_scenario(grid={"level_max": 50})
    plan = hover_plan(sc)
    cells, levels = plan.cells.copy(), plan.levels.copy()
    cells[1, 0] = [1, 1]            # UAV 0, slot 1: diagonal step (one cell too many)
    cells[2:, 0] = [1, 1]
    levels[3, 1] = 51               # UAV 1, slot 3: one level above level_max 50 (a single-level step is fine)
    cells[3, 1] = [5, 7]            # UAV 1, slot 3: two cells in one slot
    ev = evaluate(sc, dataclasses.replace(plan, cells=cells, levels=levels, slot_s=np.full(3, 3.0)))
    # UAV 0 slot 1: a diagonal step is one cell (10 m) too many and 14.1 m in 3 s stays under 10 m/s;
    # UAV 1 slot 3: 2 cells in one slot (10 m too far), one level (2 m) above the range
    assert [(v.constraint, v.uav, v.slot, v.amount) for v in ev.violations] == [
        ("C5", 0, 1, 10.0), ("C5", 1, 3, 2.0), ("C5", 1, 3, 10.0)]


def test_off_grid_c5() -> None:
    sc = tiny_scenario()
    plan = hover_plan(sc)
    cells = plan.cells.copy()
    cells[1:, 0] = [-1, 0]
    ev = evaluate(sc, dataclasses.replace(plan, cells=cells))
    off = [v for v in ev.violations if v.constraint == "C5"]
    assert [(v.uav, v.slot, v.amount) for v in off] == [(0, 1, 10.0), (0, 2, 10.0), (0, 3, 10.0)]


def test_slot_duration_c6() -> None:
    sc = tiny_scenario()
    ev = evaluate(sc, dataclasses.replace(hover_plan(sc), slot_s=np.array([0.5, 2.0, 3.5])))
    assert [(v.constraint, v.slot, v.amount) for v in ev.violations] == [("C6", 1, 0.5), ("C6", 3, 0.5)]


def test_phase_range_c7_half_open() -> None:
    sc = tiny_scenario()
    phases = np.zeros((3, 2, 4))
    phases[0, 1, 2] = math.pi          # +pi itself is outside [-pi, pi)
    phases[2, 0, 0] = -math.pi         # -pi is inside
    phases[2, 0, 1] = 4.0
    ev = evaluate(sc, dataclasses.replace(hover_plan(sc), phases=phases))
    assert [(v.constraint, v.uav, v.slot) for v in ev.violations] == [("C7", 1, 1), ("C7", 0, 3)]
    assert ev.violations[1].amount == pytest.approx(4.0 - math.pi)


def test_required_final_position() -> None:
    sc = tiny_scenario(uavs={"final_cells": [[0, 0], [5, 7]], "final_required": True})
    ev = evaluate(sc, hover_plan(sc))
    assert [(v.constraint, v.uav, v.slot, v.amount) for v in ev.violations] == [("final", 1, 3, 20.0)]


def test_kinematic_rounding_is_not_a_violation() -> None:
    t = 10.0 / 3.0 * (1 + 1e-15)
    sc = one_uav_scenario(vmax_h_mps=10.0 / 3.0, slot_max_s=3.5)
    plan = Plan(cells=np.array([[[0, 0]], [[1, 0]], [[2, 0]]]), levels=np.full((3, 1), 50),
                slot_s=np.array([3.0, t]), ma=np.zeros((2, 1), np.int64), votes=np.zeros((2, 1), np.int64),
                phases=np.zeros((2, 1, 4)))
    assert evaluate(sc, plan).other_constraints_met


@pytest.mark.parametrize(("field", "value", "key"), [
    ("ma", 1, "ma[1][0]"), ("votes", 2, "votes[1][0]"), ("votes", -1, "votes[1][0]")])
def test_indices_out_of_range_are_input_errors(field: str, value: int, key: str) -> None:
    sc = tiny_scenario()
    plan = hover_plan(sc)
    arr = getattr(plan, field).copy()
    arr[1, 0] = value
    with pytest.raises(PlanError) as err:
        evaluate(sc, dataclasses.replace(plan, **{field: arr}), source="p.json")
    assert err.value.key == key
    assert "slot 2, UAV 0" in str(err.value) and str(err.value).startswith("p.json: ")


def test_wrong_start_is_an_input_error() -> None:
    sc = tiny_scenario()
    plan = hover_plan(sc)
    cells = plan.cells.copy()
    cells[0, 1] = [4, 5]
    with pytest.raises(PlanError, match=r"cells\[0\]\[1\]"):
        evaluate(sc, dataclasses.replace(plan, cells=cells))


def test_evaluator_never_modifies_the_plan() -> None:
    sc = tiny_scenario()
    plan = hover_plan(sc)
    phases = np.full((3, 2, 4), 5.0)
    plan = dataclasses.replace(plan, phases=phases)
    before = {k: getattr(plan, k).copy() for k in ("cells", "levels", "slot_s", "ma", "votes", "phases")}
    evaluate(sc, plan)
    for key, value in before.items():
        np.testing.assert_array_equal(getattr(plan, key), value)
