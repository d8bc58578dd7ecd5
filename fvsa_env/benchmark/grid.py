"""The benchmark over a grid of presets: every formation × field, the same fields for every
controller of a preset (paired), McNemar's exact test against the tuned analytic law.

``run_grid`` plays ``episodes`` evaluation fields (2_000_000 ...) of each preset with each
controller and returns ``{"config", "presets": {preset: {"controllers": summaries,
"paired": tests}}}``; ``format_grid`` prints one row per preset and controller (success,
obstacle, interior and agent contact, p against ``analytic``).

``run_conditions`` plays that grid under each of several benchmark conditions
(:mod:`fvsa_env.conditions`), ``{"config", "conditions": {name: run_grid's report}}``, and
``format_conditions`` prints per preset a table of controllers × conditions (success, and
won/lost and p against ``analytic`` under the same condition).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import conditions, presets
from ..controllers import Controller, check_controller, resolve
from ..gains import law_gains
from ..report import format_p
from .episodes import run_episodes
from .runner import EVALUATION_SEED
from .summary import holm, paired_tests, summarize

#: the engine's presets, in its order (no empty field: it has nothing to avoid)
FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS
PRESETS = tuple(f"{f}/{fl}" for f in FORMATIONS for fl in FIELDS)
#: the controllers of the grid; ``all-avoid`` only where there are interior robots
CONTROLLERS = ("analytic", "learned", "ppo-dnu-pentagon", "planner", "replanner")
INTERIOR = ("grid", "ring")
#: the baselines every other controller of a preset is tested against (where they ran):
#: the tuned law, and the non-learned replanner on the same observation
BASELINES = ("analytic", "replanner")


def controller(
    name: str, formation: str, field: str, trust: bool = False, condition: str | None = None
) -> Controller:
    """A grid controller, by its name (``LABEL=NAME`` for one shown as LABEL,
    ``seed1=learned=runs/.../best.pt``); ``trust`` and ``condition`` as
    :func:`fvsa_env.controllers.resolve` takes them."""
    return resolve(name, formation, field, trust=trust, condition=condition)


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
    condition: str | None = None,
) -> dict[str, Any]:
    """The grid (see the module docstring); under benchmark ``condition`` (None: none) every
    controller gets its env keywords, and the config says which."""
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
    if condition is not None:
        out["config"]["condition"] = condition
        out["config"]["condition_env_kwargs"] = conditions.condition(condition).kwargs()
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
            c = controller(name, formation, field, trust_checkpoints, condition)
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
            "gains_source": law_gains(condition, formation, field)[1],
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
    """McNemar against each of :data:`BASELINES` that ran, for every other controller, from
    the kept outcomes."""
    if not any(b in outcomes for b in BASELINES):
        return []
    by = {n: _records(o) for n, o in outcomes.items()}
    return [t for t in paired_tests(by) if t["a"] in BASELINES or t["b"] in BASELINES]


def paired_test(entry: dict[str, Any], name: str, baseline: str) -> dict[str, Any] | None:
    """The paired test of ``name`` against ``baseline`` in a preset's entry (recomputed from
    its kept outcomes, so a report written before a baseline was tested has it too), with
    ``won`` and ``lost`` from ``name``'s side; None where either did not run."""
    outcomes = entry.get("outcomes", {})
    if name == baseline or name not in outcomes or baseline not in outcomes:
        return None
    by = {n: _records(outcomes[n]) for n in (baseline, name)}
    (t,) = paired_tests(by)
    return {**t, "won": t["only_b_succeeds"], "lost": t["only_a_succeeds"]}


def holm_across_presets(
    report: dict[str, Any], name: str, baseline: str
) -> dict[str, dict[str, Any]]:
    """``{preset: test}`` of ``name`` against ``baseline`` on every preset of a
    :func:`run_grid` report where both ran (:func:`paired_test`), each with ``p_holm``:
    its McNemar p adjusted by Holm's method over those presets (one family per controller
    and baseline)."""
    tests = {
        preset: t
        for preset, e in report["presets"].items()
        if (t := paired_test(e, name, baseline)) is not None
    }
    adjusted = holm([t["p_value"] for t in tests.values()])
    return {p: {**t, "p_holm": a} for (p, t), a in zip(tests.items(), adjusted, strict=True)}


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


def run_conditions(
    presets: Sequence[str],
    controllers: Sequence[str],
    names: Sequence[str],
    log: Any = None,
    **grid: Any,
) -> dict[str, Any]:
    """The grid of ``presets`` × ``controllers`` under each benchmark condition of
    ``names``: ``{"config", "conditions": {name: run_grid's report}}``. Within a condition
    every controller plays the same fields (and the same seeds of the perturbations and
    randomization), so its tests are paired as the grid's; ``grid``: :func:`run_grid`'s
    other arguments."""
    out: dict[str, Any] = {"config": {}, "conditions": {}}
    for name in names:
        rep = run_grid(presets, controllers, condition=name, **grid)
        out["conditions"][name] = rep
        if log is not None:  # this condition's column, as it ends
            log(format_conditions({"conditions": {name: rep}}))
    first = out["conditions"][names[0]]["config"]
    out["config"] = {
        **{k: v for k, v in first.items() if k not in ("condition", "condition_env_kwargs")},
        "conditions": list(names),
        "condition_env_kwargs": {n: conditions.condition(n).kwargs() for n in names},
        "presets": list(presets),
    }
    return out


