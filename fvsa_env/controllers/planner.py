"""The privileged planner: a global path for the whole formation, tracked by the attract law.

The ceiling of the benchmark (``planner``), not a controller a robot could run: at the start
of an episode it reads every obstacle of the field from the episode's scenario (it is
privileged: :meth:`Planner.reset` is given the scenarios) and plans, then drives the
co-leaders' goals along the path as moving waypoints.

Planning happens in the frame of the formation's *shift*: the formation at shift D puts
co-leader j at C_j + D, so a robot at p (a point of the desired shape, relative to the
co-leaders' goal centroid) touches obstacle (O, r) exactly when D lies in the disc of
radius r around O − p. The shape is sampled (every co-leader, the centroid, the midpoints
between them), the discs are inflated by ``MARGIN``, and a grid A* (Dijkstra on an
8-connected ``CELL`` grid with a clearance cost) finds the cheapest shift path from the
start shift (the mean goal error) to 0; string pulling shortens it. Cells inside the discs
are not forbidden but cost ``BLOCKED_COST`` each, so a path always exists (a start or goal
that sits in an inflated disc is left by the shortest way).

Tracking: the co-leaders run the attract law u_a = −(b + α) q̇_j − bα e_j with α = b =
``GAIN`` and no ν (``avoid="none"``: the path already avoids the obstacles, and ν's fixed
passing sides would fight a path that passes on the other side), plus the acceleration
residual (bα d + (b + α) ḋ)/m_j, which turns it into −((b + α)(q̇_j − ḋ) + bα(e_j − d))/m_j:
the same law attracted to the moving waypoint C_j + d(t) (the attract law is a force and the
residual an acceleration, so the residual is divided by the co-leader's mass m_j, read from
the episode's scenario with the field: its drawn masses under ``randomize_mass``). The waypoint d(t) moves along the path at
``SPEED`` while the formation keeps within ``LEASH`` of it, and stops at the goal (d = 0).
The formation term u_f and the interior robots are untouched.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..observation import SCALES, slot_feature, slot_index, slots
from .base import Controller

#: obstacles the planner's env observes: the field comes from the scenario, the observation
#: gives the formation's state alone
K_OBSTACLES = 4
GAIN = 2.0
SPEED = 1.6
LEASH = 0.6
MARGIN = 0.35
CELL = 0.2
BLOCKED_COST = 200.0
RESIDUAL_SCALE = 200.0

#: env keywords the planner runs with (its law; the field and formation are the run's)
ENV_KWARGS: dict[str, Any] = {
    "action_mode": "accel",
    "residual_scale": RESIDUAL_SCALE,
    "avoid": "none",
    "alpha": GAIN,
    "b": GAIN,
    "k_obstacles": K_OBSTACLES,
}

_ACTIVE = slot_index("active")
_GOAL_ERROR = slot_feature("goal_error")


def read_field(scenario: Any) -> dict[str, np.ndarray]:
    """The field of a scenario in the frame of the co-leaders' goal centroid C̄:
    ``obstacles`` (m, 3: x, y, r, centres relative to C̄) and ``offsets`` (each co-leader's
    goal C_j − C̄, c × 2)."""
    goals = np.asarray(scenario.goals, dtype=np.float64)[np.asarray(scenario.coleaders)]
    centre = goals.mean(axis=0)
    obst = np.asarray(scenario.obstacles, dtype=np.float64).reshape(-1, 3)
    obstacles = np.column_stack([obst[:, 0:2] - centre, obst[:, 2]])
    return {"obstacles": obstacles, "offsets": goals - centre}


def start_shift(scenario: Any) -> np.ndarray:
    """The formation's shift at the start of a scenario: the co-leaders' mean goal error."""
    cl = np.asarray(scenario.coleaders)
    start = np.asarray(scenario.start_positions, dtype=np.float64)[cl]
    return (start - np.asarray(scenario.goals, dtype=np.float64)[cl]).mean(axis=0)


def formation_shift(coleaders: np.ndarray) -> np.ndarray:
    """The formation's shift (m): the mean goal error of the active co-leader slots."""
    return coleaders[:, _GOAL_ERROR].astype(np.float64).mean(axis=0) * SCALES["length"]


