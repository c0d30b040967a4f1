"""The runner's command line: instance sets (--split), --list-solvers, --help with defaults, the default --jobs,
the summary for one instance, and learned solvers refusing their training instances."""

import json
import os
from pathlib import Path

import pytest

from agents.mappo import POLICY_DIR, mappo_trained_span
from agents.solver import TrainedInstanceError, refuse_trained_instance, trained_span
from sagin_bench import run as run_module
from sagin_bench.results import Job, ResultStore
from sagin_bench.run import main as run_main
from sagin_bench.scenario import load_scenario, splits
from tests.synthetic_records import frame, record


def test_the_three_instance_sets_are_disjoint_and_as_documented() -> None:
    assert splits.split_instances("test") == list(range(20))
    assert splits.split_instances("validation") == list(range(100, 200))
    assert not set(splits.TEST) & set(splits.VALIDATION)
    assert not set(splits.REVERSAL) & (set(splits.TEST) | set(splits.VALIDATION))
    # a sweep: every test instance, the first 10 for swarm (its oracle takes minutes), the first 20 validation ones
    assert splits.sweep_instances("test", "paper") == list(range(20))
    assert splits.sweep_instances("test", "swarm") == list(range(10))
    assert splits.sweep_instances("validation", "swarm") == list(range(100, 120))
    assert [splits.split_of(i) for i in (0, 19, 20, 100, 199, 999, 1000, 5000)] == [
        "test", "test", "none", "validation", "validation", "none", "training", "training"]


