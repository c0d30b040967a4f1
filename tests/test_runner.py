"""The runner: records, resume, failures, executors, saved plans, bad input."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from sagin_bench import run as run_module
from sagin_bench.evaluate.__main__ import main as evaluate_main
from sagin_bench.results import KEY_COLUMNS, TIMING_COLUMNS, ResultStore
from sagin_bench.results import main as results_main
from sagin_bench.run import main as run_main
from sagin_bench.run import parse_range


def _sweep(out, *extra: str) -> int:
    """Two seeded solvers x two seeds on paper: 4 jobs, on one worker process unless ``extra`` names ``--jobs``
    (a second worker would import the package again, for jobs of well under a second)."""
    return run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0-1", "--solvers", "tour,random",
                     "--out", str(out), "--jobs", "1", *extra])


def test_parse_range() -> None:
    assert parse_range("0-4", "--x") == [0, 1, 2, 3, 4]
    assert parse_range("3", "--x") == [3]
    assert parse_range("0-1,5,2", "--x") == [0, 1, 2, 5]
    for bad in ("4-0", "-1", "a", "1-", ""):
        with pytest.raises(Exception, match="must be like 0-4"):
            parse_range(bad, "--x")


def test_records_resume_and_csv_export(tmp_path, capsys) -> None:
    assert _sweep(tmp_path, "--jobs", "2") == 0
    out = capsys.readouterr()
    assert "tour" in out.out and "EPB" in out.out                         # the summary table
    store = ResultStore(tmp_path)
    df = store.load()
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    assert df[list(KEY_COLUMNS)].drop_duplicates().shape[0] == 4
    for column in ("energy_per_bit_j", "c2_satisfied_fraction", "other_constraints_met", "feasible", "violations_C3",
                   "git_commit", "package_version", "config_hash", "wall_time_s", "solver_status", "information"):
        assert column in df.columns
    assert not (tmp_path / "records.csv").exists()                      # a CSV only on demand
    assert results_main(["export-csv", str(tmp_path)]) == 0
    csv = pd.read_csv(tmp_path / "records.csv")
    assert len(csv) == 4 and list(csv.columns) == list(df.columns)
    assert results_main(["export-csv", str(tmp_path)]) == 2               # never over a file without --overwrite
    assert _sweep(tmp_path) == 0                                          # rerun: everything already recorded
    assert "0 jobs to run, 4 already recorded" in capsys.readouterr().err
    assert len(store.load()) == 4


def test_executors_give_identical_records(tmp_path) -> None:
    assert _sweep(tmp_path / "local") == 0
    assert _sweep(tmp_path / "ray", "--executor", "ray") == 0
    a, b = (ResultStore(tmp_path / d).load().drop(columns=list(TIMING_COLUMNS)) for d in ("local", "ray"))
    pd.testing.assert_frame_equal(a, b)


def test_a_failing_solver_becomes_a_failed_record(tmp_path, monkeypatch, capsys) -> None:
    """A user's package adds a solver through the entry-point group; when it raises, the sweep goes on."""
    site = tmp_path / "site"
    (site / "broken_solver-0.1.dist-info").mkdir(parents=True)
    (site / "broken_solver-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-solver\n"
                                                                   "Version: 0.1\n")
    (site / "broken_solver-0.1.dist-info" / "entry_points.txt").write_text(
        "[sagin_bench.solvers]\nbroken = broken_solver:Broken\nquitter = broken_solver:Quitter\n"
        "crasher = broken_solver:Crasher\n")
    (site / "broken_solver.py").write_text(textwrap.dedent("""
        import os, sys

        class Broken:
            name = "broken"
            information = "centralised"
            def solve(self, scenario, seed, budget):
                raise RuntimeError("the relaxation diverged")

        class Quitter(Broken):
            name = "quitter"
            def solve(self, scenario, seed, budget):
                sys.exit("giving up")

        class Crasher(Broken):
            name = "crasher"
            def solve(self, scenario, seed, budget):
                os._exit(3)
    """))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers",
                     "broken,quitter,crasher,hover", "--out", str(tmp_path / "r")]) == 0
    df = ResultStore(tmp_path / "r").load().set_index("solver")
    assert df.loc["broken", "status"] == "failed"
    assert df.loc["broken", "error"] == "RuntimeError: the relaxation diverged"
    assert df.loc["quitter", "error"] == "SystemExit: giving up"
    assert df.loc["crasher", "error"].startswith("worker process died")
    assert df.loc["hover", "status"] == "ok"
    assert "failed: broken instance 0 seed 0: RuntimeError" in capsys.readouterr().err
    # a sweep in which every job failed still ends with its summary (issue 15 item 6)
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "broken",
                     "--out", str(tmp_path / "all_failed")]) == 0
    assert "broken" in capsys.readouterr().out


