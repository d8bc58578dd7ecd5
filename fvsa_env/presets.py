"""The formation and field presets (``Scenario.random(seed, formation, field)`` draws one).

Formation presets: ``pentagon``, ``wedge``, ``line``, ``grid``, ``ring``, ``random``, or an
explicit n x 2 shape; field presets: ``empty``, ``sparse``, ``medium``, ``dense``, ``gap``.
Their parameters are tabulated in the README (and in ``src/presets/mod.rs``).
"""

from __future__ import annotations

from . import _core

#: Formation preset names (the engine's list).
FORMATIONS: tuple[str, ...] = tuple(_core.FORMATION_PRESETS)
#: Field preset names (the engine's list).
FIELDS: tuple[str, ...] = tuple(_core.FIELD_PRESETS)
#: The fields with obstacles to avoid (every one but ``empty``): the benchmark's fields.
OBSTACLE_FIELDS: tuple[str, ...] = tuple(f for f in FIELDS if f != "empty")
