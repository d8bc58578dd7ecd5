"""Controllers of the benchmark: names, resolution into env overrides and a policy, checks.

| name | what |
|---|---|
| ``analytic`` | zero residual at the tuned gains of ``models/tuned_gains.json`` for the preset |
| ``analytic-paper`` | zero residual at the paper's g = 1 |
| ``no-avoid`` | ν = 0 (ablation: attract law and formation springs only) |
| ``all-avoid`` | ν on every agent, tuned gain |
| ``learned`` | the shipped generalist (``models/generalist.pt``, :mod:`fvsa_env.student`): one co-leader policy for every formation and n, distilled from the planner, acting on the attract law (ν off) from each co-leader's local view |
| ``learned-pentagon`` | the pentagon specialist (``models/residual_ppo.zip``, central PPO on pentagon/medium, a Δν residual on the tuned analytic law) |
| ``planner`` | the privileged ceiling (:mod:`fvsa_env.planner`): a global path for the formation through the whole field, tracked by the attract law through moving waypoints |
| ``learned=PATH`` | a generalist checkpoint of ``examples/distill_planner.py`` or ``examples/train_generalist.py`` (any formation), or any SB3 checkpoint; the sidecar ``PATH.json`` of ``fvsa_env.sb3.save_checkpoint`` gives the algorithm, the mode, the env kwargs (formation included) and the VecNormalize statistics; a bare zip works too |
| ``module:callable`` | a user's controller: called with observations (num_envs, obs_dim), returns (num_envs, act_dim) actions; imported with the current directory first on ``sys.path`` |
| ``NAME[key=value;...]`` | any of the above with env keyword overrides, e.g. ``analytic[nu_gain=40]`` |

Before any episode runs, every controller is checked against the formation
(:func:`check_controller`): a checkpoint trained on another formation, or a policy whose
input or output shape does not fit, is a ``ValueError`` naming the controller and the
expected shape.
"""

from __future__ import annotations

import importlib
import json
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..gains import gains_source, tuned_gains

MODELS = Path(__file__).parent.parent / "models"

#: the pentagon specialist (``learned-pentagon``)
SHIPPED_POLICY = MODELS / "residual_ppo.zip"
#: the generalist (``learned``)
SHIPPED_GENERALIST = MODELS / "generalist.pt"

DEFAULT_CONTROLLERS = ("analytic", "learned", "no-avoid")

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class Controller:
    """A resolved controller: env keyword overrides and a policy (None = zero residual)."""

    name: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy: Policy | None = None
    shared: bool = False
    description: str = ""
    #: for checkpoints: the observation shape the policy takes and its sidecar JSON
    obs_shape: tuple[int, ...] | None = None
    meta: dict[str, Any] = field(default_factory=dict)


def split_controllers(text: str) -> list[str]:
    """Split ``a,b[k=1,j=2],c`` at the commas outside brackets."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def _parse_overrides(text: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(";"))):
        if "=" not in item:
            raise ValueError(f"controller override {item!r}: expected key=value")
        k, v = (s.strip() for s in item.split("=", 1))
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def algorithm_of(path: Path, hint: str | None = None):
    """The SB3 algorithm class that saved ``path``: the sidecar's ``algo`` if given, else
    read from the zip's ``data`` (the policy's module, then algorithm-specific fields)."""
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
        f"{path.with_suffix('.json')})"
    )


def load_policy(path: str | Path) -> tuple[Policy, dict[str, Any], bool]:
    """Load an SB3 checkpoint: (policy, env kwargs from its sidecar JSON, shared mode).

    The sidecar (``PATH.json``, written by :func:`fvsa_env.sb3.save_checkpoint`) gives the
    algorithm, the mode, the env keywords and the VecNormalize statistics; the policy
    applies those to the raw observations. Without a sidecar, ``shared`` is left False
    (:func:`resolve` then tells it from the policy's observation shape)."""
    policy, meta, _shape = _load_checkpoint_policy(path)
    return policy, dict(meta.get("env_kwargs", {})), bool(meta.get("shared", False))


def _load_checkpoint_policy(path: str | Path) -> tuple[Policy, dict[str, Any], tuple[int, ...]]:
    from ..sb3 import load_checkpoint, normalizer

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"learned={path}: no such file")
    try:
        model, meta = load_checkpoint(p)
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, EOFError) as e:
        raise ValueError(f"learned={path}: not a readable SB3 checkpoint ({e})") from None
    norm = normalizer(meta)

    def policy(obs: np.ndarray) -> np.ndarray:
        act, _ = model.predict(norm(obs), deterministic=True)
        return np.asarray(act, dtype=np.float32)

    return policy, meta, tuple(int(x) for x in model.observation_space.shape)


