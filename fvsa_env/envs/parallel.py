"""PettingZoo-compatible multi-agent FVSA environment: one agent per co-leader."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .. import _core
from .common import check_count
from .single import FVSAEnv


class FVSAParallelEnv(ParallelEnv):
    """## Description

    The formation of ``FVSA-v0`` as a PettingZoo ``ParallelEnv``: each co-leader is an agent,
    named ``coleader_<agent index>``, that outputs its own residual (Δν_j, or an acceleration
    with ``action_mode="accel"``) on top of the analytic law. Interior robots are not agents:
    they follow the formation term u_f only.

    ## Action Space

    Per agent ``Box(-1, 1, (w,), float32)``, w = 1 (``nu``) or 2 (``accel``): the agent's slice
    of the single env's action. A missing agent's action counts as zero (the analytic law).

    ## Observation Space

    Per agent ``Box(-10, 10, (8 + 6k,), float32)``: the agent's slice of the single env's
    observation (see :class:`~fvsa_env.envs.single.FVSAEnv`). ``state()`` is the
    concatenation of every slot's observation and, for every robot, its goal error (/10 m)
    and velocity (/2 m/s).

    ## Rewards

    The team reward of the single env, given to every agent (``shared_reward=True``).

    ## Starting State, Episode End

    As ``FVSA-v0``. Truncation after ``max_cycles`` steps (default 600 = 30 s).

    ## Arguments

    ``max_cycles`` (600), ``render_mode``, and every keyword of ``FVSAEnv``.
    """

    metadata = {
        "name": "fvsa_v0",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(
        self, max_cycles: int = 600, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        max_cycles = check_count("max_cycles", max_cycles)
        self._env = FVSAEnv(render_mode=render_mode, **kwargs)
        self.max_cycles = int(max_cycles)
        self.render_mode = render_mode
        self._w = self._env.action_width
        self._per = self._env.obs_per_slot
        # Which agents can ever be co-leaders: every slot's agent over a few episodes is not
        # enough for random shapes, so use the slot layout: fixed shapes give fixed slots.
        core = self._env._core
        slots = [a for a in core.slot_agents if a >= 0]
        if len(slots) == core.n_slots and core.n_slots < core.n:
            candidates = slots
        else:
            candidates = list(range(core.n)) if core.n_slots >= core.n else slots
        self.possible_agents = [f"coleader_{i}" for i in candidates]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(
            -float(_core.OBS_BOUND), float(_core.OBS_BOUND), (self._per,), np.float32
        )
        self._act_space = spaces.Box(-1.0, 1.0, (self._w,), np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        n = core.n
        self.state_space = spaces.Box(
            -float(_core.OBS_BOUND), float(_core.OBS_BOUND), (core.obs_dim + 4 * n,), np.float32
        )
        self._obs = None
        self._slot_of: dict[str, int] = {}
        self._steps = 0
        self._np_random, _ = seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    @property
    def unwrapped_env(self) -> FVSAEnv:
        """The single-agent env underneath."""
        return self._env

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        per = self._per
        return {a: obs[s * per : (s + 1) * per].copy() for a, s in self._slot_of.items()}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self._env.reset(seed=seed, options=options)
        self._obs = obs
        self._slot_of = {f"coleader_{a}": s for s, a in enumerate(self._env.slot_agents) if a >= 0}
        self.agents = [a for a in self.possible_agents if a in self._slot_of]
        self._steps = 0
        return self._split(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        full = np.zeros(self._env.action_space.shape, dtype=np.float32)
        w = self._w
        slot_of = self._slot_of
        for agent, act in actions.items():
            s = slot_of.get(agent)
            if s is None:
                if agent in self.possible_agents:
                    continue  # an agent that is done or absent this episode
                raise ValueError(f"actions: unknown agent {agent!r}; agents are {self.agents}")
            try:
                full[s * w : (s + 1) * w] = act
            except (ValueError, TypeError):
                raise ValueError(
                    f"actions[{agent!r}]: expected shape ({w},), got {np.shape(act)}"
                ) from None
            if np.ndim(act) > 1 or (np.ndim(act) == 0 and w != 1):
                raise ValueError(f"actions[{agent!r}]: expected shape ({w},), got {np.shape(act)}")
        if not np.isfinite(full).all():
            bad = next(
                a for a, s in slot_of.items() if not np.isfinite(full[s * w : (s + 1) * w]).all()
            )
            raise ValueError(
                f"actions[{bad!r}]: must be finite, got {full[slot_of[bad] * w : (slot_of[bad] + 1) * w].tolist()}"
            )
        obs, reward, terminated, _trunc, info = self._env.step(full)
        self._steps += 1
        truncated = self._steps >= self.max_cycles
        self._obs = obs
        live = list(self.agents)
        observations = self._split(obs)
        observations = {a: observations[a] for a in live}
        rewards = dict.fromkeys(live, reward)
        terminations = dict.fromkeys(live, bool(terminated))
        truncations = dict.fromkeys(live, bool(truncated))
        if (terminated or truncated) and "metrics" not in info:
            info["metrics"] = self._env.metrics()
        infos = {a: info for a in live}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        e = self._env
        if self._obs is None:
            raise RuntimeError("state() called before reset()")
        err = (e.positions - e.goals) / 10.0
        vel = e.velocities / 2.0
        extra = np.concatenate([err, vel], axis=1).reshape(-1).astype(np.float32)
        bound = float(_core.OBS_BOUND)
        return np.concatenate([self._obs, np.clip(extra, -bound, bound)])

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()


def aec_env(**kwargs: Any):
    """The AEC version (``parallel_to_aec``)."""
    return parallel_to_aec(FVSAParallelEnv(**kwargs))
