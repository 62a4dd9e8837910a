"""The one table renderer: plain text (terminal) and Markdown (reports, docs), for every table
zentrack prints or writes — ``simulate``/``analyze``, the analysis report, sweeps, the study,
the benchmarks.  Callers format their cells (each has its own number style); this lays them out.
:func:`sig` is the study's number style (significant digits), here so that its tables and prose
share one formatter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from typing import Any

#: an empty value (None, NaN) in every table a person reads: the terminal's, Markdown's,
#: HTML's; JSON writes ``null`` (``analysis.report.jsonable``), CSV an empty field
EMPTY = "–"

#: which columns are left-aligned, by index (the others are right-aligned: numbers)
Align = Callable[[int], bool]


def left_of(n: int) -> Align:
    """The first ``n`` columns left-aligned."""
    return lambda i: i < n


def left_at(indices: set[int] | frozenset[int]) -> Align:
    """The columns whose index is in ``indices`` left-aligned."""
    return lambda i: i in indices


def left_in(columns: Sequence[str], text_columns: set[str] | frozenset[str]) -> Align:
    """The columns named in ``text_columns`` left-aligned."""
    return lambda i: columns[i] in text_columns


def text(
    head: Sequence[str],
    rows: Sequence[Sequence[str]],
    left: Align,
    indent: str = "",
    breaks: Collection[int] = (),
) -> str:
    """A plain-text table: a header, a rule of dashes, the rows; columns two spaces apart; an
    empty line before each row whose index is in ``breaks`` (groups, one width)."""
    cells = [list(head), *[list(r) for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(head))]

    def line(r: Sequence[str], align: bool = True) -> str:
        parts = [
            c.ljust(w) if not align or left(i) else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        return indent + "  ".join(parts)

    rule = indent + "  ".join("-" * w for w in widths)
    out = [line(head, align=False), rule]
    for i, r in enumerate(cells[1:]):
        if i in breaks:
            out.append("")
        out.append(line(r))
    return "\n".join(out)


def markdown(head: Sequence[str], rows: Sequence[Sequence[str]], left: Align) -> str:
    """A Markdown table (``|`` in a cell is escaped by the caller when it can occur)."""
    sep = "|" + "|".join("---" if left(i) else "---:" for i in range(len(head))) + "|"
    lines = ["| " + " | ".join(head) + " |", sep]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def cell(x: Any) -> str:
    """A value as a table cell: a float with 4 significant digits (±inf as ``inf``), an empty
    one (None, NaN) as :data:`EMPTY`, anything else as ``str``."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return EMPTY
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def sig(x: Any, nd: int = 3) -> str:
    """A number with ``nd`` significant digits (no exponent for ordinary sizes); ``–`` for a
    missing one (None or NaN), ``str(x)`` for anything else that is not a finite number."""
    if not (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)):
        return EMPTY if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)
    x = float(x)
    if x == 0:
        return "0"
    if abs(x) >= 10**nd or abs(x) < 1e-3:
        return f"{x:.{nd - 1}e}"
    return f"{x:.{nd}g}"


__all__ = ["EMPTY", "Align", "cell", "left_at", "left_in", "left_of", "markdown", "sig", "text"]
