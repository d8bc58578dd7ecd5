"""Throughput benchmark of fvsa-env: one command, a table, a JSON file.

    .venv/bin/python benchmarks/throughput.py                 # full: ~15 min on 2 free cores
    .venv/bin/python benchmarks/throughput.py --quick         # a smoke run, < 30 s
    options: --reps 5  --out out/bench/throughput.json  --presets n5,n10,n50
             --num-envs 1,64,1024,4096  --threads 1,2  --window 3,12  --skip numpy,...

Measured in one run (medians of ``--reps`` repetitions of a fixed number of steps after a
warm-up), at the paper's stiffness (K = 5500, C = 12000) and the engine's default accuracy,
on the env defaults (gains, field "medium"):

1. env-steps/s and agent-steps/s of ``env.unwrapped.step``, ``gymnasium.make("FVSA-v0")``,
   the PettingZoo parallel env, the native vector env (``gymnasium.make_vec``, num_envs ×
   threads) and the SB3 VecEnv, for n = 5 (pentagon), 10 and 50 (grid), zero and random
   actions; the integrator substeps per control step of the single env; and (1b) each
   layer's own cost per step where the engine has almost nothing to do;
2. a plain numpy batched explicit implementation of the same equations
   (``benchmarks/numpy_baseline.py``) at its largest stable substep, on the same scenarios,
   as the ratio fvsa/numpy, with both implementations' accuracy against the Radau reference
   (and the engine's accuracy and substeps at looser ``sim.rtol`` / ``sim.atol``);
3. VMAS ``navigation`` (10 agents, CPU) as an outside anchor, if it is installed;
4. single-rollout cost per agent-step and per agent-substep for n = 10 … 10000, split into
   the integrator's marginal cost and the per-step work;
5. a roofline estimate (flops, bytes, libm calls and dependency chains per agent-substep of
   src/model/dynamics.rs; this CPU's peak and memory bandwidth) beside the measured ns.

The cost of a step depends on the phase of the episode (substeps rise near obstacles), so
all interfaces are timed on the same window of control steps after reset(seed); a long run
of the single env over whole episodes gives the factor to an episode-average estimate.
Nothing here asserts a timing. Every ratio is against a reference measured in the same run.
The machine's load is recorded (load average, and a 2-thread probe of the cores we get).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

# BLAS is used only by the untimed helpers (eigenvalues of the stability bound, the Radau
# reference); its thread pool spins badly on a small, busy machine (35x slower eigvals on
# 2 shared cores), and nothing timed here calls BLAS. Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import gymnasium as gym  # noqa: E402
from numpy_baseline import (  # noqa: E402
    NumpyBatch,
    empirical_stability_substeps,
    linear_stability_substeps,
)

import fvsa_env  # noqa: E402
from fvsa_env import Scenario, simulate  # noqa: E402
from fvsa_env.report import json_safe  # noqa: E402

#: the benchmark presets: the env default (pentagon, n = 5) and grids of 10 and 50
PRESETS: dict[str, dict[str, Any]] = {
    "n5": {"formation": "pentagon", "field": "medium"},
    "n10": {"formation": "grid", "n_agents": 10, "field": "medium"},
    "n50": {"formation": "grid", "n_agents": 50, "field": "medium"},
}
SEED = 0
MAX_EPISODE_STEPS = 600
#: substeps per control step of the scaling section's second run
FINE_SUBSTEPS = 20


# =========================================================================== settings


def settings(quick: bool, reps: int | None) -> dict[str, Any]:
    """Sizes of every section; --quick keeps a run well under 30 s on 2 busy cores."""
    if quick:
        return {
            "quick": True,
            "reps": reps or 3,
            "num_envs": [1, 64, 256],
            "threads": [1, 2],
            "window": (2, 6),  # (W, K): control steps [W, W + K) after reset are timed
            "single_fields": 2,
            "long_run_steps": 300,
            "max_vector_agents": 2560,  # quick only: skip vector sizes with N·n above this
            "sb3_num_envs": 64,
            "overhead_steps": 100,
            "numpy_batches": [1, 64],
            "numpy_substeps": 40,  # timed substeps per rep (cost per substep is constant)
            "stability_horizon": 0.25,
            "stability_trials": 1,  # quick: only check that the linear bound runs
            "accuracy_horizon": 0.5,
            "tolerances": [1e-6, 1e-5, 1e-4],
            "scaling_n": [10, 100, 1000, 10000],
            "scaling_agent_steps": 20000,
            "scaling_max_steps": 200,
            "roofline_duration": 10.0,
            "bandwidth_mb": 256,
            "vmas_num_envs": [1, 64],
            "vmas_min_calls": 5,
            "vmas_agent_steps": 20000,
        }
    return {
        "quick": False,
        "reps": reps or 5,
        "num_envs": [1, 64, 1024, 4096],
        "threads": [1, 2],
        "window": (3, 12),
        "single_fields": 8,
        "long_run_steps": 3000,
        "max_vector_agents": None,
        "sb3_num_envs": 64,
        "overhead_steps": 150,
        "numpy_batches": [1, 64, 1024],
        "numpy_substeps": 400,
        "stability_horizon": 20.0,
        "stability_trials": 6,
        "accuracy_horizon": 5.0,
        "tolerances": [1e-7, 1e-6, 1e-5, 1e-4, 1e-3],
        "scaling_n": [10, 100, 1000, 10000],
        "scaling_agent_steps": 400000,
        "scaling_max_steps": 600,
        "roofline_duration": 30.0,
        "bandwidth_mb": 1024,
        "vmas_num_envs": [1, 64, 1024],
        "vmas_min_calls": 20,
        "vmas_agent_steps": 400000,
    }


# =========================================================================== machine


def _cpuinfo() -> dict[str, Any]:
    info: dict[str, Any] = {"model": platform.processor() or "unknown", "mhz": None, "flags": []}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    m = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    if m:
        info["model"] = m.group(1).strip()
    mhz = [float(x) for x in re.findall(r"^cpu MHz\s*:\s*([\d.]+)", text, re.M)]
    if mhz:
        info["mhz"] = max(mhz)
    f = re.search(r"^flags\s*:\s*(.+)$", text, re.M)
    if f:
        info["flags"] = sorted(set(f.group(1).split()) & {"avx", "avx2", "fma", "avx512f"})
    return info


def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10, check=True
        )
        return r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def _loadavg() -> list[float] | None:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return None


def parallel_probe(threads: int = 2, mb: int = 32) -> dict[str, float]:
    """How many cores this process really gets now: a GIL-free hash on 1 and on ``threads``
    threads. Another busy job on the machine shows up as a speedup well below ``threads``."""
    import hashlib
    import threading

    data = b"\x00" * (mb << 20)

    def run(k: int) -> tuple[float, float]:
        ts = [threading.Thread(target=lambda: hashlib.sha256(data).digest()) for _ in range(k)]
        w, c = time.perf_counter(), time.process_time()
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        return time.perf_counter() - w, time.process_time() - c

    run(1)
    w1, _ = min(run(1) for _ in range(3))
    wk, ck = min(run(threads) for _ in range(3))
    return {
        "threads": threads,
        "speedup": threads * w1 / wk,
        "cpu_over_wall": ck / wk,
    }


def machine_info() -> dict[str, Any]:
    import pettingzoo

    cpu = _cpuinfo()
    status = _git("status", "--porcelain", "--untracked-files=no")
    out = {
        "cpu_model": cpu["model"],
        "cpu_mhz": cpu["mhz"],
        "cpu_flags": cpu["flags"],
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "pettingzoo": pettingzoo.__version__,
        "fvsa_env": fvsa_env.__version__,
        "git_commit": _git("rev-parse", "HEAD"),
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "git_dirty": None if status is None else bool(status),
        "loadavg_start": _loadavg(),
        "parallel_probe": parallel_probe(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
    }
    try:
        import stable_baselines3

        out["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        out["stable_baselines3"] = None
    return out


# =========================================================================== helpers


def median(xs: list[float]) -> float:
    return float(statistics.median(xs)) if xs else float("nan")


def action_pool(rng: np.random.Generator, shape: tuple[int, ...], size: int) -> np.ndarray:
    """``size`` random actions uniform in [-1, 1] (float32), drawn before any timing."""
    return rng.uniform(-1.0, 1.0, (size, *shape)).astype(np.float32)


def env_kwargs(preset: str) -> dict[str, Any]:
    return dict(PRESETS[preset])


def n_agents(preset: str) -> int:
    kw = PRESETS[preset]
    return Scenario.random(0, formation=kw["formation"], n_agents=kw.get("n_agents")).n


def env_scenarios(preset: str, seeds: list[int], **overrides: Any) -> list[Scenario]:
    """The scenarios the envs of a preset play after ``reset(seed=s)``, s in ``seeds``.

    Taken from the env itself, so that they carry the env's default gains and dt, whatever
    those are (``overrides`` replace env keywords, e.g. ``field``).
    """
    from fvsa_env.envs.single import FVSAEnv

    env = FVSAEnv(**{**env_kwargs(preset), **overrides})
    out = []
    for s in seeds:
        env.reset(seed=s)
        out.append(env.scenario)
    env.close()
    return out


# =========================================================================== 1. envs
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


def _window_vector(step, reset, acts, cfg: dict) -> float:
    """reset(SEED), W untimed calls, K timed calls; the timed seconds."""
    W, K = cfg["window"]
    P = len(acts)
    reset()
    for i in range(W):
        step(acts[i % P])
    t0 = time.perf_counter()
    for i in range(W, W + K):
        step(acts[i % P])
    return time.perf_counter() - t0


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
                times = [
                    _window_vector(venv.step, lambda v=venv: v.reset(seed=SEED), acts, cfg)
                    for _ in range(cfg["reps"])
                ]
                rows.append(_row(preset, n, "gymnasium.make_vec", N, T, kind, K, times))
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
            times = [_window_vector(step, reset, acts, cfg) for _ in range(cfg["reps"])]
            rows.append(_row(preset, n, "sb3.SB3VecEnv", N, T, kind, K, times))
        venv.close()


def bench_overhead(cfg: dict) -> dict:
    """µs per call of each interface where the engine has almost nothing to do (pentagon,
    field "empty": 5 substeps per step, no ν), so the layers' own cost shows."""
    from fvsa_env.envs.vector import FVSAVectorEnv
    from fvsa_env.sb3 import SB3VecEnv

    kw = {"formation": "pentagon", "field": "empty"}
    steps = cfg["overhead_steps"]
    wrapped = gym.make("FVSA-v0", **kw)
    u = wrapped.unwrapped
    core = u._core
    a = np.zeros(u.action_space.shape, np.float32)
    pz = fvsa_env.parallel_env(**kw)
    pz.reset(seed=SEED)
    d = {k: np.zeros(u.act_per_slot, np.float32) for k in pz.agents}

    def timed(step, reset) -> dict:
        """``step`` returns True when a single env's episode ended (then reset, timed)."""
        ts = []
        for _ in range(cfg["reps"]):
            reset()
            t0 = time.perf_counter()
            for _ in range(steps):
                if step():
                    reset()
            ts.append((time.perf_counter() - t0) / steps * 1e6)
        return {"us_per_call": median(ts), "us_per_call_best": min(ts)}

    def pz_step():
        pz.step(d)
        return not pz.agents

    out: dict[str, Any] = {"scenario": kw, "steps": steps, "rows": {}}
    rows = out["rows"]
    rows["_core.CoreEnv.step"] = timed(lambda: core.step(a)[2], lambda: u.reset(seed=SEED))
    rows["env.unwrapped.step"] = timed(lambda: u.step(a)[2], lambda: u.reset(seed=SEED))
    rows["gymnasium.make"] = timed(
        lambda: any(wrapped.step(a)[2:4]), lambda: wrapped.reset(seed=SEED)
    )
    rows["pettingzoo.parallel"] = timed(pz_step, lambda: pz.reset(seed=SEED))
    for N in (1, 64):
        A = np.zeros((N, *u.action_space.shape), np.float32)
        v = FVSAVectorEnv(num_envs=N, threads=1, **kw)
        rows[f"_core.CoreBatch.step N={N}"] = timed(
            lambda v=v, A=A: v._core.step(A) and False, lambda v=v: v.reset(seed=SEED)
        )
        rows[f"gymnasium.make_vec N={N}"] = timed(
            lambda v=v, A=A: v.step(A) and False, lambda v=v: v.reset(seed=SEED)
        )
        sb = SB3VecEnv(num_envs=N, threads=1, **kw)

        def sb_step(sb=sb, A=A):
            sb.step_async(A)
            sb.step_wait()
            return False

        rows[f"sb3.SB3VecEnv N={N}"] = timed(sb_step, sb.reset)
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


