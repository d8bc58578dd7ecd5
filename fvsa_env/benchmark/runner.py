"""Running the benchmark: every controller on the same fields, through the native vector env.

Seed ranges (disjoint; never tune on the evaluation seeds):

| use | seeds |
|---|---|
| training | drawn from the env's seed stream: numbers in [2^62, 2^63) |
| validation (gain sweep, checkpoint selection) | 1 000 000 … 1 009 999 |
| evaluation (this benchmark's default) | 2 000 000 … |

The episodes themselves are played by :mod:`.episodes`; with ``scenarios`` (files or
:class:`~fvsa_env.Scenario` objects) every controller plays each scenario once instead of
the preset's random fields.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .. import conditions
from .._core import MAX_EPISODE_STEPS
from ..controllers import DEFAULT_CONTROLLERS, Controller, check_controller, resolve
from ..controllers import split_controllers as split_controllers
from ..gains import gains_source, is_tuned, law_gains
from ..scenario import Scenario
from .episodes import run_episodes
from .summary import paired_tests, summarize

EVALUATION_SEED = 2_000_000


def _scenario_runs(
    resolved_by_file: list[list[Controller]],
    files: list[tuple[str, Scenario]],
    seed: int,
    base: dict[str, Any],
    threads: int,
    max_episode_steps: int | None,
    bar: Any,
    done: dict[str, set[int]],
    on_record: Callable[[dict], None] | None,
) -> tuple[dict[str, list[dict]], dict[str, float]]:
    """Each controller on each scenario once, at the scenario's dt for its duration (or
    ``max_episode_steps``, if given); scenario k's record has seed ``seed + k`` (the
    pairing key of the tests) and the scenario's name. Episodes in ``done`` are not
    played again."""
    by: dict[str, list[dict]] = {c.name: [] for c in resolved_by_file[0]}
    timing: dict[str, float] = dict.fromkeys(by, 0.0)
    for k, ((label, scn), ctrls) in enumerate(zip(files, resolved_by_file, strict=True)):
        steps = max_episode_steps or int(round(scn.duration / scn.dt))

        def named(r: dict, label: str = label) -> None:
            r["scenario"] = label
            if on_record is not None:
                on_record(r)

        for c in ctrls:
            t0 = time.perf_counter()
            kw = base | {"scenario": scn, "dt": scn.dt}
            recs = run_episodes(
                c,
                [seed + k],
                kw,
                1,
                threads,
                steps,
                bar,
                done=done.get(c.name, ()),
                on_record=named,
            )
            by[c.name].extend(recs)
            timing[c.name] += time.perf_counter() - t0
    return by, timing


def evaluate(
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    episodes: int = 300,
    seed: int = EVALUATION_SEED,
    field: Any = "medium",
    formation: Any = "pentagon",
    n_agents: int | None = None,
    num_envs: int = 64,
    threads: int = 0,
    max_episode_steps: int | None = None,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    ray: str | None = None,
    ray_cpus: int | None = None,
    scenarios: Sequence[str | Path | Scenario] | None = None,
    kept: Sequence[dict] = (),
    on_record: Callable[[dict], None] | None = None,
    trust_checkpoints: bool = False,
    condition: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns ``{"config", "controllers", "paired", "episodes",
    "seconds"}``.

    ``controllers``: names of :func:`fvsa_env.controllers.resolve`. ``field`` and
    ``formation``: preset names or parameter dicts (``{"preset": "dense", "n_obstacles":
    9}``), as the env takes them. ``scenarios``: scenario files (or objects) to play instead
    of random fields, each once per controller (``episodes`` is then their number; each
    controller runs on the scenario's own gains, at its dt, for its duration unless
    ``max_episode_steps`` is given; without scenarios it defaults to
    ``_core.MAX_EPISODE_STEPS``). ``ray``: shard the fields over Ray tasks
    (:mod:`fvsa_env.benchmark.ray_eval`): ``"local"`` (a local instance of ``ray_cpus``
    CPUs), ``"auto"`` or ``"host:port"``. Same results; the timings are then each
    controller's summed task seconds. ``trust_checkpoints``: SB3 checkpoints may be
    unpickled (see :func:`fvsa_env.controllers.resolve`); off, nothing is.

    ``kept``: episode records already played by this same run (an interrupted one's, read
    back from its CSV): they are not played again, and the report is the one an
    uninterrupted run gives, record for record. ``on_record`` is called with each new
    record as its episode ends. ``seconds`` (each controller's wall time, of this call's
    episodes only) is not part of the results: ``write_json`` leaves it out, so the file
    depends on the inputs alone.

    ``condition``: a benchmark condition (:mod:`fvsa_env.conditions`) whose env keywords
    every controller gets (over its own), the analytic variants on the gains tuned under it
    where there are (:func:`fvsa_env.gains.law_gains`); every record then has the column
    ``condition``, and the config the condition, its keywords and the analytic law's
    gains. None (the default) is the run without one: the records and config of before."""
    if isinstance(controllers, str):
        controllers = split_controllers(controllers)
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"controllers: listed twice in {list(controllers)}")
    base = {"formation": formation, "field": field, **(env_kwargs or {})}
    if n_agents is not None:
        base["n_agents"] = n_agents
    files: list[tuple[str, Scenario]] = []
    if scenarios is not None:
        if ray is not None:
            raise ValueError("scenarios: not with ray (each scenario is one episode)")
        files = [(str(f), f if isinstance(f, Scenario) else Scenario.load(f)) for f in scenarios]
        if not files:
            raise ValueError("scenarios: expected at least one scenario file")
        episodes = len(files)
        base = {k: v for k, v in base.items() if k not in ("formation", "field", "n_agents")}
    if episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    cond = None if condition is None else conditions.condition(condition)
    if cond is not None:
        on_record = _tagged(cond.name, on_record)
    steps = MAX_EPISODE_STEPS if max_episode_steps is None else int(max_episode_steps)
    if files:
        resolved_by_file = [
            [
                resolve(c, scenario=scn, trust=trust_checkpoints, condition=condition)
                for c in controllers
            ]
            for _, scn in files
        ]
        for (_, scn), ctrls in zip(files, resolved_by_file, strict=True):
            for c in ctrls:  # every controller fits every scenario before any episode runs
                check_controller(c, base | {"scenario": scn, "dt": scn.dt})
        resolved = resolved_by_file[0]
    else:
        resolved = [
            resolve(c, formation, field, trust=trust_checkpoints, condition=condition)
            for c in controllers
        ]
        for c in resolved:  # every controller fits the formation before any episode runs
            check_controller(c, base)
    seeds = list(range(seed, seed + episodes))
    done = _kept_by_controller(kept, [c.name for c in resolved], seeds)
    bar = None
    if progress:
        try:
            from tqdm.auto import tqdm

            left = episodes * len(resolved) - sum(len(d) for d in done.values())
            bar = tqdm(total=left, desc="episodes", unit="ep", leave=False)
        except ImportError:
            bar = None
    by: dict[str, list[dict]] = {}
    timing: dict[str, float] = {}
    try:
        if files:
            by, timing = _scenario_runs(
                resolved_by_file,
                files,
                seed,
                base,
                threads,
                max_episode_steps,
                bar,
                {n: set(d) for n, d in done.items()},
                on_record,
            )
        elif ray is not None:
            from .ray_eval import run_controllers

            by, timing = run_controllers(
                ray,
                resolved,
                seeds,
                base,
                formation,
                field,
                num_envs,
                steps,
                bar,
                ray_cpus,
                done={n: set(d) for n, d in done.items()},
                on_record=on_record,
                trust=trust_checkpoints,
                condition=condition,
            )
        else:
            for c in resolved:
                t0 = time.perf_counter()
                by[c.name] = run_episodes(
                    c,
                    seeds,
                    base,
                    num_envs,
                    threads,
                    steps,
                    bar,
                    done=done[c.name],
                    on_record=on_record,
                )
                timing[c.name] = time.perf_counter() - t0
    finally:
        if bar is not None:
            bar.close()  # (a bar left on the terminal line would take the next message)
    for name, recs in by.items():  # the kept episodes and the new ones, in seed order
        recs.extend(done[name].values())
        recs.sort(key=lambda r: r["seed"])
        if cond is not None:  # (the ones a Ray task returned too)
            for r in recs:
                r["condition"] = cond.name
    report: dict[str, Any] = {
        "config": {
            "controllers": list(controllers),
            "descriptions": {c.name: c.description for c in resolved},
            "env_kwargs": {c.name: c.env_kwargs for c in resolved},
            "episodes": episodes,
            "seed": seed,
            "seeds": [seed, seed + episodes - 1],
            "field": None if files else field,
            "formation": None if files else formation,
            "n_agents": None if files else n_agents,
            "scenarios": [label for label, _ in files] or None,
            "gains_tuned_for_preset": False if files else is_tuned(formation, field),
            "gains_source": "each scenario's own" if files else gains_source(formation, field),
            "num_envs": num_envs,
            "max_episode_steps": max_episode_steps if files else steps,
            "success": "every agent within goal_tolerance (0.05 m) of its goal and slower than "
            "0.1 m/s before the time limit, and no obstacle contact in the episode: safe and "
            "converged",
            "safe": "no obstacle contact in the episode",
            "converged": "every agent within goal_tolerance (0.05 m) of its goal and slower "
            "than 0.1 m/s before the time limit",
            "reached": "every agent within goal_tolerance (0.05 m) of its goal at the end of "
            "the episode (no speed test)",
        },
        "controllers": {name: summarize(recs) for name, recs in by.items()},
        "paired": paired_tests(by),
        "episodes": [r for recs in by.values() for r in recs],
        "seconds": timing,
    }
    if cond is not None:
        report["config"]["condition"] = {
            "name": cond.name,
            "env_kwargs": cond.kwargs(),
            "meaning": cond.meaning,
            "analytic_gains": "each scenario's own"
            if files
            else law_gains(cond.name, formation, field)[1],
        }
    return report


def _tagged(name: str, on_record: Callable[[dict], None] | None) -> Callable[[dict], None]:
    """``on_record`` that first puts the condition ``name`` in the record."""

    def tag(r: dict) -> None:
        r["condition"] = name
        if on_record is not None:
            on_record(r)

    return tag


def _kept_by_controller(
    kept: Sequence[dict], names: list[str], seeds: list[int]
) -> dict[str, dict[int, dict]]:
    """The kept records by controller and seed; one of another run (a controller or a seed
    this run does not play, or an episode twice) is a ``ValueError`` naming it."""
    out: dict[str, dict[int, dict]] = {n: {} for n in names}
    first, last = seeds[0], seeds[-1]
    for r in kept:
        name, s = r.get("controller"), r.get("seed")
        if name not in out:
            raise ValueError(f"kept episodes: controller {name!r} is not one of this run's {names}")
        if not isinstance(s, int) or not first <= s <= last:
            raise ValueError(f"kept episodes: seed {s!r} is not in this run's [{first}, {last}]")
        if s in out[name]:
            raise ValueError(f"kept episodes: {name} on seed {s} twice")
        out[name][s] = r
    return out
