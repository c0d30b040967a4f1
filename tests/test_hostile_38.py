"""Issue 38's hostile inputs: every one refused in one line naming the file (or flag) and the field, before any work
starts and without touching a committed file; the report readers strict under a hypothesis property."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.scaling import main as scaling_main
from agents.solver import checkpoint_path
from benchmarks import env_throughput, evaluate_speed, results_time, train_throughput
from sagin_bench.errors import InputError, ScenarioError
from sagin_bench.results import ResultStore
from sagin_bench.run import main as run_main
from sagin_bench.scaling_report import TRAINING_FILE, read_training, size_of, write_scaling_report
from sagin_bench.scenario import load_family
from sagin_bench.scenario.family import family_from_dict
from sagin_bench.scenario.scaling import member_path
from sagin_bench.solver import WORK_DIR_ENV

from .test_scaling_report import _records, _training

ROOT = Path(__file__).resolve().parent.parent


def _one_line(capsys, start: str = "error: ") -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(start) and "Traceback" not in err, err
    return err


# ---- agents.scaling: refused before training, committed policies untouched ----------------------------------

def _digest(paths: list[Path]) -> list[str]:
    return [hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else "" for p in paths]


@pytest.mark.parametrize(("flags", "field"), [
    (["--executor", "nope"], "--executor"),
    (["--budget", "huge"], "--budget"),
    (["--seeds", "0-2,x"], "--seeds"),
    (["--device", "bogus"], "--device"),
    (["--out", "FILE"], "--out"),
    (["--solvers", "no_such_solver"], "--solvers"),
])
def test_scaling_refuses_before_it_trains(flags, field, tmp_path, capsys) -> None:
    committed = [checkpoint_path("scale_j4", "neurcomm"), checkpoint_path("scale_j4", "neurcomm").with_suffix(".json")]
    before = _digest(committed)
    (tmp_path / "FILE").write_text("x")
    flags = [str(tmp_path / f) if f == "FILE" else f for f in flags]
    argv = ["--write-committed", "--sizes", "4", "--uav-steps", "1", "--solvers", "hover", "--instances", "0",
            "--out", str(tmp_path / "o"), "--runs", str(tmp_path / "r"), *flags]
    assert scaling_main(argv) == 2
    assert field in _one_line(capsys)
    assert _digest(committed) == before and not list((tmp_path / "r").glob("*"))       # nothing trained


# ---- sagin_bench.scaling_report: strict readers -------------------------------------------------------------

def _folder(tmp_path: Path, records: list[dict] | None = None) -> Path:
    results = tmp_path / "records"
    ResultStore(results).append(records if records is not None else _records())
    _training().to_csv(results / TRAINING_FILE, index=False)
    return results


@pytest.mark.parametrize(("damage", "column"), [
    (b"\x8a\x13 random bytes \x00\xff", "<file>"),
    (b"", "<file>"),
    (b"a,b\n1,2\n", "family"),
    ("wall_time_s", "wall_time_s"),
    ("negative", "wall_time_s"),
    ("bad_j", "family"),
    ("folder", "<file>"),
])
def test_a_damaged_training_log_is_one_line(damage, column, tmp_path) -> None:
    results = _folder(tmp_path)
    path = results / TRAINING_FILE
    rows = _training()
    if damage == "wall_time_s":
        rows["wall_time_s"] = rows["wall_time_s"].astype(object)
        rows.loc[1, "wall_time_s"] = "fast"
        rows.to_csv(path, index=False)
    elif damage == "negative":
        rows.loc[0, "wall_time_s"] = -5.0
        rows.to_csv(path, index=False)
    elif damage == "bad_j":
        rows.loc[0, "family"] = "scale_j3"
        rows.to_csv(path, index=False)
    elif damage == "folder":
        path.unlink()
        path.mkdir()
    else:
        path.write_bytes(damage)
    with pytest.raises(InputError) as err:
        write_scaling_report(results, tmp_path / "docs", plots=False)
    assert str(err.value).startswith(f"{path}: {column}: ") and "\n" not in str(err.value)


def _anytime(points: list, total_s: float = 5.0) -> str:
    return json.dumps({"format": "sagin-anytime/1", "total_s": total_s, "points": points})


@pytest.mark.parametrize(("edit", "column"), [
    ({"solver_anytime": 3.5}, "solver_anytime"),
    ({"solver_anytime": _anytime([["1", 1, 0.0, 1.5e-5]])}, "solver_anytime"),
    ({"solver_anytime": _anytime([[-1e9, 1, 0.0, 1.5e-5]])}, "solver_anytime"),
    ({"solver_anytime": _anytime([[1.0, 7, 0.0, 1.5e-5]])}, "solver_anytime"),
    ({"solver_anytime": _anytime([[1.0, 1, 0.0, 0.5e-5]])}, "solver_anytime"),     # below the certified bound
    ({"solver_anytime": _anytime([[1.0, 1, 0.0, 1.5e-5]], total_s=-1.0)}, "solver_anytime"),
    ({"solver_wall_time_s": -3.0}, "solver_wall_time_s"),
    ({"family": "scale_j0"}, "family"),
    ({"family": "scale_j3"}, "family"),
    ({"family": "scale_j" + "1" * 30}, "family"),
])
def test_damaged_scaling_records_are_one_line(edit, column, tmp_path) -> None:
    rows = [{**r, **edit} if "solver_anytime" in r else r for r in _records()]    # every oracle record with a curve
    results = _folder(tmp_path, rows)
    with pytest.raises(InputError) as err:
        write_scaling_report(results, tmp_path / "docs", plots=False)
    assert str(err.value).startswith(f"{ResultStore(results).parquet}: {column}: ") and "\n" not in str(err.value)


def test_records_where_every_job_failed_give_a_page(tmp_path) -> None:
    from .synthetic_records import failed

    rows = [failed("hover", i, family=f"scale_j{j}") for j in (4, 8) for i in range(2)]
    page = write_scaling_report(_folder(tmp_path, rows), tmp_path / "docs", plots=False).read_text()
    assert "Who wins as the network grows" in page


def test_size_rule() -> None:
    assert [size_of(f"scale_j{j}") for j in (1, 4, 128)] == [1, 4, 128]
    for bad in ("scale_j0", "scale_j3", "scale_j04", "scale_j" + "9" * 30, "scale_j-4", "paper"):
        with pytest.raises(InputError, match="family"):
            size_of(bad)


CELLS = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True),
                  st.text(max_size=12), st.sampled_from(["scale_j4", "scale_j3", "nan", "-1", "1e400", ""]))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(column=st.sampled_from(list(_training().columns)), row=st.integers(0, 2), value=CELLS)
def test_any_damage_to_a_training_log_is_refused_or_read_consistently(tmp_path, column, row, value) -> None:
    rows = _training().astype(object)
    rows.loc[row, column] = value
    path = tmp_path / "training.csv"
    rows.to_csv(path, index=False)
    try:
        read = read_training(path)
    except InputError as err:
        assert str(err).startswith(f"{path}: ") and "\n" not in str(err)
        return
    assert (read["wall_time_s"] >= 0).all() and all(math.isfinite(v) for v in read["wall_time_s"])
    assert [size_of(f) for f in read["family"]] == list(read["uavs"])


ANYTIME_POINTS = st.lists(st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-3, 9), st.none(),
                                             st.text(max_size=3)), min_size=3, max_size=5), max_size=3)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(points=ANYTIME_POINTS, total=st.floats(allow_nan=True), wall=st.floats(allow_nan=True))
def test_any_damaged_anytime_curve_or_time_is_refused_or_the_page_is_written(tmp_path, points, total, wall) -> None:
    rows = _records()
    oracle = next(i for i, r in enumerate(rows) if r["solver"] == "sca_oracle")
    rows[oracle] = {**rows[oracle], "solver_anytime": json.dumps({"format": "sagin-anytime/1", "total_s": total,
                                                                  "points": points}),
                    "solver_wall_time_s": wall}
    folder = tmp_path / "f"
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    try:
        write_scaling_report(_folder(folder, rows), folder / "docs", plots=False)
    except InputError as err:
        assert "\n" not in str(err)


# ---- the runner, the size cap, the environment -------------------------------------------------------------

def test_an_empty_instances_flag_is_refused(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "paper", "--instances", "", "--solvers", "hover", "--out", str(tmp_path)]) == 2
    assert "--instances" in _one_line(capsys) and not (tmp_path / "records.parquet").exists()


def test_an_empty_work_dir_variable_leaves_no_work_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(WORK_DIR_ENV, "")
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover", "--budget",
                     "smoke", "--out", str(tmp_path)]) == 0
    assert not (tmp_path / ".work").exists() and os.environ[WORK_DIR_ENV] == ""


def test_an_unreachable_ray_head_is_refused_in_one_line(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--executor", "ray", "--out", str(tmp_path)]) == 2
    assert "RAY_ADDRESS" in _one_line(capsys)


def test_every_maximum_is_refused_even_when_only_the_oracles_cap_their_jobs() -> None:
    raw = load_family(str(member_path(128))).spec.model_dump()
    assert raw["job_size_cap"] == "oracles"
    for grown in ({"slots": 100_000}, {"gts": {**raw["gts"], "count": 100_000}}):
        with pytest.raises(ScenarioError, match="<sizes>: even a heuristic's job"):
            family_from_dict({**raw, **grown}, "every maximum", "scale")


def test_a_step_before_reset_says_so() -> None:
    from sagin_bench.env.parallel import SaginParallelEnv

    from .conftest import tiny_scenario

    env = SaginParallelEnv(tiny_scenario())
    with pytest.raises(Exception, match="call reset\\(\\) before step\\(\\)"):
        env.step({})


# ---- benchmarks --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("main", "argv", "flag"), [
    (results_time.main, ["--jobs", "0"], "--jobs"),
    (results_time.main, ["--oracle-factor", "nan"], "--oracle-factor"),
    (results_time.main, ["--oracle-factor", "-1"], "--oracle-factor"),
    (results_time.main, ["--sweep-overhead-s=-1e9"], "--sweep-overhead-s"),
    (results_time.main, ["--records", "CORRUPT"], "records.parquet"),
    (evaluate_speed.main, ["--repeats", "0"], "--repeats"),
    (env_throughput.main, ["--sizes", "0"], "--sizes"),
    (env_throughput.main, ["--device", "bogus"], "--device"),
    (env_throughput.main, ["--seconds", "nan"], "--seconds"),
    (train_throughput.main, ["--updates", "0"], "--updates"),
])
def test_benchmarks_refuse_bad_flags_in_one_line(main, argv, flag, tmp_path, capsys) -> None:
    (tmp_path / "records.parquet").write_bytes(b"not parquet")
    argv = [str(tmp_path) if a == "CORRUPT" else a for a in argv]
    assert main(argv) == 2
    assert flag in _one_line(capsys)


def test_results_time_refuses_negative_job_times(tmp_path, capsys) -> None:
    df = ResultStore(ROOT / "results").load()
    df.loc[df.index[df["status"] == "ok"][0], "wall_time_s"] = -1e9
    (tmp_path / "r").mkdir()
    pd.DataFrame(df).to_parquet(tmp_path / "r" / "records.parquet", index=False)
    assert results_time.main(["--records", str(tmp_path / "r")]) == 2
    assert "wall_time_s" in _one_line(capsys)


# ---- the adapter: no unpickling of what others can write ---------------------------------------------------

class _Payload:
    def __reduce__(self):
        return (exec, ("open(__import__('os').environ['MARKER'], 'w').close()",))


@pytest.mark.parametrize("content", ["payload", "garbage"])
def test_a_benchmarl_config_that_names_code_is_refused_unrun(content, tmp_path, monkeypatch) -> None:
    import pickle

    from agents.adapter import PolicyFitError, load_benchmarl_policy

    marker = tmp_path / "ran"
    monkeypatch.setenv("MARKER", str(marker))
    checkpoint = tmp_path / "exp" / "checkpoints" / "checkpoint_1.pt"
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(b"")
    (tmp_path / "exp" / "config.pkl").write_bytes(pickle.dumps(_Payload()) if content == "payload" else b"\x80")
    with pytest.raises(PolicyFitError, match=r"config.pkl: config.pkl: refused: "):
        load_benchmarl_policy(checkpoint)
    assert not marker.exists()


def test_an_actor_that_writes_no_action_is_refused_naming_its_out_keys() -> None:
    from tensordict.nn import TensorDictModule
    from torch import nn

    from agents.adapter import PolicyFitError, play_actor
    from sagin_bench.env.torchrl_env import GROUP, SaginTorchRLEnv

    from .conftest import tiny_scenario

    env = SaginTorchRLEnv(tiny_scenario(), num_envs=1, record=True)
    actor = TensorDictModule(nn.Identity(), in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc")])
    with pytest.raises(PolicyFitError, match=r"out_keys: the actor writes .*'loc'.*not \('agents', 'action'\)"):
        play_actor(actor, env, 0, greedy=False)


def test_the_report_refuses_a_folder_given_twice(tmp_path, capsys) -> None:
    from sagin_bench.report import main as report_main

    mine = tmp_path / "mine"
    mine.mkdir()
    assert report_main(["--docs", str(tmp_path / "d"), "--no-plots", "--also", str(mine), "--also",
                        str(mine)]) == 2
    assert "--also" in _one_line(capsys)


def test_the_training_log_names_policies_from_the_repository_root(tmp_path, monkeypatch) -> None:
    from agents.scaling import policy_name

    here = policy_name("scale_j4", "neurcomm")
    monkeypatch.chdir(tmp_path)
    assert policy_name("scale_j4", "neurcomm") == here == "agents/checkpoints/scale_j4__neurcomm.pt"