def resolve(name: str, formation: Any, field_preset: Any) -> Controller:
    """Turn a controller name (see the module table) into a :class:`Controller`."""
    overrides: dict[str, Any] = {}
    base = name
    if name.endswith("]") and "[" in name:
        base, rest = name.split("[", 1)
        overrides = _parse_overrides(rest[:-1])
    gains = tuned_gains(formation, field_preset)
    source = gains_source(formation, field_preset)
    if base == "analytic":
        c = Controller(name, {**gains}, description="analytic law")
    elif base == "analytic-paper":
        c = Controller(name, {**gains, "nu_gain": 1.0}, description="analytic law, paper's g = 1")
    elif base == "no-avoid":
        c = Controller(name, {**gains, "avoid": "none"}, description="no avoidance (nu = 0)")
    elif base == "all-avoid":
        c = Controller(name, {**gains, "avoid": "all"}, description="avoidance on every agent")
    elif base == "planner":
        from .. import planner

        c = Controller(
            name,
            {**gains, **planner.ENV_KWARGS},
            planner.Planner(),
            description="privileged planner (global path for the formation, attract law "
            "tracking it through moving waypoints)",
        )
        source = "the planner's own"
    elif base == "learned" or (
        base.startswith("learned=") and _generalist_format(base.split("=", 1)[1]) is not None
    ):
        ckpt = SHIPPED_GENERALIST if base == "learned" else Path(base.split("=", 1)[1])
        if not ckpt.exists():
            raise ValueError(f"{base}: no policy at {ckpt}")
        c, source = _generalist(name, ckpt, gains, source)
    elif base == "learned-pentagon" or base.startswith("learned="):
        path = SHIPPED_POLICY if base == "learned-pentagon" else None
        path = path if path is not None else Path(base.split("=", 1)[1])
        if not Path(path).exists():
            raise ValueError(f"{base}: no policy at {path}")
        policy, meta, shape = _load_checkpoint_policy(path)
        # the checkpoint's law and action settings; its formation is checked, not applied
        kw = {
            **gains,
            **{
                k: v
                for k, v in dict(meta.get("env_kwargs", {})).items()
                if k not in ("formation", "n_agents", "formation_size") and v is not None
            },
        }
        c = Controller(
            name,
            kw,
            policy,
            bool(meta.get("shared", False)),
            description=f"learned residual ({Path(path).name})",
            obs_shape=shape,
            meta=meta,
        )
        source = "the checkpoint's" if "nu_gain" in meta.get("env_kwargs", {}) else source
    elif ":" in base:
        fn = _import_callable(base)
        c = Controller(name, {**gains}, fn, description=f"user controller {base}")
    else:
        raise ValueError(
            f"unknown controller {name!r} (use analytic, analytic-paper, no-avoid, all-avoid, "
            "learned, learned-pentagon, learned=PATH, planner, module:callable)"
        )
    c.env_kwargs.update(overrides)
    law: dict[str, Any] = {
        k: c.env_kwargs[k] for k in ("nu_gain", "alpha", "b", "avoid") if k in c.env_kwargs
    }
    given = [k for k in ("nu_gain", "alpha", "b") if k in overrides]
    if base == "analytic-paper":
        given.append("nu_gain")
    note = source if not given else f"{source}; {', '.join(sorted(set(given)))} set here"
    c.description = f"{c.description}: {_fmt_law(law)} ({note})"
    return c


def _generalist_format(path: str | Path) -> str | None:
    """The sidecar format of a generalist checkpoint at ``path`` (None for anything else)."""
    from .. import generalist, student

    fmt = generalist.sidecar_format(path)
    return fmt if fmt in (generalist.CHECKPOINT_FORMAT, student.CHECKPOINT_FORMAT) else None


def _generalist(name: str, path: Path, gains: dict[str, Any], tuned: str) -> tuple[Controller, str]:
    """A generalist checkpoint: one policy for every formation, and where its law comes
    from. A planner student of ``fvsa_env.student`` acts on the planner's attract law (its
    sidecar's env keywords); a PPO residual of ``fvsa_env.generalist`` on the preset's own
    tuned law (``tuned``, the source of the gains)."""
    from .. import generalist, student

    if _generalist_format(path) == student.CHECKPOINT_FORMAT:
        policy, meta = student.load_policy(path)
        what, source = "planner student", "the planner's attract law"
    else:
        policy, meta = generalist.load_policy(path)
        what, source = "learned residual", tuned
    c = Controller(
        name,
        {**gains, **meta.get("env_kwargs", {})},
        policy,
        description=f"{what}, every formation ({path.name})",
        meta=meta,
    )
    return c, source


def _fmt_law(law: dict[str, Any]) -> str:
    names = {"nu_gain": "g", "alpha": "alpha", "b": "b", "avoid": "avoid"}
    return ", ".join(
        f"{names[k]} = {v:g}" if not isinstance(v, str) else f"{names[k]} = {v}"
        for k, v in law.items()
    )


