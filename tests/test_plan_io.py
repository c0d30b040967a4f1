"""sagin-plan/1 files: JSON and .npz carry the same plan; the evaluate CLI prints exactly the documented keys."""

import json

import numpy as np
import pytest

from sagin_bench.evaluate import evaluate
from sagin_bench.evaluate.__main__ import main as evaluate_main
from sagin_bench.plan import load_plan, save_plan
from sagin_bench.scenario import load_scenario
from tests.conftest import hover_plan, tiny_doc, tiny_scenario

RESULT_KEYS = ["energy_j", "energy_per_uav_j", "bits_per_gt", "energy_per_bit_j", "energy_per_useful_bit_j",
               "c2_satisfied_fraction", "c2_shortfall_bits", "mission_time_s", "c2_feasible", "other_constraints_met",
               "feasible", "violations", "undefined"]


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_round_trip(suffix: str, tmp_path) -> None:
    sc = tiny_scenario()
    plan = hover_plan(sc)
    plan = type(plan)(**{**plan.__dict__, "phases": np.random.default_rng(0).uniform(-3, 3, plan.phases.shape),
                         "solver": "hover", "meta": {"seed": 3, "family": "tiny"}})
    path = tmp_path / f"plan{suffix}"
    save_plan(plan, path)
    back = load_plan(path)
    for key in ("cells", "levels", "slot_s", "ma", "votes", "phases"):
        np.testing.assert_array_equal(getattr(back, key), getattr(plan, key))
        assert getattr(back, key).dtype == getattr(plan, key).dtype
    assert back.solver == "hover" and back.meta == {"seed": 3, "family": "tiny"}
    assert evaluate(sc, back).to_json_dict() == evaluate(sc, plan).to_json_dict()
    assert not list(tmp_path.glob(".*.tmp"))  # atomic write leaves no temporary behind


def test_evaluate_cli_json_has_exactly_the_documented_keys(tmp_path, capsys) -> None:
    scenario_path = tmp_path / "tiny.json"
    scenario_path.write_text(json.dumps(tiny_doc(uavs={"final_cells": [[0, 0], [5, 4]], "final_required": True})))
    plan_path = tmp_path / "plan.json"
    save_plan(hover_plan(tiny_scenario()), plan_path)
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(plan_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc) == RESULT_KEYS
    assert doc["feasible"] is False and doc["other_constraints_met"] is False
    assert doc["violations"] == [{"constraint": "final", "uav": 1, "slot": 3, "amount": 10.0}]
    assert len(doc["energy_per_uav_j"]) == 2 and len(doc["bits_per_gt"]) == 2


def test_evaluate_cli_summary_on_a_family(tmp_path, capsys) -> None:
    sc = load_scenario("paper", 0)
    plan_path = tmp_path / "hover.npz"
    save_plan(hover_plan(sc), plan_path)
    assert evaluate_main(["--scenario", "paper", "--instance", "0", "--plan", str(plan_path)]) == 0
    out = capsys.readouterr().out
    assert "energy per bit" in out and "6 GTs satisfied" in out and "C1, C3-C8 met     yes" in out
    # hovering 10 UAVs for 60 slots of 2 s at P(0, 0) = 168.4842 W: 202,181.1 J
    assert "energy            202,181.1 J over 120.0 s" in out
