"""PPO of ``ppo-dnu``: one order-invariant Δν residual for every formation.

``examples/train_generalist.py`` and ``python -m fvsa_env.training.ppo_dnu`` run it. One PPO
(:class:`SetPolicy`: SB3's actor-critic on the set network
:class:`~fvsa_env.controllers.setnet.SetResidualNet`, a shared per-co-leader network with
pooled formation and obstacle summaries, no fixed slot count) is trained on a mix of every
formation preset and field preset at once: pentagon, wedge, line, grid and ring on the
sparse, medium, dense and gap fields, plus random formations with n from 4 to 12 on each
field. Every batch runs on its preset's tuned analytic law (``tuned_gains.json``), and the
residual starts at exactly zero, so step 0 *is* the tuned law on every preset.

Training fields come from the env's seed streams; every ``--eval-every`` steps the policy
is scored on ``--val-episodes`` validation fields (1_000_000 ...) of every validation
preset (never on the evaluation fields 2_000_000 ... that ``python -m fvsa_env evaluate``
uses), and the checkpoint with the best mean success over the presets is kept.

    python -m fvsa_env.training.ppo_dnu --timesteps 10000000 --seed 0 --out runs/generalist-s0

Outputs in ``--out``: ``best.zip`` + ``best.json`` (the sidecar: action settings, budget,
command, the per-preset validation curve; ``ppo-dnu=PATH`` runs it), ``curve.csv`` (one
row per validation and preset), ``curve.png``. ``--ship`` (from a checkout) copies the
best policy to ``fvsa_env/models/ppo_dnu.zip`` (+ ``.json``) and the curve to
``docs/figures/generalist_ppo_curve.png``.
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
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from ..benchmark import VALIDATION_SEEDS, preset_rates
from ..benchmark.grid import FIELDS, PRESETS
from ..controllers import Controller
from ..controllers.ppo_dnu import CHECKPOINT_FORMAT, policy_function
from ..controllers.setnet import SetResidualNet
from ..sb3 import MixedPresetVecEnv
from .ship import ship

#: the preset formations trained on (random formations are trained at RANDOM_SIZES)
FORMATIONS = tuple(f for f in dict.fromkeys(p.split("/")[0] for p in PRESETS) if f != "random")
#: random formations: the sizes trained on each field (together every n from 4 to 12)
RANDOM_SIZES = {
    "sparse": (4, 6, 8, 10, 12, 5),
    "medium": (4, 6, 8, 10, 12, 7),
    "dense": (4, 6, 8, 10, 12, 9),
    "gap": (4, 6, 8, 10, 12, 11),
}
MAX_SLOTS = 12
#: validation presets (formation/field, each at its default size)
VALIDATION = list(PRESETS)


class SetPolicy(ActorCriticPolicy):
    """SB3 actor-critic on :class:`SetResidualNet`: the flat (padded) observation is read
    as (slots, width); one Gaussian per slot with a shared log-std; padding slots are left
    out of the log-likelihood and the entropy."""

    def __init__(self, *args: Any, k_obstacles: int = 4, hidden: int = 64, **kwargs: Any):
        self._k_obstacles = int(k_obstacles)
        self._hidden = int(hidden)
        kwargs.setdefault("log_std_init", -1.0)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        self.net = SetResidualNet(self._k_obstacles, self._hidden)
        w = self.net.width
        dim = get_flattened_obs_dim(self.observation_space)
        slots = get_action_dim(self.action_space)
        if dim % w or dim // w != slots:
            raise ValueError(
                f"SetPolicy: observation size {dim} is not {slots} slots of {w} features"
            )
        self.log_std = nn.Parameter(torch.tensor(float(self.log_std_init)))
        # as SB3's own _build: its optimizer_class is typed as the base Optimizer (no lr)
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(k_obstacles=self._k_obstacles, hidden=self._hidden)
        return data

    def _slots(self, obs: PyTorchObs) -> torch.Tensor:
        """The flat observations as (B, slots, width)."""
        if not isinstance(obs, torch.Tensor):
            raise TypeError("SetPolicy: observations must be one flat tensor, not a dict")
        return obs.float().reshape(obs.shape[0], -1, self.net.width)

    def _heads(self, obs: PyTorchObs):
        return self.net(self._slots(obs))

    def _logp(self, mean, mask, actions):
        dist = torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))
        return (dist.log_prob(actions) * mask).sum(-1), (dist.entropy() * mask).sum(-1)

    def forward(self, obs: PyTorchObs, deterministic: bool = False):
        mean, value, mask = self._heads(obs)
        if deterministic:
            actions = mean
        else:
            actions = mean + self.log_std.exp() * torch.randn_like(mean) * mask
        logp, _ = self._logp(mean, mask, actions)
        return actions, value.unsqueeze(-1), logp

    def evaluate_actions(self, obs: PyTorchObs, actions: torch.Tensor):
        mean, value, mask = self._heads(obs)
        logp, ent = self._logp(mean, mask, actions)
        return value.unsqueeze(-1), logp, ent

    def predict_values(self, obs: PyTorchObs) -> torch.Tensor:
        return self.net.value(self._slots(obs)).unsqueeze(-1)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]

    def get_distribution(self, obs: PyTorchObs):  # pragma: no cover - not used by PPO here
        raise NotImplementedError("SetPolicy: use forward/evaluate_actions")


def save(model: Any, path: str | Path, env_kwargs: dict[str, Any], **extra: Any) -> Path:
    """Save a PPO on :class:`SetPolicy` to ``path`` (.zip) with a sidecar ``.json``:
    the format, ``env_kwargs`` (the residual's action settings; no formation and no gains,
    so every preset runs with its own tuned law) and ``extra``."""
    from .._io import atomic_write, write_text

    p = Path(path)
    if p.suffix != ".zip":
        p = p.with_name(p.name + ".zip")
    with atomic_write(p, "wb") as f:
        model.save(f)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "algo": "ppo",
        "shared": False,
        "generalist": True,
        "env_kwargs": dict(env_kwargs),
        "k_obstacles": model.policy._k_obstacles,
        "hidden": model.policy._hidden,
        **extra,
    }
    write_text(p.with_suffix(".json"), json.dumps(meta, indent=2) + "\n")
    return p


def training_specs(
    envs_per_preset: int, field_weights: dict[str, int] | None = None
) -> list[tuple[int, dict]]:
    """The training batches: ``envs_per_preset`` × the field's weight environments of every
    formation preset, and the field's weight environments of every random size."""
    w = {fl: 1 for fl in FIELDS} | dict(field_weights or {})
    specs: list[tuple[int, dict[str, Any]]] = [
        (envs_per_preset * w[fl], {"formation": f, "field": fl})
        for f in FORMATIONS
        for fl in FIELDS
    ]
    for fl, sizes in RANDOM_SIZES.items():
        specs += [(w[fl], {"formation": "random", "field": fl, "n_agents": n}) for n in sizes]
    return specs