# =========================================================================== 2. numpy


def bench_numpy(cfg: dict, env_rows: list[dict], presets: list[str]) -> dict:
    out: dict[str, Any] = {"scheme": "symplectic", "presets": {}}
    for preset in presets:
        n = n_agents(preset)
        first = [env_scenarios(preset, [SEED])[0].to_dict()]
        t0 = time.perf_counter()
        lin = linear_stability_substeps(first)
        search = empirical_stability_substeps(
            first,
            horizon=cfg["stability_horizon"],
            start=lin,
            max_trials=cfg["stability_trials"],
            linear=lin,
        )
        emp = search["substeps"]
        if cfg["quick"] or emp is None:
            # a short horizon cannot see a slowly growing mode: never go below the linear bound
            used = max(lin, emp or lin)
        else:
            used = emp
        p = {
            "n": n,
            "linear_substeps": lin,
            "empirical_substeps": emp,
            "substeps_used": used,
            "h": 0.05 / used,
            "search": search,
            "search_seconds": time.perf_counter() - t0,
            "batches": [],
        }
        for B in cfg["numpy_batches"]:
            # the fields the vector env plays after reset(seed=SEED): SEED + i
            ds = [s.to_dict() for s in env_scenarios(preset, [SEED + i for i in range(B)])]
            nb = NumpyBatch(ds, used)
            S = cfg["numpy_substeps"]
            times = []
            for _ in range(cfg["reps"]):
                nb.reset()
                nb.substep()
                nb.substep()
                t1 = time.perf_counter()
                for _ in range(S):
                    nb.substep()
                times.append(time.perf_counter() - t1)
            rates = [B * S / (t * used) for t in times]
            entry = {
                "batch": B,
                "timed_substeps": S,
                "us_per_substep": median(times) / S * 1e6,
                "ns_per_agent_substep": median(times) / S / (B * n) * 1e9,
                "env_steps_per_s": median(rates),
                "agent_steps_per_s": median(rates) * n,
            }
            for T in (1, 2):
                match = [
                    r
                    for r in env_rows
                    if r.get("preset") == preset
                    and r.get("interface") == "gymnasium.make_vec"
                    and r.get("num_envs") == B
                    and r.get("threads") == T
                    and r.get("actions") == "zero"
                ]
                if match:
                    m = match[0]
                    entry[f"fvsa_vector_t{T}_env_steps_per_s"] = m["env_steps_per_s"]
                    entry[f"ratio_fvsa_t{T}_over_numpy"] = (
                        m["env_steps_per_s"] / entry["env_steps_per_s"]
                    )
                    if "episode_avg_env_steps_per_s_est" in m:
                        entry[f"ratio_fvsa_t{T}_over_numpy_episode_avg_est"] = (
                            m["episode_avg_env_steps_per_s_est"] / entry["env_steps_per_s"]
                        )
            p["batches"].append(entry)
        out["presets"][preset] = p
    return out


