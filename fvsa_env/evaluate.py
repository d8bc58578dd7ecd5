"""The benchmark: analytic ν against learned residuals on randomized obstacle fields.

Every controller runs on the same fields (paired comparison): field k is
``Scenario.random(k, formation, field)`` (with the controller's gains), the episode an env
reset with ``seed=k`` plays.
Episodes run through the native vector env, in waves of ``num_envs`` consecutive seeds.

Seed ranges (disjoint; never tune on the evaluation seeds):

| use | seeds |
|---|---|
| training | drawn from the env's seed stream: numbers in [2^62, 2^63) |
| validation (gain sweep, checkpoint selection) | 1 000 000 … 1 009 999 |
| evaluation (this benchmark's default) | 2 000 000 … |

Controllers (``--controllers a,b,c``):

| name | what |
|---|---|
| ``analytic`` | zero residual at the tuned gains of ``models/tuned_gains.json`` for the preset |
| ``analytic-paper`` | zero residual at the paper's g = 1 |
| ``no-avoid`` | ν = 0 (ablation: attract law and formation springs only) |
| ``all-avoid`` | ν on every agent, tuned gain |
| ``learned`` | the shipped policy (``models/residual_ppo.zip``) on the tuned analytic law |
| ``learned=PATH`` | any SB3 checkpoint; the sidecar ``PATH.json`` of ``fvsa_env.sb3.save_checkpoint`` gives the algorithm, the mode, the env kwargs (formation included) and the VecNormalize statistics; a bare zip works too |
| ``module:callable`` | a user's controller: called with observations (num_envs, obs_dim), returns (num_envs, act_dim) actions; imported with the current directory first on ``sys.path`` |
| ``NAME[key=value;...]`` | any of the above with env keyword overrides, e.g. ``analytic[nu_gain=40]`` |

Before any episode runs, every controller is checked against the formation
(:func:`check_controller`): a checkpoint trained on another formation, or a policy whose
input or output shape does not fit, is a ``ValueError`` naming the controller and the
expected shape.

Per episode: success (every agent within ``goal_tolerance`` of its goal and slow before the
time limit, with no obstacle contact), obstacle contact (any agent; co-leaders and interior
agents apart), inter-agent contact, min clearance, min pair distance, time to converge,
control effort, formation error, path length. Aggregates carry 95 % intervals (Wilson for
rates, percentile bootstrap for means); McNemar's exact test compares every pair of
controllers on success, paired by field.
"""

from __future__ import annotations

import csv
import importlib
import json
import math
import time
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from . import stats
from ._io import atomic_write, save_figure, write_text
from .gains import TUNED_GAINS as TUNED_GAINS
from .gains import gains_source, is_tuned, tuned_gains
from .report import format_table, format_value, json_safe

MODELS = Path(__file__).parent / "models"
SHIPPED_POLICY = MODELS / "residual_ppo.zip"

VALIDATION_SEEDS = (1_000_000, 1_010_000)
EVALUATION_SEED = 2_000_000

DEFAULT_CONTROLLERS = ("analytic", "learned", "no-avoid")
RATE_KEYS = (
    "success",
    "obstacle_collision",
    "coleader_collision",
    "interior_collision",
    "agent_collision",
)
MEAN_KEYS = ("control_effort", "formation_error", "path_length", "final_goal_error")
MEDIAN_KEYS = ("min_clearance", "min_pair_distance", "time_to_converge")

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


# ---------------------------------------------------------------------------------------
# gains and controllers


def _split_controllers(text: str) -> list[str]:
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


_algorithm_of = algorithm_of


def load_policy(path: str | Path) -> tuple[Policy, dict[str, Any], bool]:
    """Load an SB3 checkpoint: (policy, env kwargs from its sidecar JSON, shared mode).

    The sidecar (``PATH.json``, written by :func:`fvsa_env.sb3.save_checkpoint`) gives the
    algorithm, the mode, the env keywords and the VecNormalize statistics; the policy
    applies those to the raw observations. Without a sidecar, ``shared`` is left False
    (:func:`resolve` then tells it from the policy's observation shape)."""
    policy, meta, _shape = _load_checkpoint_policy(path)
    return policy, dict(meta.get("env_kwargs", {})), bool(meta.get("shared", False))


