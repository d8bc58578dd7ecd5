"""DAgger: the privileged planner distilled into ``student-waypoint``, one co-leader policy.

The loop that produced the shipped model (``models/student_waypoint.pt``, the benchmark's
``learned``); ``examples/distill_planner.py`` and ``python -m fvsa_env.training.dagger``
run it. The student (:mod:`fvsa_env.controllers.student`: the set network shared by every
co-leader, any formation, any n) sees each co-leader's own state and its k nearest
obstacles; the expert sees the whole field of the episode's scenario. The expert is the
planner's costs as feedback: pure pursuit of the cheapest way to the goal from wherever the
formation is (:class:`fvsa_env.controllers.student.Expert`). Iteration 0: the expert drives,
its waypoint pushed off by a random offset held for 1 s (``--expert-noise``, so that the
labels also show the way back from off the cheapest way: DART, Laskey et al. 2017), and
labels its own states.
Every later iteration: the student drives and the expert labels every state the student
visits; the network is fit to every label so far (DAgger, Ross, Gordon & Bagnell 2011). Each iteration
plays ``--episodes`` training fields of every preset: pentagon, wedge, line, grid and ring
on the sparse, medium, dense and gap fields, and random formations with n from 4 to 12 on
each field. Training fields are seeds from 2^62 on (the env's training range); after every
iteration the student plays ``--val-episodes`` validation fields (1_000_000 ...) of every
formation × field preset (never the evaluation fields 2_000_000 ... of ``python -m fvsa_env
evaluate``) and the iteration with the best mean success is kept.

    python -m fvsa_env.training.dagger --iterations 8 --seed 0 --out runs/student-s0

``--conditions clean,realistic`` (benchmark conditions, :mod:`fvsa_env.conditions`) is the
training mix: every preset's ``--episodes`` training fields are played under each condition
(the condition's env keywords: sensing, noise, disturbance, actuator limit, randomized
robots), and the student is validated under each; the kept iteration has the best mean over
the conditions of the mean validation success. The expert still plans on the whole field
(the drawn radii included) and labels from the observation the student gets, noise and all.
``--init CHECKPOINT`` starts from a student's weights (the student drives from the first
iteration: there is no expert iteration). ``--baseline CHECKPOINT`` validates that student
on the same fields under the same conditions and applies the shipping rule to the kept
iteration: it must do better than the baseline on the mean over the conditions after the
first, and lose at most ``--ship-tolerance`` (0.02) of the first condition's mean success;
``--ship`` then ships only if the rule holds.

Outputs in ``--out``: ``best.pt`` + ``best.json`` (the sidecar: env keywords, budget,
command, the per-preset validation curve), ``curve.csv``, ``curve.png``. ``--ship`` (from a
checkout) copies the best student to ``fvsa_env/models/student_waypoint.pt`` (+ ``.json``)
and the curve to ``docs/figures/generalist_curve.png``.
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

from .. import conditions
from .._core import MAX_EPISODE_STEPS
from ..benchmark import preset_rates
from ..benchmark.grid import FIELDS, PRESETS
from ..controllers import Controller, student
from ..envs.vector import FVSAVectorEnv
from ..observation import per_slot
from .ship import ship

#: the preset formations trained on (random formations are trained at RANDOM_SIZES)
FORMATIONS = tuple(f for f in dict.fromkeys(p.split("/")[0] for p in PRESETS) if f != "random")
RANDOM_SIZES = (4, 5, 6, 7, 8, 9, 10, 11, 12)
#: the first training field (the env's training seed range starts at 2^62)
TRAINING_SEED = 2**62
VALIDATION = list(PRESETS)


def training_presets() -> list[dict[str, Any]]:
    """The training presets: every preset formation on every field, and random formations
    of every size of RANDOM_SIZES on every field."""
    presets: list[dict[str, Any]] = [
        {"formation": f, "field": fl} for f in FORMATIONS for fl in FIELDS
    ]
    presets += [
        {"formation": "random", "field": fl, "n_agents": n} for fl in FIELDS for n in RANDOM_SIZES
    ]
    return presets


def collect(
    preset: dict,
    seeds: range,
    drive,
    k: int,
    stride: int,
    noise: float,
    rng: np.random.Generator,
    condition_kwargs: dict[str, Any] | None = None,
):
    """Play one episode per seed, the expert (:class:`~fvsa_env.controllers.student.Expert`,
    given each episode's scenario) labelling every state; ``drive`` (None: the expert, its
    waypoint offset by ``noise`` m, redrawn every second) chooses the actions. Returns the
    student's observations (m, S, width) and targets (m, S, 4) of every ``stride``-th step
    of the live episodes, and the episodes' successes. ``condition_kwargs``: a benchmark
    condition's env keywords, the episodes are played under."""
    width = per_slot(k)
    expert = student.Expert(k)
    venv = FVSAVectorEnv(
        num_envs=len(seeds),
        threads=1,
        max_episode_steps=MAX_EPISODE_STEPS,
        **preset,
        **student.env_kwargs(k),
        **(condition_kwargs or {}),
    )
    obs, _ = venv.reset(seed=seeds[0])
    expert.reset(None, [venv.scenario(i) for i in range(len(seeds))])
    live = np.ones(len(seeds), dtype=bool)
    xs, ys, ok, t = [], [], np.zeros(len(seeds), dtype=bool), 0
    offset = np.zeros((len(seeds), 2))
    while live.any():
        d, v = expert(obs)
        if t % 20 == 0:
            offset = rng.normal(0.0, noise, offset.shape)
        mine = np.ascontiguousarray(obs.reshape(len(obs), -1, width))
        y = student.targets(mine, d, v)
        if t % stride == 0:
            xs.append(mine[live])
            ys.append(y[live])
        if drive is None:
            action = student.residual(mine, student.targets(mine, d + offset, v))
        else:
            action = drive(mine.reshape(len(obs), -1))
        obs, _r, term, trunc, info = venv.step(action)
        ended = (term | trunc) & live
        ok[ended] = np.asarray(info["is_success"])[ended]
        live &= ~ended
        t += 1
    venv.close()
    return np.concatenate(xs), np.concatenate(ys), ok


