"""The decomposed oracle (``solvers.cell_oracle``, issue 36): quotas, assignment, sub-instances that fly in the full
instance exactly as alone, the duration LP, and a whole solve on a small two-cell instance."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sagin_bench.bound import energy_per_bit_bound
from sagin_bench.evaluate import evaluate, relative_shortfall
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.scenario.model import scenario_from_dict
from sagin_bench.scenario.scaling import member_path
from sagin_bench.system import SystemModel
from solvers.cell_oracle import CellOracleSolver, assign_uavs, cell_quotas, cell_subscenario, combine, durations_lp
from solvers.heuristics import HoverSolver, NearestGtSolver, PatrolSolver, TourSolver
from solvers.schedule import play


def small_two_cell(slots: int = 30, gts_per_cell: int = 6) -> Scenario:
    """``scale_j8`` instance 0 (two cells of 4 UAVs) cut to ``slots`` slots and ``gts_per_cell`` GTs per cell, with
    30 % of the series' load per cell and slot (its demands x 0.3 x 16 / ``gts_per_cell`` x ``slots`` / 100)."""
    sc = load_scenario(str(member_path(8)), 0)
    doc = sc.to_json_dict()
    cells = np.asarray(sc.gt_cells)
    keep = np.concatenate([np.flatnonzero(cells == c)[:gts_per_cell] for c in range(2)])
    doc["slots"] = slots
    scale = 0.3 * 16 / gts_per_cell * slots / 100
    doc["gts"] = {"positions_m": np.asarray(sc.gts.positions_m)[keep].tolist(),
                  "demand_bits": (np.asarray(sc.gts.demand_bits)[keep] * scale).tolist()}
    doc["cells"]["gt_cells"] = cells[keep].tolist()
    return scenario_from_dict(doc, "small two-cell")


def test_quotas_follow_demand_with_a_uav_for_every_cell() -> None:
    sc = small_two_cell()
    assert cell_quotas(sc).tolist() == [4, 4]          # the cells' demands are close: 8 UAVs split evenly
    doc = sc.to_json_dict()
    doc["gts"]["demand_bits"] = [1e6 if c == 0 else 0.0 for c in sc.gt_cells]
    lopsided = scenario_from_dict(doc, "lopsided")
    assert cell_quotas(lopsided).tolist() == [7, 1]    # every cell keeps one UAV, the rest follow the demand


def test_assignment_gives_each_cell_its_quota_of_the_nearest_uavs() -> None:
    sc = small_two_cell()
    owner = assign_uavs(sc, np.array([4, 4]))
    assert np.bincount(owner).tolist() == [4, 4]
    starts = (np.asarray(sc.uavs.start_cells) + 0.5) * sc.grid.cell_m
    gts, cells = np.asarray(sc.gts.positions_m), np.asarray(sc.gt_cells)
    centre = np.array([gts[cells == c].mean(axis=0) for c in range(2)])
    cost = lambda o: np.hypot(*(starts - centre[o]).T).sum()                       # noqa: E731
    for a in np.flatnonzero(owner == 0):                # no swap of two UAVs between the cells lowers the cost
        for b in np.flatnonzero(owner == 1):
            swapped = owner.copy()
            swapped[[a, b]] = owner[[b, a]]
            assert cost(owner) <= cost(swapped) + 1e-9


