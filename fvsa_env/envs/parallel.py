"""PettingZoo-compatible multi-agent FVSA environment: one agent per co-leader."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .. import _core
from .common import as_action, check_count, check_each_action
from .single import FVSAEnv


class FVSAParallelEnv(ParallelEnv):
    """## Description

    The formation of ``FVSA-v0`` as a PettingZoo ``ParallelEnv``: each co-leader is an agent,
    named ``coleader_<agent index>``, that outputs its own residual (Δν_j, or an acceleration
    with ``action_mode="accel"``) on top of the analytic law. Interior robots are not agents:
    they follow the formation term u_f only.

    The agent set is fixed for the env's life: ``agents == possible_agents`` after every
    reset, for every formation. When every robot may be a co-leader (``random`` shapes,
    whose hull changes each episode; and collinear ones), every robot is an agent and those
    that are not co-leaders this episode are *inactive*: they observe the padding block
    (zeros, "slot active" = 0), their actions are ignored, ``info["active"]`` is False and
    ``active_agents`` lists the others. So SuperSuit's ``pettingzoo_env_to_vec_env_v1`` and
    TorchRL's ``PettingZooWrapper`` work for every formation.

    ## Action Space

    Per agent ``Box(-1, 1, (w,), float32)``, w = 1 (``nu``) or 2 (``accel``): the agent's slice
    of the single env's action (zero: the analytic law). ``step`` takes a dict (anything else
    is a ``TypeError``) with an action for every active agent (``active_agents``; an inactive
    agent's may be left out, it is ignored): a missing agent, or one that is not an agent of
    the env, is a ``ValueError`` naming them all. Each action must hold exactly w
    numbers (no broadcast), finite ones are clipped to [-1, 1], NaN or ±inf is a
    ``ValueError`` naming the agent and the index.

    ## Observation Space

    Per agent ``Box(-10, 10, (8 + 6k,), float32)``: the agent's slice of the single env's
    observation (see :class:`~fvsa_env.envs.single.FVSAEnv`). ``state()`` is the
    concatenation of every slot's observation and, for every robot, its goal error (/10 m)
    and velocity (/2 m/s).

    ## Rewards

    The team reward of the single env, given to every agent (``shared_reward=True``).

    ## Info

    Per agent, with the same keys at reset and at every step (TorchRL builds its specs
    from the reset): ``is_success``, ``collided`` (the team's contact during this step),
    ``episode_collided`` (any contact so far in the episode), ``contacts_so_far`` (its
    contact events) and ``active``. With
    ``info_dicts=True`` also ``reward_terms``, ``episode_seed`` at reset and ``metrics`` at
    the end; otherwise ``unwrapped_env.metrics()`` and ``unwrapped_env.reward_terms()``.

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
        self,
        max_cycles: int = _core.MAX_EPISODE_STEPS,
        render_mode: str | None = None,
        _env: Any = None,
        **kwargs: Any,
    ) -> None:
        max_cycles = check_count("max_cycles", max_cycles)
        # the single env underneath: FVSAEnv, or one with the same interface (the remote
        # client): n_slots, n_agents, slot_agents, act_per_slot, obs_per_slot,
        # agent_features(), metrics(), reward_terms(), info_dicts
        self._env = _env if _env is not None else FVSAEnv(render_mode=render_mode, **kwargs)
        self.max_cycles = int(max_cycles)
        self.render_mode = render_mode
        self._act_per_slot = self._env.act_per_slot
        self._per = self._env.obs_per_slot
        # A fixed agent set for the env's whole life (SuperSuit's vectorization and TorchRL
        # need it). Fixed shapes have fixed co-leaders: those are the agents. When every
        # robot may be a co-leader (random shapes draw a new hull each episode), every robot
        # is an agent, and the robots that are not co-leaders this episode are inactive:
        # they observe the padding block (all zeros, "slot active" = 0) and their actions
        # are ignored.
        env = self._env
        n_slots, n = env.n_slots, env.n_agents
        if n_slots >= n:
            candidates = list(range(n))
        else:
            candidates = [a for a in env.slot_agents if a >= 0]
        self.possible_agents = [f"coleader_{i}" for i in candidates]
        self._possible_set = frozenset(self.possible_agents)
        self.agents: list[str] = []
        self._obs_space = spaces.Box(
            -float(_core.OBS_BOUND), float(_core.OBS_BOUND), (self._per,), np.float32
        )
        self._act_space = spaces.Box(-1.0, 1.0, (self._act_per_slot,), np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        self.state_space = spaces.Box(
            -float(_core.OBS_BOUND),
            float(_core.OBS_BOUND),
            (env.observation_space.shape[0] + _core.AGENT_FEATURES * n,),
            np.float32,
        )
        self._obs = None
        self._slot_of: dict[str, int] = {}
        # per episode: (agent, slot or None) in agent order, and (agent, active) pairs
        self._slots: list[tuple[str, int | None]] = []
        self._active: list[tuple[str, bool]] = []
        self._zero_parts = [np.zeros(self._act_per_slot, np.float32)] * n_slots
        self._steps = 0
        self._np_random, _ = seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    @property
    def unwrapped_env(self) -> Any:
        """The single-agent env underneath."""
        return self._env

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        # one copy of the whole observation, then a row view per agent: the engine returns
        # a new array every step, and ``state()`` keeps its own reference to ``obs``
        per = self._per
        rows = obs.reshape(-1, per).copy()
        return {a: rows[s] if s is not None else np.zeros(per, np.float32) for a, s in self._slots}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        return {a: {**info, "active": act} for a, act in self._active}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self._env.reset(seed=seed, options=options)
        self._obs = obs
        self._slot_of = {f"coleader_{a}": s for s, a in enumerate(self._env.slot_agents) if a >= 0}
        self.agents = list(self.possible_agents)
        self._slots = [(a, self._slot_of.get(a)) for a in self.agents]
        self._active = [(a, s is not None) for a, s in self._slots]
        self._steps = 0
        # the same info keys at reset as at every step (TorchRL builds its specs from these)
        first: dict[str, Any] = {
            "is_success": False,
            "collided": False,
            "episode_collided": False,
            "contacts_so_far": 0,
        }
        if self._env.info_dicts:
            first["reward_terms"] = self._env.reward_terms()
            first["episode_seed"] = info["episode_seed"]
        return self._split(obs), self._infos(first)

    @property
    def active_agents(self) -> list[str]:
        """The agents that are co-leaders this episode (the others' actions are ignored)."""
        return [a for a in self.agents if a in self._slot_of]

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        if not isinstance(actions, Mapping):
            raise TypeError(
                f"actions: expected a dict {{agent: action}}, got {type(actions).__name__}"
            )
        w = self._act_per_slot
        shape = (w,)
        slot_of = self._slot_of
        if not (slot_of.keys() <= actions.keys() <= self._possible_set):
            self._raise_agents(actions)
        parts = list(self._zero_parts)  # one (w,) array per slot: zeros for padding
        ignored = []  # inactive agents' float32 actions: checked, then ignored
        for agent, act in actions.items():
            if not (type(act) is np.ndarray and act.dtype == np.float32 and act.shape == shape):
                # exactly w values (a scalar only when w = 1): a short action is not broadcast
                act = as_action(act, shape, f"actions[{agent!r}]")
            # float32 actions go to the engine unclipped: it clips to [-1, 1] (the same)
            s = slot_of.get(agent)
            if s is None:
                ignored.append(act)
            else:
                parts[s] = act
        if ignored and not np.isfinite(ignored).all():
            self._raise_non_finite(actions)
        try:
            # the engine checks the whole action for finiteness before it steps
            obs, reward, terminated, _trunc, info = self._env.step(np.concatenate(parts))
        except ValueError:
            self._raise_non_finite(actions)
            raise
        self._steps += 1
        truncated = self._steps >= self.max_cycles
        self._obs = obs
        live = self.agents
        observations = self._split(obs)
        rewards = dict.fromkeys(live, reward)
        terminations = dict.fromkeys(live, bool(terminated))
        truncations = dict.fromkeys(live, bool(truncated))
        if self._env.info_dicts and (terminated or truncated) and "metrics" not in info:
            info["metrics"] = self._env.metrics()
        infos = self._infos(info)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _raise_agents(self, actions: Mapping[str, Any]) -> None:
        """The ValueError naming the agents ``actions`` lacks and the ones it has too many."""
        missing = [a for a in self.agents if a in self._slot_of and a not in actions]
        unknown = [a for a in actions if a not in self._possible_set]
        what = []
        if missing:
            what.append(f"no action for {', '.join(map(repr, missing))}")
        if unknown:
            what.append(f"unknown agent{'s' * (len(unknown) > 1)} {', '.join(map(repr, unknown))}")
        raise ValueError(
            f"actions: {'; '.join(what)} (every active agent needs an action: "
            f"env.active_agents is {self.active_agents}; the agents are {self.agents})"
        )

    def _raise_non_finite(self, actions: dict[str, Any]) -> None:
        """The ValueError naming the agent and the index of the first non-finite action."""
        check_each_action(actions, (self._act_per_slot,))

    def state(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("state() called before reset()")
        # every agent's goal error and velocity, scaled as in the observation (by the engine)
        return np.concatenate([self._obs, self._env.agent_features()])

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()


def aec_env(**kwargs: Any):
    """The AEC version (``parallel_to_aec``)."""
    return parallel_to_aec(FVSAParallelEnv(**kwargs))