def _import_callable(spec: str) -> Policy:
    """``module:callable`` imported the way ``python -m`` does it: the current directory
    first on ``sys.path``, so the console script and ``python -m fvsa_env`` agree."""
    import os
    import sys

    mod, _, attr = spec.partition(":")
    cwd = os.getcwd()
    added = cwd not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        obj: Any = importlib.import_module(mod)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"controller {spec!r}: cannot import ({e})") from None
    finally:
        if added:
            sys.path.remove(cwd)
    if not callable(obj):
        raise ValueError(f"controller {spec!r}: {attr} is not callable")
    return obj


def _trained_formation(c: Controller) -> tuple[Any, Any]:
    """(formation, n_agents) a checkpoint was trained with, from its sidecar (None if unknown)."""
    for section in ("env_kwargs", "train_kwargs"):
        kw = c.meta.get(section, {})
        if "formation" in kw:
            return kw["formation"], kw.get("n_agents")
    return None, None


def _plain_value(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return [_plain_value(v) for v in x]
    if isinstance(x, list):
        return [_plain_value(v) for v in x]
    return x


def check_controller(c: Controller, base_kwargs: dict[str, Any], rows: int = 2) -> None:
    """Check that ``c`` fits the formation before anything runs: a checkpoint's
    observation shape, and a policy's output shape on a probe batch of ``rows`` real
    observations. The error names the controller and the expected shape."""
    from ..envs.single import FVSAEnv

    env = FVSAEnv(**{**base_kwargs, **c.env_kwargs})
    obs, _ = env.reset(seed=0)
    n_slots, act_dim = env.n_slots, env.action_space.shape[0]
    per = env.obs_per_slot
    form = base_kwargs.get("formation", "pentagon")
    where = f"formation {form!r} ({n_slots} co-leader slots, {per} observations each)"
    env.close()
    if c.policy is None:
        return
    trained, trained_n = _trained_formation(c)
    n_eval = base_kwargs.get("n_agents")
    if trained is not None and (
        _plain_value(trained) != _plain_value(form)
        or (trained_n is not None and n_eval is not None and trained_n != n_eval)
    ):
        sized = f" with n_agents {trained_n}" if trained_n is not None else ""
        raise ValueError(
            f"controller {c.name}: the policy was trained on formation {trained!r}{sized}"
            + (f" and takes observations of shape {c.obs_shape}" if c.obs_shape else "")
            + f"; {where} gives {(per,) if c.shared else obs.shape}"
            + ("" if c.shared else " per environment")
            + f"; pass --formation {trained}"
            + (f" --n-agents {trained_n}" if trained_n is not None else "")
            + " or a checkpoint trained on this formation"
        )
    if c.obs_shape is not None:
        if c.obs_shape == (per,) and (per,) != obs.shape and not c.shared:
            c.shared = True  # a parameter-sharing policy without a sidecar that says so
        want = (per,) if c.shared else obs.shape
        if c.obs_shape != want:
            raise ValueError(
                f"controller {c.name}: the policy takes observations of shape {c.obs_shape}, "
                f"but {where} gives {want}"
                + (" per co-leader" if c.shared else "")
                + "; evaluate it on the formation it was trained on"
            )
    batch = np.repeat(obs[None], rows, axis=0)
    act(c, batch, n_slots, act_dim)


def act(c: Controller, obs: np.ndarray, n_slots: int, act_dim: int) -> np.ndarray:
    n = obs.shape[0]
    if c.policy is None:
        return np.zeros((n, act_dim), dtype=np.float32)
    per = obs.shape[1] // n_slots
    # a checkpoint that takes one co-leader's observation is a parameter-sharing policy,
    # sidecar or not (the same rule in every process that runs it)
    shared = c.shared or (c.obs_shape == (per,) and per != obs.shape[1])
    if shared:
        rows = obs.reshape(n * n_slots, -1)
        width = act_dim // n_slots
        a = np.asarray(c.policy(rows), dtype=np.float32)
        if a.shape != (n * n_slots, width) and not (width == 1 and a.shape == (n * n_slots,)):
            raise ValueError(
                f"controller {c.name}: returned actions of shape {a.shape} for observations of "
                f"shape {rows.shape} (one row per co-leader); expected {(n * n_slots, width)}"
            )
        a = a.reshape(n, act_dim)
    else:
        a = np.asarray(c.policy(obs), dtype=np.float32)
        if a.shape != (n, act_dim):
            raise ValueError(
                f"controller {c.name}: returned actions of shape {a.shape} for observations of "
                f"shape {obs.shape}; expected {(n, act_dim)} (one row per environment, "
                f"{act_dim} = {n_slots} co-leader slots x {act_dim // n_slots})"
            )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"controller {c.name}: returned non-finite actions")
    return a
