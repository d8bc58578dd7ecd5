"""The tuned analytic gains (``models/tuned_gains.json``, written by examples/sweep_gain.py).

The analytic law is very sensitive to ν's gain g: the benchmark judges learned residuals
against the best analytic law for each (formation, field) preset, chosen on validation
fields, and the environments default to those gains.

Under a benchmark condition (:mod:`fvsa_env.benchmark.conditions`) the law may have gains
tuned under that condition: ``models/tuned_gains_<condition>.json``, written by
``examples/sweep_gain.py --condition NAME`` (``clean`` is the table above). The engine does
not embed these: the benchmark passes them to the analytic law as its env keywords.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from . import _core

TUNED_GAINS = Path(__file__).parent / "models" / "tuned_gains.json"

#: the condition whose gains are :data:`TUNED_GAINS` itself (every env keyword at its default)
CLEAN = "clean"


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


def condition_gains_file(condition: str) -> Path:
    """The file of the gains tuned under benchmark condition ``condition``:
    ``models/tuned_gains_<condition>.json`` (``clean``: :data:`TUNED_GAINS`)."""
    if condition == CLEAN:
        return TUNED_GAINS
    return TUNED_GAINS.with_name(f"tuned_gains_{condition}.json")


def condition_tuned_gains(
    condition: str | None, formation: Any, field: Any
) -> tuple[dict[str, float], str] | None:
    """The analytic law's gains tuned for the preset ``formation/field`` under
    ``condition``, and a phrase saying where they come from; None when there are none (no
    condition, ``clean``, no file for it, or the preset not in it): the law then has the
    clean tuned gains (:func:`tuned_gains`)."""
    if condition is None or condition == CLEAN:
        return None
    path = condition_gains_file(condition)
    key = f"{formation}/{field}" if isinstance(formation, str) and isinstance(field, str) else ""
    if not key or not path.is_file():
        return None
    entry = json.loads(path.read_text(encoding="utf-8")).get(key)
    if not isinstance(entry, dict):
        return None
    gains = {k: float(entry[k]) for k in ("nu_gain", "alpha", "b")}
    return gains, f"tuned for {key} under condition {condition} (models/{path.name})"


def law_gains(condition: str | None, formation: Any, field: Any) -> tuple[dict[str, float], str]:
    """The analytic law's gains for the preset under ``condition`` (None: none) and where
    they come from: the condition's own (:func:`condition_tuned_gains`) when there are,
    else the clean tuned ones (:func:`tuned_gains`, :func:`gains_source`), which the phrase
    then says."""
    found = condition_tuned_gains(condition, formation, field)
    if found is not None:
        return found
    source = gains_source(formation, field)
    if condition is not None and condition != CLEAN:
        source += (
            f"; none tuned under condition {condition} "
            f"(models/{condition_gains_file(condition).name} has no {formation}/{field})"
        )
    return tuned_gains(formation, field), source
