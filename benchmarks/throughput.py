"""Throughput benchmark of fvsa-env: one command, a table, a JSON file.

    .venv/bin/python benchmarks/throughput.py                 # full: ~20 min on 2 free cores
    .venv/bin/python benchmarks/throughput.py --quick         # a smoke run, < 1 min
    .venv/bin/python benchmarks/throughput.py --episodes --skip env,numpy,vmas,scaling,roofline \
        --compare-with ../parent/fvsa_env     # whole episodes, this build and a previous one
    options: --reps 5  --out out/bench/throughput.json  --presets ring10,n5,grid_dense
             --num-envs 1,64,1024,4096  --threads 1,2  --window 3,12  --skip numpy,...
             --episode-steps 600  --episode-reps 3

Measured in one run (medians of ``--reps`` repetitions of a fixed number of steps after a
warm-up), at the paper's stiffness (K = 5500, C = 12000) and the engine's default accuracy,
on the env defaults (tuned gains), one module of ``benchmarks/perf/`` per section:

1. ``envs``: env-steps/s of ``env.unwrapped.step``, ``gymnasium.make("FVSA-v0")``, the
   PettingZoo parallel env, the native vector env (``gymnasium.make_vec``, num_envs ×
   threads) and the SB3 VecEnv, zero and random actions; and (1b) each layer's own cost per
   step where the engine has little to do;
2. ``versus_numpy``: a plain numpy batched explicit implementation of the same equations
   (``benchmarks/numpy_baseline.py``) at its largest stable substep, on the same fields, as
   the ratio fvsa/numpy, with both implementations' accuracy against the Radau reference;
3. ``vmas``: VMAS ``navigation`` (10 agents, CPU) as an outside anchor, if it is installed;
4. ``scaling``: the env step per agent for grids of n = 10 … 10 000;
5. ``roofline``: operations and bytes per agent-substep, from the structure of the substep
   and the engine's tableau, against this CPU's peaks, its memory bandwidth and the
   latency of the substep's recurrences, beside the measured ns; (5b) the share of SIMD
   lanes that would work in lockstep groups; (5c) the native batch at every SIMD level the
   CPU has, against its scalar level;

6. ``episodes`` (with ``--episodes`` or ``--compare-with``): env-steps/s over whole episodes with autoreset (each case in a process of
   its own, from reset to the end of its episodes: no window, no scaling) of the vector env
   (ring10 and pentagon, 1024 and 4096 envs), the single env, ``gymnasium.make``, PettingZoo
   and an SB3 PPO training run, zero and random actions; with ``--compare-with DIR`` the same
   cases of the build in DIR (a checkout of the parent commit, built with ``make build``),
   the two builds alternating, and their ratios;

and ``targets``: every throughput target read off those sections, with its verdict (the
engine-speed targets from the ``episodes`` section, beside the previous build's figure).

The cost of a step depends on the phase of the episode (substeps rise near obstacles), so
all interfaces are timed on the same window of control steps after reset(seed); a long run
of the single env over whole episodes gives the factor to an episode-average estimate.
Nothing here asserts a timing. Every ratio is against a reference measured in the same run.
The machine's load is recorded (load average, and a 2-thread probe of the cores we get).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

# BLAS is used only by the untimed helpers (eigenvalues of the stability bound, the Radau
# reference); its thread pool spins badly on a small, busy machine, and nothing timed here
# calls BLAS. Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from perf.common import (  # noqa: E402
    DEFAULT_PRESETS,
    PRESETS,
    ROOT,
    _loadavg,
    machine_info,
    settings,
)
from perf.envs import (  # noqa: E402
    add_episode_estimates,
    bench_overhead,
    bench_sb3,
    bench_single_interfaces,
    bench_vector,
    print_envs,
)
from perf.episodes import bench_episodes, print_episodes  # noqa: E402
from perf.roofline import (  # noqa: E402
    bench_lanes,
    bench_roofline,
    bench_simd,
    print_lanes,
    print_roofline,
    print_simd,
)
from perf.scaling import bench_scaling, print_scaling  # noqa: E402
from perf.targets import print_targets, targets  # noqa: E402
from perf.versus_numpy import bench_accuracy, bench_numpy, print_numpy  # noqa: E402
from perf.vmas import bench_vmas, print_vmas  # noqa: E402

from fvsa_env.benchmark.report import json_safe  # noqa: E402

SECTIONS = ("env", "numpy", "vmas", "scaling", "roofline", "episodes")


def print_report(res: dict) -> None:
    m = res["machine"]
    print(f"\n== fvsa-env throughput ({'quick' if res['settings']['quick'] else 'full'}) ==")
    print(
        f"CPU {m['cpu_model']} @ {m['cpu_mhz']} MHz, {m['cores']} cores; python {m['python']}, "
        f"numpy {m['numpy']}, gymnasium {m['gymnasium']}; commit {str(m['git_commit'])[:10]}"
        f"{' (dirty)' if m['git_dirty'] else ''}; load average at start {m['loadavg_start']}, "
        f"at the end {m.get('loadavg_end')}"
    )
    pp = m["parallel_probe"]
    print(
        f"cores available now: a GIL-free hash on {pp['threads']} threads runs "
        f"{pp['speedup']:.2f}× the 1-thread rate (another busy job shows as < {pp['threads']}×)"
    )
    print(f"medians of {res['settings']['reps']} repetitions\n")
    if res["env"]:
        print_envs(res)
    if "numpy" in res:
        print_numpy(res)
    if "vmas" in res:
        print_vmas(res["vmas"])
    if "scaling" in res:
        print_scaling(res["scaling"])
    if "roofline" in res:
        print_roofline(res["roofline"])
    if "lanes" in res:
        print_lanes(res["lanes"])
    if "simd" in res:
        print_simd(res["simd"])
    if "episodes" in res:
        print_episodes(res["episodes"])
    print_targets(res["targets"])
    secs = ", ".join(f"{k} {v:.1f}" for k, v in res.get("section_seconds", {}).items())
    print(f"wrote {res['out']}  ({res['seconds']:.1f} s: {secs})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a run under a minute)")
    ap.add_argument("--reps", type=int, default=None, help="repetitions (default 5; 3 in --quick)")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "throughput.json"))
    ap.add_argument(
        "--presets", default=",".join(DEFAULT_PRESETS), help=f"comma list of {', '.join(PRESETS)}"
    )
    ap.add_argument("--num-envs", default=None, help="comma list of vector sizes")
    ap.add_argument("--threads", default=None, help="comma list of thread counts")
    ap.add_argument(
        "--window", default=None, help="W,K: time control steps [W, W+K) after reset (3,12)"
    )
    ap.add_argument(
        "--stability-trials",
        type=int,
        default=None,
        help="numpy baseline: trials of the empirical stability search (0 = the linear bound, "
        "the fewest substeps; default 6, 1 in --quick)",
    )
    ap.add_argument(
        "--skip", default="", help=f"comma list of sections to skip: {','.join(SECTIONS)}"
    )
    ap.add_argument(
        "--episodes",
        action="store_true",
        help="also the episodes section (whole episodes, one process per case; about 20 "
        "minutes at the full sizes, twice that with --compare-with)",
    )
    ap.add_argument(
        "--compare-with",
        type=Path,
        default=None,
        help="episodes: a previous build (a checkout built with make build, or its fvsa_env "
        "directory), measured in the same run",
    )
    ap.add_argument("--episode-steps", type=int, default=None, help="episodes: steps per case")
    ap.add_argument("--episode-reps", type=int, default=None, help="episodes: repetitions")
    ap.add_argument("--episode-num-envs", default=None, help="episodes: comma list of vector sizes")
    args = ap.parse_args(argv)
    cfg = settings(args.quick, args.reps)
    if args.episode_steps:
        cfg["episode_steps"] = args.episode_steps
    if args.episode_reps:
        cfg["episode_reps"] = args.episode_reps
    if args.episode_num_envs:
        cfg["episode_num_envs"] = [int(x) for x in args.episode_num_envs.split(",")]
    if args.num_envs:
        cfg["num_envs"] = [int(x) for x in args.num_envs.split(",")]
    if args.threads:
        cfg["threads"] = [int(x) for x in args.threads.split(",")]
    if args.stability_trials is not None:
        cfg["stability_trials"] = args.stability_trials
    if args.window:
        w, k = (int(x) for x in args.window.split(","))
        cfg["window"] = (w, k)
    presets = [p for p in args.presets.split(",") if p]
    for p in presets:
        if p not in PRESETS:
            ap.error(f"--presets: unknown {p!r} (use {', '.join(PRESETS)})")
    skip = {s for s in args.skip.split(",") if s}
    for s in skip:
        if s not in SECTIONS:
            ap.error(f"--skip: unknown section {s!r} (use {', '.join(SECTIONS)})")

    t_start = time.perf_counter()
    res: dict[str, Any] = {"machine": machine_info(), "settings": cfg, "presets": PRESETS}
    timings: dict[str, float] = {}

    def section(name: str, fn, *a):
        print(f"[{name}] …", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        out = fn(*a)
        timings[name] = time.perf_counter() - t0
        return out

    env_rows: list[dict] = []
    if "env" not in skip:
        for p in presets:
            section(f"env {p}", bench_single_interfaces, p, cfg, env_rows)
            section(f"vector {p}", bench_vector, p, cfg, env_rows)
            section(f"sb3 {p}", bench_sb3, p, cfg, env_rows)
        add_episode_estimates(env_rows)
        res["overhead"] = section("overhead", bench_overhead, cfg)
    res["env"] = env_rows
    if "numpy" not in skip:
        res["numpy"] = section("numpy", bench_numpy, cfg, env_rows, presets)
        res["accuracy"] = section("accuracy", bench_accuracy, cfg, res["numpy"])
    res["vmas"] = section("vmas", bench_vmas, cfg) if "vmas" not in skip else {"skipped": "--skip"}
    if "scaling" not in skip:
        res["scaling"] = section("scaling", bench_scaling, cfg)
    if "roofline" not in skip:
        res["roofline"] = section("roofline", bench_roofline, cfg, presets)
        res["lanes"] = section("lanes", bench_lanes, cfg, presets[0])
        res["simd"] = section("simd", bench_simd, cfg, presets)
    if (args.episodes or args.compare_with) and "episodes" not in skip:
        res["episodes"] = section("episodes", bench_episodes, cfg, args.compare_with)
    res["targets"] = targets(res)
    res["section_seconds"] = timings
    res["machine"]["loadavg_end"] = _loadavg()
    res["seconds"] = time.perf_counter() - t_start
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res["out"] = str(out)
    out.write_text(json.dumps(json_safe(res), indent=1, allow_nan=False))
    print_report(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
