"""Strict reading of users' files: regular files of bounded size only; UTF-8 text; JSON without NaN, Infinity,
numbers beyond float64, repeated keys or deep nesting.

The limits (``MAX_FILE_BYTES``, ``MAX_JSON_DEPTH``) are stated in docs/formats.md.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np

from .errors import InputError

MAX_FILE_BYTES = 2 * 1024**3
"""Largest file (and largest .npz member, uncompressed) a user may hand over: 2 GiB."""
MAX_JSON_DEPTH = 32
"""Deepest nesting of JSON arrays and objects (a plan needs 3, a scenario 3 plus its ``extra``)."""


def check_regular_file(path: Path, error_cls: type[InputError], max_bytes: int = MAX_FILE_BYTES) -> int:
    """The size in bytes of ``path``, which must be a regular file (after symlinks) of at most ``max_bytes``.

    A directory, a FIFO, a device (``/dev/zero``) or a missing path is ``error_cls`` naming it; nothing is opened,
    so a FIFO cannot block the reader.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise error_cls(str(path), "<file>", "no such file") from None
    except OSError as err:
        raise error_cls(str(path), "<file>", f"cannot be read ({err.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise error_cls(str(path), "<file>", "is a directory, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise error_cls(str(path), "<file>", "is not a regular file (a device, FIFO or socket)")
    if info.st_size > max_bytes:
        raise error_cls(str(path), "<file>", f"is {info.st_size:,} bytes; at most {max_bytes:,} are read")
    return info.st_size


def read_text(path: Path, error_cls: type[InputError]) -> str:
    """The text of a regular file of bounded size; a file that is not UTF-8 is ``error_cls`` naming it."""
    check_regular_file(Path(path), error_cls)
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise error_cls(str(path), "<file>", f"not UTF-8 text (byte {err.start})") from None


class _Refused(ValueError):
    """A JSON construct the strict reader refuses (NaN, Infinity, a repeated key, a number beyond float64)."""


def _refuse_constant(name: str) -> float:
    raise _Refused(f"{name} is not allowed (JSON numbers must be finite)")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"the number {text[:40]} is beyond the float64 range")
    return value


def _no_repeated_keys(pairs: list[tuple[str, object]]) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in pairs:
        if key in out:
            raise _Refused(f"key {key!r} appears twice")
        out[key] = value
    return out


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in JSON ``text`` (brackets inside strings do not count)."""
    skeleton = np.frombuffer(_STRING.sub("", text).encode("utf-8", "replace"), dtype=np.uint8)
    opens = (skeleton == ord("[")) | (skeleton == ord("{"))
    brackets = np.flatnonzero(opens | (skeleton == ord("]")) | (skeleton == ord("}")))
    return int(np.cumsum(np.where(opens[brackets], 1, -1)).max(initial=0))


def parse_json(text: str, source: str, error_cls: type[InputError]) -> object:
    """Parse JSON ``text`` strictly; any problem becomes ``error_cls`` naming ``source``."""
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise error_cls(source, "<json>", f"nested {depth} deep; at most {MAX_JSON_DEPTH} levels are read")
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float,
                          object_pairs_hook=_no_repeated_keys)
    except json.JSONDecodeError as err:
        where = f"line {err.lineno} column {err.colno}"
        raise error_cls(source, "<json>", f"not valid JSON: {err.msg} at {where}") from None
    except _Refused as err:
        raise error_cls(source, "<json>", str(err)) from None


def read_json(path: Path, error_cls: type[InputError]) -> object:
    """Parse a JSON file strictly; any problem becomes ``error_cls`` naming the file."""
    return parse_json(read_text(path, error_cls), str(path), error_cls)