def active_slots(obs_row_slots: np.ndarray) -> np.ndarray:
    """The active co-leader slots (c, width) of one environment's (slots, width) block."""
    return obs_row_slots[obs_row_slots[:, _ACTIVE] > 0.5]


def shape_points(offsets: np.ndarray) -> np.ndarray:
    """Points that cover the formation's desired shape: the co-leaders, the centroid and
    the midpoints between the centroid and each co-leader and between co-leaders in turn
    around the centroid."""
    c = offsets
    ang = np.arctan2(c[:, 1], c[:, 0])
    ring = c[np.argsort(ang)]
    mids = 0.5 * (ring + np.roll(ring, -1, axis=0))
    return np.vstack([c, np.zeros((1, 2)), 0.5 * c, mids])


class Grid:
    """The planning grid of one field in the frame of the formation's shift: an 8-connected
    ``CELL`` grid over the start, the goal (0) and 6 m around them, each cell costing 1 plus
    ``BLOCKED_COST`` inside an inflated disc plus a clearance term, as a sparse graph."""

    def __init__(self, field: dict[str, np.ndarray]) -> None:
        from scipy.sparse import coo_matrix

        start = field["shift"]
        goal = np.zeros(2)
        obst = field["obstacles"]
        pts = shape_points(field["offsets"])
        centres = (obst[:, None, 0:2] - pts[None, :, :]).reshape(-1, 2)
        radii = np.repeat(obst[:, 2], len(pts)) + MARGIN
        lo = np.minimum(start, goal) - 6.0
        hi = np.maximum(start, goal) + 6.0
        nx, ny = (np.ceil((hi - lo) / CELL).astype(int) + 1).tolist()
        xs = lo[0] + CELL * np.arange(nx)
        ys = lo[1] + CELL * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        cells = np.column_stack([gx.ravel(), gy.ravel()])
        clear = np.full(len(cells), np.inf)
        for c, r in zip(centres, radii, strict=True):
            clear = np.minimum(clear, np.hypot(cells[:, 0] - c[0], cells[:, 1] - c[1]) - r)
        cost = 1.0 + BLOCKED_COST * (clear < 0) + 2.0 * np.exp(-np.maximum(clear, 0.0) / 0.3)
        idx = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, w = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            a = idx[max(0, -dx) : nx - max(0, dx), max(0, -dy) : ny - max(0, dy)]
            b = idx[max(0, dx) : nx + min(0, dx), max(0, dy) : ny + min(0, dy)]
            length = CELL * np.hypot(dx, dy)
            wt = length * 0.5 * (cost[a.ravel()] + cost[b.ravel()])
            rows += [a.ravel(), b.ravel()]
            cols += [b.ravel(), a.ravel()]
            w += [wt, wt]
        self.graph = coo_matrix(
            (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
            shape=(nx * ny, nx * ny),
        ).tocsr()
        self.start, self.goal = start, goal
        self.lo, self.nx, self.ny, self.idx, self.cells = lo, nx, ny, idx, cells
        self.blocked = clear < 0

    def node(self, p: np.ndarray) -> int:
        """The grid node nearest to ``p`` (clipped to the grid)."""
        i = int(np.clip(np.rint((p[0] - self.lo[0]) / CELL), 0, self.nx - 1))
        j = int(np.clip(np.rint((p[1] - self.lo[1]) / CELL), 0, self.ny - 1))
        return int(self.idx[i, j])

    def visible(self, p: np.ndarray, q: np.ndarray) -> bool:
        """Whether the segment p–q crosses no blocked cell (its end cells aside)."""
        n = max(2, int(np.ceil(np.hypot(*(q - p)) / (0.5 * CELL))))
        t = np.linspace(0.0, 1.0, n)[:, None]
        seg = p + t * (q - p)
        ii = np.clip(np.rint((seg[:, 0] - self.lo[0]) / CELL).astype(int), 0, self.nx - 1)
        jj = np.clip(np.rint((seg[:, 1] - self.lo[1]) / CELL).astype(int), 0, self.ny - 1)
        return not self.blocked[self.idx[ii, jj]][1:-1].any()


def plan(field: dict[str, np.ndarray]) -> np.ndarray:
    """The formation's shift path (a polyline, k × 2) from ``field["shift"]`` to 0."""
    from scipy.sparse.csgraph import dijkstra

    start = field["shift"]
    goal = np.zeros(2)
    if len(field["obstacles"]) == 0:
        return np.vstack([start, goal])
    g = Grid(field)
    s, e = g.node(start), g.node(goal)
    _, pred = dijkstra(g.graph, indices=s, return_predecessors=True)
    path = [e]
    while path[-1] != s and pred[path[-1]] >= 0:
        path.append(pred[path[-1]])
    path = path[::-1]
    poly = (
        np.vstack([start, g.cells[path[1:-1]], goal]) if len(path) > 2 else np.vstack([start, goal])
    )
    out = [poly[0]]
    i = 0
    while i < len(poly) - 1:  # string pulling: go straight to the last point still in sight
        j = i + 1
        while j + 1 < len(poly) and g.visible(poly[i], poly[j + 1]):
            j += 1
        out.append(poly[j])
        i = j
    return np.array(out)


class CostToGo:
    """The cheapest way to the goal from *every* cell of a field's grid (one Dijkstra
    from the goal over the same costs as :func:`plan`): a feedback version of the plan,
    defined wherever the formation is. ``lookahead(x, distance)`` is the point reached
    by following the cheapest way from ``x`` for about ``distance`` m (the goal, 0, if it
    is nearer), shortened to the farthest of its cells still in sight of ``x``."""

    def __init__(self, field: dict[str, np.ndarray]) -> None:
        from scipy.sparse.csgraph import dijkstra

        self.empty = len(field["obstacles"]) == 0
        if self.empty:
            return
        self.grid = Grid(field)
        self.goal_node = self.grid.node(np.zeros(2))
        _, self.pred = dijkstra(self.grid.graph, indices=self.goal_node, return_predecessors=True)

    def lookahead(self, x: np.ndarray, distance: float) -> np.ndarray:
        if self.empty or np.hypot(*x) <= distance:
            return np.zeros(2)
        g = self.grid
        v = g.node(x)
        chain = [v]
        for _ in range(int(np.ceil(distance / CELL)) + 1):
            nxt = self.pred[chain[-1]]
            if nxt < 0:  # the goal cell (or a cell cut off from it)
                break
            chain.append(int(nxt))
        if chain[-1] == self.goal_node and len(chain) * CELL <= distance + CELL:
            return np.zeros(2)
        pts = g.cells[chain]
        for p in pts[::-1]:
            if np.hypot(*(p - x)) <= distance + 1e-9 and g.visible(x, p):
                return p
        return pts[min(1, len(pts) - 1)]


class _Track:
    """One episode's plan and the progress of its waypoint along it."""

    def __init__(self, path: np.ndarray) -> None:
        self.path = path
        seg = np.diff(path, axis=0)
        self.lengths = np.hypot(seg[:, 0], seg[:, 1])
        self.cum = np.concatenate([[0.0], np.cumsum(self.lengths)])
        self.s = 0.0

    def point(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        total = self.cum[-1]
        if total <= 0:
            return self.path[-1], np.zeros(2)
        s = min(max(s, 0.0), total)
        k = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.lengths) - 1)
        t = (s - self.cum[k]) / max(self.lengths[k], 1e-12)
        tangent = (self.path[k + 1] - self.path[k]) / max(self.lengths[k], 1e-12)
        return self.path[k] + t * (self.path[k + 1] - self.path[k]), tangent


