"""Section ``episodes``: env-steps/s over whole episodes with autoreset, of this build and of a
previous one (``--compare-with DIR``), measured in the same run.

Every case runs in a fresh Python process that imports one build's ``fvsa_env`` (``DIR`` on
``PYTHONPATH`` ahead of the virtualenv's own, so the other build's Python code and extension
are the ones loaded), from ``reset(seed=0)`` for a whole number of maximal episodes
(``MAX_EPISODE_STEPS`` = 600 control steps by default, ``--episode-steps``): every
environment plays its episodes to their ends (success, or the time limit) and starts the next
one on its own (the vector envs' autoreset; the single envs reset when an episode ends), so
the rate is the episode average, resets included, not a window scaled to one. The two builds
alternate case by case and repetition by repetition, so both see the same load.

Cases: the native vector env (``gymnasium.make_vec("FVSA-v0", num_envs=N, threads=T)``) on
ring10 and pentagon (n5) at ``--num-envs`` (1024 and 4096), zero and random actions; the
single env (``env.unwrapped.step`` with the time limit emulated, and ``gymnasium.make``), the
PettingZoo parallel env, zero and random actions, on ring10; and an SB3 PPO training run
(``PPO("MlpPolicy")`` on ``fvsa_env.sb3.SB3VecEnv``, 16 envs, 2 threads) on ring10. Random
actions are uniform on [−1, 1], a fresh draw every control step (a pool of 64 draws per
environment cycled, drawn before the clock starts).

Run as a worker by the section itself: ``python episodes.py --worker CASE_JSON``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
ROOT = HERE.parents[2]

#: action draws per environment in the random pools
POOL = 64


def cases(num_envs: list[int], threads: int) -> list[dict]:
    out: list[dict] = []
    for preset in ("ring10", "n5"):
        for N in num_envs:
            for actions in ("zero", "random"):
                out.append(
                    {
                        "interface": "vector",
                        "preset": preset,
                        "num_envs": N,
                        "threads": threads,
                        "actions": actions,
                    }
                )
    for interface in ("env.unwrapped.step", "gymnasium.make", "pettingzoo.parallel"):
        for actions in ("zero", "random"):
            out.append(
                {"interface": interface, "preset": "ring10", "num_envs": 1, "actions": actions}
            )
    out.append(
        {"interface": "sb3.ppo", "preset": "ring10", "num_envs": 16, "threads": 2, "actions": "ppo"}
    )
    return out


# ---------------------------------------------------------------------------------- worker


def _pool(rng, shape: tuple[int, ...], actions: str):
    import numpy as np

    if actions == "zero":
        return np.zeros((1, *shape), np.float32)
    return rng.uniform(-1.0, 1.0, (POOL, *shape)).astype(np.float32)


def _vector(case: dict, episode_steps: int) -> dict:
    import gymnasium as gym
    import numpy as np

    import fvsa_env  # noqa: F401  (registers FVSA-v0)

    N = case["num_envs"]
    venv = gym.make_vec("FVSA-v0", num_envs=N, threads=case["threads"], **case["env_kwargs"])
    acts = _pool(np.random.default_rng(54321), venv.action_space.shape, case["actions"])
    venv.reset(seed=0)
    episodes = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(episode_steps):
        _, _, term, trunc, _ = venv.step(acts[i % len(acts)])
        episodes += int(np.count_nonzero(term | trunc))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    return {
        "env_steps": N * episode_steps,
        "seconds": wall,
        "cpu_seconds": cpu,
        "episodes": episodes,
    }


def _single(case: dict, episode_steps: int) -> dict:
    import gymnasium as gym
    import numpy as np

    import fvsa_env

    kw = case["env_kwargs"]
    steps = 10 * episode_steps
    rng = np.random.default_rng(12345)
    episodes = 0
    if case["interface"] == "pettingzoo.parallel":
        pz = fvsa_env.parallel_env(max_cycles=episode_steps, **kw)
        pz.reset(seed=0)
        names = list(pz.possible_agents)
        spaces = {a: pz.action_space(a) for a in names}
        pool = [
            {a: _pool(rng, spaces[a].shape, case["actions"])[0] for a in names}
            for _ in range(1 if case["actions"] == "zero" else POOL)
        ]
        t0 = time.perf_counter()
        for i in range(steps):
            pz.step({a: pool[i % len(pool)][a] for a in pz.agents})
            if not pz.agents:
                episodes += 1
                pz.reset()
        wall = time.perf_counter() - t0
        pz.close()
        return {"env_steps": steps, "seconds": wall, "episodes": episodes}
    env = gym.make("FVSA-v0", max_episode_steps=episode_steps, **kw)
    acts = _pool(rng, env.action_space.shape, case["actions"])
    if case["interface"] == "env.unwrapped.step":
        u = env.unwrapped
        u.reset(seed=0)
        ep = 0
        t0 = time.perf_counter()
        for i in range(steps):
            term = u.step(acts[i % len(acts)])[2]
            ep += 1
            if term or ep >= episode_steps:
                episodes += 1
                ep = 0
                u.reset()
        wall = time.perf_counter() - t0
    else:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(acts[i % len(acts)])
            if term or trunc:
                episodes += 1
                env.reset()
        wall = time.perf_counter() - t0
    env.close()
    return {"env_steps": steps, "seconds": wall, "episodes": episodes}


def _ppo(case: dict, episode_steps: int) -> dict:
    import torch
    from stable_baselines3 import PPO

    from fvsa_env.sb3 import SB3VecEnv

    torch.set_num_threads(1)
    venv = SB3VecEnv(
        num_envs=case["num_envs"],
        threads=case["threads"],
        max_episode_steps=episode_steps,
        **case["env_kwargs"],
    )
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=1024, seed=0, device="cpu", verbose=0)
    steps = case["num_envs"] * 256 * 4
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    venv.close()
    return {"env_steps": steps, "seconds": wall}


def worker(case: dict) -> dict:
    steps = case.pop("episode_steps")
    if case["interface"] == "vector":
        out = _vector(case, steps)
    elif case["interface"] == "sb3.ppo":
        out = _ppo(case, steps)
    else:
        out = _single(case, steps)
    import fvsa_env

    out["package"] = str(Path(fvsa_env.__file__).resolve().parent)
    return out


# --------------------------------------------------------------------------------- section


def package_root(path: Path) -> Path:
    """The directory to put on PYTHONPATH for the build at ``path`` (a checkout or its
    ``fvsa_env`` package directory)."""
    path = path.resolve()
    if (path / "fvsa_env" / "__init__.py").exists():
        return path
    if (path / "__init__.py").exists() and path.name == "fvsa_env":
        return path.parent
    raise SystemExit(f"error: --compare-with {path}: no fvsa_env package there")


def _run(root: Path, case: dict, episode_steps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root), "OPENBLAS_NUM_THREADS": "1"}
    arg = json.dumps({**case, "episode_steps": episode_steps})
    p = subprocess.run(
        [sys.executable, str(HERE), "--worker", arg],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "failed"}
    out = json.loads(p.stdout.strip().splitlines()[-1])
    if Path(out["package"]) != root / "fvsa_env":
        return {"error": f"imported {out['package']}, not the build in {root}"}
    return out


def bench_episodes(cfg: dict, other: Path | None) -> dict:
    from .common import PRESETS  # the benchmark's presets; the workers get their keywords

    builds = {"this": ROOT}
    if other is not None:
        builds["previous"] = package_root(other)
    rows = []
    for case in cases(cfg["episode_num_envs"], 2):
        runs: dict[str, list[dict]] = {b: [] for b in builds}
        for rep in range(cfg["episode_reps"]):
            order = list(builds) if rep % 2 == 0 else list(builds)[::-1]
            for b in order:
                kw = {**case, "env_kwargs": PRESETS[case["preset"]]}
                runs[b].append(_run(builds[b], kw, cfg["episode_steps"]))
        row = dict(case)
        for b, rs in runs.items():
            ok = [r for r in rs if "error" not in r]
            if not ok:
                row[b] = {"error": rs[0]["error"]}
                continue
            rates = sorted(r["env_steps"] / r["seconds"] for r in ok)
            row[b] = {
                "env_steps_per_s": rates[len(rates) // 2],
                "reps": rates,
                "episodes": ok[0].get("episodes"),
                "env_steps": ok[0]["env_steps"],
            }
            if "cpu_seconds" in ok[0]:
                row[b]["env_steps_per_cpu_s"] = sorted(
                    r["env_steps"] / r["cpu_seconds"] for r in ok
                )[len(ok) // 2]
        this, prev = row.get("this", {}), row.get("previous", {})
        if "env_steps_per_s" in this and "env_steps_per_s" in prev:
            row["ratio"] = this["env_steps_per_s"] / prev["env_steps_per_s"]
        rows.append(row)
        print(f"[episodes] {_label(row)}: {_cells(row)}", file=sys.stderr, flush=True)
    return {"builds": {b: str(p) for b, p in builds.items()}, "rows": rows}


def _label(row: dict) -> str:
    if row["interface"] == "vector":
        return f"vector {row['preset']} {row['num_envs']} envs {row['actions']}"
    return f"{row['interface']} {row['preset']} {row['actions']}"


def _rate(r: dict) -> str:
    if "error" in r:
        return f"error: {r['error']}"
    return f"{r['env_steps_per_s']:,.0f}"


def _cells(row: dict) -> str:
    s = f"this {_rate(row['this'])}"
    if "previous" in row:
        s += f", previous {_rate(row['previous'])}"
    if "ratio" in row:
        s += f", {row['ratio']:.2f}×"
    return s


def print_episodes(res: dict) -> None:
    from .table import table

    print("\n-- env-steps/s over whole episodes with autoreset (medians; each case a process) --")
    both = "previous" in res["builds"]
    head = ["case", "this build"] + (["previous build", "this/previous"] if both else [])
    body = []
    for row in res["rows"]:
        line = [_label(row), _rate(row["this"])]
        if both:
            line += [_rate(row["previous"]), f"{row['ratio']:.2f}×" if "ratio" in row else ""]
        body.append(line)
    print(table(head, body))
    for b, p in res["builds"].items():
        print(f"  {b} build: {p}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--worker":
        print(json.dumps(worker(json.loads(sys.argv[2]))))
    else:
        raise SystemExit(__doc__)
