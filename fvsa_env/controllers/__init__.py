"""Controllers: every way the package drives the co-leaders, behind one protocol.

A :class:`Controller` has the env keywords it needs (its law and action settings), a
description, ``reset`` (episodes start, with their scenarios for the privileged planner)
and ``act`` (observations (num_envs, obs_dim) → actions (num_envs, act_dim)).
:func:`resolve` turns a name into one; every entry point takes these names: the benchmark
and ``fvsa-env evaluate --controllers``, ``fvsa-env simulate --controller``,
``fvsa_env.simulate(scenario, controller=...)``, the env (:class:`ControlledEnv`) and Ray
evaluation.

| name | what |
|---|---|
CONTROLLER_TABLE

Checkpoints keep a sidecar ``PATH.json`` that says which kind they are and how they were
trained; ``learned=PATH`` reads it and loads any of the three kinds. Old names (``NAME``
on the left of :data:`DEPRECATED`) keep working with a ``DeprecationWarning``.

Modules: :mod:`.base` (the protocol), :mod:`.analytic`, :mod:`.planner`, :mod:`.student`
(``student-waypoint``), :mod:`.ppo_dnu`, :mod:`.checkpoint` (SB3), :mod:`.user`,
:mod:`.setnet` (the set networks, torch only), :mod:`.registry` (the names, :func:`resolve`
and the checks), :mod:`.env` (:class:`ControlledEnv`) and :mod:`.rollout` (a controller's
rollout of a scenario).
"""

from __future__ import annotations

from typing import Any

from .base import Controller, Policy
from .registry import (
    CONTROLLERS,
    DEFAULT_CONTROLLERS,
    DEPRECATED,
    SHIPPED_PPO_DNU_PENTAGON,
    SHIPPED_STUDENT_WAYPOINT,
    check_controller,
    resolve,
    split_controllers,
)

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "DEPRECATED",
    "SHIPPED_PPO_DNU_PENTAGON",
    "SHIPPED_STUDENT_WAYPOINT",
    "ControlledEnv",
    "Controller",
    "Policy",
    "check_controller",
    "resolve",
    "split_controllers",
]

__doc__ = (__doc__ or "").replace(
    "CONTROLLER_TABLE", "\n".join(f"| ``{k}`` | {v} |" for k, v in CONTROLLERS.items())
)


def __getattr__(name: str) -> Any:
    if name == "ControlledEnv":  # gymnasium is imported on use only
        from .env import ControlledEnv

        return ControlledEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
