"""A controller in the env: ``ControlledEnv``, the ``FVSA-v0`` env of a controller.

``ControlledEnv(controller, **env_kwargs)`` builds the single-agent env with the
controller's env keywords over ``env_kwargs`` (its law, its action mode, the obstacles it
observes), tells the controller when an episode starts (with the episode's scenario, for
the privileged planner), and gives the controller's action for the current observation::

    env = ControlledEnv("learned", formation="ring", field="dense")
    obs, info = env.reset(seed=0)
    while True:
        obs, reward, terminated, truncated, info = env.step(env.controller_action())
        if terminated or truncated:
            break

Any action can be stepped instead (a residual of one's own, the controller's plus noise).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..envs.common import ENV_DEFAULTS
from ..envs.single import FVSAEnv
from ..scenario import Scenario
from .base import Controller

__all__ = ["ControlledEnv"]


class ControlledEnv(gym.Wrapper):
    """``FVSAEnv`` with the controller ``controller`` (a :class:`Controller` or a name
    for :func:`fvsa_env.controllers.resolve`, resolved for the env's preset or scenario).
    ``max_episode_steps`` (None: no limit) truncates as ``FVSA-v0`` does. ``trust``: a
    checkpoint named by ``controller`` may be unpickled (see
    :func:`fvsa_env.controllers.resolve`); off, nothing in it is."""

    def __init__(
        self,
        controller: Controller | str,
        max_episode_steps: int | None = None,
        trust: bool = False,
        **env_kwargs: Any,
    ) -> None:
        scn = env_kwargs.get("scenario")
        if scn is not None and not isinstance(scn, Scenario):
            scn = Scenario.from_dict(scn) if isinstance(scn, dict) else Scenario.load(scn)
            env_kwargs = {**env_kwargs, "scenario": scn}
        if isinstance(controller, str):
            from .registry import resolve

            kw = {**ENV_DEFAULTS, **env_kwargs}
            controller = resolve(controller, kw["formation"], kw["field"], scn, trust)
        self.controller = controller
        env: gym.Env = FVSAEnv(**{**env_kwargs, **controller.env_kwargs})
        if max_episode_steps is not None:
            env = gym.wrappers.TimeLimit(env, max_episode_steps)
        super().__init__(env)
        inner: Any = env.unwrapped
        controller.bind(inner.n_slots, inner.action_space.shape[0], inner.dt)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        inner: Any = self.env.unwrapped
        scenarios = [inner.scenario] if self.controller.needs_scenarios else None
        self.controller.reset([0], scenarios)
        self._obs = obs
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = obs
        return obs, reward, terminated, truncated, info

    def controller_action(self, obs: np.ndarray | None = None) -> np.ndarray:
        """The controller's action (act_dim,) for ``obs`` (default: the last observation)."""
        if obs is None:
            if self._obs is None:
                raise RuntimeError("controller_action() before reset()")
            obs = self._obs
        return self.controller.act(np.asarray(obs, dtype=np.float32)[None])[0]