def waypoint_accel(tr: _Track, shift: np.ndarray, dt: float) -> np.ndarray:
    """The acceleration residual bα·d + (b + α)·ḋ (α = b = ``GAIN``) of the waypoint d of
    ``tr``, moved one control step ``dt`` along its path at ``SPEED`` while the formation's
    ``shift`` is within ``LEASH`` of it (it stops at the path's end)."""
    k_p, k_d = GAIN * GAIN, 2.0 * GAIN
    d, tangent = tr.point(tr.s)
    ddot = np.zeros(2)
    if tr.s < tr.cum[-1] and np.hypot(*(shift - d)) < LEASH:
        tr.s += SPEED * dt
        d, tangent = tr.point(tr.s)
        if tr.s < tr.cum[-1]:
            ddot = SPEED * tangent
    return k_p * d + k_d * ddot


def slot_residuals(
    accel: np.ndarray, active: np.ndarray, inv_mass: np.ndarray | None = None
) -> np.ndarray:
    """Actions (num_envs, 2 · slots): each environment's acceleration residual (num_envs × 2,
    m/s²) on every active co-leader slot, times the slot's 1/m (``inv_mass``, num_envs ×
    slots; unit masses without it), scaled by ``RESIDUAL_SCALE`` and clipped."""
    n, n_slots = active.shape
    res = np.repeat((accel / RESIDUAL_SCALE)[:, None, :], n_slots, axis=1) * active[..., None]
    if inv_mass is not None:
        res = res * inv_mass[..., None]
    return np.clip(res, -1.0, 1.0).astype(np.float32).reshape(n, 2 * n_slots)