def test_saved_plans_can_be_rescored(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "dense_gts", "--instances", "1", "--seeds", "0", "--solvers", "tour",
                     "--out", str(tmp_path), "--save-plans"]) == 0
    capsys.readouterr()
    plan_file = tmp_path / "plans" / "dense_gts__i1__tour__s0.npz"
    assert evaluate_main(["--scenario", "dense_gts", "--instance", "1", "--plan", str(plan_file), "--json"]) == 0
    rescored = json.loads(capsys.readouterr().out)
    record = ResultStore(tmp_path).load().iloc[0]
    assert rescored["energy_j"] == pytest.approx(record["energy_j"], rel=1e-12)
    from sagin_bench.plan import load_plan

    meta = load_plan(plan_file).meta
    assert (meta["family"], meta["instance"], meta["solver"], meta["seed"]) == ("dense_gts", 1, "tour", 0)


def test_killed_and_restarted_sweep_has_one_record_per_job(tmp_path) -> None:
    cmd = [sys.executable, "-m", "sagin_bench.run", "--scenario", "dense_gts", "--instances", "0-1", "--seeds",
           "0-1", "--solvers", "random,tour", "--jobs", "1", "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = ResultStore(tmp_path)
    deadline = time.time() + 120
    while not store.parquet.exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = len(store.load())
    assert 1 <= partial <= 8
    assert subprocess.run(cmd, capture_output=True, check=False).returncode == 0
    df = store.load()
    assert len(df) == 8 and df[list(KEY_COLUMNS)].drop_duplicates().shape[0] == 8
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", "atlantis"], "unknown family; known: deep_urban"),
    (["--scenario", "paper", "--solvers", "hover,magic"],
     "magic: unknown solver; registered: cell_oracle, commnet, commnet_greedy"),
    (["--scenario", "paper", "--instances", "3-1"], "--instances: 3-1: must be like 0-4"),
    (["--scenario", "paper", "--budget", "huge"], "--budget: huge: must be one of smoke, quick, full"),
    (["--scenario", "paper", "--executor", "slurm"], "must be local or ray"),
    (["--scenario", "paper", "--out", "/proc/no_such_dir/results"], "--out: /proc/no_such_dir/results: cannot write"),
])
def test_bad_runner_input_is_one_line(args, message, capsys) -> None:
    assert run_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err


def test_known_bad_plan_is_recorded_as_infeasible() -> None:
    import numpy as np

    from sagin_bench.evaluate import evaluate, relative_shortfall
    from sagin_bench.results import evaluation_columns
    from sagin_bench.scenario import load_scenario
    from solvers.heuristics import HoverSolver

    sc = load_scenario("paper", 0)
    plan = HoverSolver().solve(sc, 0, "quick").plan
    plan.slot_s[5] = 0.2                                                   # below t_min: C6
    plan.cells[10:, 3] = plan.cells[10:, 3] + np.array([2, 0])   # two cells in slot 10: C5 (20 m in 3 s is no C3)
    ev = evaluate(sc, plan)
    cols = evaluation_columns(ev, sc.gts.demand_bits)
    assert not cols["other_constraints_met"] and not cols["feasible"]
    assert cols["c2_relative_shortfall"] == relative_shortfall(ev.bits_per_gt, sc.gts.demand_bits)
    assert (cols["c2_relative_shortfall"] == 0) == cols["c2_feasible"]
    assert (cols["violations_C6"], cols["violations_C5"], cols["violations_C3"], cols["violations"]) == (1, 1, 0, 2)


