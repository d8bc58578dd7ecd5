"""Ray RLlib: the FVSA environments in Ray's env registry.

``register()`` registers, with ``env_config`` being the env keyword arguments of
:class:`~fvsa_env.envs.single.FVSAEnv` plus ``max_episode_steps`` (600) and, for the native
batch, ``threads`` (engine threads per env runner; default 1, as RLlib parallelises over
env runners):

- ``"FVSA-v0"``: the single-agent env (one policy for all co-leaders, central). With
  ``config.env_runners(gym_env_vectorize_mode="vector_entry_point",
  num_envs_per_env_runner=N)`` each env runner steps one native batch
  (:class:`~fvsa_env.envs.vector.FVSAVectorEnv`, one Rust call per step for the N envs);
  with the default ``"sync"`` mode it steps N separate envs.
- ``"fvsa_multi"``: :class:`FVSAMultiAgentEnv`, an RLlib ``MultiAgentEnv`` whose agents
  are the co-leaders ``coleader_<agent index>``, built on the engine directly. RLlib's
  multi-agent env runner only vectorizes synchronously (one env object per sub-env), so
  there is no native batch for it.

Usage::

    import fvsa_env.rllib
    from ray.rllib.algorithms.ppo import PPOConfig

    fvsa_env.rllib.register()
    config = (
        PPOConfig()
        .environment("fvsa_multi", env_config={"field": "medium"})
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
    )

The registration lives in Ray's cluster-wide registry: call ``register()`` in the driver
(before or after ``ray.init``); the env runners on every node find it there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.utils.typing import AgentID, MultiAgentDict

from . import _core
from .envs.common import (
    ENV_DEFAULTS,
    as_action,
    build_config,
    check_count,
    check_each_action,
    engine_seed,
)

__all__ = ["FVSAMultiAgentEnv", "make_single", "make_multi", "register", "ENV_IDS"]

#: The names ``register()`` gives the envs in Ray's registry.
ENV_IDS = ("FVSA-v0", "fvsa_multi")


def _split_config(config: Any) -> tuple[dict[str, Any], int, int, int | None]:
    kw = dict(config or {})
    max_steps = check_count(
        "max_episode_steps", kw.pop("max_episode_steps", _core.MAX_EPISODE_STEPS)
    )
    threads = kw.pop("threads", 1)
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise ValueError(f"threads: must be an int >= 0 (0 = all cores), got {threads!r}")
    num_envs = kw.pop("num_envs", None)
    return kw, max_steps, int(threads), num_envs


def make_single(config: Any = None):
    """Ray's creator of ``"FVSA-v0"``: ``FVSAEnv`` under a TimeLimit, or, when RLlib asks for
    a vector env (``num_envs`` in the config: ``gym_env_vectorize_mode="vector_entry_point"``),
    the native batch ``FVSAVectorEnv``."""
    from gymnasium.wrappers import TimeLimit

    from .envs.single import FVSAEnv
    from .envs.vector import FVSAVectorEnv

    kw, max_steps, threads, num_envs = _split_config(config)
    if num_envs is None:
        return TimeLimit(FVSAEnv(**kw), max_episode_steps=max_steps)
    return FVSAVectorEnv(num_envs=num_envs, threads=threads, max_episode_steps=max_steps, **kw)


def make_multi(config: Any = None) -> FVSAMultiAgentEnv:
    """Ray's creator of ``"fvsa_multi"``."""
    kw, max_steps, _threads, num_envs = _split_config(config)
    if num_envs is not None:
        raise ValueError("fvsa_multi: num_envs is not an env kwarg (use num_envs_per_env_runner)")
    return FVSAMultiAgentEnv(max_episode_steps=max_steps, **kw)


def register() -> None:
    """Register ``"FVSA-v0"`` and ``"fvsa_multi"`` with Ray's env registry."""
    import ray
    from ray.tune import registry

    if ray.is_initialized() and hasattr(registry._global_registry, "_prefix"):
        # Ray keys registrations by the job ID, which its registry caches on first use: a
        # process that connects to a second cluster (or again) would register under the
        # first connection's job ID, where this job's env runners do not look.
        registry._global_registry._prefix = None
    registry.register_env("FVSA-v0", make_single)
    registry.register_env("fvsa_multi", make_multi)


