"""Tables of the throughput benchmark: the package's one table formatter, and the
benchmark's number format (rates as k / M)."""

from __future__ import annotations

import math
from typing import Any

from fvsa_env.report import format_table


def fmt(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    ax = abs(x)
    if ax >= 1e6:
        return f"{x / 1e6:.2f}M"
    if ax >= 1e4:
        return f"{x / 1e3:.1f}k"
    if ax >= 100:
        return f"{x:.0f}"
    if ax >= 1:
        return f"{x:.{digits - 1}f}".rstrip("0").rstrip(".") if ax < 10 else f"{x:.1f}"
    return f"{x:.{digits}g}"


def table(headers: list[str], rows: list[list[Any]]) -> str:
    """The package's table formatter (``fvsa_env.report.format_table``) on rows of cells."""
    columns = [(str(i), h, str) for i, h in enumerate(headers)]
    return format_table([{str(i): c for i, c in enumerate(r)} for r in rows], columns)
