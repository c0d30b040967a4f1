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
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            raise LockHeld(path, handle.read().strip()[:20]) from None
        try:
            handle.truncate(0)
            handle.write(str(os.getpid()))
            handle.flush()
            yield
        finally:
            handle.truncate(0)
            fcntl.flock(handle, fcntl.LOCK_UN)
