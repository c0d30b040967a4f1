"""Issue 26: the surfaces added since the first hostile-input pass (MAPPO training and policies, the report's
records, the job timeout, library constructors, retraining, the documented maxima) refuse bad input in one line
(exit 2 from a command line, an ``InputError`` from a library call) or give a correct result, and no trainer
writes under ``agents/checkpoints`` unless told to."""

from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path

import pytest
import torch

from agents import mappo, mappo_train, retrain
from agents import train as agents_train
from agents.checkpoint import COMMITTED_DIR, load, save_atomic
from sagin_bench.errors import InputError, ScenarioError
from sagin_bench.run import main as run_main
from sagin_bench.scenario import load_scenario, scenario_from_dict
from tests.conftest import tiny_doc

pytest.importorskip("torchrl")


def _one_line_refusal(capsys: pytest.CaptureFixture[str], rc: int, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and err.startswith("error: "), err
    for word in words:
        assert word in err, (word, err)
    return err


def _committed_bytes() -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in COMMITTED_DIR.rglob("*") if p.is_file()}


# ---- 1. a trainer's default output is never the committed artefact -------------------------------------------

def test_mappo_train_steps_zero_is_refused_and_touches_no_committed_file(capsys) -> None:
    before = _committed_bytes()
    _one_line_refusal(capsys, mappo_train.main(["--family", "paper", "--steps", "0"]), "--steps")
    assert _committed_bytes() == before


@pytest.mark.parametrize("out", [COMMITTED_DIR / "mappo" / "paper.pt", COMMITTED_DIR / "x.pt"])
def test_trainers_refuse_the_committed_folder_without_the_flag(out: Path, capsys) -> None:
    before = _committed_bytes()
    _one_line_refusal(capsys, mappo_train.main(["--family", "paper", "--steps", "10", "--out", str(out)]),
                      "--out", "--write-committed")
    _one_line_refusal(capsys, agents_train.main(["--method", "ia2c", "--scenario", "paper", "--steps", "5",
                                                 "--out", str(out.parent / "run")]), "--out", "--write-committed")
    _one_line_refusal(capsys, agents_train.main(["--method", "ia2c", "--scenario", "paper", "--steps", "5",
                                                 "--out", "/tmp/never-used-run", "--export", str(out)]),
                      "--export", "--write-committed")
    assert _committed_bytes() == before
    assert not Path("/tmp/never-used-run").exists()


def test_mappo_train_defaults_to_out_and_makefile_passes_the_flag() -> None:
    assert Path("out/mappo") == mappo_train.DEFAULT_OUT
    makefile = (COMMITTED_DIR.parent.parent / "Makefile").read_text()
    assert "agents.retrain --jobs 2 --write-committed" in makefile
    assert "agents.mappo_train --family $$f" in makefile and "--quiet --write-committed" in makefile


def test_mappo_train_checks_out_before_training(tmp_path, capsys, monkeypatch) -> None:
    def never(*args, **kwargs):
        raise AssertionError("trained before refusing --out")

    monkeypatch.setattr(mappo_train, "train", never)
    (tmp_path / "tiny.json").write_text("{}")
    for out, word in ((tmp_path / "tiny.json" / "p.pt", "not a folder"), (tmp_path / "p.json", "end in .pt"),
                      (tmp_path, "end in .pt")):
        _one_line_refusal(capsys, mappo_train.main(["--family", "paper", "--steps", "10", "--out", str(out)]),
                          "--out", word)
    (tmp_path / "q.json").mkdir()
    _one_line_refusal(capsys, mappo_train.main(["--family", "paper", "--steps", "10", "--out",
                                                str(tmp_path / "q.pt")]), "q.json is a folder")


def test_a_failing_mappo_run_leaves_the_earlier_files(tmp_path, monkeypatch) -> None:
    files = {tmp_path / name: f"earlier {name}" for name in ("p.pt", "p.json", "p.log.jsonl")}
    for path, text in files.items():
        path.write_text(text)

    def crash(family, steps, seed, num_envs, first_instance, epochs, minibatch, lr, cfg, log, *rest):
        log('{"iteration": 1}')
        raise RuntimeError("the run died")

    monkeypatch.setattr(mappo_train, "train", crash)
    with pytest.raises(RuntimeError, match="the run died"):
        mappo_train.main(["--family", "paper", "--steps", "10", "--out", str(tmp_path / "p.pt"), "--quiet"])
    assert {p: p.read_text() for p in files} == files
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "p.log.jsonl", "p.pt"]   # no temporary left


