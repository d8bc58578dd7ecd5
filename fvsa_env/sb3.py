"""stable-baselines3 ``VecEnv`` backed by the native batch.

``SB3VecEnv(num_envs, **env_kwargs)`` has SB3's semantics: an episode that ends is reset
in the same step, its last observation is in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` tells a time-limit end from a real one.

Infos hold ``is_success``, ``collided`` (this step's contact), ``episode_collided`` and
``contacts_so_far`` (the episode's, as in ``FVSA-v0``) (plus, with ``info_dicts=True``, the dicts
``reward_terms`` and, when an episode ends, ``metrics``). Each episode's return and length
are reported SB3's way, ``infos[i]["episode"] = {"r",
"l", "t"}`` when it ends (in shared mode on the environment's first row only), so SB3 logs
``rollout/ep_rew_mean`` and ``ep_len_mean`` without a ``VecMonitor``.

``shared=True`` is the parameter-sharing mode: every co-leader slot of every environment is
one row (``num_envs · slots`` rows of the per-agent observation and action), so one PPO
learns a single co-leader policy, as with SuperSuit's ``pettingzoo_env_to_vec_env_v1`` but
without it. Rows of one environment share its team reward and its done flag.

Helpers: :func:`residual_model` builds a PPO or SAC whose action head starts at zero (its
first policy is exactly the analytic law) in one call; :func:`save_checkpoint` writes a
model with a sidecar JSON that says how it was trained (algorithm, central or shared, env
keyword arguments, VecNormalize statistics), which ``python -m fvsa_env evaluate
--controllers learned=PATH`` reads; :func:`load_checkpoint` reads both back.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from . import _core
from ._io import read_sidecar
from .envs.common import (
    ENV_DEFAULTS,
    as_action,
    check_count,
    check_seed,
    engine_action,
    make_batch,
)
from .envs.single import METRIC_NAMES, REWARD_TERMS


class OneObjectVecEnv(VecEnv):
    """SB3's VecEnv for a batch that is one object, not a list of sub-envs: attributes and
    methods are the object's, answered once per requested index, and nothing is wrapped."""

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


