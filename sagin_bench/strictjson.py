"""Strict JSON reading: NaN and Infinity are refused and syntax errors name the file."""

from __future__ import annotations

import json
from pathlib import Path

from .errors import InputError


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed (JSON numbers must be finite)")


def read_json(path: Path, error_cls: type[InputError]) -> object:
    """Parse a JSON file strictly; any problem becomes ``error_cls`` naming the file."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as err:
        where = f"line {err.lineno} column {err.colno}"
        raise error_cls(str(path), "<json>", f"not valid JSON: {err.msg} at {where}") from None
    except ValueError as err:
        raise error_cls(str(path), "<json>", str(err)) from None
