"""Figures of a rollout, drawn as the paper draws them (Figs. 2-5).

One PNG, three panels:

(a) the paths q_i(t) in the plane, with the obstacles (grey discs), the start positions
    (open circles), the desired positions C_i (black crosses, the desired shape in black),
    the co-leaders marked (triangles; interior agents: circles) and the virtual structure —
    the X chain (solid) and the Y chain (dashed) links between consecutive agents in chain
    order σ_X, σ_Y — at a few snapshot times;
(b) the abscissas x_i(t);
(c) the ordinates y_i(t), each with its goal as a dotted line.

matplotlib is imported inside the functions (it is an optional extra, ``fvsa-env[plot]``).
Figures are built on the Agg canvas directly (no pyplot, no global backend state), so
saving works on a headless machine and in worker processes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .scenario import Rollout

__all__ = ["plot_rollout", "snapshot_indices"]


def snapshot_indices(t: np.ndarray, positions: np.ndarray, count: int = 5) -> list[int]:
    """Sample indices for the chain snapshots: ``count`` points evenly spaced in the mean
    distance travelled by the agents (not in time: the formation moves fast early and creeps
    at the end), always including the first and the last sample."""
    count = max(int(count), 0)
    if count == 0 or len(t) == 0:
        return []
    if count == 1 or len(t) == 1:
        return [0]
    step = np.linalg.norm(np.diff(positions, axis=0), axis=2).mean(axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    if s[-1] <= 0.0:
        return sorted({0, len(t) - 1})
    targets = np.linspace(0.0, s[-1], count)
    idx = np.searchsorted(s, targets, side="left")
    return sorted({int(min(i, len(t) - 1)) for i in idx})


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def _draw_chains(ax: Any, q: np.ndarray, orders: tuple[np.ndarray, np.ndarray], alpha: float):
    ox, oy = orders
    ax.plot(q[ox, 0], q[ox, 1], "-", color="0.35", lw=0.9, alpha=alpha, zorder=3)
    ax.plot(q[oy, 0], q[oy, 1], "--", color="0.35", lw=0.9, alpha=alpha, zorder=3)


def plot_rollout(
    rollout: Rollout,
    path: str | Path | None = None,
    title: str | None = None,
    snapshots: int = 5,
    dpi: int = 120,
    overwrite: bool = False,
) -> Figure:
    """Draw ``rollout`` in three panels (plane, x_i(t), y_i(t)); save a PNG if ``path``.

    Parameters
    ----------
    rollout:
        A :class:`fvsa_env.Rollout` (from :func:`fvsa_env.simulate`).
    path:
        Where to write the figure (format from the suffix, normally ``.png``); parent
        directories are created. ``None``: only return the figure.
    title:
        Figure title; default: the scenario's name (if any) and the gain g.
    snapshots:
        How many chain snapshots to draw in panel (a), spaced along the centroid's path.
    dpi:
        Resolution of the saved file.
    overwrite:
        Replace a read-only file (refused otherwise).

    Returns the :class:`matplotlib.figure.Figure` (on an Agg canvas).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    scn = rollout.scenario
    t = np.asarray(rollout.t)
    q = np.asarray(rollout.positions)
    goals = np.asarray(rollout.goals)
    n = q.shape[1]
    colors = _colors(n)
    is_co = np.zeros(n, dtype=bool)
    is_co[np.asarray(rollout.coleaders, dtype=int)] = True
    orders = scn.chain_orders
    obstacles = scn.obstacles

    fig = Figure(figsize=(15.0, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 2, width_ratios=[1.25, 1.0])
    ax = fig.add_subplot(gs[:, 0])
    axx = fig.add_subplot(gs[0, 1])
    axy = fig.add_subplot(gs[1, 1], sharex=axx)

    # (a) the plane
    for k, (cx, cy, r) in enumerate(obstacles):
        ax.add_patch(Circle((cx, cy), r, facecolor="0.75", edgecolor="0.25", lw=1.0, zorder=1))
        ax.annotate(f"O{k}", (cx, cy), ha="center", va="center", fontsize=8, zorder=2)
    snaps = snapshot_indices(t, q, snapshots)
    for j, s in enumerate(snaps):
        a = 0.35 + 0.65 * (j + 1) / max(len(snaps), 1)
        _draw_chains(ax, q[s], orders, alpha=a)
    for i in range(n):
        ax.plot(q[:, i, 0], q[:, i, 1], "-", color=colors[i], lw=1.4, zorder=4)
        mk = "^" if is_co[i] else "o"
        ax.plot(*q[0, i], marker=mk, ms=7, mfc="white", mec=colors[i], mew=1.5, zorder=5)
        for s in snaps[1:]:
            ax.plot(*q[s, i], marker=mk, ms=5, color=colors[i], zorder=5)
    # the desired shape at the goal, in black (as in the paper's Fig. 2)
    _draw_chains(ax, goals, orders, alpha=1.0)
    ax.plot(goals[:, 0], goals[:, 1], "kx", ms=7, mew=1.5, zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("(a) paths in the plane")
    ax.grid(True, lw=0.4, alpha=0.5)
    handles = [
        Line2D([], [], marker="^", ls="", mfc="white", mec="k", label="co-leader (start)"),
        Line2D([], [], marker="o", ls="", mfc="white", mec="k", label="interior (start)"),
        Line2D([], [], marker="x", ls="", color="k", label="goal C_i"),
        Line2D([], [], ls="-", color="0.35", label="X chain"),
        Line2D([], [], ls="--", color="0.35", label="Y chain"),
    ]
    if len(obstacles):
        handles.append(
            Line2D([], [], marker="o", ls="", ms=10, mfc="0.75", mec="0.25", label="obstacle")
        )
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.85)

    # (b), (c) coordinates against time
    for axis, a, name in ((axx, 0, "x"), (axy, 1, "y")):
        for i in range(n):
            ls = "-" if is_co[i] else "-."
            axis.plot(t, q[:, i, a], ls, color=colors[i], lw=1.3, label=f"agent {i}")
            axis.axhline(goals[i, a], color=colors[i], ls=":", lw=0.8)
        axis.set_ylabel(f"{name}_i (m)")
        axis.grid(True, lw=0.4, alpha=0.5)
    axx.set_title("(b) abscissas x_i(t)  (dotted: goals)", fontsize=10)
    axy.set_title("(c) ordinates y_i(t)", fontsize=10)
    axy.set_xlabel("t (s)")
    axx.legend(loc="lower right", fontsize=7, ncol=2 if n > 5 else 1, framealpha=0.85)
    axx.tick_params(labelbottom=False)

    if title is None:
        d = scn.to_dict()
        name = d.get("name", "")
        g = d["controller"]["nu_gain"]
        title = f"{name + ' — ' if name else ''}n = {n}, g = {g:g}"
    fig.suptitle(title)

    if path is not None:
        from ._io import save_figure

        save_figure(fig, path, overwrite=overwrite, dpi=dpi)
    return fig
