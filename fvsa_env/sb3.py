"""stable-baselines3 ``VecEnv`` backed by the native batch.

``FVSAVecEnv(num_envs, **env_kwargs)`` has SB3's semantics: an episode that ends is reset
in the same step, its last observation is in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` tells a time-limit end from a real one.

``shared=True`` is the parameter-sharing mode: every co-leader slot of every environment is
one row (``num_envs · slots`` rows of the per-agent observation and action), so one PPO
learns a single co-leader policy, as with SuperSuit's ``pettingzoo_env_to_vec_env_v1`` but
without it. Rows of one environment share its team reward and its done flag.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from . import _core
from .envs.common import ENV_DEFAULTS, check_count, make_batch
from .envs.single import METRIC_NAMES, REWARD_TERMS


class FVSAVecEnv(VecEnv):
    """SB3 VecEnv over ``num_envs`` FVSA environments (see the module docstring)."""

    def __init__(
        self,
        num_envs: int = 8,
        shared: bool = False,
        threads: int = 0,
        max_episode_steps: int | None = 600,
        seed: int | None = None,
        **env_kwargs: Any,
    ) -> None:
        num_envs = check_count("num_envs", num_envs)
        self.env_kwargs = {**ENV_DEFAULTS, **env_kwargs}
        self._core = make_batch(num_envs, threads, max_episode_steps, env_kwargs)
        self.n_envs = int(num_envs)
        self.shared = bool(shared)
        self.slots = self._core.n_slots
        self.width = self._core.act_dim // self.slots
        self.per = self._core.obs_per_slot
        bound = float(_core.OBS_BOUND)
        if self.shared:
            obs_space = spaces.Box(-bound, bound, (self.per,), np.float32)
            act_space = spaces.Box(-1.0, 1.0, (self.width,), np.float32)
            rows = self.n_envs * self.slots
        else:
            obs_space = spaces.Box(-bound, bound, (self._core.obs_dim,), np.float32)
            act_space = spaces.Box(-1.0, 1.0, (self._core.act_dim,), np.float32)
            rows = self.n_envs
        super().__init__(rows, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._next_seed = seed
        self.max_episode_steps = max_episode_steps

    # -- layout --------------------------------------------------------------------------
    def _rows(self, obs: np.ndarray) -> np.ndarray:
        if self.shared:
            return obs.reshape(self.n_envs * self.slots, self.per)
        return obs

    def _expand(self, x: np.ndarray) -> np.ndarray:
        return np.repeat(x, self.slots) if self.shared else x

    # -- VecEnv API ----------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        self._next_seed = seed
        return [None if seed is None else seed + i for i in range(self.n_envs)]

    def reset(self):
        seed = self._next_seed
        self._next_seed = None
        obs = self._core.reset(None if seed is None else int(seed))
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._rows(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self):
        a = self._actions
        if a is None:
            raise RuntimeError("step_wait() without step_async()")
        if self.shared:
            if a.shape not in ((self.num_envs, self.width), (self.num_envs,)):
                raise ValueError(
                    f"actions: expected shape ({self.num_envs}, {self.width}), got {a.shape}"
                )
            a = a.reshape(self.n_envs, self.slots * self.width)
        elif a.shape != (self.n_envs, self._core.act_dim):
            raise ValueError(
                f"actions: expected shape ({self.n_envs}, {self._core.act_dim}), got {a.shape}"
            )
        out = self._core.step(np.ascontiguousarray(a))
        ended = out["ended"]
        obs = out["obs"]
        terminal = obs
        if ended.any():
            terminal = obs.copy()
            obs = self._core.reset_where(ended)
        infos: list[dict[str, Any]] = []
        terms = out["terms"]
        metrics = out["metrics"]
        for i in range(self.n_envs):
            info: dict[str, Any] = {
                "is_success": bool(out["success"][i]),
                "collided": bool(out["collided"][i]),
                "reward_terms": dict(zip(REWARD_TERMS, terms[i].tolist(), strict=True)),
            }
            if ended[i]:
                info["TimeLimit.truncated"] = bool(out["truncated"][i] and not out["terminated"][i])
                info["metrics"] = dict(zip(METRIC_NAMES, metrics[i].tolist(), strict=True))
            if self.shared:
                for s in range(self.slots):
                    row = dict(info)
                    if ended[i]:
                        row["terminal_observation"] = terminal[
                            i, s * self.per : (s + 1) * self.per
                        ].copy()
                    infos.append(row)
            else:
                if ended[i]:
                    info["terminal_observation"] = terminal[i].copy()
                infos.append(info)
        rewards = self._expand(out["reward"]).astype(np.float32)
        dones = self._expand(ended)
        return self._rows(obs), rewards, dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        idx = self._get_indices(indices)
        if attr_name == "render_mode":
            return [None for _ in idx]
        value = getattr(self, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        idx = self._get_indices(indices)
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def scenario(self, i: int):
        """The current scenario of environment i."""
        from .scenario import Scenario

        return Scenario(self._core.scenario(i))