# =========================================================================== accuracy


def bench_accuracy(cfg: dict, numpy_res: dict) -> dict:
    """Max position error against Radau (rtol 1e-9) of the engine and of the numpy baseline."""
    from fvsa_env.testing.reference import reference_rollout

    H = cfg["accuracy_horizon"]
    # a short start-goal distance, so that the formation passes its obstacles within H
    scn = env_scenarios("n5", [3], field={"preset": "medium", "distance": [6.0, 7.0]})[0]
    d = scn.to_dict()
    t0 = time.perf_counter()
    _, ref = reference_rollout(d, duration=H)
    ref_s = time.perf_counter() - t0
    cl = []
    for o in d["obstacles"]:
        c = np.asarray(o["center"])
        cl.append(np.linalg.norm(ref - c, axis=2) - o["radius"])
    min_clear = float(np.min(cl)) if cl else float("inf")
    res: dict[str, Any] = {
        "scenario": "pentagon, field medium with start-goal distance 6-7 m, seed 3, env gains "
        f"{d['controller']}",
        "horizon_s": H,
        "reference_seconds": ref_s,
        "min_clearance_m": min_clear,
        "engine": [],
        "numpy": [],
    }
    default_tol = scn.to_dict()["sim"]["rtol"]
    for tol in cfg["tolerances"]:
        s = scn.replace(sim={"rtol": tol, "atol": tol})
        t1 = time.perf_counter()
        r = simulate(s, duration=H)
        el = time.perf_counter() - t1
        res["engine"].append(
            {
                "tolerance": tol,
                "default": tol == default_tol,
                "max_error_m": float(np.abs(r.positions - ref).max()),
                "substeps_per_step": r.substeps / (len(r.t) - 1),
                "seconds": el,
            }
        )
    n5 = numpy_res["presets"].get("n5")
    N = n5["substeps_used"] if n5 else linear_stability_substeps([d])
    for scheme in ("symplectic", "heun"):
        nb = NumpyBatch([d], N, scheme=scheme)
        t1 = time.perf_counter()
        _, pos = nb.rollout(H)
        el = time.perf_counter() - t1
        res["numpy"].append(
            {
                "scheme": scheme,
                "substeps_per_step": N,
                "max_error_m": float(np.abs(pos[:, 0] - ref).max()),
                "seconds": el,
            }
        )
    return res


