"""Section 4: the whole env step per agent for n = 10 … 10 000 (grid formations).

The step of ``_core.CoreEnv`` (integrator, observation, reward and metrics, the pair searches
between samples included) with zero actions, timed on the same window of control steps after
``reset(seed=0)`` for every n, in CPU seconds of this thread (the machine is shared: CPU time
does not count the time another job holds the core). The substeps per control step are set
by the error control and differ with n, so the cost is given per agent-step and per
agent-substep, each against n = 100, and once more with the substep capped at dt/5 (the same
5 substeps for every n: the step's own cost per agent).
"""

from __future__ import annotations

import time

import numpy as np

from fvsa_env import Scenario
from fvsa_env.envs.single import FVSAEnv

from .common import median
from .table import fmt, table

#: a case of fixed substeps: the field "empty" with the substep capped at dt/5, so that every
#: n takes the same 5 substeps per control step and the step's own cost per agent shows
EQUAL_SUBSTEPS = "empty, h = dt/5"


def _env(field: str, n: int) -> FVSAEnv:
    if field == EQUAL_SUBSTEPS:
        scn = Scenario.random(0, formation={"preset": "grid", "n": n}, field="empty")
        return FVSAEnv(scenario=scn.replace(sim={"max_substep": scn.dt / 5}))
    return FVSAEnv(formation="grid", n_agents=n, field=field)


def bench_scaling(cfg: dict) -> list[dict]:
    W, K = cfg["scaling_window"]
    rows = []
    for field in cfg["scaling_fields"]:
        for n in cfg["scaling_n"]:
            env = _env(field, n)
            core = env._core
            a = np.zeros(env.action_space.shape, np.float32)
            times, subs = [], 0
            for _ in range(cfg["reps"]):
                env.reset(seed=0)
                for _ in range(W):
                    core.step(a)
                subs = 0
                t0 = time.thread_time()
                for _ in range(K):
                    core.step(a)
                    subs += core.last_substeps
                times.append(time.thread_time() - t0)
            t = median(times)
            rows.append(
                {
                    "field": field,
                    "n": n,
                    "window": [W, W + K],
                    "substeps_per_step": subs / K,
                    "cpu_seconds": t,
                    "cpu_seconds_reps": times,
                    "ns_per_agent_step": t / (K * n) * 1e9,
                    "ns_per_agent_substep": t / (subs * n) * 1e9,
                }
            )
            env.close()
    for r in rows:
        base = next((b for b in rows if b["field"] == r["field"] and b["n"] == 100), None)
        for k in ("ns_per_agent_step", "ns_per_agent_substep"):
            r[f"{k}_vs_n100"] = r[k] / base[k] if base else float("nan")
    return rows


def print_scaling(rows: list[dict]) -> None:
    W0, W1 = rows[0]["window"]
    print(
        f"-- 4. the env step per agent, grid formations, zero actions, control steps [{W0}, {W1}) "
        "after reset(seed=0); CPU time of this thread (integrator, observation, metrics)"
    )
    body = [
        [
            r["field"],
            r["n"],
            f"{r['substeps_per_step']:.2f}",
            fmt(r["ns_per_agent_step"]),
            fmt(r["ns_per_agent_substep"]),
            f"{r['ns_per_agent_step_vs_n100']:.2f}×",
            f"{r['ns_per_agent_substep_vs_n100']:.2f}×",
        ]
        for r in rows
    ]
    headers = ["field", "n", "substeps/step", "ns/agent-step", "ns/agent-substep"]
    headers += ["per agent-step vs n=100", "per agent-substep vs n=100"]
    print(table(headers, body))
    print()
