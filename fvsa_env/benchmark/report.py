"""The benchmark's outputs: the terminal table, JSON and CSV."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from .._io import atomic_write, write_text
from ..conditions import describe_kwargs
from ..report import format_p, format_table, format_value, json_safe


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
                "safe": _rate(r, "safe"),
                "reached": _rate(r, "reached"),
                "obstacle": _rate(r, "obstacle_collision"),
                "interior": _rate(r, "interior_collision"),
                "agent": _rate(r, "agent_collision"),
                "clear": format_value(r["min_obstacle_clearance_median"], 3),
                "ttc": format_value(r["time_to_converge_median"], 3),
                "effort": format_value(r["control_effort_mean"], 3),
                "form": format_value(r["formation_error_mean"], 3),
            }
        )
    cols = [
        ("controller", "controller", str),
        ("n", "episodes", str),
        ("success", "success [95% CI]", str),
        ("safe", "safe", str),
        ("reached", "reached", str),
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
    cond = cfg.get("condition")
    if cond:
        head += (
            f"\ncondition {cond['name']}: {describe_kwargs(cond['env_kwargs'])}"
            f"\nanalytic gains under it: {cond['analytic_gains']}"
        )
    lines = [head, "", format_table(rows, cols), ""]
    if report["paired"]:
        prow = [
            {
                "pair": f"{p['a']} vs {p['b']}",
                "n": str(p["episodes"]),
                "only_a": str(p["only_a_succeeds"]),
                "only_b": str(p["only_b_succeeds"]),
                "p": format_p(p["p_value"]),
                "pc": format_p(p["obstacle_collision_p_value"]),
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


def write_json(report: dict[str, Any], path: str | Path, overwrite: bool = False) -> None:
    """``{"config", "controllers", "paired"}`` (strict JSON; non-finite values are null): the
    results, a function of the run's inputs alone (no timing: the same run gives the same
    bytes). ``overwrite``: see :func:`fvsa_env._io.atomic_write`."""
    doc = {k: report[k] for k in ("config", "controllers", "paired")}
    write_text(path, json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n", overwrite)


def csv_row(record: dict[str, Any]) -> dict[str, Any]:
    """An episode record as a CSV row (None, a never-converged time, as an empty cell)."""
    return {k: ("" if v is None else v) for k, v in record.items()}


def write_csv(report: dict[str, Any], path: str | Path, overwrite: bool = False) -> None:
    """One row per episode and controller, the controllers in order, each by seed."""
    rows = report["episodes"]
    with atomic_write(path, "w", overwrite=overwrite, newline="") as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow(csv_row(r))