def validate(
    net, k: int, episodes: int, presets: list[str], condition_kwargs: dict[str, Any] | None = None
) -> list[dict]:
    """The student on the validation fields of every preset (under a benchmark condition's
    env keywords ``condition_kwargs``)."""
    kw = {**student.env_kwargs(k), **(condition_kwargs or {})}
    c = Controller("student", kw, student.policy_function(net))
    return preset_rates(c, presets, episodes)


def validate_conditions(
    net, k: int, episodes: int, presets: list[str], conditions: list[str]
) -> dict[str, dict[str, Any]]:
    """:func:`validate` under each benchmark condition: ``{name: {"mean_success_rate",
    "presets"}}``."""
    out = {}
    for name in conditions:
        per = validate(net, k, episodes, presets, condition_kwargs(name))
        out[name] = {
            "mean_success_rate": float(np.mean([r["success_rate"] for r in per])),
            "presets": per,
        }
    return out


def condition_kwargs(name: str) -> dict[str, Any]:
    """The env keywords of benchmark condition ``name`` (none for ``clean``)."""
    return conditions.condition(name).kwargs()


def ship_rule(
    new: dict[str, dict[str, Any]], baseline: dict[str, dict[str, Any]], tolerance: float
) -> tuple[bool, str]:
    """The shipping rule, on validation results of :func:`validate_conditions` under the
    same conditions: the new student must do better than the baseline on the mean over the
    conditions after the first, and lose at most ``tolerance`` of the first condition's mean
    success. Returns (holds, the reason in words)."""
    names = list(new)
    first, rest = names[0], names[1:]
    if not rest:
        raise ValueError("ship rule: needs a condition besides the first (--conditions A,B)")
    mean_new = float(np.mean([new[n]["mean_success_rate"] for n in rest]))
    mean_old = float(np.mean([baseline[n]["mean_success_rate"] for n in rest]))
    drop = baseline[first]["mean_success_rate"] - new[first]["mean_success_rate"]
    better = mean_new > mean_old
    kept = drop <= tolerance
    text = (
        f"{'+'.join(rest)}: {100 * mean_new:.1f} % against the baseline's {100 * mean_old:.1f} % "
        f"({'better' if better else 'not better'}); {first}: {100 * new[first]['mean_success_rate']:.1f} % "
        f"against {100 * baseline[first]['mean_success_rate']:.1f} % (a loss of {100 * drop:.1f} "
        f"points, {'within' if kept else 'beyond'} {100 * tolerance:.0f})"
    )
    return better and kept, text


