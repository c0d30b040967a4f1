"""User-facing input errors and the CLI wrapper that turns them into one-line messages.

Every error a user can cause by handing over a bad file or argument is an ``InputError``.
Its message names the source (file) and the key, so the CLI prints exactly one line and
exits with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn, TypeVar

EXIT_USER_ERROR = 2

F = TypeVar("F", bound=Callable[..., int])
M = TypeVar("M")


def key_path(loc: Sequence[object]) -> str:
    """Render a key location such as ``("uavs", "start_cells", 3, 1)`` as ``uavs.start_cells[3][1]``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


class InputError(ValueError):
    """A user's input is wrong. ``source`` is the file (or a label), ``key`` the offending key."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        super().__init__(f"{source}: {key}: {message}")


class ScenarioError(InputError):
    """A scenario family TOML or a sagin-scenario/1 file is malformed or inconsistent."""


class PlanError(InputError):
    """A sagin-plan/1 file is malformed or does not fit the scenario it is scored on."""


def cli_entry(main: F) -> F:
    """Wrap a CLI ``main`` so an ``InputError`` (or unreadable file) prints one line and exits 2."""

    @functools.wraps(main)
    def wrapper(*args: object, **kwargs: object) -> int:
        try:
            return main(*args, **kwargs)
        except BrokenPipeError:  # output piped into a pager or head that closed early
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the interpreter's flush at exit
            return 0
        except InputError as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_USER_ERROR
        except OSError as err:
            name = getattr(err, "filename", None) or "input"
            print(f"error: {name}: {err.strerror or err}", file=sys.stderr)
            return EXIT_USER_ERROR

    return wrapper  # type: ignore[return-value]


MAX_CLI_INT = 2**31 - 1
"""Largest integer a command-line flag accepts (instances, seeds, sizes)."""


def parse_cli_int(text: str, limit: int = MAX_CLI_INT) -> int:
    """A non-negative integer written in ASCII digits only, at most ``limit``; anything else (``1_0``, ``+3``,
    `` 3 ``, ``٣``, ``1e3``) is a ``ValueError`` saying what is accepted."""
    if not (text.isascii() and text.isdigit()):
        raise ValueError(f"{text!r} is not a whole number written in the digits 0-9")
    value = int(text)
    if value > limit:
        raise ValueError(f"{text} exceeds {limit}")
    return value


def cli_int(text: str) -> int:
    """``argparse`` type of an integer flag: ``parse_cli_int`` (errors become one-line usage errors)."""
    try:
        return parse_cli_int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` whose usage errors are one-line ``InputError``s (exit 2 through ``cli_entry``)."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        raise InputError(self.prog, "<arguments>", message)


def validate_model(model_cls: type[M], data: object, source: str, error_cls: type[InputError]) -> M:
    """Validate ``data`` against a pydantic model; the first problem becomes one ``error_cls`` naming the key."""
    from pydantic import ValidationError

    try:
        return model_cls.model_validate(data)  # type: ignore[attr-defined, no-any-return]
    except ValidationError as err:
        first = err.errors()[0]
        kind = first["type"]
        if kind == "extra_forbidden":
            message = "unknown key"
        elif kind == "missing":
            message = "missing key"
        else:
            message = f"{first['msg']} (got {first.get('input')!r:.60})"
        raise error_cls(source, key_path(first["loc"]), message) from None
