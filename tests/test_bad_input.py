"""Bad input: exit code 2 and one line naming the file and the key; never a traceback, never a repair."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sagin_bench.errors import PlanError, ScenarioError
from sagin_bench.evaluate import evaluate
from sagin_bench.evaluate.__main__ import main as evaluate_main
from sagin_bench.plan import load_plan, plan_from_dict, save_plan
from sagin_bench.scenario import scenario_from_dict
from sagin_bench.scenario.__main__ import main as scenario_main
from sagin_bench.scenario.family import FAMILY_DIR
from tests.conftest import hover_plan, tiny_doc, tiny_scenario

PAPER_TOML = (FAMILY_DIR / "paper.toml").read_text()


def _edit_toml(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


TOML_CASES = [
    ("unknown top-level key", ("slots = 60", "slots = 60\nslotz = 3"), "slotz", "unknown key"),
    ("unknown nested key", ("cell_m = 10.0", "cell_m = 10.0\ncell_size = 1"), "grid.cell_size", "unknown key"),
    ("wrong type", ("slots = 60", 'slots = "60"'), "slots", "valid integer"),
    ("bool for int", ("count = 10", "count = true"), "uavs.count", "valid integer"),
    ("out of range amplitude", ("amplitude = 1.0", "amplitude = 1.5"), "ris.amplitude", "less than or equal"),
    ("cell too long for t_max", ("cell_m = 10.0", "cell_m = 40.0"), "uavs.vmax_h_mps", "slot_max_s"),
    ("level too tall for t_max", ("level_m = 2.0", "level_m = 31.0"), "uavs.vmax_v_mps", "slot_max_s"),
    ("empty level range", ("level_min = 30", "level_min = 101"), "grid.level_min", "empty"),
    ("unreachable L_f", ("final_required = false", "final_required = true"), "uavs.final_cells[0]", "unreachable"),
    ("zero GTs", ("count = 6", "count = 0"), "gts.count", "greater than 0"),
    ("negative demand", ("low_bits = 512000.0", "low_bits = -1.0"), "gts.demand.low_bits", "greater than or equal"),
    ("demand bounds swapped", ("high_bits = 512000.0", "high_bits = 1.0"), "gts.demand.low_bits", "> high_bits"),
    ("start off grid", ("cell = [0, 0]", "cell = [100, 0]"), "uavs.start_cells[0]", "off the"),
    ("start level out of range", ("level = 30", "level = 29"), "uavs.start_levels[0]", "outside"),
    ("infinite value", ("bandwidth_hz = 2.0e6", "bandwidth_hz = inf"), "radio.bandwidth_hz", "finite"),
    ("nan value", ("wavelength_m = 0.1", "wavelength_m = nan"), "radio.wavelength_m", "finite"),
    ("RIS reachable by a UAV", ("slots = 60", "slots = 120"), "ris.position_m", "reach the RIS"),
    ("not TOML", ("[grid]", "[grid"), "<toml>", "not valid TOML"),
]


@pytest.mark.parametrize(("label", "edit", "key", "phrase"), TOML_CASES, ids=[c[0] for c in TOML_CASES])
def test_bad_family_toml(label, edit, key, phrase, tmp_path, capsys) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_edit_toml(PAPER_TOML, *edit))
    assert scenario_main(["show", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert err.startswith(f"error: {path}") and f": {key}: " in err and phrase in err, err


JSON_CASES = [
    ("unknown key", lambda d: d["ris"].update(shape="square"), "ris.shape"),
    ("missing key", lambda d: d["radio"].pop("xi"), "radio.xi"),
    ("zero GTs", lambda d: d["gts"].update(positions_m=[], demand_bits=[]), "gts.positions_m"),
    ("negative demand", lambda d: d["gts"].update(demand_bits=[1.0, -5.0]), "gts.demand_bits[1]"),
    ("demand count", lambda d: d["gts"].update(demand_bits=[1.0]), "gts.demand_bits"),
    ("start count", lambda d: d["uavs"].update(start_levels=[50]), "uavs.start_levels"),
    ("cell not a pair", lambda d: d["uavs"].update(start_cells=[[0, 0, 0], [1, 1]]), "uavs.start_cells[0]"),
    ("float cell", lambda d: d["uavs"].update(start_cells=[[0.5, 0], [1, 1]]), "uavs.start_cells[0][0]"),
    ("wrong format", lambda d: d.update(format="sagin-scenario/2"), "format"),
    ("final required without cells", lambda d: d["uavs"].update(final_required=True), "uavs.final_required"),
    ("RIS on the ground", lambda d: d["ris"].update(position_m=[45.0, 45.0, 0.0]), "ris.position_m[2]"),
]


@pytest.mark.parametrize(("label", "mutate", "key"), JSON_CASES, ids=[c[0] for c in JSON_CASES])
def test_bad_scenario_json(label, mutate, key, tmp_path, capsys) -> None:
    doc = tiny_doc()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    assert scenario_main(["show", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {path}: {key}: "), err


def test_nan_in_scenario_json_is_refused(tmp_path, capsys) -> None:
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(tiny_doc()).replace('"xi": 1.99', '"xi": NaN, "_": 1.99'))
    assert scenario_main(["show", str(path)]) == 2
    assert "NaN is not allowed" in capsys.readouterr().err


def test_unknown_family_lists_the_known_ones(capsys) -> None:
    assert scenario_main(["show", "atlantis"]) == 2
    assert "paper" in capsys.readouterr().err


# ---- plans ----------------------------------------------------------------------------------------

@pytest.fixture
def tiny_files(tmp_path):
    scenario_path = tmp_path / "tiny.json"
    scenario_path.write_text(json.dumps(tiny_doc()))
    return scenario_path, hover_plan(tiny_scenario()).to_json_dict()


PLAN_CASES = [
    ("unknown key", lambda p: p.update(speed=[1]), "speed", "unknown key"),
    ("missing key", lambda p: p.pop("votes"), "votes", "missing key"),
    ("wrong format", lambda p: p.update(format="plan"), "format", "sagin-plan/1"),
    ("float cells", lambda p: p["cells"][1][0].__setitem__(0, 0.5), "cells", "integers"),
    ("bool votes", lambda p: p.update(votes=[[True, False]] * 3), "votes", "numbers"),
    ("ragged phases", lambda p: p["phases"][0][0].pop(), "phases", "rectangular"),
    ("string slot", lambda p: p["slot_s"].__setitem__(0, "2"), "slot_s", "numbers"),
    ("too few slots", lambda p: [p[k].pop() for k in ("slot_s", "ma", "votes", "phases", "cells", "levels")],
     "slot_s", "N = 3"),
    ("inconsistent J", lambda p: p.update(ma=[[0]] * 3), "ma", "does not match"),
    ("ragged ma", lambda p: p["ma"].__setitem__(0, [0]), "ma", "rectangular"),
    ("M mismatch", lambda p: p.update(phases=[[[0.0] * 5] * 2] * 3), "phases", "M = 4"),
    ("vote out of range", lambda p: p["votes"][2].__setitem__(1, 7), "votes[2][1]", "slot 3, UAV 1"),
    ("MA out of range", lambda p: p["ma"][0].__setitem__(0, 1), "ma[0][0]", "C8"),
    ("zero duration", lambda p: p["slot_s"].__setitem__(1, 0.0), "slot_s[1]", "positive"),
    ("wrong start", lambda p: p["levels"][0].__setitem__(1, 49), "levels[0][1]", "starts"),
]


@pytest.mark.parametrize(("label", "mutate", "key", "phrase"), PLAN_CASES, ids=[c[0] for c in PLAN_CASES])
def test_bad_plan_json(label, mutate, key, phrase, tiny_files, tmp_path, capsys) -> None:
    scenario_path, doc = tiny_files
    mutate(doc)
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(doc))
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(plan_path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {plan_path}: {key}: ") and phrase in err, err


def test_nan_phase_in_npz_is_refused(tiny_files, tmp_path) -> None:
    plan = hover_plan(tiny_scenario())
    plan.phases[1, 0, 2] = np.nan
    path = tmp_path / "p.npz"
    save_plan(plan, path)
    with pytest.raises(PlanError, match=r"phases\[1, 0, 2\]: must be finite"):
        load_plan(path)


def test_pickled_npz_is_refused(tmp_path) -> None:
    path = tmp_path / "evil.npz"
    arrays = hover_plan(tiny_scenario()).to_json_dict()
    arrays["phases"] = np.array([object()], dtype=object)
    np.savez(path, **{k: (np.asarray(v) if k != "format" else np.array(v)) for k, v in arrays.items()})
    with pytest.raises(PlanError, match="pickled"):
        load_plan(path)


def test_not_json_and_missing_file(tiny_files, tmp_path, capsys) -> None:
    scenario_path, _ = tiny_files
    bad = tmp_path / "plan.json"
    bad.write_text("{not json")
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(bad)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in capsys.readouterr().err


def test_cli_user_error_prints_no_traceback(tiny_files, tmp_path) -> None:
    scenario_path, doc = tiny_files
    doc["votes"][0][0] = 99
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(doc))
    proc = subprocess.run([sys.executable, "-m", "sagin_bench.evaluate", "--scenario", str(scenario_path),
                           "--plan", str(plan_path), "--json"], capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert str(plan_path) in proc.stderr and "votes[0][0]" in proc.stderr


# ---- property tests: malformed documents raise only the documented errors --------------------------

JUNK = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
                 st.text(max_size=5), st.lists(st.integers(-3, 3), max_size=3),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _mutate(doc, path, action, junk):
    target = doc
    for part in path[:-1]:
        target = target[part]
    last = path[-1]
    if action == "delete":
        if isinstance(target, dict):
            del target[last]
        else:
            target.pop(last)
    elif action == "add" and isinstance(target, dict):
        target["zz_unknown"] = junk
    else:
        target[last] = junk


SCENARIO_PATHS = list(_paths(tiny_doc()))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(SCENARIO_PATHS), action=st.sampled_from(["replace", "delete", "add"]), junk=JUNK)
def test_malformed_scenarios_raise_only_scenario_error(path, action, junk) -> None:
    doc = tiny_doc()
    _mutate(doc, path, action, junk)
    try:
        scenario_from_dict(doc, "fuzz.json")
    except ScenarioError as err:
        assert str(err).startswith("fuzz.json: ") and "\n" not in str(err)


PLAN_DOC = hover_plan(tiny_scenario()).to_json_dict()
PLAN_PATHS = list(_paths(PLAN_DOC))
TINY = tiny_scenario()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PLAN_PATHS), action=st.sampled_from(["replace", "delete", "add"]), junk=JUNK)
def test_malformed_plans_raise_only_plan_error(path, action, junk) -> None:
    doc = copy.deepcopy(PLAN_DOC)
    _mutate(doc, path, action, junk)
    try:
        ev = evaluate(TINY, plan_from_dict(doc, "fuzz.json"), source="fuzz.json")
    except PlanError as err:
        assert str(err).startswith("fuzz.json: ") and "\n" not in str(err)
    else:
        assert np.isfinite(ev.energy_j)


@settings(max_examples=60, deadline=None)
@given(cells=st.lists(st.tuples(st.integers(-3, 12), st.integers(-3, 12)), min_size=3, max_size=3),
       levels=st.lists(st.integers(20, 70), min_size=3, max_size=3),
       slot=st.lists(st.floats(0.01, 10.0), min_size=3, max_size=3),
       phase=st.floats(-10.0, 10.0))
def test_any_well_formed_plan_is_scored_with_violations_not_errors(cells, levels, slot, phase) -> None:
    doc = copy.deepcopy(PLAN_DOC)
    for n in range(3):
        doc["cells"][n + 1][0] = list(cells[n])
        doc["levels"][n + 1][0] = levels[n]
        doc["slot_s"][n] = slot[n]
        doc["phases"][n][0][0] = phase
    ev = evaluate(TINY, plan_from_dict(doc, "p.json"))
    assert np.isfinite(ev.energy_j) and all(np.isfinite(ev.bits_per_gt))
    assert ev.feasible == (not ev.violations)
