"""Bad input: exit code 2 and one line naming the file and the key; never a traceback, never a repair."""

import copy
import dataclasses
import json
import subprocess
import sys
import tomllib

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
ROOT = FAMILY_DIR.parent.parent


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
    ("zero GTs", ("count = 6", "count = 0"), "gts.count", "greater than or equal to 1"),
    ("absurd UAV count", ("count = 10", "count = 100000"), "uavs.count", "less than or equal to 1024"),
    ("negative demand", ("low_bits = 512000.0", "low_bits = -1.0"), "gts.demand.low_bits", "greater than or equal"),
    ("demand bounds swapped", ("high_bits = 512000.0", "high_bits = 1.0"), "gts.demand.low_bits", "> high_bits"),
    ("start off grid", ("cell = [0, 0]", "cell = [100, 0]"), "uavs.start", "off the"),
    ("start block off grid", ("spacing_cells = 0", "spacing_cells = 12"), "uavs.start", "reaches cell (108, 0)"),
    ("start level out of range", ("level = 30", "level = 29"), "uavs.start.level", "outside"),
    ("final cell off grid", ("final_cell = [99, 99]", "final_cell = [99, 100]"), "uavs.final_cell", "off the"),
    ("noise overflow", ("noise_psd_dbm_per_hz = -169.0", "noise_psd_dbm_per_hz = 1.0e4"),
     "radio.noise_psd_dbm_per_hz", "representable"),
    ("unknown base", ('name = "paper"', 'name = "paper"\nbase = "atlantis"'), "base", "unknown family 'atlantis'"),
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
    ("bool votes", lambda p: p.update(votes=[[True, False]] * 3), "votes[0][0]", "got a boolean"),
    ("bool among floats", lambda p: p["slot_s"].__setitem__(2, True), "slot_s[2]", "got a boolean"),
    ("bool among ints", lambda p: p["cells"][1][0].__setitem__(1, False), "cells[1][0][1]", "got a boolean"),
    ("huge integer", lambda p: p["votes"][0].__setitem__(0, 2**63), "votes[0][0]", "int64"),
    ("repeated key", None, "<json>", "appears twice"),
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
    plan_path = tmp_path / "plan.json"
    if mutate is None:   # a repeated key cannot be built as a dict: write the text
        text = json.dumps(doc)
        plan_path.write_text(text[:-1] + ', "slot_s": [2.0, 2.0, 2.0]}')
    else:
        mutate(doc)
        plan_path.write_text(json.dumps(doc))
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(plan_path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {plan_path}: {key}: ") and phrase in err, err


def test_nan_phase_in_npz_is_refused(tiny_files, tmp_path) -> None:
    plan = hover_plan(tiny_scenario())
    plan.phases[1, 0, 2] = np.nan
    path = tmp_path / "p.npz"
    save_plan(plan, path)
    with pytest.raises(PlanError, match=r"phases\[1\]\[0\]\[2\]: must be finite"):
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
    must_fail = action in ("add", "delete") and isinstance(path[-1], str)   # an unknown or a missing key
    try:
        scenario_from_dict(doc, "fuzz.json")
    except ScenarioError as err:
        assert str(err).startswith("fuzz.json: ") and "\n" not in str(err)
    else:
        assert not must_fail, f"{action} at {path} was accepted"


PLAN_DOC = hover_plan(tiny_scenario()).to_json_dict()
PLAN_PATHS = list(_paths(PLAN_DOC))
TINY = tiny_scenario()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PLAN_PATHS), action=st.sampled_from(["replace", "delete", "add"]), junk=JUNK)
def test_malformed_plans_raise_only_plan_error(path, action, junk) -> None:
    doc = copy.deepcopy(PLAN_DOC)
    _mutate(doc, path, action, junk)
    # an unknown key, a missing key or element, or a non-number in an array always breaks the plan
    junk_is_number = (type(junk) is int and abs(junk) < 2**63) or (type(junk) is float and np.isfinite(junk))
    must_fail = ((action == "add" and isinstance(path[-1], str)) or action == "delete"
                 or (len(path) > 1 and not junk_is_number))
    try:
        ev = evaluate(TINY, plan_from_dict(doc, "fuzz.json"), source="fuzz.json")
    except PlanError as err:
        assert str(err).startswith("fuzz.json: ") and "\n" not in str(err)
    else:
        assert not must_fail, f"{action} {junk!r} at {path} was accepted"
        assert np.isfinite(ev.energy_j) and np.isfinite(ev.bits_per_gt).all()