def test_one_record_per_job_when_a_family_changes_or_a_solver_is_named_twice(tmp_path, capsys) -> None:
    from sagin_bench.scenario.family import FAMILY_DIR

    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover,hover",
                     "--out", str(tmp_path)]) == 0
    assert len(ResultStore(tmp_path).load()) == 1
    edited = tmp_path / "paper.toml"     # the same family name, another demand: its jobs rerun and replace
    edited.write_text((FAMILY_DIR / "paper.toml").read_text().replace("high_bits = 512000.0", "high_bits = 6.0e5"))
    assert run_main(["--scenario", str(edited), "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--out", str(tmp_path), "--save-plans"]) == 0
    df = ResultStore(tmp_path).load()
    assert len(df) == 1 and df.iloc[0]["family"] == "paper"
    assert (tmp_path / "plans" / "paper__i0__hover__s0.npz").exists()      # named by the family, not the path
    assert "1 jobs to run" in capsys.readouterr().err


def test_a_rerun_repairs_what_a_crash_left_behind(tmp_path, capsys) -> None:
    assert _sweep(tmp_path) == 0
    store = ResultStore(tmp_path)
    trace = next(store.traces.iterdir())
    trace.unlink()                                                        # killed before the trace
    assert _sweep(tmp_path) == 0
    assert len(store.load()) == 4 and trace.exists()
    assert "1 jobs to run, 3 already recorded" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", "paper", "--jobs", "x"], "argument --jobs: 'x' is not a whole number"),
    ([], "the following arguments are required: --scenario"),
    (["--scenario", "paper", "--instances", "0-999999999"], "at most 100000 values"),
])
def test_argument_errors_are_one_line(args, message, capsys) -> None:
    assert run_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err


