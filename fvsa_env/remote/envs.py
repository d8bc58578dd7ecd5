"""Gymnasium and PettingZoo clients of an FVSA environment server.

``RemoteEnv`` is ``FVSA-v0``, ``RemoteVectorEnv`` the native vector env and
``RemoteParallelEnv`` the PettingZoo env, each stepping a world on a server
(``fvsa-env serve``) over dm_env_rpc. They take the local environments' keyword arguments,
check them the same way, and a seeded remote episode gives the local episode's
observations, rewards and metrics bit for bit: the same engine steps it, and every number
crosses the wire in its own dtype (float32 observations, float64 rewards and metrics).

Differences from the local envs: no rendering (the frames would have to cross the wire);
no copy or pickle (a client holds a network stream); and a :class:`RemoteEnv` whose episode
has terminated must be reset before it steps again (dm_env semantics: the server starts a
new episode there), where the local env would go on stepping past the end.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from dm_env_rpc.v1 import dm_env_rpc_pb2, tensor_utils
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import _core
from ..envs.common import ENV_DEFAULTS, check_count, check_keywords, engine_action, engine_seed
from ..envs.parallel import FVSAParallelEnv
from ..scenario import Scenario
from ._client import (
    UID,
    Client,
    StepCall,
    check_finite,
    create_and_join,
    metrics_dict,
    seed_settings,
    unpack,
    world_settings,
)

REWARD_TERMS: tuple[str, ...] = tuple(_core.REWARD_TERMS)
METRIC_NAMES: tuple[str, ...] = tuple(_core.METRIC_NAMES)
_TERMINATED = dm_env_rpc_pb2.EnvironmentStateType.TERMINATED
_RUNNING = dm_env_rpc_pb2.EnvironmentStateType.RUNNING


def _unpack(resp: Any, name: str) -> Any:
    return unpack(resp.observations[UID[name]])


def _connection_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    return {
        "token": kwargs.pop("token", None),
        "tls": kwargs.pop("tls", None),
        "timeout": kwargs.pop("connect_timeout", 10.0),
        "transport": kwargs.pop("transport", "native"),
    }


def _info_dicts(kwargs: dict[str, Any]) -> bool:
    v = kwargs.pop("info_dicts", False)
    if not isinstance(v, (bool, np.bool_)):
        raise TypeError(f"info_dicts: expected a bool, got {v!r}")
    return bool(v)


def _free_world(env: Any) -> None:
    """Leave and destroy the env's world, then close its stream (once; quiet when the
    server is gone or has freed the world already)."""
    client = getattr(env, "_client", None)
    if client is None or getattr(env, "_closed", False):
        return
    env._closed = True
    try:
        client.send(dm_env_rpc_pb2.LeaveWorldRequest())
        client.send(dm_env_rpc_pb2.DestroyWorldRequest(world_name=env.world_name))
    except (ConnectionError, RuntimeError, KeyError):
        pass  # the server is gone or already freed the world: nothing is left to free
    finally:
        client.close()


class RemoteEnv(gym.Env):
    """``FVSA-v0`` stepped on a server: ``RemoteEnv("host:port", **env_kwargs)``, or
    ``gym.make("FVSA-v0", server="host:port", ...)``.

    Spaces, observations, rewards, infos (``episode_seed`` at reset; ``is_success``,
    ``collided``, ``episode_collided``, ``contacts_so_far`` and, with ``info_dicts=True``,
    ``reward_terms`` and ``metrics`` at a step)
    and the extras ``metrics()``, ``reward_terms()``, ``scenario``, ``slot_agents`` are those
    of :class:`~fvsa_env.envs.single.FVSAEnv`. The time limit is ``gym.make``'s TimeLimit,
    as locally (the world has none of its own).

    Connection keywords: ``token`` (the server's ``--token``), ``tls`` (True, or the PEM
    certificate to trust), ``connect_timeout`` (s), ``transport`` ("native": the engine's
    Rust client, or "grpc": dm_env_rpc's grpcio ``Connection``; the same messages).
    ``close()`` frees the world.
    """

    metadata = {"render_modes": [], "render_fps": 20}

    def __init__(self, server: str, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None:
            raise ValueError(
                "render_mode: a remote env does not render (frames stay on the server)"
            )
        conn = _connection_kwargs(kwargs)
        check_keywords(type(self).__name__, kwargs)
        self.info_dicts = _info_dicts(kwargs)
        self._kwargs = {**ENV_DEFAULTS, **kwargs}
        settings = world_settings(kwargs)
        settings["max_episode_steps"] = tensor_utils.pack_tensor(np.int64(0))
        self._client = Client(server, **conn)
        self.world_name, self._specs = create_and_join(self._client, settings)
        obs_dim = int(self._specs.observations[UID["observation"]].shape[0])
        act_dim = int(self._specs.actions[1].shape[0])
        bound = float(_core.OBS_BOUND)
        self.observation_space: spaces.Box = spaces.Box(-bound, bound, (obs_dim,), np.float32)
        self.action_space: spaces.Box = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
        self._act_shape = (act_dim,)
        self.n_slots = int(self._client.read_property("n_slots"))
        self.n_agents = int(self._client.read_property("n_agents"))
        self.obs_per_slot = int(self._client.read_property("obs_per_slot"))
        self.act_per_slot = int(self._client.read_property("act_per_slot"))
        self._slot_agents = [int(a) for a in self._client.read_property("slot_agents")]
        self.render_mode = None
        self._started = False
        self._ended = False
        self._steps = 0
        self._horizon = 0
        self._terms: tuple[float, ...] = (0.0,) * len(REWARD_TERMS)
        self._features: np.ndarray | None = None
        self.track_agent_features = False
        names = (
            "observation",
            "reward",
            "is_success",
            "collided",
            "reward_terms",
            "contacts_so_far",
        )
        self._step_uids = [UID[k] for k in names]
        self._calls = {
            track: StepCall(
                self._step_uids + ([UID["agent_features"]] if track else []), self._act_shape
            )
            for track in (False, True)
        }

    # -- the local env's extras ----------------------------------------------------------
    @property
    def dt(self) -> float:
        """Control step (s)."""
        return float(self._kwargs["dt"])

    @property
    def slot_agents(self) -> list[int]:
        """Agent index of each action/observation slot (-1 = padding)."""
        return list(self._slot_agents)

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (replayable with ``fvsa_env.simulate``)."""
        return Scenario.from_text(str(self._client.read_property("scenario")), "json")

    def metrics(self) -> dict[str, Any]:
        """The episode's engine metrics so far."""
        return metrics_dict(np.asarray(self._client.read_property("metrics")))

    def reward_terms(self) -> dict[str, float]:
        """The weighted terms of the last step's reward (zeros right after a reset)."""
        return dict(zip(REWARD_TERMS, self._terms, strict=True))

    def agent_features(self) -> np.ndarray:
        """Every robot's goal error and velocity, scaled as in the observation (needs
        ``track_agent_features = True`` before the reset: they come with every step)."""
        if self._features is None:
            raise RuntimeError("agent_features: set track_agent_features = True, then reset()")
        return self._features

    # -- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = engine_seed(seed, True, self.np_random)  # validate before touching any state
        super().reset(seed=seed)
        s = engine_seed(seed, self._started, self.np_random)
        self._client.send(dm_env_rpc_pb2.ResetRequest(settings=seed_settings(s)))
        uids = [UID["observation"], UID["episode_seed"], UID["slot_agents"]]
        if self.track_agent_features:
            uids.append(UID["agent_features"])
        resp = self._client.step(StepCall(uids, self._act_shape), None)
        self._started = True
        self._ended = False
        self._steps = 0
        self._terms = (0.0,) * len(REWARD_TERMS)
        self._slot_agents = [int(a) for a in _unpack(resp, "slot_agents")]
        if self.track_agent_features:
            self._features = np.asarray(_unpack(resp, "agent_features"), np.float32).ravel()
        if self.info_dicts:
            self._horizon = int(self._client.read_property("horizon"))
        obs = np.asarray(_unpack(resp, "observation"), np.float32)
        return obs, {"episode_seed": int(_unpack(resp, "episode_seed"))}

    def step(self, action):
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        if self._ended:
            raise RuntimeError(
                "the episode has terminated: call reset() before stepping again "
                "(the server starts the next episode there)"
            )
        a = engine_action(action, self._act_shape)
        track = self.track_agent_features
        state, values = self._client.step_values(self._calls[track], a)
        obs, reward, is_success, collided, terms, contacts = values[:6]
        self._steps += 1
        terminated = state == _TERMINATED
        self._ended = terminated
        self._terms = tuple(terms.tolist())
        if track:
            self._features = values[6].ravel()
        info: dict[str, Any] = {"is_success": bool(is_success), "collided": bool(collided)}
        contacts = int(contacts)
        info["episode_collided"] = contacts > 0
        info["contacts_so_far"] = contacts
        if self.info_dicts:
            info["reward_terms"] = self.reward_terms()
            if terminated or self._steps >= self._horizon:
                info["metrics"] = self.metrics()
        return obs, reward, terminated, False, info

    def close(self):
        _free_world(self)

    def __reduce__(self):
        raise TypeError(
            f"{type(self).__name__} holds a network stream: it cannot be copied or pickled"
        )


class RemoteVectorEnv(VectorEnv):
    """The native vector env (``FVSAVectorEnv``) stepped on a server:
    ``gym.make_vec("FVSA-v0", num_envs=N, server="host:port")``.

    The batch steps on the server (its threads, its SIMD lanes) with NEXT_STEP autoreset;
    observations, rewards, ``terminated``, ``truncated`` and the infos (``is_success``,
    ``collided``, ``episode_collided`` and ``contacts_so_far`` with their ``_key`` masks;
    ``reward_terms`` and ``metrics`` with
    ``info_dicts=True``) are those of the in-process batch. Connection keywords as
    :class:`RemoteEnv`.
    """

    metadata = {"render_modes": [], "render_fps": 20, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        server: str | None = None,
        max_episode_steps: int | None = 600,
        threads: int = 0,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if server is None:
            raise TypeError("RemoteVectorEnv() needs server='host:port'")
        if render_mode is not None:
            raise ValueError(
                "render_mode: a remote env does not render (frames stay on the server)"
            )
        num_envs = check_count("num_envs", num_envs)
        conn = _connection_kwargs(kwargs)
        check_keywords(type(self).__name__, kwargs)
        self.info_dicts = _info_dicts(kwargs)
        self._kwargs = {**ENV_DEFAULTS, **kwargs}
        settings = world_settings(kwargs)
        settings["num_envs"] = tensor_utils.pack_tensor(np.int64(num_envs))
        settings["vector"] = tensor_utils.pack_tensor(True)
        limit = (
            0 if max_episode_steps is None else check_count("max_episode_steps", max_episode_steps)
        )
        settings["max_episode_steps"] = tensor_utils.pack_tensor(np.int64(limit))
        self._client = Client(server, **conn)
        self.world_name, self._specs = create_and_join(self._client, settings)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        obs_dim = int(self._specs.observations[UID["observation"]].shape[1])
        act_dim = int(self._specs.actions[1].shape[1])
        bound = float(_core.OBS_BOUND)
        self.single_observation_space: spaces.Box = spaces.Box(
            -bound, bound, (obs_dim,), np.float32
        )
        self.single_action_space: spaces.Box = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self.n_slots = int(self._client.read_property("n_slots"))
        self.obs_per_slot = int(self._client.read_property("obs_per_slot"))
        self._act_shape = (num_envs, act_dim)
        self._started = False
        self._terms: np.ndarray | None = None
        names = ["observation", "reward", "terminated", "truncated", "reset", "is_success"]
        names += ["collided", "reward_terms", "contacts_so_far"]
        if self.info_dicts:
            names.append("metrics")
        self._step_call = StepCall([UID[k] for k in names], self._act_shape)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, (list, tuple, np.ndarray)):
            raise TypeError("seed: RemoteVectorEnv takes one int seed s (sub-env i gets s + i)")
        seed = engine_seed(seed, True, self.np_random)
        super().reset(seed=seed)
        s = engine_seed(seed, self._started, self.np_random)
        self._client.send(dm_env_rpc_pb2.ResetRequest(settings=seed_settings(s)))
        first = StepCall([UID["observation"], UID["episode_seed"]], self._act_shape)
        resp = self._client.step(first, None)
        self._started = True
        self._terms = None
        seeds = np.asarray(_unpack(resp, "episode_seed"), np.uint64)
        obs = np.asarray(_unpack(resp, "observation"), np.float32)
        return obs, {"episode_seed": seeds, "_episode_seed": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        a = engine_action(actions, self._act_shape, "actions")
        check_finite(a, "actions")
        a = np.clip(a, -1.0, 1.0)
        resp = self._client.step(self._step_call, a)
        obs = np.asarray(_unpack(resp, "observation"), np.float32)
        reward = np.asarray(_unpack(resp, "reward"), np.float64)
        terminated = np.asarray(_unpack(resp, "terminated"), bool)
        truncated = np.asarray(_unpack(resp, "truncated"), bool)
        live = ~np.asarray(_unpack(resp, "reset"), bool)
        terms = np.asarray(_unpack(resp, "reward_terms"), np.float64)
        self._terms = terms
        infos: dict[str, Any] = {
            "is_success": np.asarray(_unpack(resp, "is_success"), bool),
            "_is_success": live,
            "collided": np.asarray(_unpack(resp, "collided"), bool),
            "_collided": live,
        }
        contacts = np.asarray(_unpack(resp, "contacts_so_far")).astype(np.int64)
        infos["episode_collided"] = contacts > 0
        infos["_episode_collided"] = live
        infos["contacts_so_far"] = contacts
        infos["_contacts_so_far"] = live
        if self.info_dicts:
            infos["reward_terms"] = {k: terms[:, j] for j, k in enumerate(REWARD_TERMS)}
            infos["_reward_terms"] = live
            ended = terminated | truncated
            if ended.any():
                m = np.asarray(_unpack(resp, "metrics"), np.float64)
                infos["metrics"] = {k: m[:, j] for j, k in enumerate(METRIC_NAMES)}
                infos["_metrics"] = ended
        return obs, reward, terminated, truncated, infos

    def reward_terms(self) -> dict[str, np.ndarray]:
        """The weighted reward terms of the last step, one array (num_envs,) per term."""
        if self._terms is None:
            return {k: np.zeros(self.num_envs) for k in REWARD_TERMS}
        return {k: self._terms[:, j].copy() for j, k in enumerate(REWARD_TERMS)}

    def scenario(self, i: int) -> Scenario:
        """The current scenario of sub-environment i."""
        texts = self._client.read_property("scenario")
        return Scenario.from_text(str(np.asarray(texts).ravel()[i]), "json")

    def close_extras(self, **kwargs: Any) -> None:
        _free_world(self)

    def __reduce__(self):
        raise TypeError(
            f"{type(self).__name__} holds a network stream: it cannot be copied or pickled"
        )


class RemoteParallelEnv(FVSAParallelEnv):
    """The PettingZoo ``ParallelEnv`` (``fvsa_v0.parallel_env``) over a :class:`RemoteEnv`:
    ``RemoteParallelEnv("host:port", **env_kwargs)``; agents, spaces, ``state()`` and infos
    as locally. ``max_cycles`` (600) truncates, as locally."""

    def __init__(
        self, server: str, max_cycles: int = 600, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        env = RemoteEnv(server, render_mode=render_mode, **kwargs)
        env.track_agent_features = True
        super().__init__(max_cycles=max_cycles, render_mode=render_mode, _env=env)