# =========================================================================== 3. VMAS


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


# =========================================================================== 4. scaling


def bench_scaling(cfg: dict) -> list[dict]:
    """simulate() of grids of n agents, field empty (no ν: the linear part alone).

    Each n runs twice: at the default substep (h = 0.01 s, 5 substeps per control step) and
    with ``sim.max_substep`` = dt/20 (20 substeps). The difference is the integrator's
    marginal cost per agent-substep; the rest is per control step (sampling, metrics, the
    output arrays) and per rollout (setup).
    """
    rows = []
    for n in cfg["scaling_n"]:
        steps = int(min(cfg["scaling_max_steps"], max(5, cfg["scaling_agent_steps"] // n)))
        scn = Scenario.random(0, formation="grid", n_agents=n, field="empty")
        fine = scn.replace(sim={"max_substep": scn.dt / FINE_SUBSTEPS})
        duration = steps * scn.dt
        simulate(scn, duration=scn.dt)  # warm-up
        res = {}
        for name, s in (("default", scn), ("fine", fine)):
            times, subs = [], 0
            for _ in range(cfg["reps"]):
                t0 = time.perf_counter()
                r = simulate(s, duration=duration)
                times.append(time.perf_counter() - t0)
                subs = r.substeps
            res[name] = (median(times), subs)
        (t, subs), (tf, subs_f) = res["default"], res["fine"]
        marginal = (tf - t) / ((subs_f - subs) * n)
        rows.append(
            {
                "n": n,
                "coleaders": int(len(scn.coleaders)),
                "steps": steps,
                "substeps": subs,
                "seconds": t,
                "ns_per_agent_step": t / (steps * n) * 1e9,
                "ns_per_agent_substep": t / (subs * n) * 1e9,
                "fine_substeps": subs_f,
                "fine_seconds": tf,
                "marginal_ns_per_agent_substep": marginal * 1e9,
                "overhead_ns_per_agent_step": (t - marginal * subs * n) / (steps * n) * 1e9,
            }
        )
    base = next((r for r in rows if r["n"] == 100), rows[0])
    for r in rows:
        for k in (
            "ns_per_agent_step",
            "marginal_ns_per_agent_substep",
            "overhead_ns_per_agent_step",
        ):
            r[f"{k}_vs_n100"] = r[k] / base[k] if base[k] > 0 else float("nan")
        r["per_agent_cost_vs_n100"] = r["ns_per_agent_step_vs_n100"]
    return rows


# =========================================================================== 5. roofline

#: flops per agent per accepted substep of the linear (implicit) part and the error control,
#: per axis, read off src/model/dynamics.rs (Integrator::first_stage, attempt, implicit_stage,
#: filter_error; Model::linear_forces; Chain::add_forces / add_spring_forces /
#: add_stiffness_forces; one link per agent). ARK3(2)4L[2]SA: stage 1 explicit, stages 2-4
#: implicit with predictors summing 1, 2 and 3 earlier stages.
LINEAR_FLOPS_PER_AXIS = {
    "stage 1: linear forces (diag + spring-damper links), ×1/m": 4 + 8 + 1,
    "stages 2-4: predictors x*, v* (6 flops per earlier stage, 1+2+3 stages) + x0 + h·": 6 * 6
    + 3 * 4,
    "stages 2-4: bα(x−C), spring links, rhs = m v* + γh F": 3 * (2 + 5 + 3),
    "stages 2-4: Thomas forward + back sweep": 3 * (3 + 2),
    "stages 2-4: V, X = x* + γh V; f_I = (V − v*)/(γh)": 3 * (2 + 2),
    "new state and error estimate: 4 stages × 9, + 6": 4 * 9 + 6,
    "error filter: stiffness links, rhs, Thomas sweeps, update": 2 + 4 + 3 + 5 + 2,
    "WRMS weights and sum": 12,
}
#: bytes moved per agent per substep per axis (8-byte loads + stores of the same loops;
#: chain order indices 8 B): what the loops touch in L1, not DRAM traffic
LINEAR_BYTES_PER_AXIS = 72 + 6 * 56 + 3 * (40 + 240 + 48 + 48) + 4 * 56 + 48 + 200 + 64
#: refactorisation (Tridiag::factor) when h changes (nearly every substep under error
#: control): per agent per axis, incl. 2 divisions
REFACTOR_FLOPS_PER_AXIS = 13
REFACTOR_DIVS_PER_AXIS = 2
#: explicit ν term, per explicit agent (co-leader) per substep: explicit_accel_and_rate
#: (stage 1, which also gives ω and the contact flag) and explicit_accel (stages 2-4); per
#: obstacle: 2 sub, 2 mul + add + sqrt (the norm), −r, |·|, max, 1/d, accumulate (≈ 7 flops
#: + 1 sqrt + 1 div), plus R, R^⊥ and the output
EXPLICIT_CALLS = 4
EXPLICIT_FLOPS_PER_OBSTACLE = 7
EXPLICIT_FLOPS_FIXED = 12
EXPLICIT_BYTES_PER_OBSTACLE = 32  # centre, radius, side


def flop_model(n: int, n_explicit: int, n_obstacles: int, refactor_fraction: float) -> dict:
    lin = 2 * sum(LINEAR_FLOPS_PER_AXIS.values())
    ref = 2 * REFACTOR_FLOPS_PER_AXIS * refactor_fraction
    frac = n_explicit / n
    expl = (
        frac * EXPLICIT_CALLS * (EXPLICIT_FLOPS_FIXED + n_obstacles * EXPLICIT_FLOPS_PER_OBSTACLE)
    )
    divsqrt = (
        frac * EXPLICIT_CALLS * n_obstacles * 2 + 2 * REFACTOR_DIVS_PER_AXIS * refactor_fraction
    )
    flops = lin + ref + expl + divsqrt
    # the engine computes norms as sqrt(dx*dx + dy*dy) (counted in div/sqrt): no libm hypot
    hypot = 0.0
    bytes_ = 2 * LINEAR_BYTES_PER_AXIS + frac * EXPLICIT_CALLS * (
        64 + n_obstacles * EXPLICIT_BYTES_PER_OBSTACLE
    )
    return {
        "flops": flops,
        "flops_linear": lin,
        "flops_refactor": ref,
        "flops_explicit": expl,
        "div_sqrt": divsqrt,
        "hypot_calls": hypot,
        "bytes_touched": bytes_,
    }


def measure_hypot_ns() -> float:
    """ns per libm hypot call, as numpy's np.hypot loop measures it (an estimate of what
    each f64::hypot in the engine costs; the engine's build may link a different libm)."""
    a = np.random.default_rng(0).uniform(-5.0, 5.0, 1 << 20)
    b = a[::-1].copy()
    o = np.empty_like(a)
    np.hypot(a, b, out=o)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        np.hypot(a, b, out=o)
        ts.append(time.perf_counter() - t0)
    return min(ts) / a.size * 1e9


def measure_bandwidth(mb: int, reps: int) -> float:
    """GB/s of a large numpy copy (read + write counted)."""
    a = np.ones(mb * (1 << 20) // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    ts = []
    for _ in range(max(reps, 3)):
        t0 = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t0)
    return 2 * a.nbytes / min(ts) / 1e9


def bench_roofline(cfg: dict, scaling: list[dict], presets: list[str]) -> dict:
    cpu = _cpuinfo()
    ghz = (cpu["mhz"] or 2000.0) / 1000.0
    cores = os.cpu_count() or 1
    # flops/cycle/core: scalar f64 on 2 FP pipes (4 with FMA); AVX2 FMA: 2 ports × 4 × 2
    peaks = {
        "scalar_f64_no_fma": 2,
        "scalar_f64_fma": 4,
        "avx2_fma": 16,
    }
    if "avx512f" in cpu["flags"]:
        peaks["avx512_fma (2 units assumed)"] = 32
    bw = measure_bandwidth(cfg["bandwidth_mb"], cfg["reps"])
    hypot_ns = measure_hypot_ns()
    # assumed throughputs (cycles) of scalar divsd/sqrtsd on recent x86 cores; libm hypot is
    # a function call of several times that
    DIV_CYCLES = 4.0
    out: dict[str, Any] = {
        "ghz": ghz,
        "cores": cores,
        "flops_per_cycle_per_core": peaks,
        "peak_gflops_all_cores": {k: v * ghz * cores for k, v in peaks.items()},
        "copy_bandwidth_gbs": bw,
        "hypot_ns_per_call": hypot_ns,
        "bandwidth_array_mb": cfg["bandwidth_mb"],
        "assumed_div_sqrt_cycles": DIV_CYCLES,
        "linear_flops_per_axis": LINEAR_FLOPS_PER_AXIS,
        "cases": [],
        "notes": [
            "flops counted from the loops of src/model/dynamics.rs (add/sub/mul = 1, div/sqrt = 1 "
            "but bounded separately by their throughput); bytes = what the loops load and "
            "store (mostly L1-resident for small n)",
            "DRAM traffic per agent-substep is tiny: the state is touched once per substep "
            "but stays in cache; for one env per thread the work is compute/latency bound",
            "latency bound: the Thomas sweeps are recurrences (forward ~3 dependent ops, "
            "back ~2, 4 cycles each) and the link-force loops carry a store-to-load chain "
            "(f[b] -= T; next link f[a] += T'), ~9 cycles per link; the X and Y chains are "
            "independent and may overlap only while both fit the out-of-order window",
            "the release build has no target-cpu flags: x86-64 baseline (SSE2), no FMA, "
            "no AVX; per-env loops are recurrences and do not vectorise anyway",
        ],
    }
    lat_cycles = 2 * (2 * (3 + 2) * 4) + 2 * 3 * 9  # 4 Thomas solves + 6 link-force loops

    def bounds(fm: dict) -> dict:
        b = {}
        for k, v in peaks.items():
            b[f"compute_{k}_ns"] = fm["flops"] / (v * ghz)
        b["div_sqrt_throughput_ns"] = fm["div_sqrt"] * DIV_CYCLES / ghz
        b["bytes_at_dram_bw_ns"] = fm["bytes_touched"] / (bw / cores)
        b["latency_chain_ns"] = lat_cycles / ghz
        b["hypot_calls_ns"] = fm["hypot_calls"] * hypot_ns
        b["largest_bound_ns"] = max(
            b["compute_scalar_f64_no_fma_ns"],
            b["div_sqrt_throughput_ns"],
            b["latency_chain_ns"],
            b["hypot_calls_ns"],
        )
        return b

    # (a) the linear part alone: field "empty" (no ν), h constant (no refactorisation)
    for r in scaling:
        fm = flop_model(r["n"], 0, 0, 0.0)
        out["cases"].append(
            {
                "case": f"integrator, grid n={r['n']}, field empty (marginal)",
                "measured_ns_per_agent_substep": r["marginal_ns_per_agent_substep"],
                "model": fm,
                "bounds_ns_per_agent_substep_one_core": bounds(fm),
            }
        )
    # (b) the env presets (field medium, the env's gains): ν and refactorisations included
    for preset in presets:
        scns = env_scenarios(preset, [0, 1])
        simulate(scns[0], duration=0.05)
        el, subs, steps = 0.0, 0, 0
        for s in scns:
            ts = []
            for _ in range(max(1, cfg["reps"] // 2)):
                t0 = time.perf_counter()
                r = simulate(s, duration=cfg["roofline_duration"])
                ts.append(time.perf_counter() - t0)
            el += median(ts)
            subs += r.substeps
            steps += len(r.t) - 1
        n = scns[0].n
        n_obs = float(np.mean([len(s.to_dict()["obstacles"]) for s in scns]))
        n_expl = len(scns[0].coleaders)
        # rotation-limited substeps change h (refactor); base substeps (5 per step) do not
        refactor = max(0.0, 1.0 - 5.0 * steps / subs)
        fm = flop_model(n, n_expl, int(round(n_obs)), refactor)
        out["cases"].append(
            {
                "case": f"simulate {preset} ({PRESETS[preset]['formation']}, n={n}, "
                f"field medium, g={scns[0].to_dict()['controller']['nu_gain']:g}), 2 fields",
                "measured_ns_per_agent_substep": el / (subs * n) * 1e9,
                "substeps_per_step": subs / steps,
                "obstacles": n_obs,
                "explicit_agents": n_expl,
                "model": fm,
                "bounds_ns_per_agent_substep_one_core": bounds(fm),
            }
        )
    return out


# =========================================================================== printing


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    ax = abs(x)
    if ax >= 1e6:
        return f"{x / 1e6:.2f}M"
    if ax >= 1e4:
        return f"{x / 1e3:.1f}k"
    if ax >= 100:
        return f"{x:.0f}"
    if ax >= 1:
        return f"{x:.{digits - 1}f}".rstrip("0").rstrip(".") if ax < 10 else f"{x:.1f}"
    return f"{x:.{digits}g}"


def table(headers: list[str], rows: list[list[Any]]) -> str:
    cells = [[str(c) for c in r] for r in rows]
    widths = [
        max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)
    ]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    sep = "  ".join("-" * w for w in widths)
    body = [
        "  ".join(
            c.rjust(w) if j else c.ljust(w) for j, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in cells
    ]
    return "\n".join([line, sep, *body])


def print_report(res: dict) -> None:
    m = res["machine"]
    print(f"\n== fvsa-env throughput ({'quick' if res['settings']['quick'] else 'full'}) ==")
    print(
        f"CPU {m['cpu_model']} @ {m['cpu_mhz']} MHz, {m['cores']} cores; python {m['python']}, "
        f"numpy {m['numpy']}, gymnasium {m['gymnasium']}; commit {str(m['git_commit'])[:10]}"
        f"{' (dirty)' if m['git_dirty'] else ''}; load average at start {m['loadavg_start']}"
    )
    pp = m["parallel_probe"]
    print(
        f"cores available now: a GIL-free hash on {pp['threads']} threads runs "
        f"{pp['speedup']:.2f}× the 1-thread rate (another busy job shows as < {pp['threads']}×)"
    )
    print(f"medians of {res['settings']['reps']} repetitions\n")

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
                    _fmt(r["env_steps_per_s"]),
                    _fmt(r["agent_steps_per_s"]),
                    ratio,
                    _fmt(r.get("episode_avg_env_steps_per_s_est")),
                    _fmt(r.get("substeps")) if "substeps" in r else "",
                ]
            )
        headers = ["interface", "envs", "thr", "actions", "env-steps/s", "agent-steps/s"]
        headers += ["ratio", "≈ episode avg env-steps/s", "substeps/step"]
        print(table(headers, body))
        print()
    for r in res["env"]:
        if "skipped" in r:
            print(f"   ({r['preset']} {r['interface']} skipped: {r['skipped']})")
    if "overhead" in res:
        ov = res["overhead"]
        print(
            f"-- 1b. interface overhead: {ov['scenario']} (5 substeps per step, no ν: the "
            "engine's own work is small); 1 thread; µs per env-step, and above "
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

    if "numpy" in res:
        _print_numpy(res)
    if "vmas" in res:
        _print_vmas(res["vmas"])
    if "scaling" in res:
        _print_scaling(res["scaling"])
    if "roofline" in res:
        _print_roofline(res["roofline"])
    secs = ", ".join(f"{k} {v:.1f}" for k, v in res.get("section_seconds", {}).items())
    print(f"\nwrote {res['out']}  ({res['seconds']:.1f} s: {secs})")


def _print_numpy(res: dict) -> None:
    nm = res["numpy"]
    print(
        "-- 2. plain numpy batched explicit baseline (semi-implicit Euler at its largest stable "
        "h), the fields the vector env plays (0..B-1), zero actions;\n   fvsa = native vector "
        "env (obs, rewards, autoreset) at num_envs = B on the timed window; '≈ ep' = with the "
        "episode-average estimate of fvsa; numpy cost per substep does not depend on the state"
    )

    def ratio(b: dict, key: str) -> str:
        return _fmt(b[key]) + "×" if key in b else "—"

    body = []
    for preset, p in nm["presets"].items():
        for b in p["batches"]:
            body.append(
                [
                    preset,
                    f"{p['substeps_used']} ({p['linear_substeps']} lin, "
                    + (f"{p['empirical_substeps']} emp)" if p["search"]["resolved"] else "emp —)"),
                    f"{p['h']:.3g}",
                    b["batch"],
                    f"{b['us_per_substep']:.0f}",
                    _fmt(b["env_steps_per_s"]),
                    _fmt(b.get("fvsa_vector_t1_env_steps_per_s")),
                    ratio(b, "ratio_fvsa_t1_over_numpy"),
                    ratio(b, "ratio_fvsa_t2_over_numpy"),
                    ratio(b, "ratio_fvsa_t1_over_numpy_episode_avg_est"),
                ]
            )
    headers = ["preset", "substeps/step N", "h (s)", "batch", "µs/substep"]
    headers += ["numpy env-steps/s", "fvsa 1 thr", "fvsa/numpy 1 thr", "fvsa/numpy 2 thr"]
    headers += ["fvsa/numpy 1 thr ≈ ep"]
    print(table(headers, body))
    for preset, p in nm["presets"].items():
        s = p["search"]
        print(
            f"   {preset}: stability search over {s['horizon']} s, trials (N, diverged at t) "
            f"{s['trials']}, resolved={s['resolved']}"
        )
    print()

    acc = res["accuracy"]
    print(
        f"-- accuracy against Radau (rtol 1e-9) over {acc['horizon_s']} s: {acc['scenario']}; "
        f"min clearance on the reference path {acc['min_clearance_m']:.3f} m"
    )
    body = []
    for e in acc["engine"]:
        body.append(
            [
                f"engine ARK3(2)4L[2]SA, rtol = atol = {e['tolerance']:g}"
                + (" (default)" if e["default"] else ""),
                f"{e['substeps_per_step']:.1f}",
                f"{e['max_error_m']:.2e}",
                f"{e['seconds'] * 1e3:.1f}",
            ]
        )
    for e in acc["numpy"]:
        body.append(
            [
                f"numpy {e['scheme']}",
                e["substeps_per_step"],
                f"{e['max_error_m']:.2e}",
                f"{e['seconds'] * 1e3:.0f}",
            ]
        )
    print(table(["integrator", "substeps/step", "max |Δq| (m)", "ms"], body))
    print()


def _print_vmas(v: dict) -> None:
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
                            _fmt(r["env_steps_per_s"]),
                            _fmt(r["agent_steps_per_s"]),
                        ]
                        for r in v["rows"]
                    ],
                )
            )
        if "error" in v:
            print(f"   error: {v['error']}")
    print()


