"""The tuned analytic gains (``models/tuned_gains.json``, written by examples/sweep_gain.py).

The analytic law is very sensitive to ν's gain g: the benchmark judges learned residuals
against the best analytic law for each (formation, field) preset, chosen on validation
fields, and the environments default to those gains.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from . import _core

TUNED_GAINS = Path(__file__).parent / "models" / "tuned_gains.json"


def tuned_gains(formation: Any, field: Any) -> dict[str, float]:
    """``{"nu_gain", "alpha", "b"}`` for the preset ``formation/field`` (names), else the
    table's ``default`` entry. The engine owns the lookup (it embeds the table at build time)."""
    return dict(_core.tuned_gains(formation, field))


def is_tuned(formation: Any, field: Any) -> bool:
    """Whether the table has gains tuned for the preset ``formation/field`` itself (otherwise
    :func:`tuned_gains` falls back to the ``default`` entry, tuned on pentagon/medium)."""
    key = f"{formation}/{field}" if isinstance(formation, str) and isinstance(field, str) else ""
    return key in _core.tuned_presets()


def gains_source(formation: Any, field: Any) -> str:
    """A phrase saying where the preset's gains come from (for tables and descriptions)."""
    if is_tuned(formation, field):
        return f"tuned for {formation}/{field}"
    return f"untuned default (the pentagon/medium gains; {formation}/{field} was not swept)"
