"""Cells (M25-M27): the format and its checks, a two-cell case by hand, a plain-loop reference on a random multi-cell
plan, the environment against the evaluator, the heuristics, and one cell reproducing the committed records."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from sagin_bench.env import Actions, BatchedEnv, EnvOptions
from sagin_bench.errors import ScenarioError
from sagin_bench.evaluate import evaluate
from sagin_bench.plan import Plan
from sagin_bench.results import ResultStore
from sagin_bench.scenario import Scenario, load_scenario, scenario_from_dict
from sagin_bench.solver import load_solver
from tests.conftest import tiny_doc

ROOT = Path(__file__).resolve().parent.parent
RIS_0 = [45.0, 45.0, 25.0]
RIS_1 = [10.0, 10.0, 25.0]


def two_cell_doc(**updates: object) -> dict:
    """``tiny_doc`` with one slot, a one-element RIS, GT 0 in cell 0 (RIS at RIS_0) and GT 1 in cell 1 (RIS_1)."""
    doc = tiny_doc(slots=1, ris={"rows": 1, "cols": 1}, **updates)
    doc["cells"] = {"gt_cells": [0, 1], "ris_positions_m": [RIS_0, RIS_1]}
    return doc


def hover_one_slot(votes: list[int], phases: list[float]) -> Plan:
    """Both UAVs of ``tiny_doc`` hover one 2 s slot at their start (UAV 0 above GT 0, UAV 1 above GT 1)."""
    cells = np.array([[[0, 0], [5, 5]]] * 2, dtype=np.int64)
    return Plan(cells=cells, levels=np.full((2, 2), 50, dtype=np.int64), slot_s=np.array([2.0]),
                ma=np.zeros((1, 2), np.int64), votes=np.array([votes], dtype=np.int64),
                phases=np.array(phases, dtype=np.float64).reshape(1, 2, 1))


# ---- the format ------------------------------------------------------------------------------------------------


def test_a_one_cell_table_is_the_scenario_without_cells() -> None:
    plain = scenario_from_dict(tiny_doc(slots=1), "tiny")
    doc = tiny_doc(slots=1)
    doc["cells"] = {"gt_cells": [0, 0], "ris_positions_m": [RIS_0]}
    table = scenario_from_dict(doc, "tiny")
    assert "cells" not in plain.to_json_dict() and table.to_json_dict()["cells"] == doc["cells"]
    rng = np.random.default_rng(1)
    plan = hover_one_slot([1, 0], [0.3, -1.2])
    plan = Plan(**{**plan.__dict__, "phases": rng.uniform(-math.pi, math.pi, (1, 2, 4))})
    assert evaluate(plain, plan).to_json_dict() == evaluate(table, plan).to_json_dict()


@pytest.mark.parametrize(("cells", "message"), [
    ({"gt_cells": [0], "ris_positions_m": [RIS_0, RIS_1]}, r"^tiny: cells\.gt_cells: has 1 entries but there are 2"),
    ({"gt_cells": [0, 2], "ris_positions_m": [RIS_0, RIS_1]}, r"^tiny: cells\.gt_cells\[1\]: cell 2 does not exist"),
    ({"gt_cells": [0, 0], "ris_positions_m": [RIS_0, RIS_1]}, r"^tiny: cells\.gt_cells: cell 1 has no GT"),
    ({"gt_cells": [0, 1], "ris_positions_m": [RIS_1, RIS_0]}, r"^tiny: cells\.ris_positions_m\[0\]: .*ris\.position_m"),
    ({"gt_cells": [0, 1], "ris_positions_m": [RIS_0, [1.0, 2.0, 0.0]]},
     r"^tiny: cells\.ris_positions_m\[1\]\[2\]: RIS height 0\.0 m"),
    ({"gt_cells": [0, 1], "ris_positions_m": [RIS_0, [10.0, 10.0, 100.0]]},
     r"^tiny: cells\.ris_positions_m\[1\]: UAV 0 can reach the RIS"),
    ({"gt_cells": [0, -1], "ris_positions_m": [RIS_0, RIS_1]}, r"^tiny: cells\.gt_cells\[1\]: Input should be greater"),
    ({"gt_cells": [0, 1], "ris_positions_m": [RIS_0, RIS_1], "bands": 2}, r"^tiny: cells\.bands: unknown key"),
])
def test_bad_cells_are_one_line_errors_naming_the_field(cells: dict, message: str) -> None:
    doc = tiny_doc()
    doc["cells"] = cells
    with pytest.raises(ScenarioError, match=message) as err:
        scenario_from_dict(doc, "tiny")
    assert "\n" not in str(err.value)


# ---- a two-cell case by hand -------------------------------------------------------------------------------------


def _rate(gain: float) -> float:
    """M15 with the tiny radio: B = 2 MHz, P = 0.5 W, N0 = 10^-19.9 W/Hz."""
    return 2e6 * math.log2(1 + gain * 0.5 / (2e6 * 10 ** -19.9))


XI = 10 ** 0.3
P_LOS_OVERHEAD = 1 / (1 + 9.61 * math.exp(-0.16 * (90 - 9.61)))   # M9 at 90 degrees


def test_two_cells_by_hand() -> None:
    sc = scenario_from_dict(two_cell_doc(), "two")
    # UAV j hovers 100 m above GT j and votes for it: each cell is served by its own UAV only (M26), through its
    # own RIS (M27). One element, one voter: |theta_bar| = 1, |h|^2 = xi^2 / (d_ur^2 d_rg^2).
    # cell 0: d_ur^2 = 45^2 + 45^2 + 75^2 = 9675, d_rg^2 = 45^2 + 45^2 + 25^2 = 4675
    # cell 1: d_ur^2 = 40^2 + 40^2 + 75^2 = 8825, d_rg^2 = 40^2 + 40^2 + 25^2 = 3825
    gain_0 = P_LOS_OVERHEAD * XI / 100**2 + (1 - P_LOS_OVERHEAD) * XI**2 / (9675 * 4675)
    gain_1 = P_LOS_OVERHEAD * XI / 100**2 + (1 - P_LOS_OVERHEAD) * XI**2 / (8825 * 3825)
    ev = evaluate(sc, hover_one_slot([0, 1], [0.7, -2.0]))
    assert ev.bits_per_gt == pytest.approx([2.0 * _rate(gain_0), 2.0 * _rate(gain_1)], rel=1e-12)
    assert ev.served_gt.tolist() == [[0, 1]]
    assert ev.energy_per_bit_j == pytest.approx(ev.energy_j / sum(ev.bits_per_gt), rel=1e-15)   # M18 over all cells
    # the same UAVs in one cell: one GT per slot for the whole fleet, as today (M16)
    one = scenario_from_dict(tiny_doc(slots=1, ris={"rows": 1, "cols": 1}), "one")
    assert evaluate(one, hover_one_slot([0, 1], [0.7, -2.0])).bits_per_gt[1] == 0.0


def test_a_cell_without_voters_schedules_nobody_and_its_voters_share_its_ris() -> None:
    sc = scenario_from_dict(two_cell_doc(), "two")
    # both vote GT 0: cell 1 has no voter (0 bits); GT 0 sums both UAVs (M14 over S_0), through RIS 0 with
    # theta_bar = (e^0 + e^0) / 2 = 1. UAV 1 at (50, 50, 100): rho = 50 sqrt 2, d^2 = 15000; d_ur^2 = 5^2 + 5^2 + 75^2.
    elevation = math.degrees(math.atan2(100, 50 * math.sqrt(2)))
    p_los_1 = 1 / (1 + 9.61 * math.exp(-0.16 * (elevation - 9.61)))
    gain = (P_LOS_OVERHEAD * XI / 100**2 + (1 - P_LOS_OVERHEAD) * XI**2 / (9675 * 4675)
            + p_los_1 * XI / 15000 + (1 - p_los_1) * XI**2 / (5675 * 4675))
    plan = hover_one_slot([0, 0], [0.0, 0.0])
    ev = evaluate(sc, plan)
    assert ev.bits_per_gt == pytest.approx([2.0 * _rate(gain), 0.0], rel=1e-12)
    assert ev.served_gt.tolist() == [[0, -1]] and ev.served_rate_bps[0, 1] == 0.0
    # and that is the one-cell model's answer, where both UAVs serve GT 0 through the one RIS
    one = scenario_from_dict(tiny_doc(slots=1, ris={"rows": 1, "cols": 1}), "one")
    assert evaluate(one, plan).bits_per_gt == pytest.approx(ev.bits_per_gt, rel=1e-14)


# ---- an independent plain-loop reference ---------------------------------------------------------------------------


def multi_cell_scenario() -> Scenario:
    """J = 4, K = 5, C = 3, a 2 x 3 RIS per cell, Q = 3, N = 4."""
    doc = tiny_doc(
        slots=4, ris={"rows": 2, "cols": 3},
        uavs={"count": 4, "start_cells": [[0, 0], [5, 5], [9, 2], [3, 8]], "start_levels": [40, 50, 35, 55]},
        gts={"positions_m": [[0.0, 0.0], [50.0, 50.0], [88.0, 15.0], [20.0, 75.0], [61.0, 33.0]],
             "demand_bits": [1e6, 2e6, 1e6, 3e6, 5e5]},
        antenna={"offsets_m": [[-0.05, 0.0], [0.0, 0.0], [0.05, 0.02]]})
    doc["cells"] = {"gt_cells": [0, 1, 2, 1, 2], "ris_positions_m": [RIS_0, [80.5, 20.5, 30.0], [15.5, 70.5, 21.0]]}
    return scenario_from_dict(doc, "multi")


def random_plan(sc: Scenario, rng: np.random.Generator) -> Plan:
    """A random plan of one-cell / one-level moves (within C3, C4), random votes, MA positions and phases."""
    n, j = sc.num_slots, sc.num_uavs
    steps = np.array([[0, 1], [0, -1], [1, 0], [-1, 0], [0, 0]])
    cells = [np.asarray(sc.uavs.start_cells)]
    levels = [np.asarray(sc.uavs.start_levels)]
    for _ in range(n):
        cells.append(np.clip(cells[-1] + steps[rng.integers(0, 5, j)], 0, 9))
        levels.append(np.clip(levels[-1] + rng.integers(-1, 2, j), 30, 60))
    return Plan(cells=np.stack(cells).astype(np.int64), levels=np.stack(levels).astype(np.int64),
                slot_s=rng.uniform(1.0, 3.0, n), ma=rng.integers(0, sc.num_ma_positions, (n, j)),
                votes=rng.integers(0, sc.num_gts, (n, j)),
                phases=rng.uniform(-math.pi, math.pi, (n, j, sc.num_ris_elements)))


def _bits_reference(sc: Scenario, plan: Plan) -> list[float]:
    """M8-M17 with M25-M27, slot by slot, cell by cell, UAV by UAV and element by element, straight from model.md."""
    radio, ris, g = sc.radio, sc.ris, sc.grid
    lam, xi = radio.wavelength_m, radio.xi
    cell_of = sc.cells.gt_cells
    bits = [0.0] * sc.num_gts

    def response(p: np.ndarray, r: np.ndarray) -> list[complex]:
        u = (p - r) / np.linalg.norm(p - r)
        out = []
        for m in range(ris.rows * ris.cols):
            m_r, m_c = divmod(m, ris.cols)
            out.append(math.sqrt(xi) / np.linalg.norm(p - r)
                       * complex(np.exp(-1j * 2 * math.pi / lam * (m_r * ris.row_spacing_m * u[0]
                                                                   + m_c * ris.col_spacing_m * u[1]))))
        return out

    for n in range(plan.num_slots):
        for c, r_c in enumerate(sc.cells.ris_positions_m):
            voters = [j for j in range(sc.num_uavs) if cell_of[plan.votes[n, j]] == c]
            if not voters:
                continue
            counts = {k: sum(plan.votes[n, j] == k for j in voters) for k in range(sc.num_gts) if cell_of[k] == c}
            served = min(counts, key=lambda k: (-counts[k], k))
            r = np.array(r_c)
            w = np.array([*sc.gts.positions_m[served], 0.0])
            theta = [sum(np.exp(1j * plan.phases[n, j, m]) for j in voters) / len(voters)
                     for m in range(ris.rows * ris.cols)]
            g_rg = response(w, r)
            gain = 0.0
            for j in voters:
                ix, iy = plan.cells[n + 1, j]
                dx, dy = sc.antenna.offsets_m[plan.ma[n, j]]
                a = np.array([ix * g.cell_m + dx, iy * g.cell_m + dy, plan.levels[n + 1, j] * g.level_m])
                elev = math.degrees(math.atan2(a[2], math.hypot(a[0] - w[0], a[1] - w[1])))
                p_los = 1.0 / (1.0 + radio.los_a * math.exp(-radio.los_b * (elev - radio.los_a)))
                g_ur = response(a, r)
                h = ris.amplitude * sum(g_rg[m] * theta[m] * g_ur[m] for m in range(len(theta)))
                gain += p_los * xi / np.linalg.norm(a - w) ** 2 + (1 - p_los) * abs(h) ** 2
            snr = gain * sc.uavs.tx_power_w / (radio.bandwidth_hz * radio.noise_psd_w_per_hz)
            bits[served] += plan.slot_s[n] * radio.bandwidth_hz * math.log2(1 + snr)
    return bits


def test_evaluator_equals_the_plain_loop_reference_on_random_multi_cell_plans() -> None:
    sc, rng = multi_cell_scenario(), np.random.default_rng(7)
    for _ in range(3):
        plan = random_plan(sc, rng)
        ev = evaluate(sc, plan)
        assert ev.other_constraints_met
        assert ev.bits_per_gt == pytest.approx(_bits_reference(sc, plan), rel=1e-10)
        assert ev.served_gt.shape == (sc.num_slots, 3)


# ---- the environment and the heuristics ------------------------------------------------------------------------


@pytest.mark.parametrize("ris_mode", ["full", "gradient", "aligned"])
def test_environment_bits_equal_the_evaluators_on_multi_cell_episodes(ris_mode: str) -> None:
    sc, b = multi_cell_scenario(), 3
    env = BatchedEnv(sc, b, EnvOptions(ris_mode=ris_mode, observation="extended"), dtype=torch.float64)
    assert env.obs_dim == 4 + 4 * sc.num_gts          # each GT's cell is observed with cells
    rng = np.random.default_rng(2)
    j, u = sc.num_uavs, sc.uavs
    while not env.done:
        ints = lambda high: torch.from_numpy(rng.integers(0, high, (b, j)))  # noqa: E731
        env.step(Actions(hor=ints(5), ver=ints(3), ma=ints(sc.num_ma_positions), vote=ints(sc.num_gts),
                         slot=torch.from_numpy(rng.uniform(u.slot_min_s, u.slot_max_s, (b, j))),
                         phase=torch.from_numpy(rng.uniform(-math.pi, math.pi, (b, j, env.phase_dim)))))
    for copy in range(b):
        ev = evaluate(sc, env.recorded_plan(copy))
        assert ev.bits_per_gt == pytest.approx(env.bits_per_gt[copy].tolist(), rel=1e-9)
        assert ev.energy_j == pytest.approx(float(env.energy_per_uav_j[copy].sum()), rel=1e-12)


@pytest.mark.parametrize("ris_mode", ["full", "aligned"])
def test_the_pettingzoo_and_torchrl_envs_conform_on_a_multi_cell_scenario(ris_mode: str) -> None:
    from pettingzoo.test import parallel_api_test
    from torchrl.envs.utils import check_env_specs

    from sagin_bench.env import parallel_env
    from sagin_bench.env.torchrl_env import SaginTorchRLEnv
    from tests.test_env_pettingzoo import _ignore_expected
    with warnings.catch_warnings():
        _ignore_expected()
        parallel_api_test(parallel_env(multi_cell_scenario(), ris_mode=ris_mode, observation="extended"),
                          num_cycles=20)
    check_env_specs(SaginTorchRLEnv(multi_cell_scenario(), num_envs=2, ris_mode=ris_mode), seed=0)


def test_one_cell_keeps_the_observation_shape() -> None:
    sc = load_scenario("paper", 0)
    assert BatchedEnv(sc, 1, EnvOptions(observation="extended")).obs_dim == 4 + 3 * sc.num_gts


def two_cell_dense_gts() -> Scenario:
    """dense_gts instance 0 split at the median x into two cells, the second RIS 137 m east of the first."""
    sc = load_scenario("dense_gts", 0)
    doc, (x0, y0, z0) = sc.to_json_dict(), sc.ris.position_m
    xs = np.asarray(sc.gts.positions_m)[:, 0]
    doc["cells"] = {"gt_cells": [int(x > np.median(xs)) for x in xs], "ris_positions_m": [[x0, y0, z0],
                                                                                          [x0 + 137.0, y0, z0]]}
    return scenario_from_dict(doc, "dense_gts two cells")


@pytest.mark.parametrize("name", ["hover", "tour"])
def test_heuristics_serve_every_cell_at_once(name: str) -> None:
    sc = two_cell_dense_gts()
    ev = evaluate(sc, load_solver(name).solve(sc, 0, "smoke").plan)
    assert ev.other_constraints_met
    served = ev.served_gt
    assert ((served >= 0).all(axis=1)).mean() > 0.5         # most slots serve a GT in both cells
    one = load_scenario("dense_gts", 0)
    assert sum(ev.bits_per_gt) > 1.5 * sum(evaluate(one, load_solver(name).solve(one, 0, "smoke").plan).bits_per_gt)


def test_the_oracles_refuse_a_multi_cell_instance_in_one_line() -> None:
    with pytest.raises(ValueError, match=r"^did not start: sca_oracle models one cell .* 3 cells \(M25\)$"):
        load_solver("sca_oracle").solve(multi_cell_scenario(), 0, "smoke")


# ---- one cell is today's model, bit for bit -----------------------------------------------------------------


@pytest.fixture(scope="module")
def committed_records():
    return ResultStore(ROOT / "results").load()


@pytest.mark.parametrize("family", ["deep_urban", "dense_gts", "fixed_antenna", "no_ris", "paper", "sparse_wide",
                                    "swarm"])
def test_one_cell_replays_the_committed_records_bit_for_bit(committed_records, family: str) -> None:
    sc = load_scenario(family, 0)
    solvers = ["hover"] + (["tour", "mappo_greedy"] if family in ("paper", "dense_gts") else [])
    for name in solvers:
        df = committed_records
        record = df[(df.solver == name) & (df.instance == 0) & (df.family == family) & (df.seed == 0)].iloc[0]
        ev = evaluate(sc, load_solver(name).solve(sc, 0, record.budget).plan)
        assert ev.energy_j == record.energy_j and ev.bits_per_gt == json.loads(record.bits_per_gt), name
