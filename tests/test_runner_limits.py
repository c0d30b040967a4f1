"""The runner's limits: a stuck solver is stopped at ``--job-timeout`` and the sweep goes on; the workers die with
the runner, whether it is killed (SIGKILL) or asked to stop (SIGTERM)."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sagin_bench.results import ResultStore
from sagin_bench.run import main as run_main


@pytest.fixture
def hanging_solver(tmp_path, monkeypatch) -> Path:
    """A user's package registering ``hang``, a solver that writes its pid to ``$HANG_PID_DIR`` and never returns.
    Returns the pid folder."""
    site = tmp_path / "site"
    info = site / "hang_solver-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hang-solver\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[sagin_bench.solvers]\nhang = hang_solver:Hang\n")
    (site / "hang_solver.py").write_text(textwrap.dedent("""
        import os, time
        from pathlib import Path

        class Hang:
            name = "hang"
            information = "centralised"
            def solve(self, scenario, seed, budget):
                (Path(os.environ["HANG_PID_DIR"]) / str(os.getpid())).write_text("")
                while True:
                    time.sleep(60)
    """))
    pids = tmp_path / "pids"
    pids.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setenv("HANG_PID_DIR", str(pids))
    return pids


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie waiting for its reaper counts as dead)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> set[int]:
    """Direct children of ``pid`` (the workers and multiprocessing's resource tracker)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _wait_for(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")


def test_a_stuck_solver_times_out_and_the_sweep_goes_on(hanging_solver, tmp_path, capsys) -> None:
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hang,hover",
                     "--budget", "smoke", "--job-timeout", "3", "--out", str(tmp_path / "r")]) == 0
    df = ResultStore(tmp_path / "r").load().set_index("solver")
    assert df.loc["hang", "status"] == "failed" and df.loc["hover", "status"] == "ok"
    assert df.loc["hang", "error"].startswith("timed out after 3 s (--job-timeout)")
    assert df.loc["hang", "wall_time_s"] >= 3.0
    (pid,) = (int(p.name) for p in hanging_solver.iterdir())
    assert not _alive(pid)                      # the stuck worker was killed, not left behind
    assert "failed: hang instance 0 seed 0: timed out" in capsys.readouterr().err


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "sigterm"])
def test_workers_die_with_the_runner(sig, hanging_solver, tmp_path) -> None:
    cmd = [sys.executable, "-m", "sagin_bench.run", "--scenario", "paper", "--instances", "0", "--seeds", "0-1",
           "--solvers", "hang", "--budget", "smoke", "--jobs", "2", "--out", str(tmp_path / "r")]
    runner = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: len(list(hanging_solver.iterdir())) == 2, 120), "the workers never started"
        children = _children(runner.pid)            # both workers and the resource tracker
        workers = {int(p.name) for p in hanging_solver.iterdir()}
        assert workers <= children
        runner.send_signal(sig)
        code = runner.wait(30)
        assert _wait_for(lambda: not any(_alive(p) for p in children), 15), \
            f"left alive: {[p for p in children if _alive(p)]}"
    finally:
        runner.kill()
        runner.wait()
    if sig == signal.SIGTERM:                       # asked to stop: it says so and exits 143
        assert code == 143 and "interrupted: 0 finished records kept" in runner.stderr.read()