def _expected_feasible(cells: np.ndarray, levels: np.ndarray, slot: np.ndarray, phases: np.ndarray) -> bool:
    """C3..C7 of the tiny scenario, written out independently of the evaluator."""
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=-1)
    climbs = np.abs(np.diff(levels, axis=0))
    on_grid = ((cells >= 0) & (cells <= 9)).all()
    return bool(on_grid and ((levels >= 30) & (levels <= 60)).all() and (steps <= 1).all() and (climbs <= 1).all()
                and (steps * 10.0 <= 10.0 * slot[:, None] + 1e-9).all() and (climbs * 2.0 <= 10.0 * slot[:, None]).all()
                and ((slot >= 1.0) & (slot <= 3.0)).all() and ((phases >= -np.pi) & (phases < np.pi)).all())


@settings(max_examples=100, deadline=None)
@given(cells=st.lists(st.tuples(st.integers(-2, 11), st.integers(-2, 11)), min_size=3, max_size=3),
       levels=st.lists(st.integers(-1, 62), min_size=3, max_size=3),
       slot=st.lists(st.floats(0.01, 10.0), min_size=3, max_size=3),
       phase=st.floats(-10.0, 10.0))
def test_any_well_formed_plan_is_scored_or_refused_never_garbage(cells, levels, slot, phase) -> None:
    doc = copy.deepcopy(PLAN_DOC)
    for n in range(3):
        doc["cells"][n + 1][0] = list(cells[n])
        doc["levels"][n + 1][0] = levels[n]
        doc["slot_s"][n] = slot[n]
        doc["phases"][n][0][0] = phase
    plan = plan_from_dict(doc, "p.json")
    try:
        ev = evaluate(TINY, plan, source="p.json")
    except PlanError as err:       # only an antenna exactly on the served GT (cell (0, 0), level 0) is unscorable
        assert "the antenna sits on" in str(err)
        assert any(c == (0, 0) and h == 0 for c, h in zip(cells, levels, strict=True))
        return
    assert np.isfinite(ev.energy_j) and np.isfinite(ev.bits_per_gt).all()
    assert ev.other_constraints_met == _expected_feasible(plan.cells, plan.levels, plan.slot_s, plan.phases)


@pytest.mark.parametrize(("level", "cell", "what"), [(0, [0, 0], "the scheduled GT"), (50, [5, 5], None)])
def test_antenna_on_the_gt_is_refused_not_scored(level, cell, what) -> None:
    """Breaking C5 to put the antenna on the served GT (level 0 over GT 0) leaves M10 undefined."""
    sc = tiny_scenario()
    plan = hover_plan(sc)
    plan.levels[2, 0] = level
    plan.cells[2, 0] = cell
    if what is None:
        ev = evaluate(sc, plan)   # a legal-looking neighbour position is simply scored (with violations)
        assert np.isfinite(ev.bits_per_gt).all()
        return
    with pytest.raises(PlanError, match=r"cells\[2\]\[0\]: slot 2, UAV 0: the antenna sits on the scheduled GT"):
        evaluate(sc, plan)


def test_files_that_are_not_utf8(tiny_files, tmp_path, capsys) -> None:
    scenario_path, _ = tiny_files
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(binary)]) == 2
    assert f"{binary}: <file>: not UTF-8" in capsys.readouterr().err
    assert scenario_main(["show", str(binary)]) == 2
    toml = tmp_path / "binary.toml"
    toml.write_bytes(b"\xff\xfe\x00garbage")
    assert scenario_main(["show", str(toml)]) == 2
    assert f"{toml}: <file>: not UTF-8" in capsys.readouterr().err


def test_garbage_npz_is_not_called_pickled(tiny_files, tmp_path) -> None:
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"this is not a zip archive at all")
    with pytest.raises(PlanError, match="no zip header"):
        load_plan(path)