def test_split_sweeps_its_instances_and_excludes_instances(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(splits, "VALIDATION_SWEEP", 2)
    assert run_main(["--scenario", "paper", "--split", "validation", "--solver-families", "heuristic,marl",
                     "--solvers", "hover,sca_oracle", "--seeds", "0", "--jobs", "1", "--budget", "smoke",
                     "--out", str(tmp_path)]) == 0
    df = ResultStore(tmp_path).load()
    assert sorted(df["instance"]) == [100, 101] and set(df["solver"]) == {"hover"}   # the oracle is model-based
    capsys.readouterr()
    assert run_main(["--scenario", "paper", "--split", "test", "--instances", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "give --split or --instances, not both" in err
    assert run_main(["--scenario", "paper", "--solver-families", "oracles", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--solver-families: oracles: must name some of model-based, marl, heuristic" in err


def test_the_queue_starts_the_longest_jobs_and_puts_the_stage_reuser_last() -> None:
    # nlp_oracle (the longest job, which stores the SCA stage) first; sca_oracle, which reads that stage, last
    names = ("sca_oracle", "hover", "nlp_oracle")
    jobs = [Job("paper", i, s, 0, "quick") for i in (0, 1) for s in names]
    order = run_module.queue_order(jobs, {s: run_module._queue_priority(s) for s in names})
    assert [(j.solver, j.instance) for j in order] == [("nlp_oracle", 0), ("nlp_oracle", 1), ("hover", 0),
                                                       ("hover", 1), ("sca_oracle", 0), ("sca_oracle", 1)]
    assert run_module._queue_priority("no_such_solver") == 0


def test_list_solvers_names_family_information_and_entry_point(capsys) -> None:
    assert run_main(["--list-solvers"]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[1:]}
    assert rows["hover"][1:4] == ["heuristic", "centralised", "solvers.heuristics:HoverSolver"]
    assert rows["neurcomm"][1:4] == ["marl", "decentralised", "agents.solver:NeurCommSolver"]
    assert rows["sca_oracle"][1] == "model-based"


def test_help_shows_defaults_and_jobs_default_to_the_usable_cores(capsys) -> None:
    with pytest.raises(SystemExit):
        run_main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: quick)" in text and "(default: 0-2)" in text and "(default: out/results)" in text
    assert f"(default: {len(os.sched_getaffinity(0))})" in text
    assert "(default: None)" not in text and "(default: False)" not in text
    assert run_module.default_jobs() == len(os.sched_getaffinity(0))


def test_summary_of_one_instance_prints_no_nan_interval() -> None:
    table = run_module.summary_table(frame([record("hover", epb=2e-5)]))
    assert "nan" not in table and "20.000 (n=1)" in table
    two = run_module.summary_table(frame([record("hover", 0, epb=2e-5), record("hover", 1, epb=3e-5)]))
    assert "(n=1)" not in two and "25.000 [" in two


def _committed_mappo_span(family: str) -> tuple[int, int]:
    """The first and last training instance that the committed MAPPO policy's provenance JSON lists."""
    first, last = json.loads((POLICY_DIR / f"{family}.json").read_text())["training_instances"]
    return first, last


def test_learned_solvers_know_their_training_instances() -> None:
    assert trained_span({"train_instances": "fresh", "instance": 900}) == (1000, None)
    assert trained_span({"train_instances": "fixed", "instance": 3}) == (3, 3)
    assert trained_span({}) == (1000, None)                       # older files: the whole training set
    first, last = _committed_mappo_span("paper")
    assert first == splits.TRAINING_FIRST < last                  # fresh training instances from the first one
    assert mappo_trained_span(POLICY_DIR / "paper.pt") == (first, last)
    sc = load_scenario("paper", 3)
    with pytest.raises(TrainedInstanceError, match="trained on paper instances 3: instance 3 is one of them"):
        refuse_trained_instance((3, 3), sc, "policy x.pt")
    refuse_trained_instance((1000, None), sc, "policy x.pt")      # instance 3 is not a training instance
    refuse_trained_instance((1000, 1052), load_scenario("paper", 1053), "policy x.pt")


def test_learned_solvers_refuse_their_training_instances_as_one_line_failed_records(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "paper", "--instances", "1000", "--seeds", "0", "--jobs", "1",
                     "--solvers", "neurcomm_greedy,mappo_greedy", "--out", str(tmp_path)]) == 0
    df = ResultStore(tmp_path).load().set_index("solver")
    assert set(df["status"]) == {"failed"}
    assert df.loc["neurcomm_greedy", "error"] == (
        "TrainedInstanceError: policy paper__neurcomm.pt trained on paper instances 1000 and up: instance 1000 is "
        "one of them; score it on the test or validation instances (sagin_bench/scenario/splits.py)")
    first, last = _committed_mappo_span("paper")
    assert f"MAPPO policy mappo/paper.pt trained on paper instances {first}-{last}: instance 1000 is one of them" in \
        df.loc["mappo_greedy", "error"]
    assert all("\n" not in e for e in df["error"])


def test_make_results_and_make_validation_sweep_the_sets_by_name() -> None:
    # the counts live in splits.py alone: the Makefile names the sets, never instance ranges
    makefile = (Path(__file__).resolve().parent.parent / "Makefile").read_text()
    results = makefile.split("\nresults:")[1].split("\n\n")[0]
    validation = makefile.split("\nvalidation:")[1].split("\n\n")[0]
    assert results.startswith(" $(DEV) validation")
    assert "--split test" in results and "--instances" not in results and "--validation $(VALIDATION_DIR)" in results
    assert "--split validation --solver-families marl,heuristic" in validation and "--instances" not in validation


def test_the_eta_comes_from_measured_job_times_or_is_left_out() -> None:
    from sagin_bench.results import Job
    from sagin_bench.run import eta_text
    jobs = [Job("f", i, s, 0, "quick") for i in range(3) for s in ("a", "b")]
    costs = {("f", "a"): 600.0, ("f", "b"): 60.0}
    assert eta_text(jobs, costs, 2) == "about 17 min left (measured job times)"          # (3*600 + 3*60) / 2 s
    assert eta_text(jobs[:1], costs, 2) == "about 10 min left (measured job times)"      # the longest job bounds it
    assert eta_text(jobs[1:2], costs, 2) == "about 1 min left (measured job times)"
    assert eta_text([Job("f", 0, "b", 0, "quick")], {("f", "b"): 5.0}, 1) == "under 1 min left (measured job times)"
    assert eta_text(jobs, {("f", "a"): 600.0}, 2) == ""                                  # b never measured: no ETA


def test_every_command_has_version_and_loudness_flags(capsys) -> None:
    import pytest

    from sagin_bench import __version__
    from sagin_bench.run import main as run_main
    with pytest.raises(SystemExit):
        run_main(["--version"])
    assert __version__ in capsys.readouterr().out
    assert run_main(["-q", "-v", "--list-solvers"]) == 2                             # one or the other


def test_quiet_leaves_warnings_and_the_default_shows_progress_lines(capsys) -> None:
    import logging

    from sagin_bench.cli import CommandParser
    log = logging.getLogger("sagin_bench.some_command")
    CommandParser(prog="some_command").parse_args(["-q"])
    log.info("a progress line")
    log.warning("a warning")
    err = capsys.readouterr().err
    assert "a warning" in err and "a progress line" not in err
    CommandParser(prog="some_command").parse_args([])
    log.info("a progress line")
    assert "a progress line" in capsys.readouterr().err