def _print_scaling(rows: list[dict]) -> None:
    print(
        "-- 4. single rollout (fvsa_env.simulate), grid, field empty (linear part only); "
        f"integrator = marginal cost from a second run at {FINE_SUBSTEPS} substeps/step, "
        "per-step = the rest (sampling, metrics, outputs, setup)"
    )
    body = []
    for r in rows:
        body.append(
            [
                r["n"],
                r["coleaders"],
                r["steps"],
                r["substeps"],
                f"{r['seconds'] * 1e3:.1f}",
                _fmt(r["ns_per_agent_step"]),
                _fmt(r["ns_per_agent_substep"]),
                _fmt(r["marginal_ns_per_agent_substep"]),
                _fmt(r["overhead_ns_per_agent_step"]),
                f"{r['ns_per_agent_step_vs_n100']:.2f}×",
                f"{r['marginal_ns_per_agent_substep_vs_n100']:.2f}×",
                f"{r['overhead_ns_per_agent_step_vs_n100']:.2f}×",
            ]
        )
    print(
        table(
            [
                "n",
                "co-leaders",
                "steps",
                "substeps",
                "ms",
                "ns/agent-step",
                "ns/agent-substep",
                "integrator ns/agent-substep",
                "per-step ns/agent-step",
                "total vs n=100",
                "integrator vs n=100",
                "per-step vs n=100",
            ],
            body,
        )
    )
    big = max(rows, key=lambda r: r["n"])
    print(
        f"   linear-scaling check at n={big['n']} against n=100 (1.00× = linear): total "
        f"{big['ns_per_agent_step_vs_n100']:.2f}×, integrator "
        f"{big['marginal_ns_per_agent_substep_vs_n100']:.2f}×, per-step work "
        f"{big['overhead_ns_per_agent_step_vs_n100']:.2f}×"
    )
    print()