def parse_field_weights(text: str | None) -> dict[str, int]:
    """``"gap=2,dense=1"`` → ``{"gap": 2, "dense": 1}`` (every field named, weights ≥ 1)."""
    out: dict[str, int] = {}
    for item in filter(None, (text or "").split(",")):
        name, _, value = item.partition("=")
        if name not in FIELDS or not value.isdigit() or int(value) < 1:
            raise SystemExit(
                f"--field-weights: {item!r}; expected FIELD=N with FIELD in {FIELDS} and N ≥ 1"
            )
        out[name] = int(value)
    return out


class Validate(BaseCallback):
    def __init__(self, args, env_kwargs: dict, out: Path) -> None:
        super().__init__()
        self.args, self.env_kwargs, self.out = args, env_kwargs, out
        self.presets = VALIDATION
        if args.val_presets:
            self.presets = args.val_presets.split(",")
        self.next = 0
        self.rows: list[dict] = []
        self.best = -1.0
        self.t0 = time.perf_counter()

    def _validate(self) -> None:
        self.model.policy.set_training_mode(False)
        t0 = time.perf_counter()
        net: Any = self.model.policy.net  # SetPolicy's
        policy = policy_function(net)
        per = preset_rates(Controller("ppo-dnu", {}, policy), self.presets, self.args.val_episodes)
        mean = float(np.mean([r["success_rate"] for r in per]))
        step = int(self.num_timesteps)
        row = {
            "timesteps": step,
            "seconds": round(time.perf_counter() - self.t0, 1),
            "mean_success_rate": mean,
            "presets": per,
        }
        self.rows.append(row)
        worst = min(per, key=lambda r: r["success_rate"])
        print(
            f"[validate] t={step:>9d} ({row['seconds']:.0f} s, validation {time.perf_counter() - t0:.0f} s) "
            f"mean success={mean:.3f} worst {worst['preset']} {worst['success_rate']:.3f} | "
            + " ".join(f"{r['preset']}={r['success_rate']:.2f}" for r in per),
            flush=True,
        )
        save(self.model, self.out / "last.zip", self.env_kwargs, timesteps=step)
        if mean > self.best:
            self.best = mean
            save(self.model, self.out / "best.zip", self.env_kwargs, timesteps=step)
            row["best"] = True
        self.model.policy.set_training_mode(True)

    def _on_training_start(self) -> None:
        if self.rows:  # resumed: the previous run validated up to here
            self.next = self.rows[-1]["timesteps"] + self.args.eval_every
            return
        self._validate()
        self.next = self.args.eval_every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self._validate()
            self.next += self.args.eval_every
        limit = self.args.max_seconds
        return limit is None or time.perf_counter() - self.t0 < limit

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps:
            self._validate()


