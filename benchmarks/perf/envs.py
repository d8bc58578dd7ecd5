"""Section 1: the interfaces (single envs, PettingZoo, native vector env, SB3 VecEnv) on one
window of control steps, and (1b) each layer's own cost where the engine has little to do.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

import fvsa_env

from .common import MAX_EPISODE_STEPS, PRESETS, SEED, action_pool, env_kwargs, median, n_agents
from .table import fmt, table

#
# The cost of a control step depends on where the formation is: the integrator takes more
# substeps near obstacles (16 per step at the start of a pentagon episode, 60-120 while it
# passes its obstacles, 37 on average over an episode). So every interface is timed on the
# same window: control steps [W, W + K) after reset(seed) (W untimed), on fields SEED ..
# SEED + F - 1 for the single envs and SEED .. SEED + N - 1 for a vector of N (sub-env i
# gets SEED + i). A "long run" of the unwrapped env over whole episodes gives the episode
# average; its ratio to the window rate scales every row to an episode-average estimate.


def _window_single(step, reset, actions, cfg: dict, substeps_of=None) -> tuple[float, list]:
    """Fields SEED..SEED+F-1: reset, W untimed steps, K timed; (timed seconds, substeps)."""
    W, K = cfg["window"]
    el, subs = 0.0, []
    for f in range(cfg["single_fields"]):
        acts = actions[f % len(actions)]
        P = len(acts)
        reset(SEED + f)
        for i in range(W):
            if step(acts[i % P]):
                reset(None)
        if substeps_of is None:
            t0 = time.perf_counter()
            for i in range(W, W + K):
                if step(acts[i % P]):
                    reset(None)
            el += time.perf_counter() - t0
        else:
            t0 = time.perf_counter()
            for i in range(W, W + K):
                done = step(acts[i % P])
                subs.append(substeps_of())
                if done:
                    reset(None)
            el += time.perf_counter() - t0
    return el, subs


def bench_single_interfaces(preset: str, cfg: dict, rows: list[dict]) -> None:
    kw = env_kwargs(preset)
    n = n_agents(preset)
    W, K = cfg["window"]
    F = cfg["single_fields"]
    rng = np.random.default_rng(12345)

    wrapped = gym.make("FVSA-v0", **kw)
    u = wrapped.unwrapped
    core = u._core
    act_shape = u.action_space.shape
    # per field, one action per step of the window (random: drawn here, before any timing)
    pools = {
        "zero": [np.zeros((1, *act_shape), np.float32)],
        "random": [action_pool(rng, act_shape, W + K) for _ in range(F)],
    }
    for kind, acts in pools.items():
        state = {"ep": 0}

        # --- env.unwrapped.step (FVSAEnv itself; the TimeLimit is emulated: reset at 600)
        def ustep(a, state=state):
            term = u.step(a)[2]
            state["ep"] += 1
            return term or state["ep"] >= MAX_EPISODE_STEPS

        def ureset(seed, state=state):
            state["ep"] = 0
            u.reset(seed=seed)

        times, subs_all = [], []
        for _ in range(cfg["reps"]):
            el, subs = _window_single(ustep, ureset, acts, cfg, lambda: core.last_substeps)
            times.append(el)
            subs_all.extend(subs)
        rows.append(
            _row(
                preset,
                n,
                "env.unwrapped.step",
                1,
                None,
                kind,
                F * K,
                times,
                substeps=float(np.mean(subs_all)),
                substeps_max=int(np.max(subs_all)),
            )
        )

        # --- the same, over whole episodes (the long-run rate; resets included)
        L = cfg["long_run_steps"]
        long_acts = acts[0] if kind == "zero" else action_pool(rng, act_shape, L)
        times, subs_all = [], []
        for _ in range(cfg["reps"]):
            ureset(SEED)
            subs = []
            t0 = time.perf_counter()
            for i in range(L):
                done = ustep(long_acts[i % len(long_acts)])
                subs.append(core.last_substeps)
                if done:
                    ureset(None)
            times.append(time.perf_counter() - t0)
            subs_all.extend(subs)
        rows.append(
            _row(
                preset,
                n,
                "env.unwrapped.step, long run",
                1,
                None,
                kind,
                L,
                times,
                substeps=float(np.mean(subs_all)),
                substeps_max=int(np.max(subs_all)),
                window="whole episodes",
            )
        )

        # --- the raw binding _core.CoreEnv.step underneath: what FVSAEnv.step adds on top
        def cstep(a, state=state):
            term = core.step(a)[2]
            state["ep"] += 1
            return term or state["ep"] >= MAX_EPISODE_STEPS

        times = [_window_single(cstep, ureset, acts, cfg)[0] for _ in range(cfg["reps"])]
        rows.append(_row(preset, n, "_core.CoreEnv.step (raw)", 1, None, kind, F * K, times))

        # --- gymnasium.make("FVSA-v0") with its wrappers (passive checker, order, TimeLimit)
        def wstep(a):
            _, _, term, trunc, _ = wrapped.step(a)
            return term or trunc

        def wreset(seed):
            wrapped.reset(seed=seed)

        times = [_window_single(wstep, wreset, acts, cfg)[0] for _ in range(cfg["reps"])]
        rows.append(_row(preset, n, "gymnasium.make", 1, None, kind, F * K, times))

    # --- PettingZoo parallel env, dict actions (built before the timing)
    pz = fvsa_env.parallel_env(max_cycles=MAX_EPISODE_STEPS, **kw)
    pz.reset(seed=SEED)
    slot_agents = pz.unwrapped_env.slot_agents
    w = pz.unwrapped_env.act_per_slot
    names = list(pz.agents)
    slot_of = {a: slot_agents.index(int(a.split("_")[1])) for a in names}
    for kind, acts in pools.items():
        dicts = [
            [{a: act[slot_of[a] * w : (slot_of[a] + 1) * w].copy() for a in names} for act in f]
            for f in acts
        ]

        def pstep(d):
            pz.step(d)
            return not pz.agents

        def preset_(seed):
            pz.reset(seed=seed)

        times = [_window_single(pstep, preset_, dicts, cfg)[0] for _ in range(cfg["reps"])]
        rows.append(_row(preset, n, "pettingzoo.parallel", 1, None, kind, F * K, times))
    wrapped.close()
    pz.close()


def _vector_sizes(cfg: dict, n: int) -> list[int]:
    cap = cfg.get("max_vector_agents")
    return [N for N in cfg["num_envs"] if cap is None or N * n <= cap or N == 1]


def _window_vector(step, reset, acts, cfg: dict) -> tuple[float, float]:
    """reset(SEED), W untimed calls, K timed calls; the timed seconds, wall clock and CPU
    time of the process (all its threads)."""
    W, K = cfg["window"]
    P = len(acts)
    reset()
    for i in range(W):
        step(acts[i % P])
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(W, W + K):
        step(acts[i % P])
    return time.perf_counter() - t0, time.process_time() - c0


def _vector_row(preset, n, interface, N, threads, actions, calls, timed) -> dict:
    """A row from (wall, CPU) pairs: also env-steps per CPU-second (on a shared machine the
    wall-clock rate counts the time other jobs hold the cores; the CPU rate does not)."""
    walls = [w for w, _ in timed]
    cpu = [calls * N / c for _, c in timed]
    return _row(
        preset,
        n,
        interface,
        N,
        threads,
        actions,
        calls,
        walls,
        env_steps_per_cpu_s=median(cpu),
        env_steps_per_cpu_s_reps=cpu,
    )


def bench_vector(preset: str, cfg: dict, rows: list[dict]) -> None:
    kw = env_kwargs(preset)
    n = n_agents(preset)
    W, K = cfg["window"]
    rng = np.random.default_rng(54321)
    left_out = [N for N in cfg["num_envs"] if N not in _vector_sizes(cfg, n)]
    if left_out:
        rows.append(
            {
                "preset": preset,
                "interface": "gymnasium.make_vec",
                "skipped": f"num_envs "
                f"{left_out}: N·n > max_vector_agents {cfg['max_vector_agents']} (--quick)",
            }
        )
    for N in _vector_sizes(cfg, n):
        for T in cfg["threads"]:
            venv = gym.make_vec("FVSA-v0", num_envs=N, threads=T, **kw)
            shape = venv.action_space.shape
            pools = {
                "zero": np.zeros((1, *shape), np.float32),
                "random": action_pool(rng, shape, W + K),
            }
            for kind, acts in pools.items():
                timed = [
                    _window_vector(venv.step, lambda v=venv: v.reset(seed=SEED), acts, cfg)
                    for _ in range(cfg["reps"])
                ]
                rows.append(_vector_row(preset, n, "gymnasium.make_vec", N, T, kind, K, timed))
            venv.close()


def bench_sb3(preset: str, cfg: dict, rows: list[dict]) -> None:
    try:
        from fvsa_env.sb3 import SB3VecEnv
    except ImportError as e:  # stable-baselines3 is an optional extra
        rows.append({"preset": preset, "interface": "sb3.SB3VecEnv", "skipped": str(e)})
        return
    kw = env_kwargs(preset)
    n = n_agents(preset)
    N = cfg["sb3_num_envs"]
    if N not in _vector_sizes({**cfg, "num_envs": [N]}, n):
        rows.append(
            {
                "preset": preset,
                "interface": "sb3.SB3VecEnv",
                "skipped": f"{N}·{n} agents > "
                f"max_vector_agents {cfg['max_vector_agents']} (--quick)",
            }
        )
        return
    W, K = cfg["window"]
    rng = np.random.default_rng(777)
    for T in cfg["threads"]:
        venv = SB3VecEnv(num_envs=N, threads=T, max_episode_steps=MAX_EPISODE_STEPS, **kw)
        shape = (N, *venv.action_space.shape)
        pools = {
            "zero": np.zeros((1, *shape), np.float32),
            "random": action_pool(rng, shape, W + K),
        }

        def step(a, venv=venv):
            venv.step_async(a)
            venv.step_wait()

        def reset(venv=venv):
            venv.seed(SEED)
            venv.reset()

        for kind, acts in pools.items():
            timed = [_window_vector(step, reset, acts, cfg) for _ in range(cfg["reps"])]
            rows.append(_vector_row(preset, n, "sb3.SB3VecEnv", N, T, kind, K, timed))
        venv.close()


def bench_overhead(cfg: dict) -> dict:
    """µs per call of each interface where the engine has little to do (ring of 10, field
    "empty": no ν, few substeps), so the layers' own cost shows."""
    from fvsa_env.envs.vector import FVSAVectorEnv
    from fvsa_env.sb3 import SB3VecEnv

    kw = {"formation": "ring", "n_agents": 10, "field": "empty"}
    steps = cfg["overhead_steps"]
    wrapped = gym.make("FVSA-v0", **kw)
    u = wrapped.unwrapped
    core = u._core
    a = np.zeros(u.action_space.shape, np.float32)
    pz = fvsa_env.parallel_env(**kw)
    pz.reset(seed=SEED)
    d = {k: np.zeros(u.act_per_slot, np.float32) for k in pz.agents}

    def rep(step, reset) -> float:
        """CPU µs per call of ``step`` (True when a single env's episode ended: then reset,
        timed). CPU time of the process (every case runs on one thread, the batch's one
        worker included): the time other jobs hold the core is not counted."""
        reset()
        t0 = time.process_time()
        for _ in range(steps):
            if step():
                reset()
        return (time.process_time() - t0) / steps * 1e6

    def pz_step():
        pz.step(d)
        return not pz.agents

    cases = {
        "_core.CoreEnv.step": (lambda: core.step(a)[2], lambda: u.reset(seed=SEED)),
        "env.unwrapped.step": (lambda: u.step(a)[2], lambda: u.reset(seed=SEED)),
        "gymnasium.make": (lambda: any(wrapped.step(a)[2:4]), lambda: wrapped.reset(seed=SEED)),
        "pettingzoo.parallel": (pz_step, lambda: pz.reset(seed=SEED)),
    }
    for N in (1, 64):
        A = np.zeros((N, *u.action_space.shape), np.float32)
        v = FVSAVectorEnv(num_envs=N, threads=1, **kw)
        sb = SB3VecEnv(num_envs=N, threads=1, **kw)

        def sb_step(sb=sb, A=A):
            sb.step_async(A)
            sb.step_wait()
            return False

        cases[f"_core.CoreBatch.step N={N}"] = (
            lambda v=v, A=A: v._core.step(A) and False,
            lambda v=v: v.reset(seed=SEED),
        )
        cases[f"gymnasium.make_vec N={N}"] = (
            lambda v=v, A=A: v.step(A) and False,
            lambda v=v: v.reset(seed=SEED),
        )
        cases[f"sb3.SB3VecEnv N={N}"] = (sb_step, sb.reset)
    # the repetitions go round the cases, so that a change of the machine's load falls on
    # every case alike; one untimed round first
    times: dict[str, list[float]] = {k: [] for k in cases}
    for r in range(1 + max(cfg["reps"], 5)):
        for k, (step, reset) in cases.items():
            t = rep(step, reset)
            if r:
                times[k].append(t)
    out: dict[str, Any] = {"scenario": kw, "steps": steps, "rows": {}}
    rows = out["rows"]
    for k, ts in times.items():
        rows[k] = {"us_per_call": median(ts), "us_per_call_best": min(ts), "us_reps": ts}
    base = rows["_core.CoreEnv.step"]["us_per_call"]
    for k, r in rows.items():
        N = int(k.split("N=")[1]) if "N=" in k else 1
        r["num_envs"] = N
        r["us_per_env_step"] = r["us_per_call"] / N
        r["over_core_env_us"] = r["us_per_env_step"] - base
    wrapped.close()
    pz.close()
    return out