def validate_analytic(presets: list[str], episodes: int) -> list[dict]:
    """The tuned analytic law on the same validation fields (the reference of the curve)."""
    return preset_rates(Controller("analytic", {}), presets, episodes)


def fit(net, opt, data: dict, updates: int, batch: int, rng: np.random.Generator) -> float:
    """``updates`` Adam steps on minibatches of one slot count at a time (drawn in
    proportion to the samples); returns the mean loss of the last quarter."""
    keys = list(data)
    sizes = np.array([len(data[s][0]) for s in keys], dtype=float)
    losses = []
    net.train()
    for _ in range(updates):
        s = keys[rng.choice(len(keys), p=sizes / sizes.sum())]
        x, y = data[s]
        idx = rng.integers(0, len(x), size=min(batch, len(x)))
        xb, yb = torch.from_numpy(x[idx]), torch.from_numpy(y[idx])
        out, mask = net(xb)
        # Huber: the labels of states far off the plan (the formation the student drove
        # away from the waypoint) are large, and squared they would drown the rest
        err = torch.nn.functional.huber_loss(out, yb, reduction="none", delta=1.0).sum(-1) * mask
        loss = err.sum() / mask.sum().clamp(min=1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    net.eval()
    return float(np.mean(losses[-max(1, updates // 4) :]))


def plot(
    rows: list[dict], path: Path, seed: int, analytic: list[dict], expert_first: bool = True
) -> None:
    """Validation success per formation and per field over the iterations, against the tuned
    analytic law on the same validation fields (dotted); ``expert_first``: iteration 0 is
    the expert's (else the student of ``--init`` drove from the start)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [r["iteration"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, part, names in (
        (axes[0], 0, (*FORMATIONS, "random")),
        (axes[1], 1, FIELDS),
    ):
        for k, name in enumerate(names):
            if not any(p["preset"].split("/")[part] == name for p in rows[0]["presets"]):
                continue

            def mean(presets, name=name, part=part):
                return np.mean(
                    [p["success_rate"] for p in presets if p["preset"].split("/")[part] == name]
                )

            color = f"C{k}"
            ax.plot(
                it, [mean(r["presets"]) for r in rows], marker="o", ms=3, color=color, label=name
            )
            ax.axhline(mean(analytic), color=color, ls=":", lw=1)
        mix = list(rows[0].get("conditions", {}))
        if mix:  # one black line per condition of the training mix
            for style, cond in zip(("-", "--", "-.", ":"), mix, strict=False):
                ax.plot(
                    it,
                    [r["conditions"][cond]["mean_success_rate"] for r in rows],
                    "k" + style,
                    lw=2.2,
                    marker="o",
                    label=f"all presets, {cond}",
                )
        else:
            ax.plot(
                it,
                [r["mean_success_rate"] for r in rows],
                "k-",
                lw=2.2,
                marker="o",
                label="all presets",
            )
        ax.set_xticks(it)
        ax.axhline(
            np.mean([p["success_rate"] for p in analytic]),
            color="k",
            ls=":",
            lw=1.5,
            label="dotted: the tuned analytic law" + (f" ({mix[0]})" if mix else ""),
        )
        ax.set_xlabel(
            "DAgger iteration (0: the expert drives)"
            if expert_first
            else "DAgger iteration (from the --init student)"
        )
        first = f"; under {mix[0]}" if mix else ""
        ax.set_title(
            [
                f"per formation (mean over its fields{first})",
                f"per field (mean over its formations{first})",
            ][part]
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, ncol=2, loc="lower right", framealpha=0.92)
    axes[0].set_ylabel("student's success on validation fields")
    axes[0].set_ylim(0, 1.02)
    fig.suptitle(f"planner student (DAgger), seed {seed}: validation success, 24 presets")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """The command line (``--help``)."""
    ap = argparse.ArgumentParser(
        prog="python -m fvsa_env.training.dagger",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--iterations", type=int, default=8, help="DAgger iterations after 0")
    ap.add_argument(
        "--episodes", type=int, default=16, help="training fields per preset and iteration"
    )
    ap.add_argument("--stride", type=int, default=4, help="keep every stride-th step's label")
    ap.add_argument("--updates", type=int, default=3000, help="Adam steps per iteration")
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--k-obstacles", type=int, default=4)
    ap.add_argument(
        "--expert-noise",
        type=float,
        default=0.5,
        help="m; the expert's waypoint offset at iteration 0",
    )
    ap.add_argument("--val-episodes", type=int, default=32)
    ap.add_argument(
        "--val-presets",
        default=None,
        help="comma-separated formation/field presets to validate on (default: all 24)",
    )
    ap.add_argument(
        "--conditions",
        default="clean",
        metavar="A,B,...",
        help="the training mix: benchmark conditions every preset's training fields are "
        "played under, and the student validated under (" + ", ".join(conditions.CONDITIONS) + ")",
    )
    ap.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from this student checkpoint's weights (no expert iteration)",
    )
    ap.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="a student checkpoint validated on the same fields; the shipping rule compares "
        "the kept iteration with it",
    )
    ap.add_argument(
        "--ship-tolerance",
        type=float,
        default=0.02,
        help="the largest loss of the first condition's mean validation success the rule allows",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--ship", action="store_true")
    ap.add_argument(
        "--replot",
        type=Path,
        default=None,
        help="only redraw DIR/curve.png from DIR/best.json (adding the analytic reference on "
        "--val-episodes fields, which must be the run's)",
    )
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    val_presets = args.val_presets.split(",") if args.val_presets else VALIDATION
    if args.replot is not None:
        meta = json.loads((args.replot / "best.json").read_text())
        if "analytic_validation" not in meta:
            presets_run = [p["preset"] for p in meta["curve"][0]["presets"]]
            meta["analytic_validation"] = validate_analytic(presets_run, args.val_episodes)
            (args.replot / "best.json").write_text(json.dumps(meta, indent=2) + "\n")
        plot(
            meta["curve"],
            args.replot / "curve.png",
            meta["seed"],
            meta["analytic_validation"],
            expert_first="init" not in meta,
        )
        print(f"wrote {args.replot / 'curve.png'}")
        return 0
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    mix = conditions.split_conditions(args.conditions)
    if len(mix) > 9:
        raise SystemExit("--conditions: at most 9 (each has its own range of training seeds)")
    if args.baseline is not None and len(mix) < 2:
        raise SystemExit("--baseline: the shipping rule needs a second condition (--conditions)")
    out = args.out or Path("runs") / f"student-s{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    if args.init is not None:
        net, _ = student.load_net(args.init)
        args.k_obstacles, args.hidden = net.k, net.hidden
    else:
        net = student.WaypointNet(args.k_obstacles, args.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    presets = training_presets()
    # every label so far, by slot count: (observations, targets)
    data: dict[int, list[np.ndarray]] = {}
    rows: list[dict] = []
    analytic = validate_analytic(val_presets, args.val_episodes)
    baseline = None
    if args.baseline is not None:
        base_net, _ = student.load_net(args.baseline)
        baseline = validate_conditions(base_net, base_net.k, args.val_episodes, val_presets, mix)
        print(
            "[baseline] "
            + " ".join(f"{n}={v['mean_success_rate']:.3f}" for n, v in baseline.items()),
            flush=True,
        )
    best, t0 = -1.0, time.perf_counter()
    samples = 0
    for it in range(args.iterations + 1):
        t_it = time.perf_counter()
        drive = None if it == 0 and args.init is None else student.policy_function(net)
        won = []
        new: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for c_i, cond in enumerate(mix):
            for p_i, preset in enumerate(presets):
                first = TRAINING_SEED + args.seed * 10**12 + c_i * 10**11 + it * 10**9 + p_i * 10**6
                x, y, ok = collect(
                    preset,
                    range(first, first + args.episodes),
                    drive,
                    args.k_obstacles,
                    args.stride,
                    args.expert_noise,
                    rng,
                    condition_kwargs(cond),
                )
                won.append(ok.mean())
                new.setdefault(x.shape[1], []).append((x, y))
                samples += len(x)
        for s, parts in new.items():  # appended once per iteration, in the order played
            old = [data[s]] if s in data else []
            data[s] = [
                np.concatenate([*(o[0] for o in old), *(x for x, _ in parts)]),
                np.concatenate([*(o[1] for o in old), *(y for _, y in parts)]),
            ]
        t_collect = time.perf_counter()
        loss = fit(net, opt, data, args.updates, args.batch_size, rng)
        t_fit = time.perf_counter()
        by_condition = validate_conditions(
            net, args.k_obstacles, args.val_episodes, val_presets, mix
        )
        per = by_condition[mix[0]]["presets"]
        mean = float(np.mean([v["mean_success_rate"] for v in by_condition.values()]))
        row = {
            "iteration": it,
            "seconds": round(time.perf_counter() - t0, 1),
            "labels": int(samples),
            "loss": loss,
            # on the training fields of this iteration: the noisy expert's success
            # (iteration 0) or the student's, driving
            "driver_success_rate": float(np.mean(won)),
            # the first condition's presets; with a mix, the mean over the conditions
            "mean_success_rate": mean,
            "presets": per,
        }
        if len(mix) > 1:
            row["conditions"] = by_condition
        rows.append(row)
        print(
            f"[iteration {it}] {row['seconds']:.0f} s (collect {t_collect - t_it:.0f}, fit {t_fit - t_collect:.0f}) "
            f"labels {samples} loss {loss:.4f} driving {row['driver_success_rate']:.3f} "
            f"validation {mean:.3f}"
            + (
                " ("
                + " ".join(f"{n}={v['mean_success_rate']:.3f}" for n, v in by_condition.items())
                + ")"
                if len(mix) > 1
                else ""
            )
            + " | "
            + " ".join(f"{r['preset']}={r['success_rate']:.2f}" for r in per),
            flush=True,
        )
        extra = {
            "seed": args.seed,
            "iteration": it,
            "labels": int(samples),
            "seconds": row["seconds"],
            "command": " ".join(["python -m fvsa_env.training.dagger", *(argv or sys.argv[1:])]),
            "curve": rows,
            "analytic_validation": analytic,
            "conditions": mix,
            **({"init": str(args.init)} if args.init is not None else {}),
            **(
                {"baseline": str(args.baseline), "baseline_validation": baseline}
                if baseline is not None
                else {}
            ),
        }
        student.save(net, out / "last.pt", **extra)
        student.save(net, out / f"iteration-{it}.pt", **extra)
        if mean > best:
            best = mean
            row["best"] = True
            student.save(net, out / "best.pt", **extra)
    meta = json.loads((out / "best.json").read_text())
    meta["curve"] = rows
    (out / "best.json").write_text(json.dumps(meta, indent=2) + "\n")
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["iteration", "seconds", "labels", "preset", "success_rate", "obstacle_collision_rate"]
        )
        for r in rows:
            for p in r["presets"]:
                w.writerow(
                    [
                        r["iteration"],
                        r["seconds"],
                        r["labels"],
                        p["preset"],
                        p["success_rate"],
                        p["obstacle_collision_rate"],
                    ]
                )
    plot(rows, out / "curve.png", args.seed, analytic, expert_first=args.init is None)
    print(f"best validation mean success {best:.3f} at iteration {meta['iteration']}; wrote {out}")
    holds = True
    if baseline is not None:
        kept = rows[meta["iteration"]]["conditions"]
        holds, why = ship_rule(kept, baseline, args.ship_tolerance)
        meta["ship_rule"] = {"holds": holds, "reason": why, "tolerance": args.ship_tolerance}
        (out / "best.json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"shipping rule {'holds' if holds else 'fails'}: {why}")
    if args.ship:
        if holds:
            ship(out, "best.pt", "student_waypoint.pt", "generalist_curve.png")
        else:
            print("not shipped: the shipping rule fails")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
