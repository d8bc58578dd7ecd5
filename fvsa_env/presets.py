"""Random scenarios from formation and field presets (drawn in Rust from a seed).

Formation presets: ``pentagon``, ``wedge``, ``line``, ``grid``, ``ring``, ``random``, or an
explicit n x 2 shape; field presets: ``empty``, ``sparse``, ``medium``, ``dense``, ``gap``.
Their parameters are tabulated in the README (and in ``src/presets.rs``).
"""

from __future__ import annotations

from typing import Any

from . import _core
from .scenario import Scenario, _plain

FORMATIONS = ("pentagon", "wedge", "line", "grid", "ring", "random")
FIELDS = ("empty", "sparse", "medium", "dense", "gap")


def random_scenario(
    seed: int,
    formation: Any = "pentagon",
    field: Any = "sparse",
    n_agents: int | None = None,
    **overrides: Any,
) -> Scenario:
    """Draw the scenario of ``seed``; ``overrides`` are scenario sections merged on top."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be a non-negative int, got {seed!r}")
    controller = overrides.pop("controller", None)
    core = _core.random_scenario(
        seed,
        _plain(formation, "formation"),
        _plain(field, "field"),
        n_agents,
        None if controller is None else _plain(controller, "controller"),
    )
    s = Scenario(core)
    if overrides:
        s = s.replace(**overrides)
    return s