def _load_checkpoint_policy(path: str | Path) -> tuple[Policy, dict[str, Any], tuple[int, ...]]:
    from .sb3 import load_checkpoint, normalizer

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
    elif base == "learned" or base.startswith("learned="):
        path = SHIPPED_POLICY if base == "learned" else Path(base.split("=", 1)[1])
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
            "learned, learned=PATH, module:callable)"
        )
    c.env_kwargs.update(overrides)
    law = {k: c.env_kwargs[k] for k in ("nu_gain", "alpha", "b", "avoid") if k in c.env_kwargs}
    given = [k for k in ("nu_gain", "alpha", "b") if k in overrides]
    if base == "analytic-paper":
        given.append("nu_gain")
    note = source if not given else f"{source}; {', '.join(sorted(set(given)))} set here"
    c.description = f"{c.description}: {_fmt_law(law)} ({note})"
    return c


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
    from .envs.single import FVSAEnv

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
    _act(c, batch, n_slots, act_dim)


# ---------------------------------------------------------------------------------------
# running episodes


def _record(controller: str, seed: int, success: bool, m: dict[str, float], steps: int) -> dict:
    ttc = m["time_to_converge"]
    return {
        "controller": controller,
        "seed": int(seed),
        "success": bool(success),
        "obstacle_collision": m["obstacle_contacts"] > 0,
        "coleader_collision": m["obstacle_contacts_coleaders"] > 0,
        "interior_collision": m["obstacle_contacts_interior"] > 0,
        "agent_collision": m["agent_contacts"] > 0,
        "obstacle_contacts": int(m["obstacle_contacts"]),
        "agent_contacts": int(m["agent_contacts"]),
        "min_clearance": float(m["min_obstacle_clearance"]),
        "min_clearance_coleaders": float(m["min_clearance_coleaders"]),
        "min_clearance_interior": float(m["min_clearance_interior"]),
        "min_pair_distance": float(m["min_pair_distance"]),
        "time_to_converge": None if ttc is None or math.isnan(ttc) else float(ttc),
        "control_effort": float(m["control_effort"]),
        "formation_error": float(m["formation_error"]),
        "path_length": float(m["path_length"]),
        "final_goal_error": float(m["final_goal_error"]),
        "steps": int(steps),
    }


def _act(c: Controller, obs: np.ndarray, n_slots: int, act_dim: int) -> np.ndarray:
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


def run_episodes(
    c: Controller,
    seeds: Sequence[int],
    base_kwargs: dict[str, Any],
    num_envs: int = 64,
    threads: int = 0,
    max_episode_steps: int = 600,
    progress: Any = None,
) -> list[dict]:
    """Play one episode per seed with controller ``c``; one record per episode."""
    from .envs.vector import FVSAVectorEnv

    seeds = list(seeds)
    k = max(1, min(num_envs, len(seeds)))
    venv = FVSAVectorEnv(
        num_envs=k,
        threads=threads,
        max_episode_steps=max_episode_steps,
        **{**base_kwargs, **c.env_kwargs, "info_dicts": True},
    )
    n_slots, act_dim = venv.n_slots, venv.single_action_space.shape[0]
    records: list[dict] = []
    for start in range(0, len(seeds), k):
        wave = seeds[start : start + k]
        if wave != list(range(wave[0], wave[0] + len(wave))):
            raise ValueError("seeds must be consecutive integers")
        obs, _ = venv.reset(seed=wave[0])
        live = np.zeros(k, dtype=bool)
        live[: len(wave)] = True
        steps = np.zeros(k, dtype=int)
        while live.any():
            obs, _r, term, trunc, info = venv.step(_act(c, obs, n_slots, act_dim))
            steps += live
            ended = (term | trunc) & live
            for i in np.flatnonzero(ended):
                m = {key: float(v[i]) for key, v in info["metrics"].items()}
                records.append(
                    _record(c.name, wave[i], bool(info["is_success"][i]), m, int(steps[i]))
                )
                if progress is not None:
                    progress.update(1)
            live &= ~ended
    venv.close()
    return records


# ---------------------------------------------------------------------------------------
# statistics


