"""RLlib envs: the engine-direct ``fvsa_multi`` against the PettingZoo route, and the
single-agent ``FVSA-v0`` with the native batch against RLlib's sync vectorization.

Measured in one process, the same fields (seeds) and actions for each contender:

1. env only: steps/s of ``FVSAMultiAgentEnv`` (``fvsa_multi``) against RLlib's
   ``ParallelPettingZooEnv(fvsa_env.parallel_env(...))``, random actions;
2. RLlib's ``MultiAgentEnvRunner.sample`` (PPO's default module, exploring) on each of the
   two, ``--envs`` envs per runner;
3. RLlib's ``SingleAgentEnvRunner.sample`` on ``FVSA-v0``: ``gym_env_vectorize_mode=
   "vector_entry_point"`` (one native ``FVSAVectorEnv``) against ``"sync"`` (N ``FVSAEnv``).

The runners run in this process with one torch thread, as an env runner actor does. Each
figure is the best of ``--repeats`` runs; ratios are against the first contender.

    python benchmarks/rllib_envs.py --steps 3000 --envs 8 --out out/bench/rllib_envs.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def env_only(make, steps: int, seed: int) -> float:
    env = make()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    space = env.get_action_space(sorted(obs)[0])
    acts = rng.uniform(-1, 1, (steps, 16, space.shape[0])).astype(np.float32)
    t0 = time.perf_counter()
    for t in range(steps):
        agents = sorted(obs)
        obs, _r, term, trunc, _i = env.step({a: acts[t, j] for j, a in enumerate(agents)})
        if term["__all__"] or trunc["__all__"]:
            seed += 1
            obs, _ = env.reset(seed=seed)
    return steps / (time.perf_counter() - t0)


def runner_rate(runner, steps: int) -> float:
    runner.sample(num_timesteps=200, explore=True)  # warm-up (first call resets)
    t0 = time.perf_counter()
    eps = runner.sample(num_timesteps=steps, explore=True)
    n = sum(len(e) for e in eps)
    return n / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--envs", type=int, default=8, help="envs per env runner")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--field", default="medium")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    from fvsa_env.benchmark.ray_eval import use_loopback

    use_loopback()  # the local Ray instances stay on 127.0.0.1
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import fvsa_env
    import fvsa_env.rllib as fr

    # As in Ray's env runner actors (OMP_NUM_THREADS = their CPUs, 1): one torch thread.
    torch.set_num_threads(1)

    kw = {"field": args.field}
    fr.register()

    def make_pz(config=None):
        cfg = dict(config or {})
        cycles = cfg.pop("max_episode_steps", fvsa_env.MAX_EPISODE_STEPS)
        return ParallelPettingZooEnv(fvsa_env.parallel_env(max_cycles=cycles, **cfg))

    register_env("fvsa_multi_pettingzoo", make_pz)

    results: dict[str, dict[str, float]] = {"env_only": {}, "multi_agent_runner": {}}
    contenders = {
        "fvsa_multi (engine)": lambda: fr.make_multi(kw),
        "PettingZoo route": lambda: make_pz(kw),
    }
    for name, make in contenders.items():
        results["env_only"][name] = max(
            env_only(make, args.steps, 1_000_000) for _ in range(args.repeats)
        )

    def multi_runner(env_id):
        cfg = (
            PPOConfig()
            .environment(env_id, env_config=kw)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
            .env_runners(num_env_runners=0, num_envs_per_env_runner=args.envs)
            .debugging(seed=0)
        )
        return MultiAgentEnvRunner(config=cfg)

    for name, env_id in (
        ("fvsa_multi (engine)", "fvsa_multi"),
        ("PettingZoo route", "fvsa_multi_pettingzoo"),
    ):
        r = multi_runner(env_id)
        results["multi_agent_runner"][name] = max(
            runner_rate(r, args.steps) for _ in range(args.repeats)
        )
        r.stop()

    results["single_agent_runner"] = {}
    for name, mode in (
        ("native batch (vector_entry_point)", "vector_entry_point"),
        ("sync (N FVSAEnv)", "sync"),
    ):
        cfg = (
            PPOConfig()
            .environment("FVSA-v0", env_config=kw)
            .env_runners(
                num_env_runners=0, num_envs_per_env_runner=args.envs, gym_env_vectorize_mode=mode
            )
            .debugging(seed=0)
        )
        r = SingleAgentEnvRunner(config=cfg)
        results["single_agent_runner"][name] = max(
            runner_rate(r, args.steps) for _ in range(args.repeats)
        )
        r.stop()

    print(
        f"Ray {ray.__version__}; {args.steps} env steps, {args.envs} envs per runner, "
        f"field {args.field}; best of {args.repeats}"
    )
    for part, rows in results.items():
        base = next(iter(rows.values()))
        print(f"\n{part}")
        for name, rate in rows.items():
            print(f"  {name:<36} {rate:>9.0f} env steps/s   x{rate / base:.2f}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        doc = {"ray": ray.__version__, "args": {**vars(args), "out": str(args.out)}, **results}
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
