"""Accuracy and stability of the engine against a tight stiff reference (scipy Radau).

    python benchmarks/accuracy.py            # ~1-2 min on 2 cores; prints two tables
    python benchmarks/accuracy.py --json out/bench/accuracy.json

Table 1: max position error over 20 s against Radau (rtol 1e-9, atol 1e-10) on every
scenario in examples/scenarios/ and on random medium fields of the default formation whose
closest approach to an obstacle is between 5 cm and 1 m (close passes, no contact), at the
default integrator settings (h_max = 0.01 s, theta = 0.01 rad) and, for the random
fields, at theta = 0.0025 (4x finer) to show the convergence.
Table 2: stability at the paper's K = 5500, C = 12000 for control steps dt up to 0.25 s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import fvsa_env
from fvsa_env.reference import reference_rollout

ROOT = Path(__file__).resolve().parent.parent


def error(s: fvsa_env.Scenario) -> tuple[float, float, float, int]:
    t0 = time.perf_counter()
    r = fvsa_env.simulate(s)
    t_engine = time.perf_counter() - t0
    _, ref = reference_rollout(s.to_dict(), list(s.coleaders))
    return (
        float(np.abs(r.positions - ref).max()),
        r.metrics["min_obstacle_clearance"],
        t_engine,
        r.substeps,
    )


def close_pass_fields(count: int) -> list[fvsa_env.Scenario]:
    out = []
    for seed in range(1_000_000, 1_000_400):
        for g in (10.0, 40.0):
            s = fvsa_env.Scenario.random(
                seed, formation="pentagon", field="medium", controller={"nu_gain": g}
            )
            s = s.replace(sim={"duration": 20.0})
            c = fvsa_env.simulate(s).metrics["min_obstacle_clearance"]
            if 0.05 < c < 1.0:
                out.append(s)
        if len(out) >= count:
            break
    return out[:count]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fields", type=int, default=8, help="random close-pass fields")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = []
    for p in sorted((ROOT / "examples" / "scenarios").glob("*.toml")):
        s = fvsa_env.Scenario.load(p)
        e, c, t, sub = error(s)
        rows.append(
            {
                "case": p.stem,
                "g": s.to_dict()["controller"]["nu_gain"],
                "theta": 0.01,
                "max_err_m": e,
                "min_clearance_m": c,
                "engine_s": t,
                "substeps_per_step": sub / 400,
            }
        )
    for k, s in enumerate(close_pass_fields(args.fields)):
        for theta in (0.01, 0.0025):
            ss = s.replace(sim={"rotation_step": theta})
            e, c, t, sub = error(ss)
            rows.append(
                {
                    "case": f"close pass {k} ({s.to_dict()['name'].split()[1]})",
                    "g": s.to_dict()["controller"]["nu_gain"],
                    "theta": theta,
                    "max_err_m": e,
                    "min_clearance_m": c,
                    "engine_s": t,
                    "substeps_per_step": sub / 400,
                }
            )
    print(
        f"{'case':34s} {'g':>5s} {'theta':>7s} {'max err (m)':>12s} {'min clear (m)':>14s} {'substeps/step':>14s} {'engine (ms)':>12s}"
    )
    for r in rows:
        print(
            f"{r['case']:34s} {r['g']:5.0f} {r['theta']:7.4f} {r['max_err_m']:12.2e} {r['min_clearance_m']:14.3f} {r['substeps_per_step']:14.1f} {1e3 * r['engine_s']:12.1f}"
        )
    touching = [r for r in rows if r["min_clearance_m"] <= 0]
    clean = [r for r in rows if r["min_clearance_m"] > 0]
    for theta in (0.01, 0.0025):
        sel = [r["max_err_m"] for r in clean if r["theta"] == theta]
        if sel:
            print(
                f"no contact, theta={theta}: worst {max(sel):.2e} m, median {np.median(sel):.2e} m over {len(sel)} runs"
            )
    if touching:
        print(
            f"{len(touching)} run(s) touch an obstacle: accuracy there is not claimed (stability only)"
        )

    stab = []
    s = fvsa_env.Scenario.load(ROOT / "examples" / "scenarios" / "fig3_one_obstacle.toml")
    for dt in (0.01, 0.05, 0.1, 0.25):
        r = fvsa_env.simulate(s, dt=dt)
        stab.append(
            {
                "dt": dt,
                "finite": bool(np.isfinite(r.positions).all()),
                "final_goal_error_m": r.metrics["final_goal_error"],
                "substeps": r.substeps,
            }
        )
    print()
    print(
        f"{'dt (s)':>7s} {'finite':>7s} {'final goal err (m)':>19s} {'substeps':>9s}   (fig3, K=5500, C=12000, 20 s)"
    )
    for r in stab:
        print(
            f"{r['dt']:7.2f} {r['finite']!s:>7s} {r['final_goal_error_m']:19.2e} {r['substeps']:9d}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"accuracy": rows, "stability": stab}, indent=2) + "\n")


if __name__ == "__main__":
    main()
