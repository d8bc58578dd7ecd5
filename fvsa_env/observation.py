"""The observation's layout, as the engine publishes it (``_core.OBS_LAYOUT``).

Every co-leader slot of an observation is its own block (goal error, velocity, R, the
analytic ν, the active flag) followed by one block per observed obstacle (offset, radius,
clearance, side, the present flag), nearest first. The engine owns the names, offsets and
widths; this module only reads them, so code that decodes observations never restates an
index.
"""

from __future__ import annotations

import numpy as np

from . import _core

__all__ = [
    "BASE",
    "PER_OBSTACLE",
    "SCALES",
    "obstacle_feature",
    "per_slot",
    "slot_feature",
    "slot_index",
    "slots",
]

#: Features of a slot's own block.
BASE: int = int(_core.OBS_LAYOUT["base"])
#: Features of one observed obstacle's block.
PER_OBSTACLE: int = int(_core.OBS_LAYOUT["per_obstacle"])
#: A feature is its quantity divided by its scale (``length``, ``speed``, ``size``, ...).
SCALES: dict[str, float] = dict(_core.OBS_SCALES)


def _feature(part: str, name: str) -> slice:
    table = _core.OBS_LAYOUT[part]
    if name not in table:
        raise KeyError(f"observation {part} block has no feature {name!r} (has {list(table)})")
    offset, width = table[name]
    return slice(int(offset), int(offset) + int(width))


def slot_feature(name: str) -> slice:
    """The columns of feature ``name`` in a slot's own block (``goal_error``, ``velocity``,
    ``combined_error``, ``nu``, ``active``)."""
    return _feature("slot", name)


def slot_index(name: str) -> int:
    """The column of a one-wide feature of a slot's own block (``nu``, ``active``)."""
    s = _feature("slot", name)
    if s.stop - s.start != 1:
        raise ValueError(f"observation feature {name!r} is {s.stop - s.start} wide")
    return s.start


def obstacle_feature(name: str) -> slice:
    """The columns of feature ``name`` in an obstacle's block (``offset``, ``radius``,
    ``clearance``, ``side``, ``present``)."""
    return _feature("obstacle", name)


def per_slot(k_obstacles: int) -> int:
    """The width of one co-leader slot with ``k_obstacles`` observed obstacles."""
    return BASE + PER_OBSTACLE * int(k_obstacles)


def slots(obs: np.ndarray, k_obstacles: int) -> np.ndarray:
    """Observations (num_envs, slots · width) as (num_envs, slots, width)."""
    obs = np.asarray(obs)
    width = per_slot(k_obstacles)
    if obs.ndim != 2 or obs.shape[1] % width:
        raise ValueError(
            f"observations of shape {obs.shape}: expected (num_envs, slots x {width}) "
            f"(k_obstacles = {k_obstacles})"
        )
    return obs.reshape(obs.shape[0], -1, width)