def merge_conditions(reports: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One report of :func:`run_conditions` from runs of the same fields with different
    controllers or conditions (each condition's grid merged by :func:`merge`)."""
    names: list[str] = []
    for r in reports:
        names += [n for n in r["config"]["conditions"] if n not in names]
    out: dict[str, Any] = {"config": dict(reports[0]["config"]), "conditions": {}}
    for n in names:
        out["conditions"][n] = merge([r["conditions"][n] for r in reports if n in r["conditions"]])
    out["config"]["conditions"] = names
    out["config"]["condition_env_kwargs"] = {
        n: out["conditions"][n]["config"].get("condition_env_kwargs", {}) for n in names
    }
    out["config"]["controllers"] = list(
        dict.fromkeys(c for g in out["conditions"].values() for c in g["config"]["controllers"])
    )
    return out


def condition_presets(report: dict[str, Any]) -> list[str]:
    """The presets of a :func:`run_conditions` report, in the order they first ran."""
    return list(dict.fromkeys(p for g in report["conditions"].values() for p in g["presets"]))


def condition_rows(
    report: dict[str, Any], preset: str, p_format: str = ".2g", emphasize: bool = False
) -> list[list[str]]:
    """The table of ``preset`` in a :func:`run_conditions` report: a header row
    (``controller`` and the conditions), then one row per controller (in the order they
    first ran) with a cell per condition: the success rate (%), and for every controller
    but analytic, against analytic under that condition, ``(won/lost, p)`` (McNemar's p in
    ``p_format``; with ``emphasize``, in bold where the controller does better at
    p < 0.05); "—" where it did not run."""

    def cell(entry: dict[str, Any], name: str) -> str:
        s = entry["controllers"][name]
        text = f"{100 * s['success_rate']:.1f}"
        t = _p_against_analytic(entry, name)
        if t is not None:
            won = t["only_b_succeeds"] if t["b"] == name else t["only_a_succeeds"]
            lost = t["only_a_succeeds"] if t["b"] == name else t["only_b_succeeds"]
            p = format_p(t["p_value"], p_format)
            better = s["success_rate"] > entry["controllers"]["analytic"]["success_rate"]
            if emphasize and better and t["p_value"] < 0.05:
                p = f"**{p}**"
            text += f" ({won}/{lost}, {p})"
        return text

    return _condition_table(report, preset, cell)


def _condition_table(report: dict[str, Any], preset: str, cell: Any) -> list[list[str]]:
    """A header row (``controller`` and the conditions), then one row per controller (in
    the order they first ran) with ``cell(entry, name)`` per condition ("—" where it did not
    run)."""
    conds = list(report["conditions"])
    cells: dict[str, dict[str, str]] = {}
    for cond, grid in report["conditions"].items():
        entry = grid["presets"].get(preset)
        if entry is None:
            continue
        for name in entry["controllers"]:
            cells.setdefault(name, {})[cond] = cell(entry, name)
    rows = [["controller", *conds]]
    rows += [[name, *(by.get(c, "—") for c in conds)] for name, by in cells.items()]
    return rows


def condition_rate_rows(
    report: dict[str, Any], preset: str, keys: Sequence[str] = ("safe", "reached")
) -> list[list[str]]:
    """The rates ``keys`` of ``preset`` in a :func:`run_conditions` report, as
    :func:`condition_rows` lays them out: a header row, then one row per controller with a
    cell per condition, the rates (%) joined by " / " ("—" where it did not run). By
    default safety and arrival apart from success: *safe* (no obstacle contact) and
    *reached* (every robot within the goal tolerance at the end, whatever its speed)."""

    def cell(entry: dict[str, Any], name: str) -> str:
        s = entry["controllers"][name]
        return " / ".join(f"{100 * s[f'{k}_rate']:.1f}" for k in keys)

    return _condition_table(report, preset, cell)


def condition_summary_rows(report: dict[str, Any], alpha: float = 0.05) -> list[list[str]]:
    """Every preset of a :func:`run_conditions` report at once: a header row, then one row
    per controller with a cell per condition, its mean success (%) over the presets it ran
    on, and against analytic under that condition the number of presets where it does
    better (↑) and worse (↓) at McNemar p < ``alpha`` (uncorrected; the per-preset tables
    give each p), and how many presets it ran on where that is not all of them."""
    conds = list(report["conditions"])
    presets = condition_presets(report)
    names: list[str] = []
    for grid in report["conditions"].values():
        for entry in grid["presets"].values():
            names += [n for n in entry["controllers"] if n not in names]
    rows = [["controller", *conds]]
    for name in names:
        row = [name]
        for cond in conds:
            entries = [
                e
                for p in presets
                if (e := report["conditions"][cond]["presets"].get(p)) is not None
                and name in e["controllers"]
            ]
            if not entries:
                row.append("—")
                continue
            mean = np.mean([e["controllers"][name]["success_rate"] for e in entries])
            text = f"{100 * mean:.1f}"
            if name != "analytic":
                up = down = 0
                for e in entries:
                    t = _p_against_analytic(e, name)
                    if t is None or t["p_value"] >= alpha:
                        continue
                    mine = e["controllers"][name]["success_rate"]
                    if mine > e["controllers"]["analytic"]["success_rate"]:
                        up += 1
                    elif mine < e["controllers"]["analytic"]["success_rate"]:
                        down += 1
                text += f" ({up}↑ {down}↓)"
            if len(entries) < len(presets):
                text += f" [{len(entries)} preset{'s' if len(entries) > 1 else ''}]"
            row.append(text)
        rows.append(row)
    return rows


def format_conditions(report: dict[str, Any]) -> str:
    """Per preset, one line per controller and one column per condition
    (:func:`condition_rows`)."""
    lines: list[str] = []
    for preset in condition_presets(report):
        rows = condition_rows(report, preset)
        widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
        lines.append(
            f"{preset}: success % under each condition (won/lost against analytic on the same "
            "fields, McNemar p)"
        )
        for r in rows:
            lines.append("  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)).rstrip())
        lines.append("")
    return "\n".join(lines).rstrip()
