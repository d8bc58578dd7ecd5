"""Soak test of the native vector env: many steps with random actions and periodic resets.

Runs ``FVSAVectorEnv`` for ``--steps`` sub-environment steps (default 10^7) with uniform
random actions in [-1.5, 1.5] (so clipping is exercised), a full seeded reset every
``--reset-every`` batch steps on top of the time-limit autoresets, and (optionally) a pickle
round trip of the whole batch every ``--pickle-every`` batch steps. It checks that

* every observation and reward is finite, and
* the resident set size (RSS) stays flat: after the warm-up it never exceeds the warm-up
  level by more than ``--rss-tolerance-mb``. The warm-up is the first ``--warmup`` of the
  steps, and at least until every operation of the loop has run once (a full reset and a
  pickle round trip, which briefly holds two batches and so sets the allocator's
  high-water mark).

Prints a summary and writes it as JSON (``--out``); exits 1 if a check fails.

    nice python benchmarks/soak.py --out out/bench/soak.json
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import sys
import time
from pathlib import Path

import numpy as np

import fvsa_env
from fvsa_env._io import write_text
from fvsa_env.envs.vector import FVSAVectorEnv


def rss_mb() -> float:
    """Current resident set size (MB), from /proc on Linux, else the peak from getrusage."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=float, default=1e7, help="sub-environment steps in all")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--field", default="medium")
    p.add_argument("--formation", default="pentagon")
    p.add_argument("--max-episode-steps", type=int, default=fvsa_env.MAX_EPISODE_STEPS)
    p.add_argument("--reset-every", type=int, default=5000, help="batch steps between resets")
    p.add_argument(
        "--pickle-every", type=int, default=0, help="batch steps between pickles (0: none)"
    )
    p.add_argument("--warmup", type=float, default=0.1, help="fraction of the run")
    p.add_argument("--rss-tolerance-mb", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    env = FVSAVectorEnv(
        num_envs=args.num_envs,
        threads=args.threads,
        max_episode_steps=args.max_episode_steps,
        field=args.field,
        formation=args.formation,
    )
    rng = np.random.default_rng(args.seed)
    batch_steps = int(np.ceil(args.steps / args.num_envs))
    # the warm-up ends after the first reset and the first pickle round trip, rounded up to
    # the next RSS sample (every 1000 batch steps)
    first_ops = max(args.reset_every, args.pickle_every)
    first_ops = first_ops if batch_steps > first_ops else 0
    warm_at = max(int(batch_steps * args.warmup), first_ops + 1)
    warm_at = min(-(-warm_at // 1000) * 1000, batch_steps)
    obs, _ = env.reset(seed=args.seed)
    nonfinite = 0
    episodes = 0
    pickles = 0
    rss_warm = None
    warm_steps = 0
    rss_max_after = 0.0
    samples: list[tuple[int, float]] = []
    t0 = time.perf_counter()
    for k in range(1, batch_steps + 1):
        a = rng.uniform(-1.5, 1.5, env.action_space.shape).astype(np.float32)
        obs, rew, term, trunc, _ = env.step(a)
        if not (np.isfinite(obs).all() and np.isfinite(rew).all()):
            nonfinite += 1
        episodes += int(np.count_nonzero(term | trunc))
        if k % args.reset_every == 0:
            obs, _ = env.reset(seed=int(rng.integers(0, 2**62)))
        if args.pickle_every and k % args.pickle_every == 0:
            env = pickle.loads(pickle.dumps(env))
            pickles += 1
        if k == warm_at:
            rss_warm = rss_mb()
            warm_steps = k * args.num_envs
        if k % 1000 == 0 or k == batch_steps:
            r = rss_mb()
            samples.append((k * args.num_envs, round(r, 2)))
            if rss_warm is not None and k > warm_at:
                rss_max_after = max(rss_max_after, r)
    elapsed = time.perf_counter() - t0
    total = batch_steps * args.num_envs
    growth = rss_max_after - (rss_warm or 0.0)
    ok = nonfinite == 0 and growth <= args.rss_tolerance_mb
    summary = {
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "sub_env_steps": total,
        "batch_steps": batch_steps,
        "num_envs": args.num_envs,
        "threads": args.threads,
        "field": args.field,
        "formation": args.formation,
        "episodes_ended": episodes,
        "full_resets": batch_steps // args.reset_every,
        "pickle_round_trips": pickles,
        "non_finite_steps": nonfinite,
        "warmup_sub_env_steps": warm_steps,
        "rss_warm_mb": round(rss_warm or 0.0, 2),
        "rss_max_after_warmup_mb": round(rss_max_after, 2),
        "rss_growth_mb": round(growth, 2),
        "rss_tolerance_mb": args.rss_tolerance_mb,
        "seconds": round(elapsed, 1),
        "steps_per_second": round(total / elapsed),
        "ok": ok,
        "rss_samples": samples[:: max(1, len(samples) // 50)],
    }
    print(
        f"{total:.3g} sub-env steps ({args.num_envs} envs, {args.threads} thread(s)) in "
        f"{elapsed:.0f} s ({total / elapsed:,.0f} steps/s); {episodes} episodes ended, "
        f"{summary['full_resets']} full resets, {pickles} pickle round trips"
    )
    print(
        f"non-finite steps: {nonfinite}; RSS after warm-up {summary['rss_warm_mb']} MB, "
        f"max later {summary['rss_max_after_warmup_mb']} MB (growth {growth:.2f} MB, "
        f"tolerance {args.rss_tolerance_mb} MB): {'OK' if ok else 'FAILED'}"
    )
    if args.out:
        write_text(args.out, json.dumps(summary, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
