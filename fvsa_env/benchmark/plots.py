"""The benchmark's figures: rates with intervals, the clearance histogram, and the same
fields replayed under each controller."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .._core import MAX_EPISODE_STEPS
from .._io import save_figure
from ..controllers import Controller, resolve
from ..render import nice_length


def trajectory(
    c: Controller,
    seed: int,
    base_kwargs: dict[str, Any],
    max_episode_steps: int = MAX_EPISODE_STEPS,
) -> tuple[Any, np.ndarray, bool]:
    """Replay field ``seed`` under ``c`` in a single env: (scenario, positions (T+1, n, 2), success)."""
    from ..envs.single import FVSAEnv

    env = FVSAEnv(**{**base_kwargs, **c.env_kwargs})
    obs, _ = env.reset(seed=seed)
    c.bind(env.n_slots, env.action_space.shape[0], env.dt)
    c.reset([0], [env.scenario] if c.needs_scenarios else None)
    pos = [env.positions]
    success = False
    for _ in range(max_episode_steps):
        a = c.act(obs[None])[0]
        obs, _r, term, _t, info = env.step(a)
        pos.append(env.positions)
        if term:
            success = info["is_success"]
            break
    return env.scenario, np.array(pos), success


#: The files make_plots writes into its folder (the fields grid only for random fields).
PLOT_FILES = ("rates.png", "clearance_hist.png", "fields_grid.png")

#: The rates of rates.png: every rate of the terminal table (``format_report``), by the
#: key of the summary and the label drawn.
RATE_PANELS = (
    ("success", "success"),
    ("obstacle_collision", "obstacle contact"),
    ("interior_collision", "interior contact"),
    ("agent_collision", "agent contact"),
)


def make_plots(
    report: dict[str, Any],
    out_dir: str | Path,
    base_kwargs: dict[str, Any] | None = None,
    n_fields: int = 4,
    overwrite: bool = False,
    trust_checkpoints: bool = False,
) -> list[Path]:
    """Rates with intervals, a clearance histogram, and a grid of the same fields under each
    controller (fields where the controllers' outcomes differ first). The grid plays the
    report's controllers again (``trust_checkpoints`` as :func:`fvsa_env.controllers.resolve`
    takes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle
    from matplotlib.ticker import MaxNLocator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(report["controllers"])
    files = []

    cfg = report["config"]
    where = f"{cfg['formation']} formation, {cfg['field']} field"
    colors = [f"C{j % 10}" for j in range(len(names))]

    # 1. rates: every rate of the terminal table, a bar per controller, its 95% interval,
    # the value written above it (a zero-height bar is drawn as a line at 0, and labelled)
    keys = RATE_PANELS
    n = len(names)
    fig, ax = plt.subplots(
        figsize=(max(6.4, 1.2 + 0.55 * n * len(keys)), 4.2), layout="constrained"
    )
    width = 0.8 / n
    label_size = 8 if n <= 3 else 7 if n <= 4 else 6
    for j, name in enumerate(names):
        r = report["controllers"][name]
        vals = np.array([r[f"{k}_rate"] for k, _ in keys], dtype=float)
        lo = [v - r[f"{k}_ci"][0] for v, (k, _) in zip(vals, keys, strict=True)]
        hi = [r[f"{k}_ci"][1] - v for v, (k, _) in zip(vals, keys, strict=True)]
        x = np.arange(len(keys)) + (j - (n - 1) / 2) * width
        ax.bar(
            x,
            vals,
            width * 0.92,
            yerr=[lo, hi],
            capsize=3,
            label=name,
            color=colors[j],
            error_kw={"lw": 1, "ecolor": "0.25"},
        )
        for xi, v, (k, _) in zip(x, vals, keys, strict=True):
            if v == 0:  # no bar to see: a line at 0 in the controller's colour
                ax.plot(
                    [xi - 0.46 * width, xi + 0.46 * width],
                    [0, 0],
                    color=colors[j],
                    lw=3,
                    solid_capstyle="butt",
                    zorder=3,
                )
            top = r[f"{k}_ci"][1]
            ax.text(
                xi,
                top + 0.015,
                f"{100 * v:.1f}%",
                ha="center",
                va="bottom",
                fontsize=label_size,
                rotation=90 if n > 3 else 0,
            )
    ax.set_xticks(np.arange(len(keys)), [k for _, k in keys])
    ax.set_ylim(-0.03, 1.18)  # below 0: a zero bar's line shows above the axis
    ax.axhline(0, color="0.5", lw=0.6, zorder=0)
    ax.set_yticks(np.linspace(0, 1, 6), [f"{int(100 * t)}%" for t in np.linspace(0, 1, 6)])
    ax.set_ylabel("rate (% of episodes); whiskers: 95% Wilson CI")
    ax.set_title(f"Rates over {cfg['episodes']} fields: {where}", fontsize=10)
    fig.legend(loc="outside lower center", ncol=min(n, 6), fontsize=9, frameon=False)
    files.append(out / PLOT_FILES[0])
    save_figure(fig, files[-1], overwrite=overwrite, dpi=120)
    plt.close(fig)

    # 2. clearance distributions: one panel per controller (small multiples, shared axes)
    eps = report["episodes"]
    per = {
        n: np.array(
            [
                e["min_obstacle_clearance"]
                for e in eps
                if e["controller"] == n and math.isfinite(e["min_obstacle_clearance"])
            ]
        )
        for n in names
    }
    allc = np.concatenate([v for v in per.values() if len(v)] or [np.zeros(0)])
    fig, axes = plt.subplots(
        len(names),
        1,
        figsize=(8, 1.6 + 1.25 * len(names)),
        sharex=True,
        squeeze=False,
        layout="constrained",
    )
    bins = np.linspace(allc.min(), allc.max(), 41) if len(allc) else 10
    if len(allc) and allc.min() == allc.max():
        bins = np.linspace(allc.min() - 0.5, allc.max() + 0.5, 41)
    top = 0
    for j, name in enumerate(names):
        ax = axes[j][0]
        c = per[name]
        if len(c):
            h, *_ = ax.hist(c, bins=bins, color=colors[j], alpha=0.85)
            top = max(top, h.max())
            ax.axvline(np.median(c), color="k", ls="--", lw=1)
            inside = float(np.mean(c < 0.0))
            ax.text(
                0.99,
                0.93,
                f"{name}: median {np.median(c):.2f} m, inside an obstacle in {100 * inside:.0f}%",
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=9,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85},
                zorder=5,
            )
        else:
            ax.text(0.5, 0.5, f"{name}: no obstacle", transform=ax.transAxes, ha="center")
        ax.axvline(0.0, color="k", lw=1.2)
        ax.set_ylabel("episodes", fontsize=8)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    for j in range(len(names)):
        axes[j][0].set_ylim(0, max(top, 1) * 1.45)
    axes[-1][0].set_xlabel(
        "closest approach to an obstacle over the episode (m); < 0: inside one; dashed: median"
    )
    axes[0][0].set_title(
        f"Minimum obstacle clearance, {cfg['episodes']} fields: {where}", fontsize=10
    )
    files.append(out / PLOT_FILES[1])
    save_figure(fig, files[-1], overwrite=overwrite, dpi=120)
    plt.close(fig)

    # 3. the same fields under each controller (random fields only: a scenario run's
    # episodes are its scenario files, each already one field)
    if cfg.get("scenarios"):
        return files
    succ = {n: {e["seed"]: e["success"] for e in eps if e["controller"] == n} for n in names}
    seeds = sorted(succ[names[0]])
    differ = [s for s in seeds if len({succ[n].get(s) for n in names}) > 1]
    chosen = (differ + [s for s in seeds if s not in differ])[:n_fields]
    base = dict(base_kwargs or {"formation": cfg["formation"], "field": cfg["field"]})
    if cfg.get("n_agents") is not None:
        base["n_agents"] = cfg["n_agents"]
    ctrls = [
        resolve(spec, cfg["formation"], cfg["field"], trust=trust_checkpoints)
        for spec in cfg["controllers"]
    ]
    runs = [[trajectory(c, s, base, cfg["max_episode_steps"]) for c in ctrls] for s in chosen]
    # one scale for every panel: the largest extent of any field (paths and obstacles)
    centers, span = [], 1.0
    for row in runs:
        pts = [p.reshape(-1, 2) for _, p, _ in row]
        scn = row[0][0]
        obs = np.asarray(scn.obstacles, dtype=float).reshape(-1, 3)
        lo = np.min([p.min(axis=0) for p in pts], axis=0)
        hi = np.max([p.max(axis=0) for p in pts], axis=0)
        if len(obs):
            lo = np.minimum(lo, (obs[:, :2] - obs[:, 2:]).min(axis=0))
            hi = np.maximum(hi, (obs[:, :2] + obs[:, 2:]).max(axis=0))
        centers.append((lo + hi) / 2)
        span = max(span, float(np.max(hi - lo)))
    half = 0.55 * span
    bar = nice_length(span)
    # panels of 2.6 in (2.2 from 5 controllers on), the figure at least 6.4 in wide so
    # that the title and the legend fit with one controller
    panel = 2.6 if len(ctrls) <= 4 else 2.2
    # a row per field, a column per controller; one controller's fields two by two
    cols = len(ctrls) if len(ctrls) > 1 else min(2, len(chosen))
    rows = len(chosen) if len(ctrls) > 1 else math.ceil(len(chosen) / cols)
    fig_w = max(panel * cols, 6.4)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(fig_w, panel * rows + 1.3),
        squeeze=False,
        layout="constrained",
    )
    for ax in axes.flat[len(chosen) * len(ctrls) :]:  # an odd number of fields
        ax.set_visible(False)
    for i, (s, row) in enumerate(zip(chosen, runs, strict=True)):
        cx, cy = centers[i]
        for j, (ctrl, (scn, pos, ok)) in enumerate(zip(ctrls, row, strict=True)):
            ax = axes[i][j] if len(ctrls) > 1 else axes.flat[i]
            for ox, oy, r in scn.obstacles:
                ax.add_patch(Circle((ox, oy), r, color="0.65", zorder=1))
            co = set(scn.coleaders.tolist())
            for a in range(pos.shape[1]):
                color = "tab:red" if a in co else "tab:blue"
                ax.plot(pos[:, a, 0], pos[:, a, 1], lw=0.8, color=color, zorder=2)
            # start: open circles; goal: a thin cross larger than the end dot, which is drawn
            # over it (a robot that reached its goal shows both)
            ax.plot(pos[0, :, 0], pos[0, :, 1], "o", mfc="none", mec="k", ms=4.5, mew=0.8, zorder=3)
            g = scn.goals
            ax.plot(g[:, 0], g[:, 1], "+", color="tab:green", ms=9, mew=1.0, zorder=4)
            ax.plot(
                pos[-1, :, 0], pos[-1, :, 1], "o", color="k", mec="w", mew=0.4, ms=3.2, zorder=6
            )
            ax.set_xlim(cx - half, cx + half)
            ax.set_ylim(cy - half, cy + half)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            x0, y0 = cx - half + 0.06 * span, cy - half + 0.06 * span
            ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=2, solid_capstyle="butt")
            ax.text(
                x0 + bar / 2, y0 + 0.02 * span, f"{bar:g} m", ha="center", va="bottom", fontsize=7
            )
            verdict = "success" if ok else "fail"
            ax.set_title(
                f"{ctrl.name}\nfield {s}: {verdict}", fontsize=8, color="k" if ok else "tab:red"
            )
    interior = any(len(scn.coleaders) < scn.n for row in runs for scn, _, _ in row)
    handles = [
        Line2D([], [], color="tab:red", lw=1.2, label="co-leader path"),
        *([Line2D([], [], color="tab:blue", lw=1.2, label="interior robot path")] * interior),
        Line2D([], [], ls="none", marker="o", mfc="none", mec="k", ms=4.5, label="start"),
        Line2D([], [], ls="none", marker="o", color="k", mec="w", ms=4, label="end"),
        Line2D([], [], ls="none", marker="+", color="tab:green", ms=9, mew=1.0, label="goal"),
        Circle((0, 0), 1, color="0.65", label="obstacle"),
    ]
    ncol = len(handles) if fig_w >= 7.5 else (len(handles) + 1) // 2
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, fontsize=8, frameon=False)
    title = "The same fields under each controller"
    fig.suptitle(f"{title}:{' ' if fig_w >= 7.5 else chr(10)}{where}", fontsize=10)
    files.append(out / PLOT_FILES[2])
    save_figure(fig, files[-1], overwrite=overwrite, dpi=110)
    plt.close(fig)
    return files