# ---- 2. every mappo_train flag -----------------------------------------------------------------------------

@pytest.mark.parametrize(("flags", "word"), [
    (["--family", "nope"], "nope"), (["--num-envs", "0"], "--num-envs"), (["--lr", "nan"], "--lr"),
    (["--lr", "-1"], "--lr"), (["--minibatch", "0"], "--minibatch"), (["--threads", "0"], "--threads"),
    (["--num-envs", "1000000000"], "--num-envs"), (["--epochs", "0"], "--epochs"),
    (["--entropy-coeff", "inf"], "--entropy-coeff"), (["--first-instance", "3"], "--first-instance"),
    (["--seed", "-1"], "--seed"), (["--family", "/etc/passwd.toml"], "passwd"),
    (["--action-format", "dict"], "--action-format"), (["--steps", "1e3"], "--steps"),
])
def test_mappo_train_refuses_each_bad_flag(flags: list[str], word: str, capsys) -> None:
    argv = ["--family", "paper", "--steps", "10", *flags]
    _one_line_refusal(capsys, mappo_train.main(argv), word)


def test_mappo_train_refuses_write_committed_for_a_foreign_family(tmp_path, capsys) -> None:
    toml = tmp_path / "mine.toml"
    toml.write_text('format = "sagin-family/1"\nname = "mine"\ndescription = "x"\nbase = "paper"\n')
    _one_line_refusal(capsys, mappo_train.main(["--family", str(toml), "--steps", "10", "--write-committed"]),
                      "--family", "shipped")


# ---- 3. the job timeout ------------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["2200000", "1e308", "inf", "nan", "-1", "1e9"])
def test_job_timeout_is_bounded(value: str, tmp_path, capsys) -> None:
    rc = run_main(["--scenario", "paper", "--solvers", "hover", "--instances", "0", "--seeds", "0",
                   "--job-timeout", value, "--out", str(tmp_path / "r")])
    _one_line_refusal(capsys, rc, "--job-timeout")
    assert not (tmp_path / "r").exists()


# ---- 5. MAPPO policy files, key by key ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_mappo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("mappo26")
    doc = tiny_doc(slots=6)
    cfg = mappo.MappoConfig()
    run = mappo_train.train(scenario_from_dict(doc, "tiny"), 4 * 6, 0, 4, 1000, 1, 12, 3e-4, cfg, log=lambda _: None)
    record = mappo.policy_record(run.actor, run.env, cfg)
    save_atomic(record, folder / "tiny.pt")
    return folder, doc


def _bad_mappo(record: dict):
    name, weight = next((k, v) for k, v in record["weights"].items() if torch.is_tensor(v) and v.dim() == 2)
    yield "wrong width", lambda r: r["weights"].__setitem__(name, torch.zeros(7, weight.shape[1],
                                                                              dtype=torch.float16)), f"weights.{name}"
    yield "action format None", lambda r: r["config"].__setitem__("action_format", None), "config.action_format"
    yield "action format unknown", lambda r: r["config"].__setitem__("action_format", "dict"), "config.action_format"
    yield "no weights", lambda r: r.pop("weights"), "weights: missing key"
    yield "missing weight", lambda r: r["weights"].pop(name), f"weights.{name}: missing key"
    yield "extra weight", lambda r: r["weights"].__setitem__("x", torch.zeros(1)), "weights.x: unknown key"
    yield "string config", lambda r: r.__setitem__("config", "box"), "config: must be a table"
    yield "string width", lambda r: r["config"].__setitem__("num_cells", "64"), "config.num_cells"
    yield "huge width", lambda r: r["config"].__setitem__("num_cells", 10**9), "config.num_cells"
    yield "float32 weights", lambda r: r["weights"].__setitem__(name, weight.float()), f"weights.{name}"
    yield "unknown key", lambda r: r.__setitem__("extra", 1), "extra: unknown key"
    yield "string size", lambda r: r.__setitem__("num_uavs", "2"), "num_uavs"


