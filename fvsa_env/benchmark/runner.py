"""Running the benchmark: every controller on the same fields, through the native vector env.

Field k is ``Scenario.random(k, formation, field)`` (with the controller's gains), the
episode an env reset with ``seed=k`` plays. Episodes run in waves of ``num_envs``
consecutive seeds.

Seed ranges (disjoint; never tune on the evaluation seeds):

| use | seeds |
|---|---|
| training | drawn from the env's seed stream: numbers in [2^62, 2^63) |
| validation (gain sweep, checkpoint selection) | 1 000 000 … 1 009 999 |
| evaluation (this benchmark's default) | 2 000 000 … |

Per episode: success (every agent within ``goal_tolerance`` of its goal and slow before the
time limit, with no obstacle contact), obstacle contact (any agent; co-leaders and interior
agents apart), inter-agent contact, min clearance, min pair distance, time to converge,
control effort, formation error, path length (:func:`record`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..gains import gains_source, is_tuned
from .controllers import (
    DEFAULT_CONTROLLERS,
    Controller,
    act,
    check_controller,
    resolve,
    split_controllers,
)
from .summary import paired_tests, summarize

VALIDATION_SEEDS = (1_000_000, 1_010_000)

EVALUATION_SEED = 2_000_000


def record(controller: str, seed: int, success: bool, m: dict[str, float], steps: int) -> dict:
    """One episode's row of the benchmark from its end-of-episode metrics."""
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
        "min_obstacle_clearance": float(m["min_obstacle_clearance"]),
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


def run_episodes(
    c: Controller,
    seeds: Sequence[int],
    base_kwargs: dict[str, Any],
    num_envs: int = 64,
    threads: int = 0,
    max_episode_steps: int = 600,
    progress: Any = None,
    server: str | None = None,
) -> list[dict]:
    """Play one episode per seed with controller ``c``; one record per episode. With
    ``server`` ("host:port"), the episodes step on that environment server (same records)."""
    from .._entry import make_vector_env

    seeds = list(seeds)
    k = max(1, min(num_envs, len(seeds)))
    venv = make_vector_env(
        num_envs=k,
        server=server,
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
            obs, _r, term, trunc, info = venv.step(act(c, obs, n_slots, act_dim))
            steps += live
            ended = (term | trunc) & live
            for i in np.flatnonzero(ended):
                m = {key: float(v[i]) for key, v in info["metrics"].items()}
                records.append(
                    record(c.name, wave[i], bool(info["is_success"][i]), m, int(steps[i]))
                )
                if progress is not None:
                    progress.update(1)
            live &= ~ended
    venv.close()
    return records


def preset_rates(
    c: Controller,
    presets: Sequence[str],
    episodes: int,
    seed: int = VALIDATION_SEEDS[0],
    threads: int = 1,
) -> list[dict]:
    """Play ``episodes`` consecutive fields from ``seed`` of every preset with ``c``: one
    row per preset, its name and its rates of success and of obstacle, interior and agent
    contact (the training scripts' validation curves). A preset is ``"formation/field"``,
    or ``"formation/field/nN"`` for N agents."""
    seeds = range(seed, seed + episodes)
    rows = []
    for preset in presets:
        formation, field, *size = preset.split("/")
        base: dict[str, Any] = {"formation": formation, "field": field}
        if size:
            base["n_agents"] = int(size[0].removeprefix("n"))
        recs = run_episodes(c, seeds, base, threads=threads)
        rows.append(
            {
                "preset": preset,
                **{
                    f"{key}_rate": float(np.mean([r[key] for r in recs]))
                    for key in (
                        "success",
                        "obstacle_collision",
                        "interior_collision",
                        "agent_collision",
                    )
                },
            }
        )
    return rows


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
        controllers = split_controllers(controllers)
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
    timing: dict[str, float] = {}
    if ray is not None:
        from ..ray_eval import run_controllers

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
