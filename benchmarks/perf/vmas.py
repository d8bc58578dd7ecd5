"""Section 3: VMAS ``navigation`` (10 agents, CPU) as an outside anchor, if installed."""

from __future__ import annotations

import math
import time
from typing import Any

from .common import SEED, median
from .table import fmt, table


def bench_vmas(cfg: dict) -> dict:
    try:
        import torch
        import vmas
    except ImportError as e:
        return {"skipped": f"vmas not importable ({e}); install it to get the outside anchor"}
    out: dict[str, Any] = {"version": getattr(vmas, "__version__", None), "rows": []}
    try:
        for N in cfg["vmas_num_envs"]:
            env = vmas.make_env(
                "navigation",
                num_envs=N,
                device="cpu",
                continuous_actions=True,
                n_agents=10,
                seed=SEED,
            )
            env.reset()
            zero = [torch.zeros_like(env.get_random_action(a)) for a in env.agents]
            rand = [[env.get_random_action(a) for a in env.agents] for _ in range(4)]
            calls = max(cfg["vmas_min_calls"], math.ceil(cfg["vmas_agent_steps"] / (10 * N)))
            for kind, pool in (("zero", [zero]), ("random", rand)):
                times = []
                for _ in range(cfg["reps"]):
                    env.reset()
                    env.step(pool[0])
                    t0 = time.perf_counter()
                    for i in range(calls):
                        env.step(pool[i % len(pool)])
                    times.append(time.perf_counter() - t0)
                rates = [calls * N / t for t in times]
                out["rows"].append(
                    {
                        "num_envs": N,
                        "actions": kind,
                        "calls_per_rep": calls,
                        "env_steps_per_s": median(rates),
                        "agent_steps_per_s": median(rates) * 10,
                        "torch_threads": torch.get_num_threads(),
                    }
                )
        out["note"] = "navigation, 10 agents, CPU, default physics; no resets (episodes do not end)"
    except Exception as e:  # an API change must not lose the rest of the benchmark
        out["error"] = f"{type(e).__name__}: {e}"
    return out


def print_vmas(v: dict) -> None:
    print("-- 3. VMAS navigation (10 agents, CPU)")
    if "skipped" in v:
        print(f"   skipped: {v['skipped']}")
    else:
        if v.get("rows"):
            print(
                table(
                    ["envs", "actions", "env-steps/s", "agent-steps/s"],
                    [
                        [
                            r["num_envs"],
                            r["actions"],
                            fmt(r["env_steps_per_s"]),
                            fmt(r["agent_steps_per_s"]),
                        ]
                        for r in v["rows"]
                    ],
                )
            )
        if "error" in v:
            print(f"   error: {v['error']}")
    print()
