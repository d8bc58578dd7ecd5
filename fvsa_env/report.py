"""Plain-text tables and JSON export of rollout metrics (used by the CLI and the examples).

JSON has no infinity: :func:`json_safe` writes every non-finite float (``inf``: a clearance
with no obstacle; ``nan``) as ``null``, and ``time_to_converge`` is ``null`` when the
formation never settles. :func:`null_notes` says, for one metrics dict, what each ``null``
stands for, so that a JSON file can carry its own explanation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from . import _core

__all__ = [
    "METRICS",
    "format_metrics",
    "format_p",
    "format_table",
    "format_value",
    "json_safe",
    "null_notes",
]

#: metric key -> (unit, one-line meaning), in the engine's order (``_core.METRIC_INFO``).
METRICS: dict[str, tuple[str, str]] = {
    name: (unit, meaning) for name, unit, meaning in _core.METRIC_INFO
}

_NULL_MEANING = {
    "time_to_converge": "never converged (no time after which all agents stay within 5 cm)",
}


#: The smallest p-value printed as a number: below it (scipy's exact tests give 0.0 once p
#: underflows the float range, about 1e-308) a p-value prints as ``< 1e-300``.
P_FLOOR = 1e-300


def format_p(p: float, spec: str = ".3g") -> str:
    """A p-value in the format ``spec``; ``< 1e-300`` below :data:`P_FLOOR` (a p of 0.0 is
    one too small for a float, not an impossible outcome)."""
    if p < P_FLOOR:
        return f"< {P_FLOOR:.0e}"
    return format(p, spec)


def format_value(value: Any, digits: int = 4) -> str:
    """A compact rendering: ints as is, floats with ``digits`` significant digits,
    ``inf``/``-inf``/``nan`` spelled out, ``None`` as ``never``."""
    if value is None:
        return "never"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if value == 0.0:
            return "0"
        a = abs(value)
        if 1e-2 <= a < 1e5:
            # fixed point with `digits` significant digits, trailing zeros kept short
            decimals = max(digits - 1 - int(math.floor(math.log10(a))), 0)
            return f"{value:.{decimals}f}"
        return f"{value:.{digits - 1}e}"
    return str(value)


def format_metrics(metrics: Mapping[str, Any], describe: bool = True) -> str:
    """An aligned ``metric  value  unit  meaning`` table of one metrics dict.

    Known metrics come first in :data:`METRICS` order, any others after them.
    """
    keys = [k for k in METRICS if k in metrics] + [k for k in metrics if k not in METRICS]
    rows = [
        {
            "metric": k,
            "value": metrics[k],
            "unit": METRICS.get(k, ("", ""))[0],
            "meaning": METRICS.get(k, ("", ""))[1],
        }
        for k in keys
    ]
    cols: list[Column] = [
        ("metric", "metric", str),
        ("value", "value", None),
        ("unit", "unit", str),
    ]
    if describe:
        cols.append(("meaning", "meaning", str))
    return format_table(rows, cols, align="lrll")


Column = tuple[str, str, Callable[[Any], str] | None]


def format_table(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[Column], align: str | None = None
) -> str:
    """The one aligned text table of the package: ``columns`` are ``(key, header, formatter
    or None)`` (None: :func:`format_value`); ``align`` has an ``l`` or ``r`` per column
    (default: the first left, the others right). Missing keys print as ``-``."""
    align = align or "l" + "r" * (len(columns) - 1)
    cells = []
    for r in rows:
        line = []
        for key, _, fmt in columns:
            if key not in r:
                line.append("-")
            else:
                line.append((fmt or format_value)(r[key]))
        cells.append(line)
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, (_, h, _) in enumerate(columns)]

    def render(items: Sequence[str]) -> str:
        out = []
        for i, (s, w) in enumerate(zip(items, widths, strict=True)):
            out.append(f"{s:<{w}}" if align[i] == "l" else f"{s:>{w}}")
        return "  ".join(out).rstrip()

    lines = [render([h for _, h, _ in columns]), "  ".join("-" * w for w in widths)]
    lines += [render(c) for c in cells]
    return "\n".join(lines)


def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` that ``json.dumps(..., allow_nan=False)`` accepts: non-finite
    floats become ``None`` (``null``); numpy scalars and arrays become plain Python."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return json_safe(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def null_notes(metrics: Mapping[str, Any]) -> dict[str, str]:
    """For each metric that :func:`json_safe` writes as ``null``: what the null means."""
    notes = {}
    for k, v in metrics.items():
        if v is None:
            notes[k] = _NULL_MEANING.get(k, "no value")
        elif isinstance(v, float) and not math.isfinite(v):
            if math.isnan(v):
                notes[k] = "nan"
            elif "clearance" in k and v > 0:
                notes[k] = "+inf: no obstacle (or no agent of that kind) to be near"
            else:
                notes[k] = "+inf" if v > 0 else "-inf"
    return notes