def add_episode_estimates(rows: list[dict]) -> None:
    """Scale every row by (long-run / window) rate of the unwrapped env, same preset+actions."""
    for r in rows:
        if "skipped" in r:
            continue
        ref = {
            x["interface"]: x["env_steps_per_s"]
            for x in rows
            if x.get("preset") == r["preset"] and x.get("actions") == r["actions"]
        }
        win, lr = ref.get("env.unwrapped.step"), ref.get("env.unwrapped.step, long run")
        if win and lr:
            f = 1.0 if r["interface"] == "env.unwrapped.step, long run" else lr / win
            r["episode_avg_factor"] = f
            r["episode_avg_env_steps_per_s_est"] = r["env_steps_per_s"] * f


def _row(preset, n, interface, N, threads, actions, calls, times, **extra) -> dict:
    rates = [calls * N / t for t in times]
    r = {
        "preset": preset,
        "n": n,
        "interface": interface,
        "num_envs": N,
        "threads": threads,
        "actions": actions,
        "calls_per_rep": calls,
        "env_steps_per_rep": calls * N,
        "rep_seconds": times,
        "env_steps_per_s": median(rates),
        "agent_steps_per_s": median(rates) * n,
        "env_steps_per_s_reps": rates,
        "env_steps_per_s_best": max(rates),
    }
    r.update(extra)
    return r