class FVSAMultiAgentEnv(MultiAgentEnv):
    """## Description

    The formation of ``FVSA-v0`` as an RLlib ``MultiAgentEnv``: each co-leader is an agent,
    ``coleader_<agent index>``, that outputs its own residual (Δν_j, or an acceleration with
    ``action_mode="accel"``) on top of the analytic law; interior robots follow the
    formation term only. Stepped on the engine directly (one ``CoreEnv``), the same
    dynamics, observations and rewards as ``fvsa_env.parallel_env`` with the same seed.

    ## Action Space

    Per agent ``Box(-1, 1, (w,), float32)``, w = 1 (``nu``) or 2 (``accel``). An agent
    missing from the action dict acts zero (the analytic law).

    ## Observation Space

    Per agent ``Box(-10, 10, (8 + 6k,), float32)``: the agent's slot of the single env's
    observation (see :class:`~fvsa_env.envs.single.FVSAEnv`).

    ## Rewards

    The team reward of the single env, given to every agent.

    ## Starting State

    As ``FVSA-v0``: a random formation and field from the episode seed.

    ## Episode End

    ``terminateds["__all__"]`` when every agent is at its goal and slow, or on contact with
    ``terminate_on_collision``; ``truncateds["__all__"]`` after ``max_episode_steps`` steps.
    The last step's infos hold ``is_success``, ``collided`` (that step's contact),
    ``episode_collided`` and ``contacts_so_far`` (the episode's) for every agent;
    ``metrics()`` gives the engine's episode metrics.

    ## Arguments

    ``max_episode_steps`` (600) and every keyword of ``FVSAEnv`` (not ``render_mode``).
    """

    metadata = {"render_modes": []}

    def __init__(self, max_episode_steps: int = _core.MAX_EPISODE_STEPS, **kwargs: Any) -> None:
        super().__init__()
        self.max_episode_steps = check_count("max_episode_steps", max_episode_steps)
        self._kwargs = {**ENV_DEFAULTS, **kwargs}
        cfg, core_scn = build_config(kwargs)
        self._core = _core.CoreEnv(cfg, core_scn)
        core = self._core
        self._per = core.obs_per_slot
        self._act_per_slot = core.act_dim // core.n_slots
        # The same possible agents as the PettingZoo env: fixed shapes have fixed co-leaders;
        # when every robot may be a co-leader (random shapes draw a new hull each episode),
        # every robot is a possible agent. Unlike the PettingZoo env (a fixed agent set with
        # inactive agents masked), an episode's agents are its co-leaders only: RLlib takes
        # agents that come and go, and no padding rows enter the training batch.
        if core.n_slots >= core.n:
            candidates = list(range(core.n))
        else:
            candidates = [a for a in core.slot_agents if a >= 0]
        self.possible_agents = [f"coleader_{i}" for i in candidates]
        self.agents = []
        bound = float(_core.OBS_BOUND)
        obs_space = spaces.Box(-bound, bound, (self._per,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self._act_per_slot,), np.float32)
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, act_space)
        self._slot_of: dict[AgentID, int] = {}
        self._act_dim = core.act_dim
        self._started = False
        self._steps = 0

    def _split(self, obs: np.ndarray) -> MultiAgentDict:
        per = self._per
        return {a: obs[s * per : (s + 1) * per] for a, s in self._slot_of.items()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = engine_seed(seed, True, self.np_random)  # validate before touching any state
        super().reset(seed=seed, options=options)
        obs = self._core.reset(engine_seed(seed, self._started, self.np_random))
        self._started = True
        self._steps = 0
        self._slot_of = {f"coleader_{a}": s for s, a in enumerate(self._core.slot_agents) if a >= 0}
        self.agents = [a for a in self.possible_agents if a in self._slot_of]
        episode = {"episode_seed": self._core.episode_seed}
        return self._split(obs), {a: episode for a in self.agents}

    def step(self, action_dict: MultiAgentDict):
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        w, slot_of = self._act_per_slot, self._slot_of
        shape = (w,)
        full = np.zeros(self._act_dim, dtype=np.float32)
        for agent, act in action_dict.items():
            s = slot_of.get(agent)
            if s is None:
                if agent in self.possible_agents:
                    continue  # not a co-leader this episode
                raise ValueError(f"actions: unknown agent {agent!r}; agents are {self.agents}")
            # the other envs' check: real numbers of the agent's width, finite, clipped; a
            # float32 action of that width goes to the engine as it is (it checks the
            # whole action for finiteness before it steps, and clips to [-1, 1]: the same)
            if not (type(act) is np.ndarray and act.dtype == np.float32 and act.shape == shape):
                act = as_action(act, shape, f"actions[{agent!r}]")
            full[s * w : (s + 1) * w] = act
        try:
            obs, reward, terminated, success, collided, _terms, contacts = self._core.step(full)
        except ValueError:
            check_each_action(action_dict, shape, slot_of)  # the error naming the agent
            raise
        self._steps += 1
        truncated = not terminated and self._steps >= self.max_episode_steps
        live = self.agents
        observations = self._split(obs)
        rewards = dict.fromkeys(live, float(reward))
        terminateds = dict.fromkeys(live, bool(terminated))
        truncateds = dict.fromkeys(live, bool(truncated))
        terminateds["__all__"] = bool(terminated)
        truncateds["__all__"] = bool(truncated)
        infos: MultiAgentDict = {}
        if terminated or truncated:
            end = {
                "is_success": bool(success),
                "collided": bool(collided),
                "episode_collided": contacts > 0,
                "contacts_so_far": contacts,
            }
            infos = {a: end for a in live}
            self.agents = []
        return observations, rewards, terminateds, truncateds, infos

    def metrics(self) -> dict[str, Any]:
        """The episode's engine metrics so far."""
        return self._core.metrics()

    @property
    def slot_agents(self) -> list[int]:
        """Agent index of each slot of the single env's observation (-1 = padding)."""
        return self._core.slot_agents