def test_instance_must_match_a_scenario_file(tiny_files, tmp_path, capsys) -> None:
    scenario_path, _ = tiny_files
    assert scenario_main(["show", str(scenario_path), "--instance", "7"]) == 2
    assert "holds instance 0, not 7" in capsys.readouterr().err
    no_suffix = tmp_path / "tiny_scenario"
    no_suffix.write_text(scenario_path.read_text())
    assert scenario_main(["show", str(no_suffix), "--json"]) == 0   # recognised as a file, not a family name
    assert json.loads(capsys.readouterr().out)["family"] == "tiny"


def test_denormal_cell_size_is_refused_cleanly(capsys, tmp_path) -> None:
    doc = tiny_doc(grid={"cell_m": 1e-320})
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(doc))
    assert scenario_main(["show", str(path)]) in (0, 2)   # whatever the verdict, one line and no traceback
    assert "Traceback" not in capsys.readouterr().err


def _leaf(doc, path):
    for part in path:
        doc = doc[part]
    return doc


TOML_RAW = tomllib.loads(PAPER_TOML)
TOML_NUMERIC_PATHS = [p for p in _paths(TOML_RAW) if type(_leaf(TOML_RAW, p)) in (int, float)]
NUMBERS = st.one_of(st.floats(allow_nan=False), st.integers(-10**30, 10**30),
                    st.sampled_from([0, -1, 1e-320, 1e308, -1e308, 2**63, 0.5]))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(TOML_NUMERIC_PATHS), value=NUMBERS)
def test_fuzzed_family_numbers_raise_only_scenario_error(path, value) -> None:
    from sagin_bench.scenario.family import family_from_dict
    from sagin_bench.scenario.generate import make_instance

    raw = copy.deepcopy(TOML_RAW)
    _mutate(raw, path, "replace", value)
    try:
        sc = make_instance(family_from_dict(raw, "fuzz.toml", "paper"), 0)
    except ScenarioError as err:
        assert str(err).startswith("fuzz.toml") and "\n" not in str(err)
    else:
        assert sc.num_uavs >= 1


# ---- issue 15: the hostile pass ---------------------------------------------------------------------

def test_in_memory_plan_is_validated_like_a_loaded_one() -> None:
    """A NaN duration in a plan built in memory was scored feasible with NaN energy (evaluate re-checked nothing)."""
    sc = tiny_scenario()
    plan = hover_plan(sc)
    plan.slot_s[0] = np.nan
    with pytest.raises(PlanError, match=r"^plan: slot_s\[0\]: must be finite"):
        evaluate(sc, plan)
    plan = hover_plan(sc)
    plan.phases[1, 0, 2] = np.inf     # was blamed on "the scenario's radio values"
    with pytest.raises(PlanError, match=r"phases\[1\]\[0\]\[2\]: must be finite"):
        evaluate(sc, plan, source="mine")
    float_cells = dataclasses.replace(hover_plan(sc), cells=hover_plan(sc).cells.astype(float))
    with pytest.raises(PlanError, match="cells: must hold integers"):
        evaluate(sc, float_cells)


BAD_FLOATS = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e-300, 0.0, -1.0, 5e-324, 10.0])


@settings(max_examples=150, deadline=None)
@given(slot=st.lists(BAD_FLOATS | st.floats(0.5, 4.0), min_size=3, max_size=3),
       phase=BAD_FLOATS | st.floats(-4.0, 4.0), move=st.booleans(), level=st.integers(-5, 200))
def test_evaluator_never_calls_a_non_finite_score_feasible(slot, phase, move, level) -> None:
    """Plans built in memory with NaN, infinity and absurd values: refused, or scored with every metric finite,
    or marked infeasible with the non-finite metrics listed as undefined (printed as null)."""
    plan = hover_plan(TINY)
    plan.slot_s[:] = slot
    plan.phases[0, 1, 3] = phase
    if move:
        plan.cells[1:, 0] = [1, 0]
        plan.levels[2:, 1] = level
    try:
        ev = evaluate(TINY, plan)
    except PlanError as err:
        assert "\n" not in str(err)
        return
    doc = ev.to_json_dict()
    json.dumps(doc, allow_nan=False)                       # never a partial JSON
    numbers = [ev.energy_j, ev.mission_time_s, ev.c2_shortfall_bits, *ev.bits_per_gt, *ev.energy_per_uav_j,
               *(v.amount for v in ev.violations)]
    finite = all(np.isfinite(numbers)) and all(x is None or np.isfinite(x)
                                               for x in (ev.energy_per_bit_j, ev.energy_per_useful_bit_j))
    assert finite == (not ev.undefined)
    if ev.other_constraints_met:
        assert finite and np.isfinite(slot).all()