def print_envs(res: dict) -> None:
    rows = [r for r in res["env"] if "skipped" not in r]
    for preset in PRESETS:
        pr = [r for r in rows if r["preset"] == preset]
        if not pr:
            continue
        ref = {
            r["actions"]: r["env_steps_per_s"] for r in pr if r["interface"] == "env.unwrapped.step"
        }
        n = pr[0]["n"]
        W, K = res["settings"]["window"]
        print(
            f"-- 1. environments, {preset}: {PRESETS[preset]} (n = {n}). Timed: control steps "
            f"[{W}, {W + K}) after reset(seed) on {res['settings']['single_fields']} fields "
            "(single envs) or N fields (vector of N);\n   ratio: over env.unwrapped.step, same "
            "actions; '≈ episode avg': scaled by the long-run/window rate of env.unwrapped.step "
            f"(long run: {res['settings']['long_run_steps']} steps from reset, resets included)"
        )
        body = []
        for r in pr:
            ratio = ""
            if r["actions"] in ref:
                ratio = f"{r['env_steps_per_s'] / ref[r['actions']]:.2f}×"
            body.append(
                [
                    r["interface"],
                    r["num_envs"],
                    r["threads"] if r["threads"] is not None else "",
                    r["actions"],
                    fmt(r["env_steps_per_s"]),
                    fmt(r.get("env_steps_per_cpu_s")),
                    fmt(r["agent_steps_per_s"]),
                    ratio,
                    fmt(r.get("episode_avg_env_steps_per_s_est")),
                    fmt(r.get("substeps")) if "substeps" in r else "",
                ]
            )
        headers = ["interface", "envs", "thr", "actions", "env-steps/s", "per CPU-s"]
        headers += ["agent-steps/s"]
        headers += ["ratio", "≈ episode avg env-steps/s", "substeps/step"]
        print(table(headers, body))
        print()
    for r in res["env"]:
        if "skipped" in r:
            print(f"   ({r['preset']} {r['interface']} skipped: {r['skipped']})")
    if "overhead" in res:
        ov = res["overhead"]
        print(
            f"-- 1b. interface overhead: {ov['scenario']} (no ν: the "
            "engine's own work is small); 1 thread; CPU µs per env-step, and above "
            "_core.CoreEnv.step (the raw single-env binding)"
        )
        body = [
            [
                k,
                r["num_envs"],
                f"{r['us_per_call']:.1f}",
                f"{r['us_per_env_step']:.2f}",
                f"{r['over_core_env_us']:+.2f}",
            ]
            for k, r in ov["rows"].items()
        ]
        print(table(["interface", "envs", "µs/call", "µs/env-step", "µs over raw"], body))
        print()