def summarize(records: Sequence[dict], n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Aggregate one controller's episodes (rates with Wilson CIs, means with bootstrap CIs)."""
    out: dict[str, Any] = {"episodes": len(records)}
    for k in RATE_KEYS:
        r = stats.summarize_rate([bool(x[k]) for x in records])
        out[f"{k}_rate"] = r["rate"]
        out[f"{k}_ci"] = r["ci"]
    for k in MEAN_KEYS:
        x = np.array([r[k] for r in records], dtype=float)
        out[f"{k}_mean"] = float(np.mean(x)) if len(x) else math.nan
        out[f"{k}_ci"] = list(stats.bootstrap_mean_ci(x, n_boot=n_boot, seed=seed))
    for k in MEDIAN_KEYS:
        x = np.array([math.nan if r[k] is None else r[k] for r in records], dtype=float)
        if k == "time_to_converge":
            out["converged_rate"] = float(np.mean(~np.isnan(x))) if len(x) else math.nan
        out[f"{k}_median"] = stats.median_ignoring_nan(x[np.isfinite(x)]) if len(x) else math.nan
    return out


def paired_tests(by_controller: dict[str, list[dict]]) -> list[dict[str, Any]]:
    """McNemar's exact test on success for every pair of controllers, paired by seed."""
    out = []
    for a, b in combinations(by_controller, 2):
        sa = {r["seed"]: r["success"] for r in by_controller[a]}
        sb = {r["seed"]: r["success"] for r in by_controller[b]}
        common = sorted(set(sa) & set(sb))
        xa = np.array([sa[s] for s in common], dtype=bool)
        xb = np.array([sb[s] for s in common], dtype=bool)
        t = stats.mcnemar_test(xa, xb)
        ca = {r["seed"]: r["obstacle_collision"] for r in by_controller[a]}
        cb = {r["seed"]: r["obstacle_collision"] for r in by_controller[b]}
        tc = stats.mcnemar_test(
            np.array([ca[s] for s in common], dtype=bool),
            np.array([cb[s] for s in common], dtype=bool),
        )
        out.append(
            {
                "a": a,
                "b": b,
                "episodes": len(common),
                "success_a": int(xa.sum()),
                "success_b": int(xb.sum()),
                "only_a_succeeds": int(t["b10"]),
                "only_b_succeeds": int(t["b01"]),
                "p_value": float(t["p_value"]),
                "obstacle_collision_p_value": float(tc["p_value"]),
                "test": "McNemar exact (two-sided binomial on discordant pairs), on success",
            }
        )
    return out


# ---------------------------------------------------------------------------------------
# the benchmark


def evaluate(
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    episodes: int = 300,
    seed: int = EVALUATION_SEED,
    field: Any = "medium",
    formation: Any = "pentagon",
    n_agents: int | None = None,
    num_envs: int = 64,
    threads: int = 0,
    max_episode_steps: int = 600,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    ray: str | None = None,
    ray_cpus: int | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns ``{"config", "controllers", "paired", "episodes"}``.

    ``ray``: shard the fields over Ray tasks (``fvsa_env.ray_eval``): ``"local"`` (a local
    instance of ``ray_cpus`` CPUs), ``"auto"`` or ``"host:port"``. Same results; the
    timings are then each controller's summed task seconds."""
    if isinstance(controllers, str):
        controllers = _split_controllers(controllers)
    if episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"controllers: listed twice in {list(controllers)}")
    resolved = [resolve(c, formation, field) for c in controllers]
    base = {"formation": formation, "field": field, **(env_kwargs or {})}
    if n_agents is not None:
        base["n_agents"] = n_agents
    for c in resolved:  # every controller fits the formation before any episode runs
        check_controller(c, base)
    seeds = list(range(seed, seed + episodes))
    bar = None
    if progress:
        try:
            from tqdm.auto import tqdm

            bar = tqdm(total=episodes * len(resolved), desc="episodes", unit="ep", leave=False)
        except ImportError:
            bar = None
    by: dict[str, list[dict]] = {}
    timing = {}
    if ray is not None:
        from .ray_eval import run_controllers

        by, timing = run_controllers(
            ray, resolved, seeds, base, formation, field, num_envs, max_episode_steps, bar, ray_cpus
        )
    else:
        for c in resolved:
            t0 = time.perf_counter()
            by[c.name] = run_episodes(c, seeds, base, num_envs, threads, max_episode_steps, bar)
            by[c.name].sort(key=lambda r: r["seed"])
            timing[c.name] = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    report = {
        "config": {
            "controllers": list(controllers),
            "descriptions": {c.name: c.description for c in resolved},
            "env_kwargs": {c.name: c.env_kwargs for c in resolved},
            "episodes": episodes,
            "seed": seed,
            "seeds": [seed, seed + episodes - 1],
            "field": field,
            "formation": formation,
            "n_agents": n_agents,
            "gains_tuned_for_preset": is_tuned(formation, field),
            "gains_source": gains_source(formation, field),
            "num_envs": num_envs,
            "max_episode_steps": max_episode_steps,
            "success": "every agent within goal_tolerance (0.05 m) of its goal and slower than "
            "0.1 m/s before the time limit, and no obstacle contact in the episode",
            "seconds": timing,
        },
        "controllers": {name: summarize(recs) for name, recs in by.items()},
        "paired": paired_tests(by),
        "episodes": [r for recs in by.values() for r in recs],
    }
    return report


# ---------------------------------------------------------------------------------------
# output


def _rate(r: dict, key: str) -> str:
    lo, hi = r[f"{key}_ci"]
    return f"{100 * r[f'{key}_rate']:.1f}% [{100 * lo:.0f},{100 * hi:.0f}]"


def format_report(report: dict[str, Any]) -> str:
    """The terminal table: one row per controller, then the paired tests."""
    rows = []
    for name, r in report["controllers"].items():
        rows.append(
            {
                "controller": name,
                "n": r["episodes"],
                "success": _rate(r, "success"),
                "obstacle": _rate(r, "obstacle_collision"),
                "interior": _rate(r, "interior_collision"),
                "agent": _rate(r, "agent_collision"),
                "clear": format_value(r["min_clearance_median"], 3),
                "ttc": format_value(r["time_to_converge_median"], 3),
                "effort": format_value(r["control_effort_mean"], 3),
                "form": format_value(r["formation_error_mean"], 3),
            }
        )
    cols = [
        ("controller", "controller", str),
        ("n", "episodes", str),
        ("success", "success [95% CI]", str),
        ("obstacle", "obstacle contact", str),
        ("interior", "interior contact", str),
        ("agent", "agent contact", str),
        ("clear", "clearance med (m)", str),
        ("ttc", "t_conv med (s)", str),
        ("effort", "effort mean", str),
        ("form", "form err (m)", str),
    ]
    cfg = report["config"]
    head = (
        f"FVSA benchmark: {cfg['episodes']} fields ({cfg['formation']} formation, "
        f"{cfg['field']} field), seeds {cfg['seeds'][0]}..{cfg['seeds'][1]}"
    )
    if not cfg.get("gains_tuned_for_preset", True):
        head += (
            f"\nanalytic gains: untuned default (the pentagon/medium gains): "
            f"{cfg['formation']}/{cfg['field']} was not swept (examples/sweep_gain.py)"
        )
    lines = [head, "", format_table(rows, cols), ""]
    if report["paired"]:
        prow = [
            {
                "pair": f"{p['a']} vs {p['b']}",
                "n": str(p["episodes"]),
                "only_a": str(p["only_a_succeeds"]),
                "only_b": str(p["only_b_succeeds"]),
                "p": f"{p['p_value']:.3g}",
                "pc": f"{p['obstacle_collision_p_value']:.3g}",
            }
            for p in report["paired"]
        ]
        pcols = [
            ("pair", "paired (McNemar exact)", str),
            ("n", "fields", str),
            ("only_a", "only a succeeds", str),
            ("only_b", "only b succeeds", str),
            ("p", "p (success)", str),
            ("pc", "p (obstacle contact)", str),
        ]
        lines += [format_table(prow, pcols)]
    return "\n".join(lines)


def write_json(report: dict[str, Any], path: str | Path) -> None:
    """``{"config", "controllers", "paired"}`` (strict JSON; non-finite values are null)."""
    doc = {k: report[k] for k in ("config", "controllers", "paired")}
    write_text(path, json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")


def write_csv(report: dict[str, Any], path: str | Path) -> None:
    """One row per episode and controller."""
    rows = report["episodes"]
    with atomic_write(path, "w", newline="") as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def trajectory(
    c: Controller, seed: int, base_kwargs: dict[str, Any], max_episode_steps: int = 600
) -> tuple[Any, np.ndarray, bool]:
    """Replay field ``seed`` under ``c`` in a single env: (scenario, positions (T+1, n, 2), success)."""
    from .envs.single import FVSAEnv

    env = FVSAEnv(**{**base_kwargs, **c.env_kwargs})
    obs, _ = env.reset(seed=seed)
    pos = [env.positions]
    success = False
    for _ in range(max_episode_steps):
        a = _act(c, obs[None], env.n_slots, env.action_space.shape[0])[0]
        obs, _r, term, _t, info = env.step(a)
        pos.append(env.positions)
        if term:
            success = info["is_success"]
            break
    return env.scenario, np.array(pos), success


def _scale_bar_length(span: float) -> float:
    """A round length (1, 2 or 5 × 10^k m) near a fifth of ``span``."""
    target = max(span / 5.0, 1e-9)
    k = math.floor(math.log10(target))
    return min((m * 10.0**k for m in (1, 2, 5, 10)), key=lambda x: abs(x - target))


def make_plots(
    report: dict[str, Any],
    out_dir: str | Path,
    base_kwargs: dict[str, Any] | None = None,
    n_fields: int = 4,
) -> list[Path]:
    """Rates with intervals, a clearance histogram, and a grid of the same fields under each
    controller (fields where the controllers' outcomes differ first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(report["controllers"])
    files = []

    cfg = report["config"]
    where = f"{cfg['formation']} formation, {cfg['field']} field"
    colors = [f"C{j % 10}" for j in range(len(names))]

    # 1. rates
    fig, ax = plt.subplots(figsize=(8, 4))
    keys = [
        ("success", "success"),
        ("obstacle_collision", "obstacle contact"),
        ("agent_collision", "agent contact"),
    ]
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        r = report["controllers"][name]
        vals = [r[f"{k}_rate"] for k, _ in keys]
        lo = [r[f"{k}_rate"] - r[f"{k}_ci"][0] for k, _ in keys]
        hi = [r[f"{k}_ci"][1] - r[f"{k}_rate"] for k, _ in keys]
        x = np.arange(len(keys)) + (j - (len(names) - 1) / 2) * width
        ax.bar(x, vals, width, yerr=[lo, hi], capsize=3, label=name, color=colors[j])
    ax.set_xticks(np.arange(len(keys)), [k for _, k in keys])
    ax.set_ylim(0, 1)
    ax.set_ylabel("rate (95% Wilson CI)")
    ax.set_title(f"{cfg['episodes']} fields: {where}")
    ax.legend()
    fig.tight_layout()
    files.append(out / "rates.png")
    save_figure(fig, files[-1], dpi=120)
    plt.close(fig)

    # 2. clearance distributions: one panel per controller (small multiples, shared axes)
    eps = report["episodes"]
    per = {
        n: np.array(
            [
                e["min_clearance"]
                for e in eps
                if e["controller"] == n and math.isfinite(e["min_clearance"])
            ]
        )
        for n in names
    }
    allc = np.concatenate([v for v in per.values() if len(v)] or [np.zeros(0)])
    fig, axes = plt.subplots(
        len(names), 1, figsize=(8, 1.1 + 1.25 * len(names)), sharex=True, squeeze=False
    )
    bins = np.linspace(allc.min(), allc.max(), 41) if len(allc) else 10
    if len(allc) and allc.min() == allc.max():
        bins = np.linspace(allc.min() - 0.5, allc.max() + 0.5, 41)
    top = 0
    for j, name in enumerate(names):
        ax = axes[j][0]
        c = per[name]
        if len(c):
            h, *_ = ax.hist(c, bins=bins, color=colors[j], alpha=0.85)
            top = max(top, h.max())
            ax.axvline(np.median(c), color="k", ls="--", lw=1)
            inside = float(np.mean(c < 0.0))
            ax.text(
                0.99,
                0.9,
                f"{name}: median {np.median(c):.2f} m, inside an obstacle in {100 * inside:.0f}%",
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=9,
            )
        else:
            ax.text(0.5, 0.5, f"{name}: no obstacle", transform=ax.transAxes, ha="center")
        ax.axvline(0.0, color="k", lw=1.2)
        ax.set_ylabel("episodes", fontsize=8)
    for j in range(len(names)):
        axes[j][0].set_ylim(0, max(top, 1) * 1.25)
    axes[-1][0].set_xlabel(
        "closest approach to an obstacle over the episode (m); < 0: inside one; dashed: median"
    )
    axes[0][0].set_title(f"Minimum obstacle clearance, {cfg['episodes']} fields: {where}")
    fig.tight_layout()
    files.append(out / "clearance_hist.png")
    save_figure(fig, files[-1], dpi=120)
    plt.close(fig)

    # 3. the same fields under each controller
    succ = {n: {e["seed"]: e["success"] for e in eps if e["controller"] == n} for n in names}
    seeds = sorted(succ[names[0]])
    differ = [s for s in seeds if len({succ[n].get(s) for n in names}) > 1]
    chosen = (differ + [s for s in seeds if s not in differ])[:n_fields]
    base = dict(base_kwargs or {"formation": cfg["formation"], "field": cfg["field"]})
    if cfg.get("n_agents") is not None:
        base["n_agents"] = cfg["n_agents"]
    ctrls = [resolve(n, cfg["formation"], cfg["field"]) for n in names]
    runs = [[trajectory(c, s, base, cfg["max_episode_steps"]) for c in ctrls] for s in chosen]
    # one scale for every panel: the largest extent of any field (paths and obstacles)
    centers, span = [], 1.0
    for row in runs:
        pts = [p.reshape(-1, 2) for _, p, _ in row]
        scn = row[0][0]
        obs = np.asarray(scn.obstacles, dtype=float).reshape(-1, 3)
        lo = np.min([p.min(axis=0) for p in pts], axis=0)
        hi = np.max([p.max(axis=0) for p in pts], axis=0)
        if len(obs):
            lo = np.minimum(lo, (obs[:, :2] - obs[:, 2:]).min(axis=0))
            hi = np.maximum(hi, (obs[:, :2] + obs[:, 2:]).max(axis=0))
        centers.append((lo + hi) / 2)
        span = max(span, float(np.max(hi - lo)))
    half = 0.55 * span
    bar = _scale_bar_length(span)
    fig, axes = plt.subplots(
        len(chosen),
        len(ctrls),
        figsize=(3.0 * len(ctrls), 3.0 * len(chosen) + 0.9),
        squeeze=False,
    )
    for i, (s, row) in enumerate(zip(chosen, runs, strict=True)):
        cx, cy = centers[i]
        for j, (c, (scn, pos, ok)) in enumerate(zip(ctrls, row, strict=True)):
            ax = axes[i][j]
            for ox, oy, r in scn.obstacles:
                ax.add_patch(Circle((ox, oy), r, color="0.65", zorder=1))
            co = set(scn.coleaders.tolist())
            for a in range(pos.shape[1]):
                color = "tab:red" if a in co else "tab:blue"
                ax.plot(pos[:, a, 0], pos[:, a, 1], lw=0.8, color=color, zorder=2)
            ax.plot(pos[0, :, 0], pos[0, :, 1], "o", mfc="none", mec="k", ms=3.5, mew=0.8, zorder=3)
            ax.plot(pos[-1, :, 0], pos[-1, :, 1], "o", color="k", ms=1.8, zorder=4)
            g = scn.goals
            ax.plot(g[:, 0], g[:, 1], "+", color="tab:green", ms=6, mew=1.2, zorder=5)
            ax.set_xlim(cx - half, cx + half)
            ax.set_ylim(cy - half, cy + half)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            x0, y0 = cx - half + 0.06 * span, cy - half + 0.06 * span
            ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=2, solid_capstyle="butt")
            ax.text(
                x0 + bar / 2, y0 + 0.02 * span, f"{bar:g} m", ha="center", va="bottom", fontsize=7
            )
            verdict = "success" if ok else "fail"
            ax.set_title(
                f"{c.name}\nfield {s}: {verdict}", fontsize=8, color="k" if ok else "tab:red"
            )
    interior = any(len(scn.coleaders) < scn.n for row in runs for scn, _, _ in row)
    handles = [
        Line2D([], [], color="tab:red", lw=1.2, label="co-leader path"),
        *([Line2D([], [], color="tab:blue", lw=1.2, label="interior robot path")] * interior),
        Line2D([], [], ls="none", marker="o", mfc="none", mec="k", label="start"),
        Line2D([], [], ls="none", marker="o", color="k", ms=3, label="end"),
        Line2D([], [], ls="none", marker="+", color="tab:green", ms=8, mew=1.5, label="goal"),
        Circle((0, 0), 1, color="0.65", label="obstacle"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f"The same fields under each controller: {where}", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    files.append(out / "fields_grid.png")
    save_figure(fig, files[-1], dpi=110)
    plt.close(fig)
    return files