def _print_roofline(rl: dict) -> None:
    print(
        f"-- 5. roofline, one core: {rl['ghz']:.2f} GHz; peak flops/cycle "
        f"{rl['flops_per_cycle_per_core']}; copy bandwidth {rl['copy_bandwidth_gbs']:.1f} GB/s "
        f"(all cores, {rl['bandwidth_array_mb']} MB arrays)"
    )
    body = []
    for c in rl["cases"]:
        b = c["bounds_ns_per_agent_substep_one_core"]
        fm = c["model"]
        meas = c["measured_ns_per_agent_substep"]
        body.append(
            [
                c["case"],
                f"{fm['flops']:.0f}",
                f"{fm['bytes_touched']:.0f}",
                f"{fm['hypot_calls']:.1f}",
                f"{meas:.1f}",
                f"{b['compute_scalar_f64_no_fma_ns']:.1f}",
                f"{b['compute_avx2_fma_ns']:.2f}",
                f"{b['div_sqrt_throughput_ns']:.1f}",
                f"{b['hypot_calls_ns']:.1f}",
                f"{b['latency_chain_ns']:.1f}",
                f"{b['bytes_at_dram_bw_ns']:.0f}",
                f"{meas / b['largest_bound_ns']:.1f}×",
            ]
        )
    headers = ["case (ns per agent-substep)", "flops", "bytes", "hypot", "measured"]
    headers += ["scalar bound", "AVX2-FMA bound", "div/sqrt", "hypot calls", "latency chain"]
    headers += ["bytes from DRAM", "measured/largest"]
    print(table(headers, body))
    print(
        f"   hypot: libm call, {rl['hypot_ns_per_call']:.1f} ns each as np.hypot measures it; "
        "'bytes from DRAM' = if the loops' bytes streamed from memory (they stay in cache); "
        "'measured/largest' = distance to the largest single bound"
    )
    for note in rl["notes"]:
        print(f"   - {note}")


