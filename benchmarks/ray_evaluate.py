"""``evaluate --ray``: wall time against the local run, in one process, same fields.

Contenders, each the benchmark's whole ``evaluate`` call (controller loading, every
episode, statistics):

- local, one engine thread (``threads=1``): the reference;
- local, all cores (``threads=0``, the CLI's default: rayon threads across the batch);
- local with the CLI's defaults: all cores and torch's default thread count for the
  learned policy (the two local runs above use one torch thread, as Ray's workers do);
- ``ray="local"`` with 1 and 2 worker CPUs (a fresh local Ray instance each, started and
  stopped inside the call, so its start-up is counted; it is also reported alone).

Every Ray run's records are checked equal to the local run's. Each figure is the best of
``--repeats``.

    python benchmarks/ray_evaluate.py --episodes 300 --repeats 2 --out out/bench/ray_evaluate.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--controllers", default="analytic,learned,no-avoid")
    p.add_argument("--field", default="medium")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument(
        "--skip-cli-default",
        action="store_true",
        help="leave out the local run with torch's default thread count",
    )
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    from fvsa_env.benchmark.ray_eval import use_loopback

    use_loopback()  # the local Ray instances stay on 127.0.0.1
    import ray

    from fvsa_env import benchmark as ev

    kw = dict(
        controllers=args.controllers,
        episodes=args.episodes,
        field=args.field,
        num_envs=args.num_envs,
        progress=False,
    )
    import torch

    default_torch_threads = torch.get_num_threads()
    # (evaluate kwargs, torch threads in this process). Ray's workers run torch with one
    # thread (Ray sets OMP_NUM_THREADS to the task's CPUs), so the reference does too.
    runs = {
        "local, threads=1": (dict(threads=1), 1),
        "local, threads=0 (all cores)": (dict(threads=0), 1),
        f"local, CLI default (torch {default_torch_threads} threads)": (
            dict(threads=0),
            default_torch_threads,
        ),
        "ray local, 1 worker CPU": (dict(ray="local", ray_cpus=1), 1),
        "ray local, 2 worker CPUs": (dict(ray="local", ray_cpus=2), 1),
    }
    if args.skip_cli_default:
        runs = {k: v for k, v in runs.items() if not k.startswith("local, CLI default")}
    best: dict[str, float] = {}
    reference = None
    for _ in range(args.repeats):
        for name, (extra, torch_threads) in runs.items():
            torch.set_num_threads(torch_threads)
            t0 = time.perf_counter()
            report = ev.evaluate(**kw, **extra)
            dt = time.perf_counter() - t0
            best[name] = min(dt, best.get(name, float("inf")))
            if reference is None:
                reference = report["episodes"]
            elif report["episodes"] != reference:
                raise SystemExit(f"{name}: records differ from the local run")
    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray.shutdown()
    startup += time.perf_counter() - t0

    n_ctrl = len(ev.split_controllers(args.controllers))
    base = best["local, threads=1"]
    print(
        f"{args.episodes} fields x {n_ctrl} controllers ({args.controllers}), {args.field} field, "
        f"waves of {args.num_envs}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
        f"best of {args.repeats}; Ray {ray.__version__}"
    )
    for name, dt in best.items():
        print(f"  {name:<42} {dt:7.1f} s   speed-up x{base / dt:.2f}")
    print(f"  {'Ray start + stop alone (2 CPUs)':<42} {startup:7.1f} s")
    print("  records identical to the local run: yes")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "args": {**vars(args), "out": str(args.out)},
            "ray": ray.__version__,
            "seconds": best,
            "speedup_vs_local_threads_1": {k: base / v for k, v in best.items()},
            "ray_start_stop_seconds": startup,
        }
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