def test_git_commit_is_dirty_for_code_changes_but_not_for_generated_outputs(tmp_path: Path,
                                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    repo = tmp_path / "repo"
    for path in ("sagin_bench/x.py", "results/r.csv", "agents/checkpoints/p.json", "README.md"):
        (repo / path).parent.mkdir(parents=True, exist_ok=True)
        (repo / path).write_text("0\n")
    git = lambda *a: subprocess.run(["git", *a], cwd=repo, check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    monkeypatch.setattr(run_module, "REPO", repo)
    head = run_module.git_commit()
    assert len(head) == 40
    (repo / "results/r.csv").write_text("1\n")
    (repo / "agents/checkpoints/p.json").write_text("1\n")
    (repo / "README.md").write_text("1\n")                          # make results' who-wins block
    assert run_module.git_commit() == head                          # a run's outputs changed: still clean
    (repo / "sagin_bench/x.py").write_text("1\n")
    assert run_module.git_commit() == head + "-dirty"


def test_summary_ranks_feasibility_first_and_names_the_commits() -> None:
    from tests.synthetic_records import CLEAN, failed, frame, record

    df = frame([record("cheap", epb=1e-5, shortfall=0.4), record("meets", epb=5e-5), failed("broken")])
    lines = run_module.summary_table(df).splitlines()
    assert [line.split()[2] for line in lines[1:4]] == ["meets", "cheap", "broken"]
    assert [line.split()[1] for line in lines[1:4]] == ["1", "2", "-"]          # a solver that never ran: unranked
    assert lines[-1] == f"records from commit(s) {CLEAN[:12]}"


def test_the_sweep_gives_solvers_a_work_folder_and_restores_the_callers_environment(tmp_path, monkeypatch) -> None:
    """Jobs see ``SAGIN_BENCH_WORK_DIR`` (OUT/.work unless the caller set one); the caller's environment is the same
    after the sweep (a leaked folder would let later solves in the process read another run's work)."""
    from sagin_bench.solver import WORK_DIR_ENV

    monkeypatch.delenv(WORK_DIR_ENV, raising=False)
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--out", str(tmp_path / "r")]) == 0
    assert WORK_DIR_ENV not in os.environ
    assert not (tmp_path / "r" / ".work").exists()          # the sweep's own work folder is removed when it ends
    monkeypatch.setenv(WORK_DIR_ENV, str(tmp_path / "mine"))
    assert run_main(["--scenario", "paper", "--instances", "1", "--seeds", "0", "--solvers", "hover",
                     "--out", str(tmp_path / "r")]) == 0
    assert os.environ[WORK_DIR_ENV] == str(tmp_path / "mine")


def test_several_families_run_as_one_sweep_under_one_progress_bar(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "paper,no_ris", "--instances", "0-1", "--seeds", "0", "--solvers", "hover",
                     "--out", str(tmp_path), "--jobs", "1"]) == 0
    df = ResultStore(tmp_path).load()
    assert sorted(df.groupby("family").size().items()) == [("no_ris", 2), ("paper", 2)]
    err = capsys.readouterr().err
    assert "paper: 2 jobs to run" in err and "no_ris: 2 jobs to run" in err
    assert "2 families: 4/4 jobs" in err and "paper: 0/" not in err                 # one bar, for both
    assert sorted(p.name for p in (tmp_path / "traces").iterdir()) == [
        "no_ris__i0__hover__s0.json.xz", "paper__i0__hover__s0.json.xz"]          # each family's first instance


def test_the_runner_says_what_it_loads_before_it_imports_torch(tmp_path) -> None:
    """Item 6 of issue 37: the first line within seconds. Importing the runner (and reading a family's files) pulls
    in neither torch nor scipy; the first log line comes before the first solver class loads, which needs them."""
    code = textwrap.dedent("""
        import logging, sys
        import sagin_bench.run as run
        from sagin_bench.scenario import load_family
        load_family("paper")
        heavy = sorted(m for m in ("torch", "scipy", "cvxpy", "casadi") if m in sys.modules)
        records, seen = [], []
        handler = logging.Handler()
        handler.emit = records.append
        logging.getLogger("sagin_bench.run").addHandler(handler)
        def first_solver_class(name):
            seen.append(("torch" in sys.modules, [r.getMessage() for r in records]))
            raise SystemExit(0)
        run.registered_min_cells = first_solver_class
        try:
            run.main(["--scenario", "paper", "--instances", "0-1", "--out", sys.argv[1]])
        finally:
            print(heavy, seen)
    """)
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent).stdout.strip()
    solvers = len(run_module.available_solvers())
    assert out == f"[] [(False, ['paper: loading {solvers} solvers and 2 instances'])]", out


def test_the_eta_counts_down_while_no_job_finishes() -> None:
    """Issue 37 item 5: the ETA is honest between finished jobs too: the seconds the workers spent on the
    remaining jobs since the last one finished come off it."""
    from sagin_bench.results import Job
    from sagin_bench.run import eta_text
    jobs = [Job("f", i, "a", 0, "quick") for i in range(4)]          # 4 x 300 s on 2 workers: 10 min
    assert eta_text(jobs, {("f", "a"): 300.0}, 2) == "about 10 min left (measured job times)"
    assert eta_text(jobs, {("f", "a"): 300.0}, 2, running_s=290.0) == "about 6 min left (measured job times)"
    assert eta_text(jobs, {("f", "a"): 300.0}, 2, running_s=900.0) == "under 1 min left (measured job times)"


def test_a_terminal_sees_the_bar_redrawn_while_no_job_finishes(monkeypatch) -> None:
    """On a terminal the bar is redrawn every BAR_TICK_S with a fresh ETA; off a terminal (a log file) never."""
    import types

    class Bar:
        disable, postfix, draws = False, "", 0

        def refresh(self) -> None:
            self.draws += 1

    monkeypatch.setattr(run_module, "BAR_TICK_S", 0.01)
    for tty, redrawn in ((True, True), (False, False)):
        monkeypatch.setattr(run_module.sys, "stderr", types.SimpleNamespace(isatty=lambda tty=tty: tty))
        bar = Bar()
        with run_module.ticking(bar, lambda: "about 3 min left"):
            time.sleep(0.2)
        draws = bar.draws
        time.sleep(0.05)
        assert (draws > 0) is redrawn and bar.draws == draws                       # none after the block
        assert bar.postfix == ("about 3 min left" if redrawn else "")