# =========================================================================== main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a run well under 30 s)")
    ap.add_argument("--reps", type=int, default=None, help="repetitions (default 5; 3 in --quick)")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "throughput.json"))
    ap.add_argument("--presets", default=",".join(PRESETS), help="comma list of n5,n10,n50")
    ap.add_argument("--num-envs", default=None, help="comma list of vector sizes")
    ap.add_argument("--threads", default=None, help="comma list of thread counts")
    ap.add_argument(
        "--window", default=None, help="W,K: time control steps [W, W+K) after reset (3,12)"
    )
    ap.add_argument(
        "--skip", default="", help="comma list of sections to skip: env,numpy,vmas,scaling,roofline"
    )
    args = ap.parse_args(argv)
    cfg = settings(args.quick, args.reps)
    if args.num_envs:
        cfg["num_envs"] = [int(x) for x in args.num_envs.split(",")]
    if args.threads:
        cfg["threads"] = [int(x) for x in args.threads.split(",")]
    if args.window:
        w, k = (int(x) for x in args.window.split(","))
        cfg["window"] = (w, k)
    presets = [p for p in args.presets.split(",") if p]
    for p in presets:
        if p not in PRESETS:
            ap.error(f"--presets: unknown {p!r} (use {', '.join(PRESETS)})")
    skip = {s for s in args.skip.split(",") if s}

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
        res["roofline"] = section("roofline", bench_roofline, cfg, res.get("scaling", []), presets)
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
