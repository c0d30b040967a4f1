"""Records under concurrency (issue 38): two writers of one folder, a writer killed mid-write, two runners on one
``--out``, and the pool starting no worker it has no job for."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
from pathlib import Path

import pytest

from sagin_bench import run as run_module
from sagin_bench.locks import exclusive_or_refuse
from sagin_bench.results import JOB_COLUMNS, ResultStore
from sagin_bench.run import main as run_main
from tests.synthetic_records import record

ROOT = Path(__file__).resolve().parent.parent
WRITERS = 3
APPENDS = 8


def _writer(directory: str, writer: int) -> None:
    """Append ``APPENDS`` records of its own, one at a time (a runner's pattern)."""
    store = ResultStore(directory)
    for i in range(APPENDS):
        store.append([record(f"w{writer}", instance=i)])


def test_concurrent_appends_lose_no_row(tmp_path) -> None:
    ctx = multiprocessing.get_context("fork")
    writers = [ctx.Process(target=_writer, args=(str(tmp_path), w)) for w in range(WRITERS)]
    for p in writers:
        p.start()
    for p in writers:
        p.join()
    assert [p.exitcode for p in writers] == [0] * WRITERS
    df = ResultStore(tmp_path).load()
    assert len(df) == WRITERS * APPENDS and not df.duplicated(list(JOB_COLUMNS)).any()
    assert not list(ResultStore(tmp_path).pending.iterdir()) and not list(tmp_path.glob(".*.tmp"))


def test_a_writer_killed_after_its_write_ahead_copy_loses_nothing(tmp_path, monkeypatch) -> None:
    store = ResultStore(tmp_path)
    store.append([record("a", 0)])

    def killed() -> None:
        raise KeyboardInterrupt                      # the process dies before the table is rewritten

    monkeypatch.setattr(store, "_merge_pending", killed)
    with pytest.raises(KeyboardInterrupt):
        store.append([record("a", 1)])
    fresh = ResultStore(tmp_path)                    # a rerun: the row is read from the write-ahead copy ...
    assert sorted(fresh.load()["instance"]) == [0, 1]
    fresh.append([record("b", 0)])                   # ... and merged into the table by the next append
    assert len(fresh._load_table()) == 3 and not list(fresh.pending.iterdir())


def test_a_damaged_table_names_the_previous_one(tmp_path) -> None:
    from sagin_bench.results import RecordsError

    store = ResultStore(tmp_path)
    store.append([record("a", 0)])
    store.append([record("a", 1)])
    store.parquet.write_bytes(store.parquet.read_bytes()[:100])          # truncated
    with pytest.raises(RecordsError, match=r"records.parquet: <file>: not a records table .*previous.parquet"):
        store.load()


def test_a_second_runner_is_refused_in_one_line(tmp_path, capsys) -> None:
    with exclusive_or_refuse(tmp_path / ".run.lock"):
        assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover",
                         "--budget", "smoke", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another sagin_bench.run" in err and "--out" in err
    assert not (tmp_path / "records.parquet").exists()


TRIALS = 3


@pytest.mark.parametrize("trial", range(TRIALS))
def test_two_runners_on_one_out_lose_no_row(trial, tmp_path) -> None:
    """Started together: each either records its sweep or is refused in one line; every row is there once."""
    argv = [sys.executable, "-m", "sagin_bench.run", "--scenario", "paper", "--instances", "0", "--seeds",
            f"0-{trial + 1}", "--solvers", "hover,tour", "--budget", "smoke", "--jobs", "1", "--traces", "none",
            "--out", str(tmp_path)]
    runners = [subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
               for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in runners]
    for code, err in results:
        assert code == 0 or (code == 2 and err.strip().splitlines()[-1].startswith("error: --out: ")
                             and "another sagin_bench.run" in err), err
    assert 0 in [code for code, _ in results]
    df = ResultStore(tmp_path).load()
    # hover ignores its seed (one job), tour runs every seed
    assert len(df) == 1 + trial + 2 and not df.duplicated(list(JOB_COLUMNS)).any()
    assert set(df["status"]) == {"ok"}


def test_one_job_starts_one_worker_whatever_jobs_says(monkeypatch) -> None:
    started = []

    class Counted(run_module._Worker):
        def __init__(self, *args: object) -> None:
            started.append(1)
            super().__init__(*args)

    monkeypatch.setattr(run_module, "_Worker", Counted)
    job = run_module.Job("paper", 0, "hover", 0, "smoke")
    outcomes = list(run_module._pool_run([job], 6, False, "test", 0.0))
    assert len(outcomes) == 1 and outcomes[0][1]["record"]["status"] == "ok" and len(started) == 1


def test_jobs_above_the_cores_are_capped_with_a_message(tmp_path, capsys) -> None:
    assert run_main(["--scenario", "paper", "--instances", "0", "--seeds", "0", "--solvers", "hover",
                     "--budget", "smoke", "--jobs", str(2**31 - 1), "--out", str(tmp_path)]) == 0
    assert f"running at most {run_module.default_jobs()} workers" in capsys.readouterr().err