def test_cell_plans_fly_in_the_full_instance_as_they_do_alone() -> None:
    """Each cell's sub-instance played alone, then combined: every GT gets the bits it got alone and the fleet
    spends the cells' energies summed (the cells share nothing with equal slot durations, M26, M27)."""
    sc = small_two_cell()
    owner = assign_uavs(sc, cell_quotas(sc))
    parts = [cell_subscenario(sc, c, np.flatnonzero(owner == c)) for c in range(2)]
    assert all(p.scenario.num_cells == 1 and p.scenario.grid.nx < sc.grid.nx for p in parts)
    alone = [play(p.scenario, HoverSolver(), "hover").plan for p in parts]
    assert np.array_equal(alone[0].slot_s, alone[1].slot_s)
    full = evaluate(sc, combine(sc, parts, alone))
    assert full.other_constraints_met
    bits = np.zeros(sc.num_gts)
    energy = 0.0
    for part, plan in zip(parts, alone, strict=True):
        ev = evaluate(part.scenario, plan)
        bits[part.gts] = ev.bits_per_gt
        energy += ev.energy_j
    assert np.allclose(full.bits_per_gt, bits, rtol=1e-9)
    assert full.energy_j == pytest.approx(energy, rel=1e-9)


def test_the_duration_lp_keeps_every_gts_bits_and_lowers_energy_per_bit() -> None:
    sc = small_two_cell()
    model = SystemModel.build(sc)
    owner = assign_uavs(sc, cell_quotas(sc))
    parts = [cell_subscenario(sc, c, np.flatnonzero(owner == c)) for c in range(2)]
    toured = combine(sc, parts, [play(p.scenario, TourSolver(), "tour").plan for p in parts])
    plan = dataclasses.replace(toured, slot_s=np.full(sc.num_slots, sc.uavs.slot_max_s))     # the longest slots
    before = evaluate(sc, plan, model=model)
    slot_s = durations_lp(sc, model, plan, before)
    after = evaluate(sc, dataclasses.replace(plan, slot_s=slot_s), model=model)
    assert after.other_constraints_met
    floor = np.minimum(before.bits_per_gt, sc.gts.demand_bits)
    assert (np.asarray(after.bits_per_gt) >= floor * (1 - 1e-9)).all()
    assert after.energy_per_bit_j <= before.energy_per_bit_j * (1 + 1e-9)
    assert not np.allclose(slot_s, plan.slot_s)          # it did choose other durations


@pytest.fixture(scope="module")
def solved() -> tuple[Scenario, object]:
    sc = small_two_cell(slots=12, gts_per_cell=3)
    return sc, CellOracleSolver().solve(sc, 0, "smoke")


def test_the_decomposed_oracle_plans_two_cells_no_worse_than_the_heuristics(solved) -> None:
    sc, result = solved
    ev = evaluate(sc, result.plan)
    assert ev.other_constraints_met
    demand = np.asarray(sc.gts.demand_bits)
    key = lambda e: (not e.c2_feasible, relative_shortfall(e.bits_per_gt, demand), e.energy_per_bit_j)  # noqa: E731
    for heuristic in (HoverSolver, NearestGtSolver, PatrolSolver, TourSolver):
        other = evaluate(sc, heuristic().solve(sc, 0, "smoke").plan)
        assert key(ev) <= key(other), heuristic.name
    bound = energy_per_bit_bound(sc)
    assert ev.energy_per_bit_j >= (bound.energy_per_bit_j if ev.c2_feasible else bound.demand_free_energy_per_bit_j)
    assert result.info.extra["cells"] == 2 and result.info.extra["uavs_per_cell"] == "4,4"


def test_the_runner_runs_cell_oracle_by_default_only_on_families_of_several_cells(tmp_path) -> None:
    from sagin_bench.run import check_arguments
    from sagin_bench.scenario.scaling import member_path

    one = check_arguments(["--scenario", "dense_gts", "--instances", "0", "--out", str(tmp_path / "a")])
    assert "sca_oracle" in one.solvers and "cell_oracle" not in one.solvers
    named = check_arguments(["--scenario", "dense_gts", "--instances", "0", "--solvers", "cell_oracle",
                             "--out", str(tmp_path / "b")])
    assert named.solvers == ["cell_oracle"]                         # named, it runs on one cell too
    four = check_arguments(["--scenario", str(member_path(16)), "--instances", "0", "--out", str(tmp_path / "c")])
    assert "cell_oracle" in four.solvers                             # scale_j16: 4 cells
