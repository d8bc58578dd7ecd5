"""Settings, machine description and helpers shared by the benchmark's sections."""

from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fvsa_env
from fvsa_env import Scenario

ROOT = Path(__file__).resolve().parents[2]

#: the benchmark presets: a ring of 10 (the targets' reference), the env default (pentagon,
#: n = 5), the default grid in a dense field, and grids of 10 and 50
PRESETS: dict[str, dict[str, Any]] = {
    "ring10": {"formation": "ring", "n_agents": 10, "field": "medium"},
    "n5": {"formation": "pentagon", "field": "medium"},
    "grid_dense": {"formation": "grid", "field": "dense"},
    "n10": {"formation": "grid", "n_agents": 10, "field": "medium"},
    "n50": {"formation": "grid", "n_agents": 50, "field": "medium"},
}
#: the presets a run measures unless told otherwise
DEFAULT_PRESETS = ["ring10", "n5", "grid_dense"]
SEED = 0
MAX_EPISODE_STEPS = fvsa_env.MAX_EPISODE_STEPS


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
            "scaling_n": [100, 1000],
            "scaling_fields": ["empty", "empty, h = dt/5"],
            "scaling_window": (3, 5),
            "roofline_n": [100],
            "roofline_duration": 2.0,
            "bandwidth_mb": 256,
            "vmas_num_envs": [1, 64],
            "vmas_min_calls": 5,
            "vmas_agent_steps": 20000,
            "episode_num_envs": [64],
            "episode_steps": 60,
            "episode_reps": 1,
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
        "overhead_steps": 400,
        "numpy_batches": [1, 64, 1024],
        "numpy_substeps": 400,
        "stability_horizon": 20.0,
        "stability_trials": 6,
        "accuracy_horizon": 5.0,
        "tolerances": [1e-7, 1e-6, 1e-5, 1e-4, 1e-3],
        "scaling_n": [10, 100, 1000, 10000],
        "scaling_fields": ["empty", "empty, h = dt/5", "medium"],
        "scaling_window": (3, 20),
        "roofline_n": [100, 10000],
        "roofline_duration": 30.0,
        "bandwidth_mb": 1024,
        "vmas_num_envs": [1, 64, 1024],
        "vmas_min_calls": 20,
        "vmas_agent_steps": 400000,
        "episode_num_envs": [1024, 4096],
        "episode_steps": MAX_EPISODE_STEPS,
        "episode_reps": 3,
    }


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
