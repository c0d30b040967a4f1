"""The conventions every ``sagin_bench`` command shares: ``--version``, ``-v``/``-q`` and where messages go.

A command's final output (a table, a listing, JSON) is printed on stdout; everything else (what it wrote, what it
skipped, warnings) goes through ``logging`` to stderr: INFO by default, DEBUG with ``-v``, warnings only with
``-q``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from typing import Any

from . import __version__
from .errors import ArgumentParser


class CommandParser(ArgumentParser):
    """``ArgumentParser`` with ``--version``, ``-v/--verbose`` and ``-q/--quiet``; ``parse_args`` sets up the log."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
        loudness = self.add_mutually_exclusive_group()
        loudness.add_argument("-v", "--verbose", action="store_true", help="debug messages too")
        loudness.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")

    def add_subparsers(self, **kwargs: Any) -> Any:
        """Subcommands parse with a plain ``ArgumentParser``: the shared flags go before the subcommand."""
        kwargs.setdefault("parser_class", ArgumentParser)
        return super().add_subparsers(**kwargs)

    def parse_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                   namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        parsed = super().parse_args(args, namespace)
        configure_logging(logging.DEBUG if parsed.verbose else logging.WARNING if parsed.quiet else logging.INFO)
        return parsed


LOGGERS = ("sagin_bench", "__main__")
"""The loggers a command configures: the package's, and its own module's when run with ``python -m``."""


def configure_logging(level: int) -> None:
    """Send the ``LOGGERS``' records at ``level`` and above to stderr as bare lines (no level or time); other
    libraries' loggers are left as they are."""
    for name in LOGGERS:
        logger = logging.getLogger(name)
        logger.setLevel(level)
        ours = [h for h in logger.handlers if getattr(h, "sagin_cli", False)]
        if not ours:
            handler = logging.StreamHandler(sys.stderr)
            handler.setFormatter(logging.Formatter("%(message)s"))
            handler.sagin_cli = True  # type: ignore[attr-defined]
            logger.addHandler(handler)
            logger.propagate = False
            ours = [handler]
        for handler in ours:
            handler.stream = sys.stderr    # the current stderr (a test's capture included; the old one may be closed)
