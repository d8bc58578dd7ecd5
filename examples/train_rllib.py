"""Train the co-leaders' residual with Ray RLlib PPO: one policy shared by every co-leader.

The env is ``"fvsa_multi"`` (:mod:`fvsa_env.rllib`): each co-leader ``coleader_<i>`` is an
agent, and all map to the one module ``"shared"``. Training fields come from the envs' seed
streams (seeds in [2^62, 2^63)); the policy is scored on the validation fields
1 000 000 … (the benchmark's validation range; never the evaluation fields 2 000 000 …),
with its mean action, in the native vector env, next to the analytic law on the same
fields.

    # local: a Ray instance on this machine
    python examples/train_rllib.py --num-env-runners 2 --iterations 10

    # a running cluster (the package installed on every node, see the README)
    python examples/train_rllib.py --address auto --num-env-runners 16 --iterations 200

Each iteration logs the env steps sampled, the iteration's env steps/s (sampling and
learning) and the mean episode return; ``--val-every`` scores the policy on
``--val-episodes`` validation fields (always after the last iteration). After training,
the env runners sample ``--sampling-steps`` env steps on their own, timed from the driver:
the sampling throughput, all runners together. ``--out`` saves the final checkpoint and a
JSON log of every iteration.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import fvsa_env


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--address", default=None, help="Ray cluster (auto, host:port); local if absent")
    p.add_argument("--num-env-runners", type=int, default=1, help="remote env runners (0: driver)")
    p.add_argument("--iterations", type=int, default=5, help="PPO iterations")
    p.add_argument("--envs-per-runner", type=int, default=4, help="envs per env runner")
    p.add_argument("--train-batch", type=int, default=4000, help="env steps per iteration")
    p.add_argument("--minibatch", type=int, default=500, help="PPO minibatch (agent steps)")
    p.add_argument("--epochs", type=int, default=4, help="PPO epochs per iteration")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--hidden", default="64,64", help="hidden layer sizes")
    p.add_argument("--formation", default="pentagon")
    p.add_argument("--field", default="medium")
    p.add_argument("--max-episode-steps", type=int, default=fvsa_env.MAX_EPISODE_STEPS)
    p.add_argument("--val-episodes", type=int, default=64, help="validation fields (0: none)")
    p.add_argument("--val-every", type=int, default=0, help="validate every k iterations (0: end)")
    p.add_argument(
        "--sampling-steps",
        type=int,
        default=4000,
        help="after training, time the env runners sampling this many env steps (0: skip)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance")
    p.add_argument("--out", type=Path, default=None, help="checkpoint and log folder")
    args = p.parse_args(argv)
    for name in ("iterations", "envs_per_runner", "train_batch", "minibatch", "epochs"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: must be >= 1")
    if args.num_env_runners < 0:
        p.error("--num-env-runners: must be >= 0")
    return args


def build_config(args: argparse.Namespace, env_config: dict):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    hidden = [int(h) for h in args.hidden.split(",") if h]
    return (
        PPOConfig()
        .environment("fvsa_multi", env_config=env_config)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.envs_per_runner,
            num_cpus_per_env_runner=1,
            rollout_fragment_length="auto",
        )
        .training(
            train_batch_size_per_learner=args.train_batch,
            minibatch_size=args.minibatch,
            num_epochs=args.epochs,
            lr=args.lr,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=hidden, vf_share_layers=False))
        .debugging(seed=args.seed)
    )


def module_policy(module):
    """The module's deterministic action (the Gaussian's mean, clipped) for rows of obs."""
    import torch

    def policy(rows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(rows, dtype=torch.float32)})
        dist = out["action_dist_inputs"].numpy()
        w = dist.shape[1] // 2
        return np.clip(dist[:, :w], -1.0, 1.0).astype(np.float32)

    return policy


def measure_sampling(algo, steps: int, num_env_runners: int) -> dict:
    """Env steps per second of the env runners sampling in parallel (no learning): each
    runner samples ``steps / runners`` env steps; timed from the driver, after a warm-up."""
    group = algo.env_runner_group
    remote = num_env_runners > 0
    per = max(1, steps // max(1, num_env_runners))

    def sample(k):
        def run(er):
            eps = er.sample(num_timesteps=k, explore=True)
            return sum(len(e) for e in eps), sum(e.agent_steps() for e in eps)

        return group.foreach_env_runner(run, local_env_runner=not remote)

    sample(min(per, 200))  # warm-up: the first call resets the envs
    t0 = time.perf_counter()
    counts = sample(per)
    seconds = time.perf_counter() - t0
    env_steps = sum(c[0] for c in counts)
    agent_steps = sum(c[1] for c in counts)
    return {
        "env_steps": env_steps,
        "agent_steps": agent_steps,
        "seconds": seconds,
        "env_steps_per_s": env_steps / seconds,
        "agent_steps_per_s": agent_steps / seconds,
    }


def validate(module, env_kwargs: dict, episodes: int, max_episode_steps: int) -> dict:
    """Success of the policy and of the analytic law on the first validation fields."""
    from fvsa_env import benchmark as ev

    seeds = list(range(ev.VALIDATION_SEEDS[0], ev.VALIDATION_SEEDS[0] + episodes))
    out = {}
    for name, policy in (("policy", module_policy(module)), ("analytic", None)):
        c = ev.Controller(name, dict(env_kwargs), policy, shared=True)
        recs = ev.run_episodes(
            c, seeds, {}, num_envs=min(64, episodes), threads=0, max_episode_steps=max_episode_steps
        )
        out[name] = float(np.mean([r["success"] for r in recs]))
    out["fields"] = [seeds[0], seeds[-1]]
    return out


def train(args: argparse.Namespace, ray) -> None:
    """Build PPO on this connection, train, measure, validate, save."""
    import fvsa_env.rllib

    fvsa_env.rllib.register()
    env_kwargs = {"formation": args.formation, "field": args.field}
    env_config = {**env_kwargs, "max_episode_steps": args.max_episode_steps}
    algo = build_config(args, env_config).build_algo()
    try:
        _loop(args, algo, env_kwargs, ray)
    finally:
        algo.stop()


def _loop(args: argparse.Namespace, algo, env_kwargs: dict, ray) -> None:
    cpus = ray.cluster_resources().get("CPU", 0)
    print(
        f"Ray {ray.__version__}, cluster CPUs {cpus:g}; env runners {args.num_env_runners} x "
        f"{args.envs_per_runner} envs; {args.train_batch} env steps per iteration"
    )
    log = []
    print(f"{'iter':>4} {'env steps':>9} {'seconds':>8} {'env steps/s':>11} {'return':>8}")
    for it in range(1, args.iterations + 1):
        t0 = time.perf_counter()
        r = algo.train()
        wall = time.perf_counter() - t0
        steps = int(r["env_runners"]["num_env_steps_sampled"])
        row = {
            "iteration": it,
            "env_steps": steps,
            "seconds": wall,
            "env_steps_per_s": steps / wall,
            "episode_return_mean": float(r["env_runners"].get("episode_return_mean", np.nan)),
        }
        line = (
            f"{it:>4} {steps:>9} {wall:>8.2f} {row['env_steps_per_s']:>11.0f} "
            f"{row['episode_return_mean']:>8.1f}"
        )
        if args.val_episodes and (
            it == args.iterations or (args.val_every and it % args.val_every == 0)
        ):
            row["validation"] = validate(
                algo.get_module("shared"), env_kwargs, args.val_episodes, args.max_episode_steps
            )
            v = row["validation"]
            line += (
                f"   validation success {100 * v['policy']:.1f}% (analytic {100 * v['analytic']:.1f}%)"
                f" on fields {v['fields'][0]}..{v['fields'][1]}"
            )
        print(line, flush=True)
        log.append(row)
    sampling = None
    if args.sampling_steps:
        sampling = measure_sampling(algo, args.sampling_steps, args.num_env_runners)
        print(
            f"sampling throughput: {sampling['env_steps_per_s']:.0f} env steps/s "
            f"({sampling['agent_steps_per_s']:.0f} agent steps/s; {sampling['env_steps']} env "
            f"steps on {max(1, args.num_env_runners)} env runner(s) x {args.envs_per_runner} "
            f"envs in {sampling['seconds']:.2f} s, the trained policy exploring)"
        )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        algo.save(str(args.out.resolve() / "checkpoint"))
        doc = {
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
            "ray": ray.__version__,
            "cluster_cpus": cpus,
            "iterations": log,
            "sampling": sampling,
        }
        (args.out / "log.json").write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.out / 'checkpoint'} and {args.out / 'log.json'}")


def main(argv=None) -> int:
    args = parse_args(argv)
    if not args.address:
        from fvsa_env.benchmark.ray_eval import use_loopback

        use_loopback()  # a local instance stays on 127.0.0.1
    import ray

    t_start = time.perf_counter()
    if args.address:
        ray.init(address=args.address, log_to_driver=False)
    else:
        ray.init(
            address="local", num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False
        )
    try:
        train(args, ray)
    finally:
        ray.shutdown()
    print(f"total {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