def test_mappo_policy_files_are_checked_key_by_key(tiny_mappo, tmp_path, monkeypatch) -> None:
    folder, doc = tiny_mappo
    sc = scenario_from_dict(doc, "tiny")
    good = load(folder / "tiny.pt")
    monkeypatch.setattr(mappo, "POLICY_DIR", tmp_path)
    for label, edit, where in _bad_mappo(good):
        record = copy.deepcopy(good)
        edit(record)
        torch.save(record, tmp_path / "tiny.pt")
        with pytest.raises(mappo.MappoPolicyError) as info:
            mappo.MappoSolver().solve(sc, 0, "quick")
        message = str(info.value)
        assert "\n" not in message and len(message) < 300 and where in message, (label, message)
    save_atomic(good, tmp_path / "tiny.pt")
    assert mappo.MappoSolver().solve(sc, 0, "quick").plan.solver == "mappo"


def test_a_bad_policy_file_gives_one_line_and_no_warning(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(mappo, "POLICY_DIR", tmp_path)
    sc = scenario_from_dict(tiny_doc(slots=6), "tiny")
    for content in (b"", b"not a torch file", b"PK\x03\x04garbage"):
        (tmp_path / "tiny.pt").write_bytes(content)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with pytest.raises(mappo.MappoPolicyError, match=r"tiny.pt: <file>: not a readable checkpoint"):
                mappo.MappoSolver().solve(sc, 0, "quick")
        assert not [w for w in caught if issubclass(w.category, UserWarning)], content


def test_torchs_warning_about_a_bad_file_is_not_printed_before_the_error(tmp_path, monkeypatch) -> None:
    """torch may warn about a file before it fails to read it: the one-line error is all the user sees."""
    from agents import checkpoint

    def warn_then_fail(*args, **kwargs):
        warnings.warn("a storage of an unknown kind", UserWarning, stacklevel=2)
        raise RuntimeError("bad file")

    monkeypatch.setattr(checkpoint.torch, "load", warn_then_fail)
    (tmp_path / "c.pt").write_bytes(b"x")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(checkpoint.CheckpointError, match=r"c.pt: <file>: not a readable checkpoint"):
            load(tmp_path / "c.pt")
    assert not caught


# ---- 6. library constructors ---------------------------------------------------------------------------------

def test_torchrl_env_refuses_a_batch_larger_than_memory_with_the_estimate() -> None:
    from sagin_bench.env.torchrl_env import SaginTorchRLEnv

    with pytest.raises(InputError, match=r"^SaginTorchRLEnv: num_envs: 1000000000 copies of paper instance 0 need "
                       r"about [0-9.e+]+ GiB over an episode \(estimate\), more than the"):
        SaginTorchRLEnv("paper", 0, num_envs=10**9)
    for bad in (0, -3, 2.5, True, "4", 70_000):
        with pytest.raises(InputError, match="^SaginTorchRLEnv: num_envs: must be"):
            SaginTorchRLEnv("paper", 0, num_envs=bad)


@pytest.mark.parametrize(("call", "pattern"), [
    (lambda: load_scenario("paper", -1), r"^paper: instance: must be an integer in \[0, 2147483647\]"),
    (lambda: load_scenario("paper", 2**31), r"^paper: instance: must be an integer"),
    (lambda: load_scenario("paper", True), r"^paper: instance: must be an integer"),
    (lambda: load_scenario("paper", 1.0), r"^paper: instance: must be an integer"),
    (lambda: load_scenario(7), r"^load_scenario: scenario: must be a family name"),
])
def test_load_scenario_checks_the_instance(call, pattern: str) -> None:
    with pytest.raises(ScenarioError, match=pattern):
        call()


def test_parallel_env_checks_its_arguments() -> None:
    from sagin_bench.env import parallel_env

    with pytest.raises(ScenarioError, match=r"^paper: instance: must be"):
        parallel_env("paper", -1)
    for kwargs, key in (({"device": "tpu"}, "device"), ({"reward_scale": math.nan}, "reward_scale"),
                        ({"action_bins": 10**9}, "action_bins"), ({"scenario": 3}, "scenario")):
        with pytest.raises(InputError, match=f"^parallel_env: {key}: "):
            parallel_env(**kwargs)


def test_benchmarl_task_checks_its_config() -> None:
    pytest.importorskip("benchmarl")
    from sagin_bench.env.benchmarl_task import SaginTask

    with pytest.raises(ScenarioError, match=r"^paper: instance: must be an integer"):
        SaginTask("paper", {"instance": -1})
    for config, key in (("box", "config"), ({"nope": 1}, "config.nope"), ({"instance": "3"}, "config.instance"),
                        ({"reward_scale": math.inf}, "config.reward_scale"), ({"infos": 1}, "config.infos")):
        with pytest.raises(InputError, match=f"^SaginTask: {key}: "):
            SaginTask("paper", config)
    assert SaginTask("paper", {"instance": 1001}).config["instance"] == 1001


# ---- 7. retrain --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("flags", "word"), [
    (["--families", ""], "--families"), (["--families", "paper,"], "--families"), (["--methods", ""], "--methods"),
    (["--families", "../x"], "--families"), (["--jobs", "0"], "--jobs"),
    (["--runs", str(COMMITTED_DIR / "runs")], "--runs"),
])
def test_retrain_refuses_bad_flags(flags: list[str], word: str, capsys) -> None:
    _one_line_refusal(capsys, retrain.main(flags), word)