class SB3VecEnv(OneObjectVecEnv):
    """SB3 VecEnv over ``num_envs`` FVSA environments (see the module docstring)."""

    def __init__(
        self,
        num_envs: int = 8,
        shared: bool = False,
        threads: int = 0,
        max_episode_steps: int | None = _core.MAX_EPISODE_STEPS,
        seed: int | None = None,
        **env_kwargs: Any,
    ) -> None:
        num_envs = check_count("num_envs", num_envs)
        self.env_kwargs = {**ENV_DEFAULTS, **env_kwargs}
        self._core = make_batch(num_envs, threads, max_episode_steps, env_kwargs, "SB3VecEnv")
        self.info_dicts = bool(self.env_kwargs["info_dicts"])
        self._ep_return = np.zeros(num_envs)
        self._ep_length = np.zeros(num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()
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
        self._next_seed = check_seed(seed)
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
        self._next_seed = check_seed(seed)
        return [None if seed is None else seed + i for i in range(self.n_envs)]

    def reset(self):
        seed = self._next_seed
        self._next_seed = None
        obs = self._core.reset(None if seed is None else int(seed))
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return self._rows(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        a = self._actions
        if a is None:
            raise RuntimeError("step_wait() without step_async()")
        if self.shared:
            if self.width == 1 and a.shape == (self.num_envs,):
                a = a.reshape(self.num_envs, 1)
            a = as_action(a, (self.num_envs, self.width), "actions")
            a = a.reshape(self.n_envs, self.slots * self.width)
        else:
            a = engine_action(a, (self.n_envs, self._core.act_dim), "actions")
        out = self._core.step(a)
        ended = out["ended"]
        obs = out["obs"]
        terminal = obs
        if ended.any():
            terminal = obs.copy()
            obs = self._core.reset_where(ended)
        terms = out["terms"]
        metrics = out["metrics"]
        self._ep_return += out["reward"]
        self._ep_length += 1
        # one dict per env from Python lists (indexing numpy arrays element by element costs
        # more than the engine's step at small n); the ended envs are few
        per_env: list[dict[str, Any]] = [
            {"is_success": s, "collided": c, "episode_collided": k > 0, "contacts_so_far": k}
            for s, c, k in zip(
                out["success"].tolist(),
                out["collided"].tolist(),
                out["contacts"].tolist(),
                strict=True,
            )
        ]
        if self.info_dicts:
            for info, t in zip(per_env, terms.tolist(), strict=True):
                info["reward_terms"] = dict(zip(REWARD_TERMS, t, strict=True))
        episodes: dict[int, dict[str, Any]] = {}
        if ended.any():
            now = round(time.perf_counter() - self._t0, 6)
            truncated, terminated = out["truncated"], out["terminated"]
            for i in np.flatnonzero(ended).tolist():
                info = per_env[i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if self.info_dicts:
                    info["metrics"] = dict(zip(METRIC_NAMES, metrics[i].tolist(), strict=True))
                episodes[i] = {
                    "r": float(self._ep_return[i]),
                    "l": int(self._ep_length[i]),
                    "t": now,
                }
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
        if self.shared:
            infos: list[dict[str, Any]] = []
            per = self.per
            for i, info in enumerate(per_env):
                episode = episodes.get(i)
                if episode is None:
                    infos.extend(dict(info) for _ in range(self.slots))
                    continue
                for s in range(self.slots):
                    row = dict(info)
                    if s == 0:
                        row["episode"] = episode
                    row["terminal_observation"] = terminal[i, s * per : (s + 1) * per].copy()
                    infos.append(row)
        else:
            infos = per_env
            for i, episode in episodes.items():
                per_env[i]["terminal_observation"] = terminal[i].copy()
                per_env[i]["episode"] = episode
        rewards = self._expand(out["reward"]).astype(np.float32)
        dones = self._expand(ended)
        return self._rows(obs), rewards, dones, infos

    def scenario(self, i: int):
        """The current scenario of environment i."""
        from .scenario import Scenario

        return Scenario(self._core.scenario(i))


# ---------------------------------------------------------------------------------------
# residual models and self-describing checkpoints

#: Env keywords that shape what a policy sees and does (kept with a checkpoint and used to
#: evaluate it). The rest (the field, reward weights, terminate_on_collision) only shape
#: training.
POLICY_KWARGS = (
    "formation",
    "n_agents",
    "formation_size",
    "action_mode",
    "residual_scale",
    "dt",
    "nu_gain",
    "alpha",
    "b",
    "avoid",
    "k_obstacles",
    "goal_tolerance",
    "speed_tolerance",
)
CHECKPOINT_FORMAT = "fvsa-env checkpoint 1"
ALGORITHMS = ("ppo", "sac", "td3", "a2c", "ddpg")


class MixedPresetVecEnv(OneObjectVecEnv):
    """One SB3 VecEnv over several :class:`SB3VecEnv` batches (central
    mode), each with its own formation, field and size; every observation is padded to
    ``max_slots`` co-leader slots (padding slots read as inactive) and every action is cut
    back to the batch's own slots.

    ``specs``: a list of ``(num_envs, env_kwargs)``; ``seed``: batch i's first episodes
    play fields ``seed + 10**6 · i`` on (later episodes come from the engine's stream).
    """

    def __init__(
        self,
        specs: Sequence[tuple[int, dict[str, Any]]],
        max_slots: int,
        seed: int,
        max_episode_steps: int = _core.MAX_EPISODE_STEPS,
        **common: Any,
    ) -> None:

        self.subs = []
        for i, (n, kw) in enumerate(specs):
            sub = SB3VecEnv(
                n,
                max_episode_steps=max_episode_steps,
                seed=int(seed) + 10**6 * i,
                threads=1,
                **{**common, **kw},
            )
            if sub.slots > max_slots:
                raise ValueError(
                    f"max_slots: {kw} has {sub.slots} co-leader slots, more than {max_slots}"
                )
            self.subs.append(sub)
        self.specs = [dict(kw) for _, kw in specs]
        per = {s.per for s in self.subs}
        if len(per) != 1:
            raise ValueError("every batch must observe the same number of obstacles")
        self.per = per.pop()
        self.max_slots = int(max_slots)
        self.counts = [s.num_envs for s in self.subs]
        self.offsets = np.cumsum([0, *self.counts])
        bound = float(_core.OBS_BOUND)
        obs_space = spaces.Box(-bound, bound, (self.max_slots * self.per,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.max_slots,), np.float32)
        super().__init__(int(self.offsets[-1]), obs_space, act_space)
        self._actions: np.ndarray | None = None

    def _pad(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((obs.shape[0], self.max_slots * self.per), dtype=np.float32)
        out[:, : obs.shape[1]] = obs
        return out

    def reset(self):
        obs = [self._pad(s.reset()) for s in self.subs]
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self):
        a = self._actions
        if a is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rew, done, infos = [], [], [], []
        for s, lo, hi in zip(self.subs, self.offsets[:-1], self.offsets[1:], strict=True):
            s.step_async(a[lo:hi, : s.slots])
            o, r, d, inf = s.step_wait()
            obs.append(self._pad(o))
            rew.append(r)
            done.append(d)
            for info in inf:
                if "terminal_observation" in info:
                    info["terminal_observation"] = self._pad(info["terminal_observation"][None])[0]
            infos.extend(inf)
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(done), infos

    def seed(self, seed: int | None = None):
        return [None for _ in range(self.num_envs)]


def zero_action_head(model: Any) -> Any:
    """Zero the weights and bias of the layer that outputs the action mean (PPO/A2C:
    ``policy.action_net``; SAC/TD3/DDPG: the actor's last layer), so the initial mean
    residual is exactly 0: the first policy is the analytic law. Returns ``model``."""
    import torch

    policy = model.policy
    layers = []
    if hasattr(policy, "action_net"):
        layers.append(policy.action_net)
    elif hasattr(policy, "actor") and hasattr(policy.actor, "mu"):
        mu = policy.actor.mu
        if isinstance(mu, torch.nn.Sequential):  # TD3/DDPG: Linear, then Tanh
            mu = [m for m in mu if isinstance(m, torch.nn.Linear)][-1]
        layers.append(mu)
        if hasattr(policy, "actor_target") and policy.actor_target is not None:
            tmu = policy.actor_target.mu
            if isinstance(tmu, torch.nn.Sequential):
                tmu = [m for m in tmu if isinstance(m, torch.nn.Linear)][-1]
            layers.append(tmu)
    else:
        raise TypeError(f"zero_action_head: no action layer found in {type(policy).__name__}")
    with torch.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()
    return model


def residual_model(algo: str, env: Any, **kwargs: Any) -> Any:
    """An SB3 ``PPO`` or ``SAC`` (``"ppo"``/``"sac"``) on ``env`` whose action head starts
    at zero, so training starts *at* the analytic law instead of below it.

    ``kwargs`` go to the algorithm (``policy`` defaults to ``"MlpPolicy"``, ``device`` to
    ``"cpu"``). For PPO, the policy's initial log-std defaults to -1 (a residual of ±0.37
    per unit action at first, instead of ±1).
    """
    import stable_baselines3 as sb3

    name = str(algo).lower()
    if name not in ("ppo", "sac"):
        raise ValueError(f"algo: must be 'ppo' or 'sac', got {algo!r}")
    policy = kwargs.pop("policy", "MlpPolicy")
    kwargs.setdefault("device", "cpu")
    if name == "ppo":
        pk = dict(kwargs.pop("policy_kwargs", None) or {})
        pk.setdefault("log_std_init", -1.0)
        kwargs["policy_kwargs"] = pk
    model = getattr(sb3, name.upper())(policy, env, **kwargs)
    return zero_action_head(model)


def _fvsa_vec_env(env: Any) -> Any:
    """The SB3VecEnv under ``env`` (or, for SB3's DummyVecEnv/SubprocVecEnv of
    ``FVSA-v0``, a stand-in with its env kwargs and ``shared=False``); None otherwise."""
    from types import SimpleNamespace

    while env is not None:
        if isinstance(env, SB3VecEnv):
            return env
        envs = getattr(env, "envs", None)
        if envs:
            inner = getattr(envs[0], "unwrapped", None)
            kwargs = getattr(inner, "_kwargs", None)
            if isinstance(kwargs, dict) and hasattr(inner, "_core"):
                return SimpleNamespace(env_kwargs=dict(kwargs), shared=False)
        env = getattr(env, "venv", None)
    return None


def _vecnormalize_of(env: Any) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    while env is not None:
        if isinstance(env, VecNormalize):
            return env
        env = getattr(env, "venv", None)
    return None


def _sidecar(path: str | Path) -> Path:
    p = Path(path)
    return p.with_suffix(".json")


def save_checkpoint(
    model: Any,
    path: str | Path,
    env: Any = None,
    vecnormalize: Any = None,
    **extra: Any,
) -> Path:
    """Save ``model`` to ``path`` (``.zip``) and its sidecar ``path`` with ``.json``.

    The sidecar holds everything ``evaluate`` needs: ``algo``, ``shared`` (parameter
    sharing: one row per co-leader), ``env_kwargs`` (the training env's policy-relevant
    keywords: formation, action mode, scale, gains, ...), ``train_kwargs`` (every keyword
    the training env had), the observation and action shapes, and ``vecnormalize`` (the
    observation normalization statistics, when the env is, or wraps, a ``VecNormalize``;
    or pass it). ``env`` defaults to ``model.get_env()``; it must be, or wrap, an
    :class:`SB3VecEnv`. ``extra`` keys (JSON-serializable) are added to the sidecar.
    Returns the path of the ``.zip``.
    """
    env = model.get_env() if env is None else env
    base = _fvsa_vec_env(env)
    if base is None:
        raise TypeError(
            "save_checkpoint: env must be an SB3VecEnv (or a DummyVecEnv of FVSA-v0), or wrap "
            f"one, got {type(env).__name__}"
        )
    vn = vecnormalize if vecnormalize is not None else _vecnormalize_of(env)
    algo = type(model).__name__.lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"save_checkpoint: unsupported algorithm {type(model).__name__}")
    p = Path(path)
    if p.suffix != ".zip":
        p = p.with_name(p.name + ".zip")
    from ._io import atomic_write

    with atomic_write(p, "wb") as f:  # a failed save leaves an existing checkpoint intact
        model.save(f)
    train_kwargs = {k: v for k, v in base.env_kwargs.items() if k != "info_dicts" and v is not None}
    policy_kwargs = {k: train_kwargs[k] for k in POLICY_KWARGS if k in train_kwargs}
    if "scenario" not in train_kwargs:
        # the analytic law the policy was trained on: the tuned gains of its preset unless set
        from .gains import tuned_gains

        law = tuned_gains(train_kwargs.get("formation"), train_kwargs.get("field"))
        policy_kwargs = {**law, **policy_kwargs}
    meta: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "algo": algo,
        "shared": bool(base.shared),
        "env_kwargs": policy_kwargs,
        "train_kwargs": train_kwargs,
        "observation_shape": list(model.observation_space.shape),
        "action_shape": list(model.action_space.shape),
        "vecnormalize": None,
    }
    if vn is not None:
        rms = vn.obs_rms
        meta["vecnormalize"] = {
            "norm_obs": bool(vn.norm_obs),
            "clip_obs": float(vn.clip_obs),
            "epsilon": float(vn.epsilon),
            "mean": np.asarray(rms.mean, dtype=float).tolist(),
            "var": np.asarray(rms.var, dtype=float).tolist(),
            "count": float(rms.count),
        }
    meta.update(extra)
    from ._io import write_text

    write_text(_sidecar(p), json.dumps(_plain_json(meta), indent=2) + "\n")
    return p


def _plain_json(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain_json(x.tolist())
    if isinstance(x, (np.integer, np.floating, np.bool_)):
        return x.item()
    return x


def normalizer(meta: dict[str, Any]):
    """The observation transform of a sidecar's VecNormalize statistics (identity if none)."""
    vn = meta.get("vecnormalize")
    if not vn or not vn.get("norm_obs", True):
        return lambda obs: obs
    mean = np.asarray(vn["mean"], dtype=np.float64)
    std = np.sqrt(np.asarray(vn["var"], dtype=np.float64) + float(vn.get("epsilon", 1e-8)))
    clip = float(vn.get("clip_obs", 10.0))

    def apply(obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - mean) / std, -clip, clip).astype(np.float32)

    return apply


def load_checkpoint(
    path: str | Path, device: str = "cpu", trust: bool = False
) -> tuple[Any, dict[str, Any]]:
    """``(model, sidecar)`` of a checkpoint written by :func:`save_checkpoint` (or any SB3
    zip: then the sidecar is ``{}`` and the algorithm is read from the zip).

    Nothing in the file is unpickled: the model is rebuilt from its description (the
    sidecar's algorithm, the zip's JSON ``data``: the policy's architecture, the spaces, the
    hyper-parameters written as JSON) and its weights are read with
    ``torch.load(..., weights_only=True)``. The model predicts exactly as the saved one; what
    SB3 keeps only as a pickle (schedules, the replay buffer's class, the last observations)
    takes its default or its written value, so continue training from it with care.

    The pickles SB3 writes into ``data`` are read as opcodes only (:func:`pickle_names`):
    one that refers to anything SB3's own pickles do not (``builtins.exec``, a custom policy
    class, a custom activation) makes the checkpoint an :class:`UntrustedCheckpoint` error
    naming the file, the entry and ``--trust-checkpoint``. ``trust=True`` loads such a
    checkpoint with SB3's own loader, which unpickles the file and so runs any code its
    author put in it (a ``UserWarning`` says so); a checkpoint that needs no pickle loads as
    without ``trust``. Weights are read with ``weights_only=True`` either way."""
    p = Path(path)
    meta = read_sidecar(p)
    cls = algorithm_of(p, meta.get("algo"))
    try:
        return _load_weights_only(p, cls, meta, device), meta
    except UntrustedCheckpoint as e:
        if not trust:
            raise UntrustedCheckpoint(
                f"checkpoint {p}: {e}; it is not loaded (nothing in it ran): loading it would "
                "run code from the file. Only if you trust the file, pass --trust-checkpoint "
                "(trust=True in the Python API)"
            ) from None
        import warnings

        warnings.warn(
            f"checkpoint {p}: {e}; loading it with pickle as --trust-checkpoint (trust=True) "
            "asks: this runs any code the file holds",
            UserWarning,
            stacklevel=2,
        )
    return cls.load(p, device=device), meta


class UntrustedCheckpoint(ValueError):
    """An SB3 checkpoint that cannot be rebuilt without unpickling (running code from it)."""


#: The names a pickle in an SB3 zip's ``data`` may refer to, as SB3 writes them (module
#: prefixes ending in ``.``, else exact modules, each with the names allowed, ``*``: any):
#: its classes, schedules, buffers, spaces, NumPy arrays and torch's layers and optimizers.
#: A pickle that names anything else (``builtins.exec``, ``os.system``, a custom class) is
#: not what SB3 writes: the checkpoint is refused without ``trust``. Nothing is unpickled
#: either way; this only tells an ordinary zip from a crafted or custom one.
_PICKLE_NAMES: dict[str, tuple[str, ...]] = {
    "stable_baselines3.": ("*",),
    "gymnasium.spaces.": ("*",),
    "torch.nn.modules.activation": ("*",),
    "torch.optim.": ("*",),
    "collections": ("deque", "OrderedDict"),
    "copyreg": ("_reconstructor",),
    "builtins": ("object", "dict", "list", "tuple", "set", "frozenset", "float", "int"),
    "numpy": ("dtype", "ndarray", "float32", "float64", "int64", "bool_"),
    "numpy._core.numeric": ("_frombuffer",),
    "numpy.core.numeric": ("_frombuffer",),
    "numpy._core.multiarray": ("_reconstruct", "scalar"),
    "numpy.core.multiarray": ("_reconstruct", "scalar"),
    "numpy.random._pickle": (
        "__generator_ctor",
        "__bit_generator_ctor",
        "__randomstate_ctor",
    ),
    "numpy.random._pcg64": ("PCG64",),
    "numpy.random._mt19937": ("MT19937",),
    "numpy.random._generator": ("Generator",),
    "numpy.random.bit_generator": ("*",),
}


def _allowed_name(module: str, name: str) -> bool:
    for key, names in _PICKLE_NAMES.items():
        if module == key or (key.endswith(".") and module.startswith(key)):
            if "*" in names or name in names:
                return True
    return False


def pickle_names(raw: bytes) -> list[str]:
    """The globals (``module.name``) that pickle ``raw`` would import, read from its opcodes
    without running them (:mod:`pickletools` parses; nothing is unpickled). A name that the
    opcodes do not spell out (``STACK_GLOBAL`` of computed strings) is ``"?"``; a pickle
    that does not parse is a ``ValueError``."""
    import pickletools

    mark = object()
    stack: list[Any] = []
    memo: dict[Any, Any] = {}
    names: list[str] = []
    strings = {"STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE"}
    strings |= {"SHORT_BINUNICODE", "BINUNICODE8"}
    try:
        for op, arg, _pos in pickletools.genops(raw):
            before, after = op.stack_before, op.stack_after
            if op.name in ("GLOBAL", "INST"):
                module, _, name = str(arg).partition(" ")
                names.append(f"{module}.{name}")
            if op.name == "STACK_GLOBAL":
                top = stack.pop() if stack else None
                under = stack.pop() if stack else None
                ok = isinstance(under, str) and isinstance(top, str)
                names.append(f"{under}.{top}" if ok else "?")
                stack.append(None)
                continue
            if op.name in ("PUT", "BINPUT", "LONG_BINPUT"):
                memo[arg] = stack[-1] if stack else None
                continue
            if op.name == "MEMOIZE":
                memo[len(memo)] = stack[-1] if stack else None
                continue
            if op.name in ("GET", "BINGET", "LONG_BINGET"):
                stack.append(memo.get(arg))
                continue
            if op.name == "DUP":
                stack.append(stack[-1] if stack else None)
                continue
            popped_mark = op.name == "POP" and bool(stack) and stack[-1] is mark
            if pickletools.markobject in before or popped_mark:
                while stack and stack.pop() is not mark:
                    pass  # the slice above the mark, then the mark
                # what lies under the mark (SETITEMS' dict, APPENDS' list), popped too
                cut = before.index(pickletools.markobject) if not popped_mark else 0
                before = before[:cut]
            n = len(before)
            if n:
                del stack[-n:]
            for a in after:
                if a is pickletools.markobject:
                    stack.append(mark)
                else:
                    stack.append(arg if op.name in strings else None)
    except Exception as e:  # noqa: BLE001 - any parse failure: not a pickle SB3 wrote
        raise ValueError(f"a pickle that does not parse ({e})") from None
    return names


def _foreign_names(raw: bytes) -> list[str]:
    """The names pickle ``raw`` refers to that SB3's own pickles do not (see
    :data:`_PICKLE_NAMES`)."""
    out = []
    for full in pickle_names(raw):
        module, _, name = full.rpartition(".")
        if full == "?" or not _allowed_name(module, name):
            out.append(full)
    return out


#: Classes an SB3 zip names (as text) that the weights-only loader rebuilds, by the text.
_SAFE_CLASSES = {
    **{
        f"torch.nn.modules.activation.{n}": ("torch.nn", n)
        for n in ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus")
    },
    **{
        f"torch.optim.{m}.{n}": ("torch.optim", n)
        for m, n in (("adam", "Adam"), ("adamw", "AdamW"), ("rmsprop", "RMSprop"), ("sgd", "SGD"))
    },
    "stable_baselines3.common.torch_layers.FlattenExtractor": (
        "stable_baselines3.common.torch_layers",
        "FlattenExtractor",
    ),
}

#: Entries of an SB3 zip's ``data`` that only a pickle holds and prediction does not use:
#: left out (SB3 recreates them when training starts).
_UNUSED = (
    "_last_obs",
    "_last_episode_starts",
    "_last_original_obs",
    "ep_info_buffer",
    "ep_success_buffer",
    "action_noise",
)


def _class_text(text: Any) -> str | None:
    """``"a.b.C"`` of a class's text ``"<class 'a.b.C'>"``; None for other text."""
    import re

    m = re.fullmatch(r"<class '([\w.]+)'>", str(text))
    return m.group(1) if m else None


def _safe_class(text: Any, what: str) -> Any:
    import importlib

    name = _class_text(text)
    if name not in _SAFE_CLASSES:
        raise UntrustedCheckpoint(f"{what} is {text!r}, which only its pickle can rebuild")
    module, attr = _SAFE_CLASSES[name]
    return getattr(importlib.import_module(module), attr)


def _plain_kwargs(entry: Any) -> dict[str, Any]:
    """The policy's keyword arguments of a ``data`` entry, from its JSON text alone."""
    if not isinstance(entry, dict):
        return {}
    if ":serialized:" not in entry:
        return dict(entry)
    out: dict[str, Any] = {}
    for k, v in entry.items():
        if k in (":type:", ":serialized:"):
            continue
        if k.endswith("_class") or k.endswith("_fn"):
            out[k] = _safe_class(v, f"policy_kwargs[{k!r}]")
        elif isinstance(v, str) and v.startswith("<"):
            raise UntrustedCheckpoint(f"policy_kwargs[{k!r}] is {v!r}, which only its pickle holds")
        else:
            out[k] = v
    return out


def _numbers(text: Any, size: int) -> np.ndarray | None:
    """A numpy array's printed text (``"[-1. -1.]"``) as ``size`` floats; None if it was
    summarised (``...``) with unequal values or does not parse."""
    words = str(text).replace("[", " ").replace("]", " ").split()
    try:
        vals = [float(w) for w in words if w != "..."]
    except ValueError:
        return None
    if len(vals) == size:
        return np.asarray(vals)
    if "..." in words and vals and len(set(vals)) == 1:
        return np.full(size, vals[0])
    return None


def _box(entry: Any, what: str, shape: Sequence[int] | None) -> spaces.Box:
    """A Box space from its JSON text in ``data`` (shape, dtype, bounds)."""
    import re

    if not isinstance(entry, dict) or "Box" not in str(entry.get(":type:", "")):
        raise UntrustedCheckpoint(f"{what} is not a Box space ({entry.get(':type:')!r})")
    written = entry.get("_shape", shape)
    dims = tuple(int(x) for x in re.findall(r"\d+", str(written)))
    if not dims or (shape is not None and tuple(shape) != dims):
        raise ValueError(f"{what}: shape {written!r} does not match the sidecar's {shape}")
    size = int(np.prod(dims))
    dtype = np.dtype(str(entry.get("dtype", "float32")))
    bounds = []
    for key in ("low", "high"):
        text = entry.get(f"{key}_repr")
        vals = None
        if text is not None:
            vals = _numbers(text, 1)
            vals = None if vals is None else np.full(size, vals[0])
        if vals is None:
            vals = _numbers(entry.get(key), size)
        if vals is None:
            raise UntrustedCheckpoint(f"{what}: its {key} bound cannot be read from its text")
        bounds.append(vals.reshape(dims).astype(dtype))
    return spaces.Box(bounds[0], bounds[1], dims, dtype.type)


def _schedule(entry: Any, default: float) -> Any:
    """A constant schedule of the value written in a schedule's text (else ``default``)."""
    import re

    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule

    m = re.search(r"ConstantSchedule\(val=([-+0-9.eE]+)\)", str(entry))
    return FloatSchedule(ConstantSchedule(float(m.group(1)) if m else default))


def _pickles(raw: dict[str, Any]) -> dict[str, bytes]:
    """The pickles of an SB3 zip's ``data``, by entry, as bytes (not unpickled)."""
    import base64
    import binascii

    out = {}
    for key, entry in raw.items():
        if isinstance(entry, dict) and ":serialized:" in entry:
            try:
                out[key] = base64.b64decode(str(entry[":serialized:"]), validate=True)
            except (binascii.Error, ValueError):
                raise ValueError(f"its data entry {key!r} is not base64") from None
    return out


def _load_weights_only(path: Path, cls: Any, meta: dict[str, Any], device: str) -> Any:
    """The SB3 model of ``path`` rebuilt without unpickling (see :func:`load_checkpoint`)."""
    import io
    import pickle
    import zipfile

    import torch
    from stable_baselines3.common.save_util import recursive_setattr

    try:
        with zipfile.ZipFile(path) as z:
            raw = json.loads(z.read("data"))
            weights = {
                name[: -len(".pth")]: torch.load(
                    io.BytesIO(z.read(name)), map_location=device, weights_only=True
                )
                for name in z.namelist()
                if name.endswith(".pth")
            }
    except (pickle.UnpicklingError, RuntimeError) as e:
        raise ValueError(f"its weights cannot be read as tensors alone ({e})") from None
    if not isinstance(raw, dict):
        raise ValueError("its data is not a JSON object")
    policy = cls.policy_aliases["MlpPolicy"]
    pickles = _pickles(raw)
    for key, blob in pickles.items():
        foreign = _foreign_names(blob)
        if foreign:
            raise UntrustedCheckpoint(
                f"its data entry {key!r} is a pickle that refers to "
                f"{', '.join(dict.fromkeys(foreign))}, which SB3 does not write"
            )
    data: dict[str, Any] = {}
    for key, entry in raw.items():
        pickled = key in pickles
        if key == "policy_class":
            named = pickle_names(pickles[key]) if pickled else []
            own = f"{policy.__module__}.{policy.__qualname__}"
            if named != [own]:
                raise UntrustedCheckpoint(
                    f"its policy class is {', '.join(named) or repr(entry)}, not "
                    f"{cls.__name__}'s MlpPolicy ({own}), which this loader rebuilds"
                )
            data[key] = policy
        elif key == "policy_kwargs":
            kw = _plain_kwargs(entry)
            kw.pop("device", None)
            arch = kw.get("net_arch")
            if isinstance(arch, list) and arch and isinstance(arch[0], dict):
                kw["net_arch"] = arch[0]  # SB3 < 1.8's layout, as SB3's loader converts it
            data[key] = kw
        elif key == "observation_space":
            data[key] = _box(entry, key, meta.get("observation_shape"))
        elif key == "action_space":
            data[key] = _box(entry, key, meta.get("action_shape"))
        elif key in ("rollout_buffer_class", "replay_buffer_class"):
            base = "RolloutBuffer" if key.startswith("rollout") else "ReplayBuffer"
            init = str(entry.get("__init__", "")) if isinstance(entry, dict) else str(entry)
            if pickled and f"{base}.__init__" not in init:
                raise UntrustedCheckpoint(f"its {key} is a class only its pickle can rebuild")
            data[key] = None  # the algorithm's default, RolloutBuffer / ReplayBuffer
        elif key in ("lr_schedule", "clip_range", "clip_range_vf") and pickled:
            data[key] = _schedule(entry, float(raw.get("learning_rate", 3e-4)))
        elif key == "train_freq" and pickled:
            data[key] = 1  # SB3's default; used only to train
        elif key in _UNUSED:
            data[key] = None
        elif pickled:
            raise UntrustedCheckpoint(
                f"its entry {key!r} ({entry.get(':type:')}) is a pickle, which loading would run"
            )
        else:
            data[key] = entry
    for key in ("observation_space", "action_space"):
        if key not in data:
            raise ValueError(f"its data has no {key}")
    model = cls(policy=policy, env=None, device=device, _init_setup_model=False)
    model.__dict__.update(data)
    model._setup_model()
    variables = weights.pop("pytorch_variables", None) or weights.pop("tensors", None) or {}
    try:
        model.set_parameters(weights, exact_match=True, device=device)
        for name, value in dict(variables).items():
            recursive_setattr(model, f"{name}.data", value.data)
    except (RuntimeError, ValueError, KeyError, AttributeError) as e:
        raise ValueError(f"its weights do not fit its {policy.__qualname__} ({e})") from None
    return model


def algorithm_of(path: str | Path, hint: str | None = None):
    """The SB3 algorithm class that saved ``path``: the sidecar's ``algo`` if given, else
    read from the zip's ``data`` (the policy's module, then algorithm-specific fields)."""
    import zipfile

    import stable_baselines3 as sb3

    names = ("ppo", "sac", "td3", "a2c", "ddpg", "dqn")
    if hint:
        if hint.lower() not in names:
            raise ValueError(f"learned={path}: unknown algorithm {hint!r} (use one of {names})")
        return getattr(sb3, hint.upper())
    with zipfile.ZipFile(path) as z:
        data = json.loads(z.read("data"))
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in names:
        if f".{name}." in module:
            return getattr(sb3, name.upper())
    for key, name in (("clip_range", "ppo"), ("target_entropy", "sac"), ("policy_delay", "td3")):
        if key in data:
            return getattr(sb3, name.upper())
    if "normalize_advantage" in data:
        return sb3.A2C
    raise ValueError(
        f"learned={path}: cannot tell which SB3 algorithm saved it; save it with "
        'fvsa_env.sb3.save_checkpoint (or add "algo" to '
        f"{Path(path).with_suffix('.json')})"
    )