def test_infinite_result_is_null_with_the_reason(tiny_files, tmp_path, capsys) -> None:
    """evaluate --json printed a partial ``{"energy_j": `` and raised on slot_s = 1e308."""
    scenario_path, doc = tiny_files
    doc["slot_s"] = [1e308] * 3
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(doc))
    assert evaluate_main(["--scenario", str(scenario_path), "--plan", str(plan_path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["energy_j"] is None and result["mission_time_s"] is None and result["feasible"] is False
    assert result["other_constraints_met"] is False
    assert "overflows" in result["undefined"]["energy_j"] and "mission_time_s" in result["undefined"]


@pytest.mark.parametrize("name", ["../../ESCAPED", "sub/dir", "a.b", "", "x" * 65])
def test_family_name_must_be_an_identifier(name, tmp_path, capsys) -> None:
    path = tmp_path / "evil.toml"
    path.write_text(_edit_toml(PAPER_TOML, 'name = "paper"', f"name = {json.dumps(name)}"))
    assert scenario_main(["show", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {path}: name: "), err


def test_scenario_family_name_must_be_an_identifier(tmp_path, capsys) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tiny_doc(family="../../ESCAPED")))
    assert scenario_main(["show", str(path)]) == 2
    assert f"error: {path}: family: " in capsys.readouterr().err


def test_non_finite_extra_is_refused(tmp_path, capsys) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tiny_doc(extra={"x": 1.0})).replace('"x": 1.0', '"x": 1e400'))
    assert scenario_main(["show", str(path), "--json"]) == 2
    assert "beyond the float64 range" in capsys.readouterr().err
    with pytest.raises(ScenarioError, match=r"^mem: extra: .*finite"):
        scenario_from_dict(tiny_doc(extra={"deep": [{"x": float("inf")}]}), "mem")


@pytest.mark.parametrize("text", ["1_0", "+3", " 3 ", "3 ", "\u0663", "1e3", "-1", "2147483648", "0x3", "", "3-"])
def test_instances_and_seeds_are_strict_integers(text) -> None:
    from sagin_bench.run import RunError, parse_range

    with pytest.raises(RunError, match="--seeds: "):
        parse_range(text, "--seeds")
    assert parse_range("0-2,7", "--seeds") == [0, 1, 2, 7]


@pytest.mark.parametrize("text", ["\u0663", "1_0", "+3", "99999999999999999999"])
def test_instance_flags_are_strict_integers(text, tiny_files, capsys) -> None:
    scenario_path, _ = tiny_files
    assert scenario_main(["show", str(scenario_path), "--instance", text]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--instance" in err


def _deep(depth: int) -> str:
    return "[" * depth + "]" * depth


def test_deep_json_is_refused(tiny_files, tmp_path, capsys) -> None:
    scenario_path, doc = tiny_files
    deep_scenario = tmp_path / "deep.json"
    deep_scenario.write_text(json.dumps(tiny_doc(extra={"x": 0})).replace('"x": 0', f'"x": {_deep(100_000)}'))
    assert scenario_main(["show", str(deep_scenario)]) == 2
    assert f"{deep_scenario}: <json>: nested 100002 deep" in capsys.readouterr().err
    deep_plan = tmp_path / "deep.json"
    deep_plan.write_text(_deep(100_000))
    with pytest.raises(PlanError, match="nested 100000 deep"):
        load_plan(deep_plan)
    brackets_in_strings = tmp_path / "strings.json"     # brackets inside strings are not nesting
    brackets_in_strings.write_text(json.dumps({**doc, "solver": "[[[[" * 20 + '\\"'}))
    assert load_plan(brackets_in_strings).solver.startswith("[[[[")


def test_base_cycle_through_an_absolute_path(tmp_path, capsys) -> None:
    path = tmp_path / "loop.toml"
    path.write_text(_edit_toml(PAPER_TOML, 'name = "paper"', f'name = "loop"\nbase = "{path}"'))
    assert scenario_main(["show", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {path}: base: inheritance cycle"), err
    relative = tmp_path / "rel.toml"      # a relative base path is read beside the file naming it
    relative.write_text(_edit_toml(PAPER_TOML, 'name = "paper"', 'name = "rel"\nbase = "rel.toml"'))
    assert scenario_main(["show", str(relative)]) == 2
    assert "inheritance cycle" in capsys.readouterr().err


def test_plan_paths_must_be_regular_files(tiny_files, tmp_path, capsys) -> None:
    import os

    scenario_path, _ = tiny_files
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)                      # opening it would block forever
    zero = tmp_path / "zero.npz"
    zero.symlink_to("/dev/zero")         # reading it would never end
    folder = tmp_path / "folder.json"
    folder.mkdir()
    for path, phrase in ((fifo, "is not a regular file"), (zero, "is not a regular file"), (folder, "is a directory")):
        with pytest.raises(PlanError, match=f"^{path}: <file>: {phrase}"):
            load_plan(path)
        assert scenario_main(["show", str(path)]) == 2
        assert f"{path}: <file>: {phrase}" in capsys.readouterr().err


def test_npz_header_is_checked_before_allocation(tmp_path) -> None:
    import zipfile

    doc = hover_plan(tiny_scenario()).to_json_dict()
    path = tmp_path / "bomb.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in doc.items() if k != "slot_s"})
    with zipfile.ZipFile(path, "a") as archive, archive.open("slot_s.npy", "w", force_zip64=True) as member:
        np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
        member.write(b"\0" * 64)
    with pytest.raises(PlanError, match=rf"^{path}: slot_s: declares shape \(1000000000000,\)"):
        load_plan(path)


def test_overflowing_radio_is_blamed_on_the_scenario(tiny_files, tmp_path, capsys) -> None:
    """radio.xi = 1e308 was reported as the plan's slot_s[0]."""
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tiny_doc(radio={"xi": 1e308})))
    assert scenario_main(["show", str(path)]) == 2
    assert f"error: {path}: radio.xi: " in capsys.readouterr().err


def test_directory_is_not_called_missing(tmp_path, capsys) -> None:
    folder = tmp_path / "fam.toml"
    folder.mkdir()
    assert scenario_main(["show", str(folder)]) == 2
    assert f"{folder}: <file>: is a directory" in capsys.readouterr().err


def _write_plan_main():
    import importlib.util

    spec = importlib.util.spec_from_file_location("write_plan", ROOT / "examples" / "write_plan.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


@pytest.mark.parametrize("argv", [["--instance", "x", "--out", "p.json"], ["--scenario", "atlantis", "--out", "p.json"],
                                  ["--out", "p.txt"], ["--out", "no/such/dir/p.json"], []])
def test_example_write_plan_refuses_bad_arguments(argv, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert _write_plan_main()(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err


# ---- records folders ---------------------------------------------------------------------------------

def _records_folder(tmp_path):
    from sagin_bench.results import ResultStore

    store = ResultStore(tmp_path / "r")
    store.append([{"family": "paper", "instance": 0, "solver": "hover", "seed": 0, "budget": "smoke",
                   "config_hash": "abc", "status": "failed", "error": "x", "information": "centralised",
                   "wall_time_s": 1.0}])
    return store


@pytest.mark.parametrize(("target", "content", "key"), [
    ("records.parquet", b"\x8a\x13 random bytes \x00\xff", "<file>"),
    (".records.pending/00000000000000000001-1-abc.parquet", b"", "<file>"),
    (".records.pending/00000000000000000001-1-abc.parquet", b"\x8a\x13 random bytes \x00\xff", "<file>"),
])
def test_corrupt_records_folder_is_one_line(target, content, key, tmp_path, capsys) -> None:
    from sagin_bench.report import main as report_main
    from sagin_bench.run import main as run_main

    store = _records_folder(tmp_path)
    (store.directory / target).parent.mkdir(exist_ok=True)
    (store.directory / target).write_bytes(content)
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--out", str(store.directory)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"error: {store.directory / target}: {key}: "), err
    if target == "records.parquet":
        assert report_main(["--results", str(store.directory), "--docs", str(tmp_path / "d"), "--no-plots"]) == 2
        assert f"error: {store.parquet}: <file>: not a records table" in capsys.readouterr().err


def test_records_table_without_status_or_with_a_path_for_a_name(tmp_path) -> None:
    import pandas as pd

    from sagin_bench.results import RecordsError

    store = _records_folder(tmp_path)
    df = store.load()
    df.drop(columns=["status"]).to_parquet(store.parquet)
    with pytest.raises(RecordsError, match=r"records.parquet: status: missing column"):
        store.load()
    pd.concat([df.assign(family="../../ESCAPED")]).to_parquet(store.parquet)
    with pytest.raises(RecordsError, match=r"records.parquet: family: '../../ESCAPED' is not a name"):
        store.load()


def test_a_table_that_cannot_be_written_leaves_every_file_alone(tmp_path) -> None:
    """A seed >= 2**63 once wrote records.csv, then raised writing records.parquet: the two files disagreed."""
    store = _records_folder(tmp_path)
    before = store.parquet.read_bytes()
    with pytest.raises(Exception):  # noqa: B017 - whatever pyarrow raises, nothing may be renamed into place
        store.append([{**store.load().iloc[0].to_dict(), "seed": 2**64 + 1, "extra": object()}])
    assert store.parquet.read_bytes() == before and len(store.load()) == 1
    assert not list(store.directory.rglob(".*.tmp")) and not list(store.pending.iterdir())


def test_corrupt_trace_names_its_file(tmp_path) -> None:
    from sagin_bench.results import RecordsError

    store = _records_folder(tmp_path)
    store.traces.mkdir()
    bad = store.traces / "paper__i0__hover__s0.json.gz"
    bad.write_bytes(b"\x1f\x8b\x09 not gzip")
    with pytest.raises(RecordsError, match=f"^{bad}: <file>: not a compressed JSON trace"):
        store.read_trace("paper__i0__hover__s0")
    bad.unlink()
    bad = bad.with_name("paper__i0__hover__s0.json.xz")
    bad.write_bytes(b"\xfd7zXZ not xz")
    with pytest.raises(RecordsError, match=f"^{bad}: <file>: not a compressed JSON trace"):
        store.read_trace("paper__i0__hover__s0")


def test_report_does_not_draw_a_user_family_on_the_shipped_one(tmp_path, capsys) -> None:
    """Records of a user's TOML named ``paper`` were plotted on the shipped ``paper`` instance."""
    from sagin_bench.report import main as report_main
    from sagin_bench.run import main as run_main

    mine = tmp_path / "paper.toml"
    mine.write_text(_edit_toml(PAPER_TOML, "high_bits = 512000.0", "high_bits = 6.0e5"))
    out = tmp_path / "r"
    assert run_main(["--scenario", str(mine), "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--budget", "smoke", "--out", str(out)]) == 0
    capsys.readouterr()
    assert report_main(["--results", str(out), "--docs", str(tmp_path / "d"), "--allow-dirty"]) == 0
    assert "not of the shipped family" in capsys.readouterr().err
    assert "No figures" in (tmp_path / "d" / "paper.md").read_text()
    # the figures of the records alone, no instance figures
    assert sorted(p.name for p in (tmp_path / "d" / "paper").iterdir()) == ["profile.png", "tradeoff.png"]


# ---- MARL training: checkpoints and flags ---------------------------------------------------------------

def _bad_checkpoint(state):
    import torch

    yield "no policy", {k: v for k, v in state.items() if k != "policy"}, "policy: missing key"
    yield "unknown method", {**state, "config": {**state["config"], "method": "qmix"}}, "config.method: must be one of"
    yield "string counter", {**state, "counters": {**state["counters"], "updates": "6"}}, "counters.updates: must be"
    yield "string number in config", {**state, "config": {**state["config"], "hidden": "32"}}, "config.hidden: must be"
    name, weight = next(iter(state["policy"].items()))
    yield "wrong shape", {**state, "policy": {**state["policy"], name: torch.zeros(3, 1)}}, f"policy.{name}: is a"
    yield "not a table", {**state, "env": [1, 2]}, "env: must be a table"


def test_checkpoint_content_is_checked_against_the_config(tmp_path, capsys) -> None:
    import torch

    from agents.train import main as train_main

    out = tmp_path / "run"
    assert train_main(["--method", "dial", "--scenario", "paper", "--ris-mode", "aligned", "--num-envs", "1",
                       "--rollout", "5", "--hidden", "4", "--steps", "5", "--threads", "1", "--quiet",
                       "--out", str(out)]) == 0
    capsys.readouterr()
    good = torch.load(out / "checkpoint.pt", weights_only=True)
    for label, state, message in _bad_checkpoint(good):
        torch.save(state, out / "checkpoint.pt")
        assert train_main(["--resume", "--out", str(out), "--quiet", "--steps", "10"]) == 2, label
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith(f"error: {out / 'checkpoint.pt'}: ") and message in err, (label, err)


def test_a_fresh_run_into_a_run_folder_is_refused(tmp_path, capsys) -> None:
    """Starting again in a folder that holds a run would append to its log: refused, --resume named."""
    from agents.train import main as train_main

    argv = ["--method", "ia2c", "--scenario", "paper", "--ris-mode", "aligned", "--num-envs", "1", "--rollout", "5",
            "--hidden", "4", "--steps", "5", "--threads", "1", "--quiet", "--out", str(tmp_path / "run")]
    assert train_main(argv) == 0
    capsys.readouterr()
    assert train_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--out" in err and "holds a run already (checkpoint.pt)" in err and "--resume" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--device", "bogus"], "--device: 'bogus' is not a torch device"),
    (["--device", "cuda:99"], "--device: cuda:99"),
    (["--hidden", "2000000000"], "--hidden: must be <= 4096"),
    (["--num-envs", "1000000000"], "--num-envs: must be <= 65536"),
    (["--steps", "1_000"], "--steps: '1_000' is not a whole number"),
])
def test_training_flags_are_refused_in_one_line(argv, message, tmp_path, capsys) -> None:
    from agents.train import main as train_main

    assert train_main([*argv, "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err


def test_cuda_on_a_cpu_only_torch_is_refused(tmp_path, capsys, monkeypatch) -> None:
    import torch

    from agents.train import main as train_main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert train_main(["--device", "cuda", "--out", str(tmp_path / "run"), "--quiet"]) == 2
    assert "--device: cuda: this torch has no CUDA device" in capsys.readouterr().err


@pytest.mark.parametrize(("content", "key"), [
    (b"{not json", "<json>"), (b"\xff\xfe", "<file>"), (b"[1, 2]", "<root>"), (b'{"label": 3}', "label"),
])
def test_corrupt_experiment_summary_is_one_line(content, key, tmp_path, capsys) -> None:
    from agents.experiment import main as experiment_main

    summary = tmp_path / "paper__neurcomm__a0.9__s0" / "summary.json"
    summary.parent.mkdir()
    summary.write_bytes(content)
    assert experiment_main(["report", "--out", str(tmp_path), "--docs", str(tmp_path / "docs")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"error: {summary}: {key}: "), err


def test_aggregate_of_a_sweep_where_every_job_failed() -> None:
    """A sweep in which every job failed wrote correct failed records, then aggregate raised KeyError."""
    import math

    import pandas as pd

    from sagin_bench.results import aggregate

    df = pd.DataFrame([{"family": "paper", "instance": 0, "solver": "hang", "seed": s, "budget": "smoke",
                        "config_hash": "", "status": "failed", "error": "timed out", "information": "centralised",
                        "wall_time_s": 1.0} for s in (0, 1)])
    row = aggregate(df).iloc[0]
    assert (row["runs"], row["failed"]) == (2, 2) and math.isnan(row["epb_mean_j"])