def test_retrain_exports_outside_the_committed_folder_unless_told(tmp_path) -> None:
    argv = retrain.train_argv("paper", "ia2c", tmp_path)
    assert argv[argv.index("--export") + 1].endswith("policies/paper__ia2c.pt") and "--write-committed" not in argv
    committed = retrain.train_argv("paper", "ia2c", tmp_path, write_committed=True)
    assert Path(committed[committed.index("--export") + 1]).resolve() == COMMITTED_DIR / "paper__ia2c.pt"
    assert "--write-committed" in committed


# ---- 8. the documented maxima --------------------------------------------------------------------------------

MAXIMA_TOML = """format = "sagin-family/1"
name = "maxima"
description = "every per-key maximum at once"
base = "swarm"
slots = 100000
[uavs]
count = 1024
[uavs.start]
cell = [0, 0]
level = 30
spacing_cells = 0
columns = 1024
[gts]
count = 100000
[ris]
rows = 1024
cols = 1024
[antenna]
points_per_side = 64
"""


def test_a_family_at_every_per_key_maximum_is_refused_with_its_size(tmp_path, capsys) -> None:
    from sagin_bench.scenario.__main__ import main as scenario_main

    path = tmp_path / "maxima.toml"
    path.write_text(MAXIMA_TOML)
    err = _one_line_refusal(capsys, scenario_main(["show", str(path)]), f"{path}: <sizes>: one job would need about")
    assert "GB and" in err and "s accepted" in err
    _one_line_refusal(capsys, run_main(["--scenario", str(path), "--solvers", "hover", "--out", str(tmp_path / "r")]),
                      "<sizes>")
    _one_line_refusal(capsys, mappo_train.main(["--family", str(path), "--steps", "10"]), "<sizes>")


def test_the_size_estimate_is_printed_and_every_shipped_family_is_within_it(capsys) -> None:
    from sagin_bench.scenario import family_names
    from sagin_bench.scenario.__main__ import main as scenario_main
    from sagin_bench.scenario.model import scenario_job_size
    from sagin_bench.scenario.size import MAX_JOB_BYTES, MAX_JOB_SECONDS, job_size

    assert scenario_main(["show", "swarm"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("size"))
    assert "GB and" in line and "s per job" in line
    for family in family_names():
        size = scenario_job_size(load_scenario(family, 0))
        assert size.memory_bytes <= MAX_JOB_BYTES and size.seconds <= MAX_JOB_SECONDS, family
    # the estimate grows with each size it depends on
    base = job_size(32, 24, 100, 256, 9)
    for grown in (job_size(64, 24, 100, 256, 9), job_size(32, 48, 100, 256, 9), job_size(32, 24, 200, 256, 9)):
        assert grown.memory_bytes > base.memory_bytes and grown.seconds > base.seconds
    assert job_size(32, 24, 100, 1024, 9).memory_bytes > base.memory_bytes
    assert job_size(32, 24, 100, 256, 36).memory_bytes > base.memory_bytes
