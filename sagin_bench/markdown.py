"""Markdown tables, the one way the generated pages write them (``tabulate``, which ``DataFrame.to_markdown``
needs, is not a dependency)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def table(head: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A pipe table: ``| a | b |`` for ``head`` and each row (cells written with ``str``), under a ``|---|---|``
    rule; no trailing newline. Every row must have as many cells as ``head`` (else a ``ValueError``)."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        if len(row) != len(head):
            raise ValueError(f"a row of {len(row)} cells under a header of {len(head)}: {row!r}")
        lines.append("| " + " | ".join(map(str, row)) + " |")
    return "\n".join(lines)
