"""Cost of the analytic closed loop per preset: ms per episode and integrator substeps per
control step, on the same random fields for every engine build.

    python benchmarks/step_cost.py                      # 40 fields per preset, ~1 min
    python benchmarks/step_cost.py --fields 10 --json out/bench/step_cost.json
    python benchmarks/step_cost.py --compare-with ../old/fvsa_env   # an older build, same run

Every formation preset (pentagon, wedge, line, grid, ring, random) × every field preset
(sparse, medium, dense, gap), at the preset's tuned gains (``fvsa_env.gains``), fields
``Scenario.random(seed)`` for seeds 4 000 000 + 1000·p + k. The script uses only
``Scenario.random``, ``simulate`` and ``Rollout.substeps``, so it measures an older build
too: ``--compare-with DIR`` imports the ``fvsa_env`` package in DIR (a checkout of another
commit, built with ``make build``) under another name and times both builds field by field,
alternating, in the same process (the same load on the machine for both), and checks that
the two builds' rollouts (positions, velocities, controls, substeps) are the same bits.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np

import fvsa_env
from fvsa_env import presets
from fvsa_env.gains import tuned_gains

FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS


def load_other(path: Path) -> ModuleType:
    """The fvsa_env package in ``path`` (with its built extension) as module ``fvsa_other``."""
    spec = importlib.util.spec_from_file_location(
        "fvsa_other", path / "__init__.py", submodule_search_locations=[str(path)]
    )
    if spec is None or spec.loader is None:
        raise SystemExit(f"error: no package at {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fvsa_other"] = mod
    spec.loader.exec_module(mod)
    return mod


def one(pkg: ModuleType, gains, seed: int, formation: str, field: str):
    s = pkg.Scenario.random(seed, formation=formation, field=field, controller=gains)
    t0 = time.perf_counter()
    r = pkg.simulate(s)
    ms = 1e3 * (time.perf_counter() - t0)
    return ms, r.substeps / (len(r.t) - 1), int(s.n), r


def stats(ms: list[float], per_step: list[float]) -> dict:
    return {
        "ms_per_episode_median": float(np.median(ms)),
        "ms_per_episode_mean": float(np.mean(ms)),
        "substeps_per_step_mean": float(np.mean(per_step)),
        "substeps_per_step_max": float(np.max(per_step)),
    }


def measure(formation: str, field: str, p: int, fields: int, other: ModuleType | None) -> dict:
    gains = tuned_gains(formation, field)
    runs: dict[str, tuple[list[float], list[float]]] = {"this": ([], []), "other": ([], [])}
    n = 0
    identical = True
    for k in range(fields):
        seed = 4_000_000 + 1000 * p + k
        pkgs = [("this", fvsa_env)] + ([("other", other)] if other is not None else [])
        if k % 2:
            pkgs.reverse()
        rollouts = {}
        for name, pkg in pkgs:
            ms, sub, n, rollouts[name] = one(pkg, gains, seed, formation, field)
            runs[name][0].append(ms)
            runs[name][1].append(sub)
        if other is not None:
            a, b = rollouts["this"], rollouts["other"]
            identical &= all(
                np.array_equal(getattr(a, f), getattr(b, f))
                for f in ("positions", "velocities", "controls", "substeps_per_step")
            )
    out = {"preset": f"{formation}/{field}", "n": n, **stats(*runs["this"])}
    if other is not None:
        out["other"] = stats(*runs["other"])
        out["bit_identical"] = bool(identical)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fields", type=int, default=40, help="random fields per preset")
    ap.add_argument("--presets", default="", help="comma list formation/field (default all)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--compare-with", type=Path, default=None, help="an older build's fvsa_env/ directory"
    )
    args = ap.parse_args()
    other = load_other(args.compare_with.resolve()) if args.compare_with else None
    wanted = [p for p in args.presets.split(",") if p]
    rows = []
    head = f"{'preset':18s} {'n':>3s} {'ms/episode':>11s} {'substeps/step':>14s} {'max':>6s}"
    if other is not None:
        head += (
            f" | {'other ms':>9s} {'substeps/step':>14s} {'max':>6s} {'fewer substeps':>14s}"
            f" {'speed-up':>8s} same bits"
        )
    print(head)
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        if wanted and f"{fo}/{fi}" not in wanted:
            continue
        r = measure(fo, fi, p, args.fields, other)
        rows.append(r)
        line = (
            f"{r['preset']:18s} {r['n']:3d} {r['ms_per_episode_median']:11.2f} "
            f"{r['substeps_per_step_mean']:14.1f} {r['substeps_per_step_max']:6.0f}"
        )
        if other is not None:
            o = r["other"]
            fewer = o["substeps_per_step_mean"] / r["substeps_per_step_mean"]
            ratio = o["ms_per_episode_median"] / r["ms_per_episode_median"]
            line += (
                f" | {o['ms_per_episode_median']:9.2f} {o['substeps_per_step_mean']:14.1f} "
                f"{o['substeps_per_step_max']:6.0f} {fewer:13.1f}x {ratio:7.2f}x "
                f"{r['bit_identical']!s:>9s}"
            )
        print(line, flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"fields": args.fields, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