def main(argv=None) -> int:
    """The command line (``--help``)."""
    ap = argparse.ArgumentParser(
        prog="python -m fvsa_env.training.ppo_dnu",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--timesteps", type=int, default=10_000_000, help="env steps, all envs")
    ap.add_argument("--envs-per-preset", type=int, default=2)
    ap.add_argument(
        "--field-weights",
        default=None,
        help="environments per field relative to the others, e.g. gap=2 (default: all 1)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        help="also stop (after a last validation) once training has run this long",
    )
    ap.add_argument("--n-steps", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=2048)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--residual-scale", type=float, default=10.0)
    ap.add_argument("--obstacle-weight", type=float, default=5.0)
    ap.add_argument("--eval-every", type=int, default=500_000)
    ap.add_argument("--val-episodes", type=int, default=32)
    ap.add_argument(
        "--val-presets",
        default=None,
        help="comma-separated formation/field presets to validate on (default: all 24)",
    )
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint and its curve (best.json)",
    )
    ap.add_argument("--ship", action="store_true")
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    out = args.out or Path("runs") / f"generalist-s{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = {"action_mode": "nu", "residual_scale": args.residual_scale, "k_obstacles": 4}
    specs = training_specs(args.envs_per_preset, parse_field_weights(args.field_weights))
    previous = json.loads((out / "best.json").read_text()) if args.resume else {}
    if args.resume and "curve" not in previous:
        raise SystemExit(f"--resume: {out / 'best.json'} has no curve (the run did not finish)")
    venv = MixedPresetVecEnv(
        specs,
        MAX_SLOTS,
        # a resumed run plays new training fields
        seed=10**12 * (args.seed + 1) + 10**9 * len(previous.get("commands", [])),
        terminate_on_collision=True,
        reward_weights={"obstacle": args.obstacle_weight},
        **env_kwargs,
    )
    print(f"{len(specs)} batches, {venv.num_envs} envs, observation {venv.observation_space.shape}")
    model = PPO(
        SetPolicy,
        venv,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.epochs,
        learning_rate=args.lr,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,
        policy_kwargs={"k_obstacles": 4, "hidden": args.hidden, "log_std_init": -1.0},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    cb = Validate(args, env_kwargs, out)
    if args.resume:
        model = PPO.load(out / "last.zip", env=venv, device="cpu")
        cb.rows = list(previous["curve"])
        cb.best = max(r["mean_success_rate"] for r in cb.rows)
        cb.t0 -= previous["seconds"]
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=cb, reset_num_timesteps=not args.resume)
    elapsed = time.perf_counter() - t0 + previous.get("seconds", 0.0)
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "seconds", "preset", "success_rate", "obstacle_collision_rate"])
        for row in cb.rows:
            for p in row["presets"]:
                w.writerow(
                    [
                        row["timesteps"],
                        row["seconds"],
                        p["preset"],
                        p["success_rate"],
                        p["obstacle_collision_rate"],
                    ]
                )
    best = max(cb.rows, key=lambda r: r["mean_success_rate"])
    meta = {
        **json.loads((out / "best.json").read_text()),
        "seed": args.seed,
        "timesteps": args.timesteps,
        "timesteps_run": int(model.num_timesteps),
        "max_seconds": args.max_seconds,
        "num_envs": venv.num_envs,
        "training_batches": [kw for _, kw in specs],
        "seconds": round(elapsed, 1),
        "best_at_timesteps": best["timesteps"],
        "best_validation_mean_success_rate": best["mean_success_rate"],
        "baseline_validation_mean_success_rate": cb.rows[0]["mean_success_rate"],
        "validation_seeds": [
            VALIDATION_SEEDS[0],
            VALIDATION_SEEDS[0] + args.val_episodes - 1,
        ],
        "commands": [
            *previous.get("commands", []),
            " ".join(["python -m fvsa_env.training.ppo_dnu", *(argv or sys.argv[1:])]),
        ],
        "curve": cb.rows,
    }
    (out / "best.json").write_text(json.dumps(meta, indent=2) + "\n")
    plot_curve(cb.rows, out / "curve.png", f"generalist PPO, seed {args.seed}")
    print(
        f"best validation mean success {best['mean_success_rate']:.3f} at {best['timesteps']} "
        f"steps (analytic {cb.rows[0]['mean_success_rate']:.3f}); {elapsed:.0f} s; wrote {out}"
    )
    if args.ship:
        ship(out, "best.zip", "ppo_dnu.zip", "generalist_ppo_curve.png")
    return 0


def plot_curve(rows: list[dict], path: Path, title: str) -> None:
    """Validation success per formation (mean over its fields) and per field (mean over
    the formations), with the mean over every preset and its step-0 value (the tuned law)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["timesteps"] for r in rows]) / 1e6
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, part, what in ((axes[0], 0, "formation"), (axes[1], 1, "field")):
        groups = list(dict.fromkeys(p["preset"].split("/")[part] for p in rows[0]["presets"]))
        for g in groups:
            y = [
                np.mean(
                    [p["success_rate"] for p in r["presets"] if p["preset"].split("/")[part] == g]
                )
                for r in rows
            ]
            ax.plot(t, y, "-", lw=1.2, label=g)
        ax.plot(t, [r["mean_success_rate"] for r in rows], "ko-", lw=2, ms=4, label="all presets")
        ax.axhline(
            rows[0]["mean_success_rate"], color="k", ls=":", lw=1, label="all, step 0 (tuned law)"
        )
        ax.set_xlabel("environment steps (millions)")
        ax.set_title(f"per {what} (mean over its presets)", fontsize=10)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    axes[0].set_ylabel("success rate on validation fields")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
