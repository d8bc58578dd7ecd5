"""Train a residual co-leader policy of one preset with stable-baselines3 (``sb3=PATH``).

The loop that produced ``ppo-dnu-pentagon`` (``models/ppo_dnu_pentagon.zip``);
``examples/train_residual.py`` and ``python -m fvsa_env.training.residual`` run it.

The policy starts as the analytic law: the action head's weights and bias are zeroed, so
its mean residual is exactly 0 at step 0 and the first policy *is* the tuned baseline.
Training fields come from the env's seed stream (seeds in [2^62, 2^63));
checkpoints are scored on the validation fields 1_000_000 ... (never on the evaluation
fields 2_000_000 ... that ``python -m fvsa_env evaluate`` uses), and the best is kept.

    # the shipped policy (see the README for the exact budget and its curve):
    python -m fvsa_env.training.residual --algo ppo --mode central --timesteps 3000000 --seed 0

    # parameter sharing: one policy for every co-leader (rows = env x co-leader)
    python -m fvsa_env.training.residual --mode shared

The model comes from ``fvsa_env.sb3.residual_model`` (the zeroed action head) and every
checkpoint is written by ``fvsa_env.sb3.save_checkpoint``, so ``python -m fvsa_env evaluate
--controllers sb3=runs/.../best.zip`` finds the algorithm, the mode, the env kwargs and
(with ``--normalize-obs``) the VecNormalize statistics by itself.

Outputs in ``--out`` (default ``runs/<algo>-<mode>-s<seed>``): ``best.zip`` and its sidecar
``best.json`` (env kwargs, mode, seed, budget, command, validation curve), ``curve.csv``,
``curve.png``, and periodic checkpoints. ``--ship`` (from a checkout) copies the best policy
to ``fvsa_env/models/ppo_dnu_pentagon.zip`` (+ ``.json``) and the curve to
``docs/figures/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from .._io import read_sidecar
from ..benchmark import VALIDATION_SEEDS, run_episodes, summarize, tuned_gains
from ..controllers import Controller
from ..sb3 import SB3VecEnv, residual_model, save_checkpoint
from .ship import ship


def make_policy_fn(model, vecnormalize=None):
    def policy(obs: np.ndarray) -> np.ndarray:
        if vecnormalize is not None:
            obs = vecnormalize.normalize_obs(obs)
        a, _ = model.predict(obs, deterministic=True)
        return a

    return policy


class Validate(BaseCallback):
    """Every ``every`` steps: play the validation fields, log, checkpoint, keep the best."""

    def __init__(self, args, env_kwargs: dict, out: Path) -> None:
        super().__init__()
        self.args, self.env_kwargs, self.out = args, env_kwargs, out
        self.next = 0
        self.rows: list[dict] = []
        self.best = -1.0
        self.t0 = time.perf_counter()

    def _validate(self) -> None:
        a = self.args
        vn = self.model.get_env() if isinstance(self.model.get_env(), VecNormalize) else None
        c = Controller(
            "learned", dict(self.env_kwargs), make_policy_fn(self.model, vn), a.mode == "shared"
        )
        seeds = range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + a.val_episodes)
        base = {"formation": a.formation, "field": a.field}
        recs = run_episodes(c, seeds, base, num_envs=min(64, a.val_episodes))
        s = summarize(recs, n_boot=200)
        row = {
            "timesteps": int(self.num_timesteps),
            "seconds": round(time.perf_counter() - self.t0, 1),
            "success_rate": s["success_rate"],
            "obstacle_collision_rate": s["obstacle_collision_rate"],
            "agent_collision_rate": s["agent_collision_rate"],
        }
        self.rows.append(row)
        print(
            f"[validate] t={row['timesteps']:>9d} ({row['seconds']:.0f} s) success={row['success_rate']:.3f} "
            f"obstacle={row['obstacle_collision_rate']:.3f} agent={row['agent_collision_rate']:.3f}",
            flush=True,
        )
        save_checkpoint(self.model, self.out / f"ckpt_{self.num_timesteps}.zip")
        if row["success_rate"] > self.best:
            self.best = row["success_rate"]
            save_checkpoint(self.model, self.out / "best.zip", timesteps=int(self.num_timesteps))
            row["best"] = True

    def _on_training_start(self) -> None:
        self._validate()
        self.next = self.args.eval_every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self._validate()
            self.next += self.args.eval_every
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps:
            self._validate()


def main(argv=None) -> int:
    """The command line (``--help``)."""
    ap = argparse.ArgumentParser(
        prog="python -m fvsa_env.training.residual",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    ap.add_argument("--mode", choices=["central", "shared"], default="central")
    ap.add_argument(
        "--timesteps", type=int, default=3_000_000, help="env steps (all envs together)"
    )
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--formation", default="pentagon")
    ap.add_argument("--field", default="medium")
    ap.add_argument("--action-mode", choices=["nu", "accel"], default="nu")
    ap.add_argument("--residual-scale", type=float, default=None)
    ap.add_argument(
        "--obstacle-weight", type=float, default=5.0, help="reward weight per agent in an obstacle"
    )
    ap.add_argument("--terminate-on-collision", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument(
        "--normalize-obs",
        action="store_true",
        help="wrap the env in SB3's VecNormalize (observations only; kept in the checkpoint)",
    )
    ap.add_argument("--eval-every", type=int, default=250_000)
    ap.add_argument("--val-episodes", type=int, default=200)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--ship", action="store_true", help="copy the best policy into fvsa_env/models/"
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    out = args.out or Path("runs") / f"{args.algo}-{args.mode}-s{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    gains = tuned_gains(args.formation, args.field)
    env_kwargs = {**gains, "action_mode": args.action_mode}
    if args.residual_scale is not None:
        env_kwargs["residual_scale"] = args.residual_scale
    train_kwargs = {
        **env_kwargs,
        "formation": args.formation,
        "field": args.field,
        "terminate_on_collision": args.terminate_on_collision,
        "reward_weights": {"obstacle": args.obstacle_weight},
    }
    venv: Any = SB3VecEnv(
        args.num_envs, shared=args.mode == "shared", seed=args.seed, **train_kwargs
    )
    if args.normalize_obs:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
    if args.algo == "ppo":
        model = residual_model(
            "ppo",
            venv,
            n_steps=256,
            batch_size=2048,
            n_epochs=5,
            learning_rate=3e-4,
            gamma=0.99,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.0,
            policy_kwargs={"net_arch": [128, 128], "log_std_init": -1.0},
            seed=args.seed,
            verbose=0,
        )
    else:
        model = residual_model(
            "sac",
            venv,
            buffer_size=500_000,
            batch_size=512,
            learning_starts=10_000,
            train_freq=1,
            gradient_steps=1,
            policy_kwargs={"net_arch": [128, 128]},
            seed=args.seed,
            verbose=0,
        )
    cb = Validate(args, env_kwargs, out)
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=cb, progress_bar=not args.no_progress)
    elapsed = time.perf_counter() - t0
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(
            f,
            fieldnames=[
                "timesteps",
                "seconds",
                "success_rate",
                "obstacle_collision_rate",
                "agent_collision_rate",
                "best",
            ],
        )
        w.writeheader()
        w.writerows(cb.rows)
    best_row = max(cb.rows, key=lambda r: r["success_rate"])
    meta = {
        **read_sidecar(out / "best.zip"),  # what save_checkpoint wrote with the best model
        "seed": args.seed,
        "timesteps": args.timesteps,
        "num_envs": args.num_envs,
        "seconds": round(elapsed, 1),
        "best_at_timesteps": best_row["timesteps"],
        "best_validation_success_rate": best_row["success_rate"],
        "baseline_validation_success_rate": cb.rows[0]["success_rate"],
        "validation_seeds": [
            VALIDATION_SEEDS[0],
            VALIDATION_SEEDS[0] + args.val_episodes - 1,
        ],
        "command": " ".join(["python -m fvsa_env.training.residual", *(argv or sys.argv[1:])]),
        "curve": cb.rows,
    }
    (out / "best.json").write_text(json.dumps(meta, indent=2) + "\n")
    plot_curve(cb.rows, out / "curve.png", f"{args.algo.upper()} {args.mode}, seed {args.seed}")
    print(
        f"best validation success {best_row['success_rate']:.3f} at {best_row['timesteps']} steps "
        f"(baseline {cb.rows[0]['success_rate']:.3f}); {elapsed:.0f} s; wrote {out}"
    )
    if args.ship:
        ship(out, "best.zip", "ppo_dnu_pentagon.zip", "training_curve.png")
    return 0


def plot_curve(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r["timesteps"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, [r["success_rate"] for r in rows], "o-", label="success")
    ax.plot(t, [r["obstacle_collision_rate"] for r in rows], "s-", label="obstacle contact")
    ax.axhline(rows[0]["success_rate"], color="k", ls=":", lw=1, label="analytic (step 0)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("rate on validation fields")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
