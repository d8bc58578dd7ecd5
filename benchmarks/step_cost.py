"""Cost of the analytic closed loop per preset: ms per episode and integrator substeps per
control step, on the same random fields for every engine build.

    python benchmarks/step_cost.py                      # 40 fields per preset, ~1 min
    python benchmarks/step_cost.py --fields 10 --json out/bench/step_cost.json

Every formation preset (pentagon, wedge, line, grid, ring, random) × every field preset
(sparse, medium, dense, gap), at the preset's tuned gains (``fvsa_env.gains``), fields
``Scenario.random(seed)`` for seeds 4 000 000 + 1000·p + k. The script uses only
``Scenario.random``, ``simulate`` and ``Rollout.substeps``, so the same file measures an
older build too (check out that commit, build it, and run this file with its interpreter).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import fvsa_env
from fvsa_env.gains import tuned_gains

FORMATIONS = ("pentagon", "wedge", "line", "grid", "ring", "random")
FIELDS = ("sparse", "medium", "dense", "gap")


def measure(formation: str, field: str, p: int, fields: int) -> dict:
    ms, per_step = [], []
    for k in range(fields):
        s = fvsa_env.Scenario.random(
            4_000_000 + 1000 * p + k,
            formation=formation,
            field=field,
            controller=tuned_gains(formation, field),
        )
        t0 = time.perf_counter()
        r = fvsa_env.simulate(s)
        ms.append(1e3 * (time.perf_counter() - t0))
        per_step.append(r.substeps / (len(r.t) - 1))
    return {
        "preset": f"{formation}/{field}",
        "n": int(s.n),
        "ms_per_episode_median": float(np.median(ms)),
        "ms_per_episode_mean": float(np.mean(ms)),
        "substeps_per_step_mean": float(np.mean(per_step)),
        "substeps_per_step_max": float(np.max(per_step)),
        "episode_s": float(r.t[-1]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fields", type=int, default=40, help="random fields per preset")
    ap.add_argument("--presets", default="", help="comma list formation/field (default all)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    wanted = [p for p in args.presets.split(",") if p]
    rows = []
    print(
        f"{'preset':18s} {'n':>3s} {'ms/episode med':>15s} {'mean':>8s} {'substeps/step':>14s} {'max':>7s}"
    )
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        if wanted and f"{fo}/{fi}" not in wanted:
            continue
        r = measure(fo, fi, p, args.fields)
        rows.append(r)
        print(
            f"{r['preset']:18s} {r['n']:3d} {r['ms_per_episode_median']:15.2f} "
            f"{r['ms_per_episode_mean']:8.2f} {r['substeps_per_step_mean']:14.1f} "
            f"{r['substeps_per_step_max']:7.0f}",
            flush=True,
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"fields": args.fields, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
