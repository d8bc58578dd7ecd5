"""The Δν label: the residual on ν that best realizes the planner's acceleration, and that
label played as a controller (``dnu-ceiling``), the ceiling of the Δν action space.

A Δν policy acts in the env's ``"nu"`` action mode: the tuned analytic law stays on (ν
included) and the action adds Δν_j = scale·a_j to co-leader j's ν_j, so its force is

    u_j = u_f + u_a(α, b) + (ν_j + Δν_j) R_j^⊥,   u_a(α, b) = −(b + α) q̇_j − bα e_j,

with R_j = q̇_j + α e_j. The privileged planner (:mod:`~fvsa_env.controllers.planner`) would
apply instead (same state, same u_f; unit masses, as every preset has)

    u*_j = u_f + u_a(G, G) + G² d + 2G ḋ,

its attract law at gain G toward the moving waypoint C_j + d(t). The Δν that brings u_j
closest to u*_j is a one-dimensional least squares along R_j^⊥ (the only direction Δν
moves):

    Δν_j = ((u_a(G, G) + G² d + 2G ḋ − u_a(α, b)) · R_j^⊥) / ‖R_j‖² − ν_j,

clipped to the action bound (|a_j| ≤ 1, so |Δν_j| ≤ the env's ``residual_scale``). The
component of u*_j − u_j along R_j is out of reach of every Δν: a Δν policy turns the
co-leaders' approach, it cannot slow or speed it (the attract law's Lyapunov decrease in
‖R_j‖ is kept whatever Δν does). Everything but the planner's waypoint comes from the
observation (e_j, q̇_j, R_j and the analytic ν_j of each co-leader slot); α and b are the
episode's own gains, read from its scenario.

:func:`dnu_labels` is the label of a batch of states (what a Δν student is trained on);
:class:`DnuCeiling` plays it, with the planner's plan and waypoint, as a controller: the
best any policy of this action space can do by imitating the planner step by step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import _core
from ..observation import SCALES, slot_feature, slot_index, slots
from .base import Controller
from .planner import GAIN, K_OBSTACLES

_ACTIVE = slot_index("active")
_GOAL_ERROR = slot_feature("goal_error")
_VELOCITY = slot_feature("velocity")
_COMBINED = slot_feature("combined_error")
_NU = slot_index("nu")

#: a co-leader with ‖R_j‖ below this (m/s) gets no label: ν's direction R_j^⊥ is undefined
#: there (it is at its goal, at rest) and no Δν acts
MIN_R = 1e-6


def dnu_labels(
    block: np.ndarray,
    alpha: float,
    b: float,
    waypoint: np.ndarray,
    residual_scale: float,
) -> np.ndarray:
    """The Δν actions (slots,) of one environment: ``block`` its observation as (slots,
    width), ``alpha``, ``b`` the tuned law's gains under the residual, ``waypoint`` the
    planner's acceleration residual G²d + 2Gḋ (m/s², 2), ``residual_scale`` Δν per unit
    action. Inactive slots get 0."""
    block = np.asarray(block, dtype=np.float64)
    e = block[:, _GOAL_ERROR] * SCALES["length"]
    v = block[:, _VELOCITY] * SCALES["speed"]
    r = block[:, _COMBINED] * SCALES["combined"]
    nu = np.sinh(block[:, _NU] * SCALES["nu"])
    want = -2.0 * GAIN * v - GAIN * GAIN * e + np.asarray(waypoint, dtype=np.float64)[None, :]
    have = -(b + alpha) * v - b * alpha * e
    perp = np.column_stack([-r[:, 1], r[:, 0]])
    rr = np.einsum("ij,ij->i", r, r)
    ok = (block[:, _ACTIVE] > 0.5) & (np.sqrt(rr) > MIN_R)
    dnu = np.zeros(len(block))
    dnu[ok] = np.einsum("ij,ij->i", want[ok] - have[ok], perp[ok]) / rr[ok] - nu[ok]
    return np.clip(dnu / residual_scale, -1.0, 1.0)


class DnuCeiling(Controller):
    """The Δν label as a controller (``"nu"`` mode over the run's tuned gains): per
    environment row the planner student's expert (:class:`~fvsa_env.controllers.student.Expert`:
    the cheapest way to the goal from every cell of the field, privileged, from the
    scenario; its waypoint d the point ``LOOKAHEAD`` m along it from where the formation is,
    ḋ = 0), and at every step the Δν that best realizes the planner's law toward that
    waypoint. The waypoint depends on the current state alone, so the label is defined in
    every state a Δν policy drives to (the labels DAgger needs)."""

    needs_scenarios = True

    def __init__(self, name: str = "dnu-ceiling", dt: float | None = None, **kwargs: Any) -> None:
        from .student import Expert

        env_kwargs = {**kwargs.pop("env_kwargs", {}), "action_mode": "nu"}
        env_kwargs.setdefault("k_obstacles", K_OBSTACLES)
        super().__init__(name, env_kwargs, **kwargs)
        self.policy = self._residual
        if dt is not None:
            self.dt = float(dt)
        self.expert = Expert(int(env_kwargs["k_obstacles"]))
        self.gains: dict[int, tuple[float, float]] = {}

    def reset(self, rows: Sequence[int] | None = None, scenarios: Sequence[Any] | None = None):
        if scenarios is None:
            raise ValueError(
                f"controller {self.name}: reset() needs the episodes' scenarios (the planner's "
                "costs it imitates come from the field, and the label needs the episode's gains)"
            )
        rows = range(len(scenarios)) if rows is None else rows
        self.expert.reset(rows, scenarios)
        for i, scn in zip(rows, scenarios, strict=True):
            law = scn.to_dict()["controller"]
            self.gains[int(i)] = (float(law["alpha"]), float(law["b"]))

    def _scale(self) -> float:
        scale = self.env_kwargs.get("residual_scale")
        if scale is None:
            scale = _core.RESIDUAL_SCALES["nu"]
        return float(scale)

    def _residual(self, obs: np.ndarray) -> np.ndarray:
        k = int(self.env_kwargs.get("k_obstacles", K_OBSTACLES))
        obs = np.asarray(obs, dtype=np.float32)
        blocks = slots(obs, k)
        n, n_slots = blocks.shape[:2]
        missing = [i for i in range(n) if i not in self.gains]
        if missing:
            raise ValueError(
                f"controller {self.name}: no scenario for environment row {missing[0]}; call "
                "reset(scenarios=...) at the start of its episode"
            )
        d, ddot = self.expert(obs)
        out = np.zeros((n, n_slots), dtype=np.float32)
        for i in range(n):
            alpha, b = self.gains[i]
            accel = GAIN * GAIN * d[i] + 2.0 * GAIN * ddot[i]
            out[i] = dnu_labels(blocks[i], alpha, b, accel, self._scale())
        return out
