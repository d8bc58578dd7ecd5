"""The controller protocol: what every controller of the package is.

A controller is the env keywords it needs (its law: gains, action mode, residual scale,
observed obstacles), a description, ``reset`` at the start of episodes, and ``act`` on a
batch of observations (num_envs, obs_dim) → actions (num_envs, act_dim). The analytic
variants act with zeros (the residual is zero: the env's own law); the learned ones, the
planner and a user's callable return their residual.

``bind`` fixes the slot layout of the env it acts in (the runners call it; without it the
layout follows from the controller's env keywords). ``act`` checks what it returns: the
shape, finiteness, and for parameter-sharing policies it feeds one row per co-leader.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _core
from ..observation import per_slot

__all__ = ["Controller", "Policy"]

#: A policy function: observations (rows, width) → actions (rows, act width).
Policy = Callable[[np.ndarray], np.ndarray]


class Controller:
    """A controller: env keywords, a description, ``reset`` and ``act``.

    ``policy`` (None: zero actions, the env's analytic law) maps observation batches to
    actions. ``shared``: the policy takes one co-leader's observation per row (parameter
    sharing). ``obs_shape`` and ``meta`` describe a checkpoint (its input shape, its
    sidecar). Subclasses that need the episode's scenario (the privileged planner) set
    ``needs_scenarios`` and receive it in :meth:`reset`.
    """

    #: whether :meth:`reset` needs the episodes' scenarios (runners fetch them only then)
    needs_scenarios: bool = False

    def __init__(
        self,
        name: str,
        env_kwargs: dict[str, Any] | None = None,
        policy: Policy | None = None,
        shared: bool = False,
        description: str = "",
        obs_shape: tuple[int, ...] | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.name = name
        #: the name it was resolved from (``LABEL=NAME`` included): what resolves it again
        self.spec = name
        self.env_kwargs: dict[str, Any] = dict(env_kwargs or {})
        self.policy = policy
        self.shared = bool(shared)
        self.description = description
        self.obs_shape = obs_shape
        self.meta: dict[str, Any] = dict(meta or {})
        self._layout: tuple[int, int] | None = None
        #: the env's control step (s)
        self.dt = float(_core.env_defaults()["dt"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"

    # -- the protocol --------------------------------------------------------------------
    def reset(self, rows: Sequence[int] | None = None, scenarios: Sequence[Any] | None = None):
        """Episodes start in environment rows ``rows`` (None: every row), playing
        ``scenarios`` (one per row, when :attr:`needs_scenarios`). Stateless controllers
        ignore it."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (num_envs, act_dim) for observations (num_envs, obs_dim), checked."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2:
            raise ValueError(
                f"controller {self.name}: observations of shape {obs.shape}; expected "
                "(num_envs, obs_dim)"
            )
        n_slots, act_dim = self.layout(obs)
        return self._checked(obs, n_slots, act_dim)

    def bind(self, n_slots: int, act_dim: int, dt: float | None = None) -> Controller:
        """Fix the slot layout of the env this controller acts in, and its control step
        ``dt`` (None: left as it is; a controller that moves a waypoint needs it). Returns
        ``self``."""
        self._layout = (int(n_slots), int(act_dim))
        if dt is not None:
            self.dt = float(dt)
        return self

    def layout(self, obs: np.ndarray) -> tuple[int, int]:
        """(co-leader slots, action size) of observations ``obs``: the bound layout, else
        what the controller's env keywords give (observed obstacles, action mode)."""
        if self._layout is not None:
            return self._layout
        kw = {**dict(_core.env_defaults()), **self.env_kwargs}
        per = per_slot(kw["k_obstacles"])
        if obs.shape[1] % per:
            raise ValueError(
                f"controller {self.name}: observations of width {obs.shape[1]} are not slots "
                f"of {per} (k_obstacles = {kw['k_obstacles']}); bind() it to its env"
            )
        n_slots = obs.shape[1] // per
        return n_slots, n_slots * (2 if kw["action_mode"] == "accel" else 1)

    # -- the checks ----------------------------------------------------------------------
    def _checked(self, obs: np.ndarray, n_slots: int, act_dim: int) -> np.ndarray:
        n = obs.shape[0]
        if self.policy is None:
            return np.zeros((n, act_dim), dtype=np.float32)
        per = obs.shape[1] // n_slots
        # a checkpoint that takes one co-leader's observation is a parameter-sharing policy,
        # sidecar or not (the same rule in every process that runs it)
        shared = self.shared or (self.obs_shape == (per,) and per != obs.shape[1])
        if shared:
            rows = obs.reshape(n * n_slots, -1)
            width = act_dim // n_slots
            a = np.asarray(self.policy(rows), dtype=np.float32)
            if a.shape != (n * n_slots, width) and not (width == 1 and a.shape == (n * n_slots,)):
                raise ValueError(
                    f"controller {self.name}: returned actions of shape {a.shape} for "
                    f"observations of shape {rows.shape} (one row per co-leader); expected "
                    f"{(n * n_slots, width)}"
                )
            a = a.reshape(n, act_dim)
        else:
            a = np.asarray(self.policy(obs), dtype=np.float32)
            if a.shape != (n, act_dim):
                raise ValueError(
                    f"controller {self.name}: returned actions of shape {a.shape} for "
                    f"observations of shape {obs.shape}; expected {(n, act_dim)} (one row per "
                    f"environment, {act_dim} = {n_slots} co-leader slots x {act_dim // n_slots})"
                )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"controller {self.name}: returned non-finite actions")
        return a
