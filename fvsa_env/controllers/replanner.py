"""The replanner: the planner's path and tracking, on the obstacles the robots have observed.

A non-learned baseline on the same information as the learned policies. Where the
privileged :mod:`~fvsa_env.controllers.planner` reads the whole field from the scenario
once, the replanner reads obstacles only from the env's observation (each co-leader's
``k_obstacles`` nearest: offset and radius), keeps every obstacle it has seen in a map, and
plans again from the formation's current shift whenever the map gains an obstacle and every
``REPLAN_EVERY`` control steps. The scenario gives it the formation's design alone (the
co-leaders' goal offsets C_j − C̄, which place an obstacle seen by co-leader j in the
planning frame), never the obstacles.

An obstacle seen by co-leader j at offset o (O − q_j) with goal error e_j (q_j − C_j) lies
at O − C̄ = o + e_j + (C_j − C̄) in the frame of the co-leaders' goal centroid. A sighting
within ``SAME`` m of a mapped centre (and of its radius) is that obstacle again. Planning
and tracking are the planner's (grid A* in the frame of the formation's shift, the attract
law on a waypoint moving along the path); a new plan starts at the formation's current
shift, so the waypoint never jumps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..observation import BASE, SCALES, obstacle_feature, slot_feature, slot_index, slots
from .base import Controller
from .planner import (
    ENV_KWARGS,
    K_OBSTACLES,
    _Track,
    formation_shift,
    plan,
    read_field,
    slot_residuals,
    waypoint_accel,
)

#: control steps between two plans when the map has not changed
REPLAN_EVERY = 40
#: a sighting this close (m) to a mapped obstacle, centre and radius, is that obstacle
SAME = 0.05

_ACTIVE = slot_index("active")
_GOAL_ERROR = slot_feature("goal_error")
_OFFSET = obstacle_feature("offset")
_RADIUS = obstacle_feature("radius")
_PRESENT = obstacle_feature("present")


class _Map:
    """The obstacles one environment's robots have observed (x, y, r; frame of C̄)."""

    def __init__(self) -> None:
        self.obstacles = np.zeros((0, 3))

    def add(self, seen: np.ndarray) -> bool:
        """Add the sightings (m × 3) that are new; true if the map grew."""
        grew = False
        for o in seen:
            m = self.obstacles
            if len(m):
                d = np.hypot(m[:, 0] - o[0], m[:, 1] - o[1])
                if np.any((d <= SAME) & (np.abs(m[:, 2] - o[2]) <= SAME)):
                    continue
            self.obstacles = np.vstack([m, o[None]])
            grew = True
        return grew


class Replanner(Controller):
    """The replanner as a controller (accel mode, the planner's ``ENV_KWARGS``): per
    environment row, a map of the obstacles observed since :meth:`reset` and a plan on it,
    made again when the map grows and every ``REPLAN_EVERY`` steps."""

    needs_scenarios = True

    def __init__(self, name: str = "replanner", dt: float | None = None, **kwargs: Any) -> None:
        super().__init__(name, {**kwargs.pop("env_kwargs", {}), **ENV_KWARGS}, **kwargs)
        self.policy = self._residual
        if dt is not None:
            self.dt = float(dt)
        self.offsets: dict[int, np.ndarray] = {}
        self.maps: dict[int, _Map] = {}
        self.tracks: dict[int, _Track] = {}
        self.age: dict[int, int] = {}
        self.plans = 0

    def reset(self, rows: Sequence[int] | None = None, scenarios: Sequence[Any] | None = None):
        if scenarios is None:
            raise ValueError(
                f"controller {self.name}: reset() needs the episodes' scenarios (the "
                "replanner reads the formation's goal offsets from them, not the obstacles)"
            )
        rows = range(len(scenarios)) if rows is None else rows
        for i, scn in zip(rows, scenarios, strict=True):
            i = int(i)
            self.offsets[i] = read_field(scn)["offsets"]
            self.maps[i] = _Map()
            self.tracks.pop(i, None)
            self.age[i] = 0

    def sightings(self, block: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """The obstacles one environment's slots (slots × width) observe, in the frame of
        C̄ (m × 3); slot s is co-leader s of the scenario (its offset ``offsets[s]``)."""
        k = int(self.env_kwargs.get("k_obstacles", K_OBSTACLES))
        length, size = SCALES["length"], SCALES["size"]
        out = []
        for s in range(min(len(block), len(offsets))):
            row = block[s]
            if row[_ACTIVE] <= 0.5:
                continue
            e = row[_GOAL_ERROR].astype(np.float64) * length
            obs = row[BASE:].reshape(k, -1)
            for o in obs[obs[:, _PRESENT][:, 0] > 0.5]:
                centre = o[_OFFSET].astype(np.float64) * length + e + offsets[s]
                out.append([centre[0], centre[1], float(o[_RADIUS][0]) * size])
        return np.asarray(out, dtype=np.float64).reshape(-1, 3)

    def _residual(self, obs: np.ndarray) -> np.ndarray:
        k = int(self.env_kwargs.get("k_obstacles", K_OBSTACLES))
        blocks = slots(np.asarray(obs, dtype=np.float32), k)
        n = blocks.shape[0]
        active = blocks[:, :, _ACTIVE] > 0.5
        out = np.zeros((n, 2), dtype=np.float64)
        for i in range(n):
            if i not in self.maps:
                raise ValueError(
                    f"controller {self.name}: no scenario for environment row {i}; call "
                    "reset(scenarios=...) at the start of its episode"
                )
            shift = formation_shift(blocks[i][active[i]])
            grew = self.maps[i].add(self.sightings(blocks[i], self.offsets[i]))
            tr = self.tracks.get(i)
            if tr is None or grew or self.age[i] >= REPLAN_EVERY:
                field = {
                    "obstacles": self.maps[i].obstacles,
                    "offsets": self.offsets[i],
                    "shift": shift,
                }
                tr = _Track(plan(field))
                self.tracks[i] = tr
                self.age[i] = 0
                self.plans += 1
            self.age[i] += 1
            out[i] = waypoint_accel(tr, shift, self.dt)
        return slot_residuals(out, active)
