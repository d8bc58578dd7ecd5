"""Playing episodes: one record per episode from the native vector env.

Field k is ``Scenario.random(k, formation, field)`` (with the controller's gains), the
episode an env reset with ``seed=k`` plays; episodes run in waves of ``num_envs``
consecutive seeds. A fixed scenario (``scenario`` in the env keywords) plays the same field
whatever the seed. Per episode: success (every agent within ``goal_tolerance`` of its goal
and slow before the time limit, with no obstacle contact) and its two parts, safe (no
obstacle contact) and converged (within ``goal_tolerance`` and slow before the time limit),
reached (every agent within ``goal_tolerance`` at the end, whatever its speed), obstacle contact (any agent;
co-leaders and interior agents apart), inter-agent contact, min clearance, min pair
distance, time to converge, control effort, formation error, path length (:func:`record`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Iterator, Sequence
from typing import Any

import numpy as np

from .._core import MAX_EPISODE_STEPS, env_defaults
from ..controllers import Controller

#: the goal tolerance of ``reached`` when the env keywords do not set one (m)
DEFAULT_GOAL_TOLERANCE: float = float(env_defaults()["goal_tolerance"])

#: the validation seeds (gain sweep, checkpoint selection): [first, end)
VALIDATION_SEEDS = (1_000_000, 1_010_000)


def record(
    controller: str,
    seed: int,
    success: bool,
    m: dict[str, float],
    steps: int,
    converged: bool,
    goal_tolerance: float = DEFAULT_GOAL_TOLERANCE,
) -> dict:
    """One episode's row of the benchmark from its end-of-episode metrics. ``converged``:
    the episode ended on the convergence test (every agent within ``goal_tolerance`` of its
    goal and slow); success is converged and safe."""
    ttc = m["time_to_converge"]
    safe = m["obstacle_contacts"] == 0
    return {
        "controller": controller,
        "seed": int(seed),
        "success": bool(success),
        "safe": bool(safe),
        "reached": bool(m["final_goal_error"] < goal_tolerance),
        "converged": bool(converged),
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


#: The columns of an episode record (:func:`record`), in order, with their types: what
#: :func:`parse_record` reads back from a CSV row.
RECORD_TYPES: dict[str, type] = {
    "controller": str,
    "seed": int,
    "success": bool,
    "safe": bool,
    "reached": bool,
    "converged": bool,
    "obstacle_collision": bool,
    "coleader_collision": bool,
    "interior_collision": bool,
    "agent_collision": bool,
    "obstacle_contacts": int,
    "agent_contacts": int,
    "min_obstacle_clearance": float,
    "min_clearance_coleaders": float,
    "min_clearance_interior": float,
    "min_pair_distance": float,
    "time_to_converge": float,  # empty: never converged (None)
    "control_effort": float,
    "formation_error": float,
    "path_length": float,
    "final_goal_error": float,
    "steps": int,
    "scenario": str,  # with scenario files only: the file played
    "condition": str,  # with a benchmark condition only: its name
}


def parse_record(row: dict[str, str]) -> dict[str, Any]:
    """An episode record from a CSV row as :func:`fvsa_env.benchmark.write_csv` writes it:
    the same values, bit for bit (floats are written in their shortest exact form). A key
    or a value that is not a record's is a ``ValueError`` naming it."""
    out: dict[str, Any] = {}
    for key, text in row.items():
        kind = RECORD_TYPES.get(key)
        if kind is None:
            raise ValueError(f"column {key!r}: not a column of the episode records")
        if text is None:
            raise ValueError(f"column {key!r}: missing in a row")
        try:
            if kind is bool:
                if text not in ("True", "False"):
                    raise ValueError(text)
                out[key] = text == "True"
            elif kind is float and text == "" and key == "time_to_converge":
                out[key] = None
            else:
                out[key] = kind(text)
        except ValueError:
            raise ValueError(f"column {key!r}: {text!r} is not a {kind.__name__}") from None
    return out


def waves(seeds: Sequence[int], num_envs: int) -> Iterator[list[int]]:
    """The waves in which :func:`run_episodes` plays ``seeds``: runs of ``num_envs``
    consecutive seeds (the last one shorter), each in one vector env of
    ``min(num_envs, len(seeds))`` environments."""
    k = max(1, min(num_envs, len(seeds)))
    for start in range(0, len(seeds), k):
        yield list(seeds[start : start + k])


def run_episodes(
    c: Controller,
    seeds: Sequence[int],
    base_kwargs: dict[str, Any],
    num_envs: int = 64,
    threads: int = 0,
    max_episode_steps: int = MAX_EPISODE_STEPS,
    progress: Any = None,
    server: str | None = None,
    done: Collection[int] = (),
    on_record: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Play one episode per seed with controller ``c``; one record per episode. With
    ``server`` ("host:port"), the episodes step on that environment server (same records).

    ``done``: seeds already played (an interrupted run's): a wave of them all is skipped,
    and a wave with some of them is played whole, as it was, so that every batch the
    controller sees is the one of an uninterrupted run, but their records are left out.
    ``on_record`` is called with each record as its episode ends (the streamed CSV)."""
    from .._entry import make_vector_env

    seeds = list(seeds)
    done = set(done)
    k = max(1, min(num_envs, len(seeds)))
    todo = [w for w in waves(seeds, num_envs) if not done.issuperset(w)]
    if not todo:
        return []
    venv = make_vector_env(
        num_envs=k,
        server=server,
        threads=threads,
        max_episode_steps=max_episode_steps,
        **{**base_kwargs, **c.env_kwargs, "info_dicts": True},
    )
    kw = {**base_kwargs, **c.env_kwargs}
    c.bind(venv.n_slots, venv.single_action_space.shape[0], kw.get("dt"))
    goal_tolerance = float(kw.get("goal_tolerance") or DEFAULT_GOAL_TOLERANCE)
    stop_on_contact = bool(kw.get("terminate_on_collision"))
    records: list[dict] = []

    try:
        for wave in todo:
            if wave != list(range(wave[0], wave[0] + len(wave))):
                raise ValueError("seeds must be consecutive integers")
            obs, _ = venv.reset(seed=wave[0])
            c.reset(None, [venv.scenario(i) for i in range(k)] if c.needs_scenarios else None)
            live = np.zeros(k, dtype=bool)
            live[: len(wave)] = True
            steps = np.zeros(k, dtype=int)
            while live.any():
                # a row that has ended plays on unrecorded (autoreset) until the wave is over;
                # its controller is not reset, so its actions there are the old episode's
                obs, _r, term, trunc, info = venv.step(c.act(obs))
                steps += live
                ended = (term | trunc) & live
                for i in np.flatnonzero(ended):
                    if wave[i] in done:
                        continue
                    m = {key: float(v[i]) for key, v in info["metrics"].items()}
                    success = bool(info["is_success"][i])
                    # terminated on the convergence test: every termination but one on a
                    # contact (terminate_on_collision) that did not also converge
                    converged = success or (
                        bool(term[i]) and not (stop_on_contact and bool(info["collided"][i]))
                    )
                    rec = record(
                        c.name, wave[i], success, m, int(steps[i]), converged, goal_tolerance
                    )
                    records.append(rec)
                    if on_record is not None:
                        on_record(rec)
                    if progress is not None:
                        progress.update(1)
                live &= ~ended
    finally:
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
