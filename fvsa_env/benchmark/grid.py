"""The benchmark over a grid of presets: every formation × field, the same fields for every
controller of a preset (paired), McNemar's exact test against the tuned analytic law.

``run_grid`` plays ``episodes`` evaluation fields (2_000_000 ...) of each preset with each
controller and returns ``{"config", "presets": {preset: {"controllers": summaries,
"paired": tests}}}``; ``format_grid`` prints one row per preset and controller (success,
obstacle, interior and agent contact, p against ``analytic``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from .. import presets
from ..controllers import Controller, check_controller, resolve
from ..gains import gains_source
from ..report import format_p
from .episodes import run_episodes
from .runner import EVALUATION_SEED
from .summary import paired_tests, summarize

#: the engine's presets, in its order (no empty field: it has nothing to avoid)
FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS
PRESETS = tuple(f"{f}/{fl}" for f in FORMATIONS for fl in FIELDS)
#: the controllers of the grid; ``all-avoid`` only where there are interior robots
CONTROLLERS = ("analytic", "learned", "ppo-dnu-pentagon", "planner")
INTERIOR = ("grid", "ring")


def controller(name: str, formation: str, field: str, trust: bool = False) -> Controller:
    """A grid controller, by its name (``LABEL=NAME`` for one shown as LABEL,
    ``seed1=learned=runs/.../best.pt``); ``trust`` as :func:`fvsa_env.controllers.resolve`
    takes it."""
    return resolve(name, formation, field, trust=trust)


def run_grid(
    presets: Sequence[str] = PRESETS,
    controllers: Sequence[str] = CONTROLLERS,
    episodes: int = 300,
    seed: int = EVALUATION_SEED,
    all_avoid_where_interior: bool = True,
    num_envs: int = 64,
    threads: int = 0,
    log: Any = None,
    trust_checkpoints: bool = False,
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "config": {
            "episodes": episodes,
            "seeds": [seed, seed + episodes - 1],
            "controllers": [n.partition("=")[0] if "=" in n else n for n in controllers],
            "success": "every agent within 0.05 m of its goal and slower than 0.1 m/s before "
            "30 s, and no obstacle contact in the episode",
            "test": "McNemar exact (two-sided), paired by field, on success, against analytic",
        },
        "presets": {},
    }
    seeds = range(seed, seed + episodes)
    for preset in presets:
        formation, field = preset.split("/")
        names = list(controllers)
        if all_avoid_where_interior and formation in INTERIOR and "all-avoid" not in names:
            names.append("all-avoid")
        by: dict[str, list[dict]] = {}
        seconds: dict[str, float] = {}
        base = {"formation": formation, "field": field}
        skipped: dict[str, str] = {}
        for name in names:
            c = controller(name, formation, field, trust_checkpoints)
            try:  # a policy for other formations (the pentagon specialist) sits this one out
                check_controller(c, base)
            except ValueError as e:
                skipped[c.name] = str(e)
                continue
            t0 = time.perf_counter()
            by[c.name] = sorted(
                run_episodes(c, seeds, base, num_envs=num_envs, threads=threads),
                key=lambda r: r["seed"],
            )
            seconds[c.name] = round(time.perf_counter() - t0, 1)
        outcomes = {n: _outcomes(r) for n, r in by.items()}
        out["presets"][preset] = {
            "gains_source": gains_source(formation, field),
            "seconds": seconds,
            "controllers": {n: summarize(r, n_boot=200) for n, r in by.items()},
            "paired": _paired(outcomes),
            "outcomes": outcomes,
            "skipped": skipped,
        }
        if log is not None:
            log(format_grid(out, [preset]))
    return out


#: per-episode outcomes kept in the report (as strings of 0/1, one character per field)
OUTCOMES = ("success", "obstacle_collision", "interior_collision", "agent_collision")


def _outcomes(records: list[dict]) -> dict[str, Any]:
    out: dict[str, Any] = {"seeds": [records[0]["seed"], records[-1]["seed"]]}
    if [r["seed"] for r in records] != list(range(out["seeds"][0], out["seeds"][1] + 1)):
        raise ValueError("outcomes: the records must cover consecutive seeds")
    for k in OUTCOMES:
        out[k] = "".join("1" if r[k] else "0" for r in records)
    return out


def _records(o: dict[str, Any]) -> list[dict]:
    first = o["seeds"][0]
    return [
        {"seed": first + i, **{k: o[k][i] == "1" for k in OUTCOMES}}
        for i in range(len(o["success"]))
    ]


def _paired(outcomes: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """McNemar against ``analytic`` for every other controller, from the kept outcomes."""
    if "analytic" not in outcomes:
        return []
    by = {n: _records(o) for n, o in outcomes.items()}
    return [t for t in paired_tests(by) if "analytic" in (t["a"], t["b"])]


def merge(reports: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One report from runs of the same fields with different controllers (the paired
    tests are recomputed from the kept per-episode outcomes)."""
    out: dict[str, Any] = {"config": dict(reports[0]["config"]), "presets": {}}
    names: list[str] = []
    for r in reports:
        if r["config"]["seeds"] != out["config"]["seeds"]:
            raise ValueError("merge: the runs played different fields")
        names += [n for n in r["config"]["controllers"] if n not in names]
        for preset, e in r["presets"].items():
            m = out["presets"].setdefault(
                preset,
                {"gains_source": e["gains_source"], "seconds": {}, "controllers": {},
                 "outcomes": {}},
            )  # fmt: skip
            m.setdefault("skipped", {})
            for key in ("seconds", "controllers", "outcomes", "skipped"):
                m[key].update(e.get(key, {}))
    out["config"]["controllers"] = names
    for m in out["presets"].values():
        m["paired"] = _paired(m["outcomes"])
    return out


def _p_against_analytic(entry: dict[str, Any], name: str) -> dict[str, Any] | None:
    for t in entry["paired"]:
        if {t["a"], t["b"]} == {"analytic", name}:
            return t
    return None


def format_grid(report: dict[str, Any], presets: Sequence[str] | None = None) -> str:
    """One line per preset and controller."""
    lines = []
    head = (
        f"{'preset':16s} {'controller':11s} {'success':>8s} {'obstacle':>9s} {'interior':>9s} "
        f"{'agent':>6s} {'won/lost vs analytic':>21s} {'p (McNemar)':>12s}"
    )
    lines.append(head)
    lines.append("-" * len(head))
    for preset in presets or report["presets"]:
        entry = report["presets"][preset]
        for name, s in entry["controllers"].items():
            t = _p_against_analytic(entry, name)
            if t is None:
                wl, p = "", ""
            else:
                won = t["only_b_succeeds"] if t["b"] == name else t["only_a_succeeds"]
                lost = t["only_a_succeeds"] if t["b"] == name else t["only_b_succeeds"]
                wl, p = f"{won}/{lost}", format_p(t["p_value"], ".2g")
            lines.append(
                f"{preset:16s} {name:11s} {100 * s['success_rate']:7.1f}% "
                f"{100 * s['obstacle_collision_rate']:8.1f}% "
                f"{100 * s['interior_collision_rate']:8.1f}% "
                f"{100 * s['agent_collision_rate']:5.1f}% {wl:>21s} {p:>12s}"
            )
    return "\n".join(lines)
