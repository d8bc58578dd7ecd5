"""The tuned analytic gains (``models/tuned_gains.json``, written by examples/sweep_gain.py).

The analytic law is very sensitive to ν's gain g: the benchmark judges learned residuals
against the best analytic law for each (formation, field) preset, chosen on validation
fields, and the environments default to those gains.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

TUNED_GAINS = Path(__file__).parent / "models" / "tuned_gains.json"
#: Used when the table has neither the preset nor a "default" entry.
FALLBACK = {"nu_gain": 10.0, "alpha": 1.0, "b": 1.0}


@lru_cache(maxsize=1)
def _table() -> dict[str, Any]:
    return json.loads(TUNED_GAINS.read_text()) if TUNED_GAINS.exists() else {}


def tuned_gains(formation: Any, field: Any) -> dict[str, float]:
    """``{"nu_gain", "alpha", "b"}`` for the preset ``formation/field`` (or the default entry)."""
    table = _table()
    key = f"{formation}/{field}" if isinstance(formation, str) and isinstance(field, str) else ""
    entry = table.get(key) or table.get("default") or FALLBACK
    return {k: float(entry[k]) for k in ("nu_gain", "alpha", "b") if k in entry}


def is_tuned(formation: Any, field: Any) -> bool:
    """Whether the table has gains tuned for the preset ``formation/field`` itself (otherwise
    :func:`tuned_gains` falls back to the ``default`` entry, tuned on pentagon/medium)."""
    key = f"{formation}/{field}" if isinstance(formation, str) and isinstance(field, str) else ""
    return key in _table()


def gains_source(formation: Any, field: Any) -> str:
    """A phrase saying where the preset's gains come from (for tables and descriptions)."""
    if is_tuned(formation, field):
        return f"tuned for {formation}/{field}"
    return f"untuned default (the pentagon/medium gains; {formation}/{field} was not swept)"
