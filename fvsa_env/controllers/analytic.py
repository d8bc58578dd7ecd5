"""The analytic variants: zero residual, so the env's own law drives (the paper's
controller at the preset's tuned gains, at the paper's gain, and two ablations)."""

from __future__ import annotations

from typing import Any

from .base import Controller

__all__ = ["VARIANTS", "analytic"]

#: variant → (env keywords over the tuned gains, description)
VARIANTS: dict[str, tuple[dict[str, Any], str]] = {
    "analytic": ({}, "analytic law"),
    "analytic-paper": ({"nu_gain": 1.0}, "analytic law, paper's g = 1"),
    "no-avoid": ({"avoid": "none"}, "no avoidance (nu = 0)"),
    "all-avoid": ({"avoid": "all"}, "avoidance on every agent"),
}


def analytic(name: str, variant: str, gains: dict[str, Any]) -> Controller:
    """The analytic ``variant`` under the name ``name``, on the law ``gains``."""
    kw, what = VARIANTS[variant]
    return Controller(name, {**gains, **kw}, description=what)