def slot_inverse_masses(scenario: Any) -> np.ndarray:
    """1/m of each co-leader of ``scenario``, in its co-leader order (the observation's and the
    action's slot order)."""
    mass = scenario.to_dict()["formation"].get("mass", 1.0)
    m = np.broadcast_to(np.asarray(mass, dtype=np.float64), (int(scenario.n),))
    return 1.0 / m[np.asarray(scenario.coleaders, dtype=int)]


class Planner(Controller):
    """The planner as a controller (accel mode, ``ENV_KWARGS``): one plan per environment
    row, made at the first step after :meth:`reset` from the row's scenario and the
    formation's shift, then tracked."""

    needs_scenarios = True

    def __init__(self, name: str = "planner", dt: float | None = None, **kwargs: Any) -> None:
        # the planner's law over the run's gains (``env_kwargs``: the preset's tuned ones)
        super().__init__(name, {**kwargs.pop("env_kwargs", {}), **ENV_KWARGS}, **kwargs)
        self.policy = self._residual
        if dt is not None:  # the control step its waypoint moves by (else the env default)
            self.dt = float(dt)
        self.tracks: dict[int, _Track] = {}
        self.fields: dict[int, dict[str, np.ndarray]] = {}
        self.inv_mass: dict[int, np.ndarray] = {}

    def reset(self, rows: Sequence[int] | None = None, scenarios: Sequence[Any] | None = None):
        if scenarios is None:
            raise ValueError(
                f"controller {self.name}: reset() needs the episodes' scenarios (the planner "
                "reads the field from them)"
            )
        rows = range(len(scenarios)) if rows is None else rows
        for i, scn in zip(rows, scenarios, strict=True):
            self.fields[int(i)] = read_field(scn)
            self.inv_mass[int(i)] = slot_inverse_masses(scn)
            self.tracks.pop(int(i), None)

    def _residual(self, obs: np.ndarray) -> np.ndarray:
        k = int(self.env_kwargs.get("k_obstacles", K_OBSTACLES))
        blocks = slots(np.asarray(obs, dtype=np.float32), k)
        n = blocks.shape[0]
        active = blocks[:, :, _ACTIVE] > 0.5
        out = np.zeros((n, 2), dtype=np.float64)
        for i in range(n):
            act = blocks[i][active[i]]
            tr = self.tracks.get(i)
            shift = formation_shift(act)
            if tr is None:
                if i not in self.fields:
                    raise ValueError(
                        f"controller {self.name}: no scenario for environment row {i}; call "
                        "reset(scenarios=...) at the start of its episode"
                    )
                tr = _Track(plan({**self.fields[i], "shift": shift}))
                self.tracks[i] = tr
            out[i] = waypoint_accel(tr, shift, self.dt)
        inv_mass = np.ones(active.shape)
        for i in range(n):
            m = self.inv_mass.get(i)
            if m is not None:
                inv_mass[i, : len(m)] = m[: active.shape[1]]
        return slot_residuals(out, active, inv_mass)
