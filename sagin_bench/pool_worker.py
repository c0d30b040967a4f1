"""The entry point of one local worker process of the runner's pool (``sagin_bench.run``).

It is started by ``spawn`` with no ``__main__`` to re-import (``sagin_bench.run._light_main``), so its first act,
before importing numpy, torch or any solver, is to arm its death with the runner (``die_with_parent``): a worker
never outlives the runner, even while it is still importing.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection

_PR_SET_PDEATHSIG = 1
READY = "ready"
_PARENT_POLL_S = 1.0


def die_with_parent(parent_pid: int) -> None:
    """Make this worker exit when the runner does, whatever kills it: on Linux the kernel sends SIGKILL when the
    parent exits (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread polls the parent pid."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):    # no prctl: the watchdog below still ends the worker
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(_PARENT_POLL_S)
        os._exit(1)

    if os.getppid() != parent_pid:     # the runner died before the death signal was armed
        os._exit(1)
    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def worker_main(conn: Connection, threads: int, parent_pid: int) -> None:
    """A pool worker: run the jobs the runner sends until it sends None or goes away."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # Ctrl-C reaches the whole process group: the runner handles it
    from .job import failed_outcome, run_job  # the heavy imports, once the worker cannot be orphaned

    if threads:
        import torch

        torch.set_num_threads(threads)
    conn.send(READY)                              # a job's time starts when its worker is ready, not at its spawn
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        job, keep_plan, commit = task
        try:
            outcome = run_job(job, keep_plan, commit)
        except BaseException as err:  # noqa: BLE001 - whatever escapes run_job is this job's failure
            outcome = failed_outcome(job, "", commit, f"{type(err).__name__}: {err}")
        conn.send(outcome)


