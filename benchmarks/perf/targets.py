"""The throughput targets, each read off the sections of the same run, with its verdict.

Every figure is a median of the run's repetitions; a ratio is against a reference measured
in the same run. Nothing here times anything itself.
"""

from __future__ import annotations

from typing import Any

from .table import fmt, table

#: (preset, goal with zero actions, goal with random actions) of the native vector env
VECTOR = [("ring10", 1_000_000, 500_000), ("n5", None, None), ("grid_dense", None, None)]
#: (interface, goal in steps/s) of the single envs on ring10
SINGLE = [
    ("env.unwrapped.step", 200_000),
    ("gymnasium.make", 100_000),
    ("pettingzoo.parallel", 50_000),
]


def _env_row(res: dict, preset: str, interface: str, actions: str, **kw: Any) -> dict | None:
    for r in res.get("env", []):
        if (
            "skipped" not in r
            and r["preset"] == preset
            and r["interface"] == interface
            and r["actions"] == actions
            and all(r.get(k) == v for k, v in kw.items())
        ):
            return r
    return None


def _verdict(value: float | None, goal: float, kind: str = "min") -> str:
    if value is None:
        return "not measured"
    if kind == "min":
        return "met" if value >= goal else f"not met: {goal / value:.1f}× short"
    return "met" if value <= goal else f"not met: {value / goal:.1f}× over"


def targets(res: dict) -> list[dict]:
    out: list[dict] = []
    big = max(res["settings"]["num_envs"])
    for preset, goal_zero, goal_random in VECTOR:
        for actions, goal in (("zero", goal_zero), ("random", goal_random)):
            r = _env_row(res, preset, "gymnasium.make_vec", actions, num_envs=big, threads=2)
            v = r["env_steps_per_s"] if r else None
            out.append(
                {
                    "target": f"native vector env, {preset}, {big} envs, 2 threads, "
                    f"{actions} actions (env-steps/s)",
                    "goal": goal,
                    "measured": v,
                    "verdict": _verdict(v, goal) if goal else "reported",
                }
            )
    nm = res.get("numpy", {}).get("presets", {}).get("ring10")
    if nm:
        b = max(nm["batches"], key=lambda b: b["batch"])
        v = b.get("ratio_fvsa_t2_over_numpy")
        out.append(
            {
                "target": f"fvsa / numpy explicit baseline, ring10, batch {b['batch']}, 2 threads",
                "goal": 500,
                "measured": v,
                "verdict": _verdict(v, 500),
            }
        )
    for interface, goal in SINGLE:
        for actions in ("zero", "random"):
            r = _env_row(res, "ring10", interface, actions)
            v = r["env_steps_per_s"] if r else None
            out.append(
                {
                    "target": f"{interface}, ring10, {actions} actions (steps/s)",
                    "goal": goal,
                    "measured": v,
                    "verdict": _verdict(v, goal),
                }
            )
    ov = res.get("overhead", {}).get("rows", {})
    for N in (64,):
        sb, core = ov.get(f"sb3.SB3VecEnv N={N}"), ov.get(f"_core.CoreBatch.step N={N}")
        if sb and core:
            v = sb["us_per_env_step"] - core["us_per_env_step"]
            out.append(
                {
                    "target": f"SB3 VecEnv info overhead per env-step, {N} envs (µs)",
                    "goal": 1.0,
                    "measured": v,
                    "verdict": _verdict(max(v, 0.0), 1.0, "max"),
                }
            )
    rows = res.get("scaling", [])
    if rows:
        top = max(r["n"] for r in rows)
        for r in rows:
            if r["n"] != top:
                continue
            for k, what in (
                ("ns_per_agent_step_vs_n100", "per agent-step"),
                ("ns_per_agent_substep_vs_n100", "per agent-substep"),
            ):
                out.append(
                    {
                        "target": f"env step {what}, grid n={top} / n=100, field {r['field']}",
                        "goal": 1.2,
                        "measured": r[k],
                        "verdict": _verdict(r[k], 1.2, "max"),
                    }
                )
    out.extend(episode_targets(res.get("episodes")))
    return out


#: the engine's episode-average targets: (interface, preset, envs, actions, goal in env-steps/s)
EPISODE_GOALS = [
    ("vector", "ring10", 4096, "zero", 1_000_000),
    ("vector", "ring10", 4096, "random", 500_000),
    ("env.unwrapped.step", "ring10", 1, "zero", 100_000),
    ("env.unwrapped.step", "ring10", 1, "random", 100_000),
    ("pettingzoo.parallel", "ring10", 1, "zero", 50_000),
    ("pettingzoo.parallel", "ring10", 1, "random", 50_000),
]


def episode_targets(ep: dict | None) -> list[dict]:
    """The targets over whole episodes (section ``episodes``), with the previous build's
    figure from the same run beside this one's."""
    if not ep:
        return []
    out = []
    for interface, preset, N, actions, goal in EPISODE_GOALS:
        row = next(
            (
                r
                for r in ep["rows"]
                if (r["interface"], r["preset"], r["num_envs"], r["actions"])
                == (interface, preset, N, actions)
            ),
            None,
        )
        this = (row or {}).get("this", {}).get("env_steps_per_s")
        prev = (row or {}).get("previous", {}).get("env_steps_per_s")
        what = f"{N} envs" if interface == "vector" else "one env"
        out.append(
            {
                "target": f"{interface}, {preset}, {what}, {actions} actions, whole episodes "
                "(env-steps/s)",
                "goal": goal,
                "measured": this,
                "previous": prev,
                "verdict": _verdict(this, goal),
            }
        )
    return out


def print_targets(rows: list[dict]) -> None:
    print("-- targets (medians of this run)")
    body = [
        [
            r["target"],
            fmt(r["goal"]) if r["goal"] else "—",
            fmt(r["measured"]),
            fmt(r["previous"]) if r.get("previous") is not None else "—",
            r["verdict"],
        ]
        for r in rows
    ]
    print(table(["target", "goal", "measured", "previous build", "verdict"], body))
    print()
