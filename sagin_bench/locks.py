"""Advisory file locks (``fcntl.flock``) that the kernel releases when their holder exits or dies.

``held`` waits for a lock (a short read-modify-write); ``exclusive_or_refuse`` takes one or says at once who holds
it (a whole sweep). Lock files are named ``.NAME.lock`` (git-ignored) and hold the holder's pid, for the message.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO


class LockHeld(RuntimeError):
    """Another process holds the lock; ``pid`` is what it wrote into the lock file ("" if nothing)."""

    def __init__(self, path: Path, pid: str) -> None:
        self.path = path
        self.pid = pid
        super().__init__(f"{path} is held by process {pid or 'unknown'}")


@contextlib.contextmanager
def held(path: Path, shared: bool = False) -> Iterator[None]:
    """Hold ``path``'s lock (shared or exclusive) for the block, waiting for other holders first."""
    with path.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextlib.contextmanager
def exclusive_or_refuse(path: Path) -> Iterator[None]:
    """Hold ``path``'s lock exclusively for the block, writing this process's pid into it; ``LockHeld`` at once
    (nothing waited for) when another process holds it."""
    with path.open("a+") as handle:
        _take_or_refuse(handle, path)
        try:
            handle.truncate(0)
            handle.write(str(os.getpid()))
            handle.flush()
            yield
        finally:
            handle.truncate(0)
            fcntl.flock(handle, fcntl.LOCK_UN)


def refuse_if_held(path: Path) -> None:
    """``LockHeld`` at once when another process holds ``path``'s lock; otherwise take it and let it go at once (a
    probe: a command refuses before its first output, then takes the lock with ``exclusive_or_refuse``)."""
    with path.open("a+") as handle:
        _take_or_refuse(handle, path)
        fcntl.flock(handle, fcntl.LOCK_UN)


def _take_or_refuse(handle: IO[str], path: Path) -> None:
    """Take ``handle``'s exclusive lock without waiting, or raise ``LockHeld`` with the pid its holder wrote."""
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        raise LockHeld(path, handle.read().strip()[:20]) from None
