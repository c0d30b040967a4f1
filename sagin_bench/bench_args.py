"""``argparse`` types of the benchmarks (``benchmarks/*.py``): every count and duration is finite and in range, or a
one-line usage error (``sagin_bench.errors.ArgumentParser`` through ``cli_entry``: exit 2, no traceback)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

from .errors import InputError, parse_cli_int

MAX_SECONDS = 86_400.0
"""Longest duration a benchmark flag accepts: a day."""
MAX_COUNT = 1_000_000
"""Largest count (repeats, updates, batch size) a benchmark flag accepts."""


def positive_int(text: str) -> int:
    """A whole number in [1, ``MAX_COUNT``]."""
    try:
        value = parse_cli_int(text, MAX_COUNT)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be >= 1")
    return value


def positive_ints(text: str) -> list[int]:
    """A comma-separated list of ``positive_int`` (at least one)."""
    return [positive_int(part) for part in text.split(",")]


def optional_positive_ints(text: str) -> list[int]:
    """``positive_ints``, or none for the empty string."""
    return positive_ints(text) if text else []


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return value


def positive_seconds(text: str) -> float:
    """A duration in (0, ``MAX_SECONDS``] seconds."""
    value = _number(text)
    if not 0 < value <= MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"{text} must be a number of seconds in (0, {MAX_SECONDS:g}]")
    return value


def seconds_at_least_zero(text: str) -> float:
    """A duration in [0, ``MAX_SECONDS``] seconds."""
    value = _number(text)
    if not 0 <= value <= MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"{text} must be a number of seconds in [0, {MAX_SECONDS:g}]")
    return value


def positive_factor(text: str) -> float:
    """A finite factor > 0 (at most 1000)."""
    value = _number(text)
    if not 0 < value <= 1000:
        raise argparse.ArgumentTypeError(f"{text} must be a factor in (0, 1000]")
    return value


def names(text: str, known: Sequence[str], prog: str, flag: str) -> list[str]:
    """A comma-separated list of ``known`` names (each once); else an ``InputError`` naming ``prog`` and ``flag``."""
    chosen = [n.strip() for n in text.split(",")]
    unknown = [n for n in chosen if n not in known]
    if unknown:
        raise InputError(prog, flag, f"{unknown[0]!r} is not one of {', '.join(known)}")
    return list(dict.fromkeys(chosen))
