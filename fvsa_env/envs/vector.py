"""``FVSAVectorEnv``: N FVSA environments stepped by one Rust call (GIL released)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import _core
from ..scenario import Scenario
from .common import (
    ENV_DEFAULTS,
    check_count,
    draw_scenario,
    engine_action,
    engine_seed,
    fit_scenario_view,
    make_batch,
)
from .single import METRIC_NAMES, REWARD_TERMS


class FVSAVectorEnv(VectorEnv):
    """N copies of ``FVSA-v0`` in one native batch.

    Semantics are Gymnasium's: ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP`` (the
    step after an episode ends returns the first observation of the next episode, reward 0,
    and ignores that sub-environment's action); truncation after ``max_episode_steps``;
    ``reset(seed=s)`` seeds sub-environment i with s + i, so the batch equals N single
    ``FVSA-v0`` environments reset with those seeds, step for step. Infos are batched with
    ``_key`` masks: ``is_success``, ``collided`` (this step's contact),
    ``episode_collided`` (any contact so far in the episode) and ``contacts_so_far`` (its
    contact events, int64) at every step; with ``info_dicts=True``
    also ``reward_terms`` (a dict of arrays) at every step and ``metrics`` (a dict of
    arrays, mask ``_metrics``) where an episode ended. ``reward_terms()`` gives the last
    step's terms as a dict of arrays. ``reset`` returns ``{"episode_seed": (N,) uint64,
    "_episode_seed": all True}``.

    Every action is checked (shape, finiteness by index) before any sub-environment steps,
    so a bad one changes nothing; ``copy.deepcopy`` and ``pickle`` continue every episode
    exactly.

    Arguments: ``num_envs``, ``threads`` (0 = all cores; results do not depend on it),
    ``max_episode_steps`` (600), ``render_mode`` ("rgb_array": frames of every sub-env), and
    every keyword of :class:`~fvsa_env.envs.single.FVSAEnv`.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        threads: int = 0,
        max_episode_steps: int | None = _core.MAX_EPISODE_STEPS,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        num_envs = check_count("num_envs", num_envs)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: must be 'rgb_array' or None, got {render_mode!r}")
        self._kwargs = {**ENV_DEFAULTS, **kwargs}
        self._core = make_batch(num_envs, threads, max_episode_steps, kwargs, type(self).__name__)
        self.info_dicts = bool(self._kwargs["info_dicts"])
        self.num_envs = int(num_envs)
        self.max_episode_steps = max_episode_steps
        bound = float(_core.OBS_BOUND)
        obs_space = spaces.Box(-bound, bound, (self._core.obs_dim,), np.float32)
        self.single_observation_space: spaces.Box = obs_space
        self.single_action_space: spaces.Box = spaces.Box(
            -1.0, 1.0, (self._core.act_dim,), np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.n_slots = self._core.n_slots
        self.obs_per_slot = self._core.obs_per_slot
        self._act_shape = (self.num_envs, self._core.act_dim)
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, (list, tuple, np.ndarray)):
            raise TypeError("seed: FVSAVectorEnv takes one int seed s (sub-env i gets s + i)")
        seed = engine_seed(seed, True, self.np_random)
        super().reset(seed=seed)
        obs = self._core.reset(engine_seed(seed, self._started, self.np_random))
        self._started = True
        self._terms = None
        self._episode_steps = np.zeros(self.num_envs, dtype=np.int64)  # the frames' time
        seeds = self._core.episode_seeds()
        return obs, {"episode_seed": seeds, "_episode_seed": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        # every action is checked before any sub-environment steps: a bad one changes nothing
        out = self._core.step(engine_action(actions, self._act_shape, "actions"))
        live = ~out["reset"]
        steps = getattr(self, "_episode_steps", None)
        if steps is not None:
            self._episode_steps = np.where(live, steps + 1, 0)
        terms = out["terms"]
        infos: dict[str, Any] = {
            "is_success": out["success"],
            "_is_success": live,
            "collided": out["collided"],
            "_collided": live,
            "episode_collided": out["contacts"] > 0,
            "_episode_collided": live,
            "contacts_so_far": out["contacts"].astype(np.int64),
            "_contacts_so_far": live,
        }
        self._terms = terms
        if not self.info_dicts:
            return out["obs"], out["reward"], out["terminated"], out["truncated"], infos
        infos["reward_terms"] = {k: terms[:, j] for j, k in enumerate(REWARD_TERMS)}
        infos["_reward_terms"] = live
        ended = out["ended"]
        if ended.any():
            m = out["metrics"]
            infos["metrics"] = {k: m[:, j] for j, k in enumerate(METRIC_NAMES)}
            infos["_metrics"] = ended
        return out["obs"], out["reward"], out["terminated"], out["truncated"], infos

    # -- copy and pickle: the batch continues every episode exactly ------------------------
    def __getstate__(self) -> dict[str, Any]:
        return self.__dict__.copy()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # -- extras --------------------------------------------------------------------------
    def reward_terms(self) -> dict[str, np.ndarray]:
        """The weighted reward terms of the last step, one array (num_envs,) per term."""
        t = getattr(self, "_terms", None)
        if t is None:
            return {k: np.zeros(self.num_envs) for k in REWARD_TERMS}
        return {k: t[:, j].copy() for j, k in enumerate(REWARD_TERMS)}

    def scenario(self, i: int) -> Scenario:
        """The current scenario of sub-environment i."""
        return Scenario(self._core.scenario(i))

    def positions(self, i: int) -> np.ndarray:
        """(n, 2) positions of sub-environment i."""
        return self._core.positions(i)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        from ..render import Renderer

        frames = []
        for i in range(self.num_envs):
            scn = self.scenario(i)
            r = Renderer(width=320, height=320)
            steps = getattr(self, "_episode_steps", None)
            t = None if steps is None else float(steps[i]) * scn.dt
            frames.append(
                draw_scenario(r, scn, self.positions(i), fit_scenario_view(r, scn), None, t)
            )
        return tuple(frames)
