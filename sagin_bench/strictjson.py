"""Strict reading of users' text files: UTF-8 only; JSON without NaN, Infinity or repeated keys."""

from __future__ import annotations

import json
from pathlib import Path

from .errors import InputError


def read_text(path: Path, error_cls: type[InputError]) -> str:
    """The file's text; a file that is not UTF-8 is ``error_cls`` naming it."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise error_cls(str(path), "<file>", f"not UTF-8 text (byte {err.start})") from None


class _Refused(ValueError):
    """A JSON construct the strict reader refuses (NaN, Infinity, a repeated key)."""


def _refuse_constant(name: str) -> float:
    raise _Refused(f"{name} is not allowed (JSON numbers must be finite)")


def _no_repeated_keys(pairs: list[tuple[str, object]]) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in pairs:
        if key in out:
            raise _Refused(f"key {key!r} appears twice")
        out[key] = value
    return out


def read_json(path: Path, error_cls: type[InputError]) -> object:
    """Parse a JSON file strictly; any problem becomes ``error_cls`` naming the file."""
    text = read_text(path, error_cls)
    try:
        return json.loads(text, parse_constant=_refuse_constant, object_pairs_hook=_no_repeated_keys)
    except json.JSONDecodeError as err:
        where = f"line {err.lineno} column {err.colno}"
        raise error_cls(str(path), "<json>", f"not valid JSON: {err.msg} at {where}") from None
    except _Refused as err:
        raise error_cls(str(path), "<json>", str(err)) from None
