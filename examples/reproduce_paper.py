"""Reproduce the paper's Figs. 2-5 (El Kamel et al., FVSA formation control, Section 6).

    python examples/reproduce_paper.py [--out out/paper] [--scenarios fvsa_env/scenarios]

For each figure this simulates the shipped scenario file (``fvsa_env/scenarios/``, linked
from ``examples/scenarios/``; positions,
obstacles and gains are our choices — the paper gives none; each file says what was chosen
and why), draws it as the paper does — (a) the paths in the plane with the obstacles,
(b) x_i(t), (c) y_i(t) — into ``<out>/<figure>.png``, and, for the obstacle figures, runs
it a second time at the paper's gain g = 1 (``<out>/<figure>_g1.png``). It then prints
one table of metrics for all runs and writes them to ``<out>/metrics.json`` (non-finite
numbers as null: a null clearance is +inf, i.e. no obstacle). Takes a few seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import fvsa_env
from fvsa_env import Scenario, simulate
from fvsa_env.plotting import plot_rollout
from fvsa_env.report import format_table, format_value, json_safe

#: (file stem, title, run again at g = 1?)
FIGURES = [
    ("fig2_recovery", "Fig. 2: recovering the desired shape after a perturbation", False),
    ("fig3_one_obstacle", "Fig. 3: navigation with one obstacle", True),
    ("fig4_two_distant_obstacles", "Fig. 4: through two distant obstacles", True),
    ("fig5_two_close_obstacles", "Fig. 5: through two close obstacles", True),
]

PAPER_GAIN = 1.0
#: a co-leader clearance below this (m) is reported as "grazes", not a clean pass
GRAZE = 0.01


def _contacts(m: dict) -> str:
    return f"{m['obstacle_contacts']} ({m['obstacle_contacts_coleaders']}/{m['obstacle_contacts_interior']})"


COLUMNS = [
    ("run", "run", str),
    ("g", "g", lambda v: f"{v:g}"),
    ("final_goal_error", "goal err (m)", None),
    ("min_clearance_coleaders", "clear co (m)", None),
    ("min_clearance_interior", "clear in (m)", None),
    ("min_pair_distance", "min pair (m)", None),
    ("time_to_converge", "t_conv (s)", None),
    ("formation_error", "form err (m)", None),
    ("contacts", "obst contacts (co/in)", str),
    ("agent_contacts", "agent contacts", None),
    ("verdict", "co-leaders avoid?", str),
]


def run_all(scenario_dir: Path, out_dir: Path, plots: bool = True) -> list[dict]:
    """Simulate (and draw) every figure; return one row of metrics per run."""
    rows = []
    for stem, title, also_paper_gain in FIGURES:
        base = Scenario.load(scenario_dir / f"{stem}.toml")
        runs = [(stem, base)]
        g = float(base.to_dict()["controller"]["nu_gain"])
        if also_paper_gain and g != PAPER_GAIN:
            runs.append((f"{stem}_g1", base.replace(controller={"nu_gain": PAPER_GAIN})))
        for name, scn in runs:
            r = simulate(scn)
            m = r.metrics
            gain = float(scn.to_dict()["controller"]["nu_gain"])
            has_obstacles = len(scn.obstacles) > 0
            clear = m["min_clearance_coleaders"]
            if not has_obstacles:
                verdict = "(no obstacle)"
            elif clear <= 0.0:
                verdict = "NO"
            elif clear < GRAZE:
                verdict = "grazes"  # contacts are only seen at the samples: check a finer dt
            else:
                verdict = "yes"
            if plots:
                label = f"{title} — g = {gain:g}" if has_obstacles else title
                plot_rollout(r, out_dir / f"{name}.png", title=label)
            rows.append({"run": name, "g": gain, **m, "contacts": _contacts(m), "verdict": verdict})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/paper"), help="output directory")
    ap.add_argument(
        "--scenarios",
        type=Path,
        default=fvsa_env.scenarios.DIR,
        help="scenario directory (default: the package's, fvsa_env/scenarios)",
    )
    ap.add_argument("--no-plots", action="store_true", help="only print the metrics")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_all(args.scenarios, args.out, plots=not args.no_plots)
    print(format_table(rows, COLUMNS))
    print()
    print(
        "clearances: min over the run of |q_i - O_k| - r_k at the dt samples, co-leaders /\n"
        "interior agents (< 0: inside an obstacle; inf: no obstacle). t_conv: first time after\n"
        "which every agent stays within 5 cm of its goal. g = 1 is the paper's gain.\n"
        f"'grazes': co-leader clearance below {GRAZE:g} m (contacts between samples are not seen)."
    )
    metrics = {r["run"]: {k: v for k, v in r.items() if k not in ("run", "contacts")} for r in rows}
    (args.out / "metrics.json").write_text(
        json.dumps(json_safe(metrics), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    if not args.no_plots:
        print(f"\nwrote {len(rows)} figures and metrics.json to {args.out}/")
    print(f"({format_value(time.perf_counter() - t0, 2)} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
