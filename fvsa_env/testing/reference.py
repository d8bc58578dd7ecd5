"""An independent pure numpy/scipy reference of the closed-loop FVSA ODE.

This module restates the model of ``fvsa-model.md`` in matrix form and integrates it with
scipy's Radau (implicit, L-stable, order 5) at tight tolerances. Tests use it to check the
Rust engine; it therefore must never import ``fvsa_env._core``.

The model
---------
n planar agents, double integrators ``m_i q̈_i = u_i``. With the desired shape ``S`` (n × 2)
and the goal centroid ``g_c`` the desired positions are ``C_i = S_i − mean(S) + g_c``.

Formation keeping ``u_f``. On each axis a ∈ {x, y}, σ_a is the stable argsort of ``S[:, a]``
(ties by index). Link k = 1..n−1 joins ``σ(k−1)`` and ``σ(k)``. With the (n−1) × n incidence
matrix ξ (row k−1: +1 at σ(k), −1 at σ(k−1)), the rest lengths ``L = ξ S[:, a]`` (≥ 0) and the
diagonal link matrices K = diag(K_k), Cd = diag(C_k), the tensions are
``T = K(ξ p − L) + Cd ξ v`` and the force on the agents is ``−ξᵀ T``::

    u_f,a = −(B v + D p + E),   D = ξᵀ K ξ,   B = ξᵀ Cd ξ,   E = −ξᵀ K L

(weighted path-graph Laplacians, tridiagonal in the order σ_a). Since 1ᵀ ξᵀ = 0 the internal
forces sum to zero on each axis.

Co-leader law, for a co-leader j with ``e_j = q_j − C_j`` and ``R_j = q̇_j + α e_j``::

    u_a,j = −(b + α) q̇_j − b α e_j
    u_r,j = ν_j R_j^⊥,              v^⊥ = (−v_y, v_x)
    ν_j   = g Σ_k s_jk / max(d_jk, d_min),   d_jk = | ‖q_j − O_k‖ − r_k |
    s_jk  = sign((O_k − C_j) × (q_j(0) − C_j)),   a × b = a_x b_y − a_y b_x,   sign(0) = +1

Who gets ``u_r`` is ``controller.avoid``: ``"coleaders"`` (the co-leaders), ``"all"`` (every
agent, each with its own ``C_i``; interior agents still get no ``u_a``) or ``"none"``.
Everyone gets ``u_f``.

State layout
------------
``y = [X (n), Y (n), VX (n), VY (n)]``: all x positions, all y positions, all x velocities,
all y velocities, in agent order. The closed loop is ``ẏ = A y + c + N(y)`` with the linear
part (springs, dampers, attract law) in ``A, c`` and the regulate term ``N`` (ν R^⊥ / m) apart.
The Jacobian is analytic: ``A`` plus the 2 × 4 per-agent blocks of ``∂N/∂y``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial import ConvexHull, QhullError

__all__ = [
    "ReferenceModel",
    "chain_order",
    "controls",
    "hull_coleaders",
    "reference_rollout",
    "reference_trajectory",
    "sample_times",
]

# ---------------------------------------------------------------------------- formation


def chain_order(shape: np.ndarray, axis: int) -> np.ndarray:
    """σ_a: agents sorted by their desired coordinate on ``axis`` (stable, ties by index)."""
    return np.argsort(shape[:, axis], kind="stable")


def incidence(order: np.ndarray) -> np.ndarray:
    """ξ, (n−1) × n: row k−1 is +1 at σ(k) and −1 at σ(k−1), so (ξ p)_k = p_σ(k) − p_σ(k−1)."""
    n = len(order)
    xi = np.zeros((n - 1, n))
    for k in range(1, n):
        xi[k - 1, order[k]] = 1.0
        xi[k - 1, order[k - 1]] = -1.0
    return xi


def _per_link(value: Any, axis: int, n: int, what: str) -> np.ndarray:
    """Link values K_k or C_k of one axis in chain order: a scalar, or {"x": [...], "y": [...]}."""
    if isinstance(value, dict):
        v = np.asarray(value["x" if axis == 0 else "y"], dtype=float)
        if v.shape != (n - 1,):
            raise ValueError(f"formation.{what}: expected {n - 1} values per axis, got {v.shape}")
        return v
    return np.full(n - 1, float(value))


def hull_coleaders(shape: Sequence[Sequence[float]] | np.ndarray, tol: float = 1e-9) -> list[int]:
    """Indices (sorted) of the agents on the boundary of the convex hull of ``shape``.

    Hull vertices and points lying on hull edges both count. With n ≤ 3, or all points
    collinear, every agent is a co-leader. ``tol`` is relative to the size of the shape.
    """
    pts = np.asarray(shape, dtype=float)
    n = len(pts)
    if n <= 3:
        return list(range(n))
    scale = max(float(np.max(np.abs(pts))), 1e-300)
    centred = pts - pts.mean(axis=0)
    # collinear: the centred cloud has rank ≤ 1
    if np.linalg.svd(centred, compute_uv=False)[-1] <= tol * scale:
        return list(range(n))
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return list(range(n))
    on = np.zeros(n, dtype=bool)
    on[hull.vertices] = True
    for ia, ib in hull.simplices:  # in 2-D each simplex is one hull edge
        a, b = pts[ia], pts[ib]
        ab = b - a
        length = float(np.hypot(*ab))
        ap = pts - a
        # distance of every point to the line (a, b), and its projection on the segment
        dist = np.abs(ab[0] * ap[:, 1] - ab[1] * ap[:, 0]) / length
        proj = ap @ ab / length
        on |= (dist <= tol * scale) & (proj >= -tol * scale) & (proj <= length + tol * scale)
    return [int(i) for i in np.flatnonzero(on)]


def sample_times(duration: float, dt: float) -> np.ndarray:
    """t_k = k·dt for k = 0..floor(duration/dt + 1e-9), as the engine samples."""
    steps = int(np.floor(duration / dt + 1e-9))
    return np.arange(steps + 1) * dt


# ---------------------------------------------------------------------------- model


class ReferenceModel:
    """The closed-loop FVSA right-hand side of one scenario, with its analytic Jacobian.

    Parameters
    ----------
    scenario:
        A canonical scenario dict, every key present: ``Scenario.to_dict()`` (the engine owns
        the defaults; this model takes them as given).
    coleaders:
        Co-leader indices. ``None`` resolves the scenario's ``formation.coleaders``
        (``"hull"`` via :func:`hull_coleaders`, or the list it gives).

    Attributes (all agent-indexed)
    ------------------------------
    n, mass (n,), goals C (n, 2), q0, v0 (n, 2), coleaders (sorted list),
    is_coleader, avoids (n,) bools, sides s (n, n_obstacles), obstacle centres (m, 2),
    radii (m,), orders σ_x σ_y, links per axis (K, C, L), A (4n × 4n), c (4n,).
    """

    def __init__(self, scenario: dict, coleaders: Sequence[int] | None = None):
        f = scenario["formation"]
        shape = np.asarray(f["shape"], dtype=float)
        if shape.ndim != 2 or shape.shape[1] != 2 or len(shape) < 2:
            raise ValueError(f"formation.shape must be n ≥ 2 rows of [x, y], got {shape.shape}")
        n = len(shape)
        for i in range(n):
            for j in range(i):
                if np.array_equal(shape[i], shape[j]):
                    raise ValueError(f"formation.shape: agents {j} and {i} share a desired point")
        self.n = n
        self.shape = shape
        self.mass = np.broadcast_to(np.asarray(f["mass"], dtype=float), (n,)).copy()

        # desired positions C_i = S_i − mean(S) + goal
        goal = np.asarray(scenario["goal"]["center"], dtype=float)
        rel = shape - shape.mean(axis=0)
        self.goals = rel + goal

        # initial state
        start = scenario["start"]
        if "positions" in start:
            self.q0 = np.asarray(start["positions"], dtype=float).reshape(n, 2)
        else:
            self.q0 = rel + np.asarray(start["center"], dtype=float)
        vel = start.get("velocities")
        self.v0 = np.zeros((n, 2)) if vel is None else np.asarray(vel, dtype=float).reshape(n, 2)

        # controller
        ctl = scenario["controller"]
        self.alpha = float(ctl["alpha"])
        self.b = float(ctl["b"])
        self.nu_gain = float(ctl["nu_gain"])
        self.nu_d_min = float(ctl["nu_d_min"])
        avoid = ctl["avoid"]

        if coleaders is None:
            choice = f["coleaders"]
            coleaders = hull_coleaders(shape) if choice == "hull" else choice
        self.coleaders = sorted(int(j) for j in coleaders)
        self.is_coleader = np.zeros(n, dtype=bool)
        self.is_coleader[self.coleaders] = True
        if avoid == "coleaders":
            self.avoids = self.is_coleader.copy()
        elif avoid == "all":
            self.avoids = np.ones(n, dtype=bool)
        elif avoid == "none":
            self.avoids = np.zeros(n, dtype=bool)
        else:
            raise ValueError(f"controller.avoid: unknown mode {avoid!r}")

        # obstacles and the fixed sides s_ik = sign((O_k − C_i) × (q_i(0) − C_i)), sign(0) = +1
        obs = scenario["obstacles"]
        self.obs_centers = np.asarray([o["center"] for o in obs], dtype=float).reshape(-1, 2)
        self.obs_radii = np.asarray([o["radius"] for o in obs], dtype=float).reshape(-1)
        oc = self.obs_centers[None, :, :] - self.goals[:, None, :]  # (n, m, 2)
        qc = (self.q0 - self.goals)[:, None, :]  # (n, 1, 2)
        cross = oc[..., 0] * qc[..., 1] - oc[..., 1] * qc[..., 0]
        self.sides = np.where(cross < 0.0, -1.0, 1.0)  # (n, m)
        # sensing range ρ: obstacle k enters ν_i while ‖q_i − O_k‖ − r_k ≤ ρ (+∞: always)
        self.sensing_range = float(scenario.get("sensing", {}).get("range", np.inf))
        # actuator limit: each robot's acceleration a_i = u_i/m_i saturated at ‖a_i‖ ≤ u_max
        self.u_max = float(scenario.get("actuator", {}).get("u_max", np.inf))

        # chains, and the linear part ẏ = A y + c
        self.orders = [chain_order(shape, a) for a in (0, 1)]
        self.links = []  # per axis: (K, C, L) in chain order
        A = np.zeros((4 * n, 4 * n))
        c = np.zeros(4 * n)
        inv_m = 1.0 / self.mass
        eye = np.eye(n)
        lead = self.is_coleader.astype(float)
        for a in (0, 1):
            xi = incidence(self.orders[a])
            K = _per_link(f["stiffness"], a, n, "stiffness")
            Cd = _per_link(f["damping"], a, n, "damping")
            L = xi @ shape[:, a]
            self.links.append((K, Cd, L))
            D = xi.T @ (K[:, None] * xi)  # spring Laplacian ξᵀKξ
            B = xi.T @ (Cd[:, None] * xi)  # damper Laplacian ξᵀCξ
            E = -xi.T @ (K * L)
            pos, vel_ = slice(a * n, (a + 1) * n), slice((2 + a) * n, (3 + a) * n)
            A[pos, vel_] = eye  # q̇ = v
            # m v̇ = −(B v + D p + E) + [co-leader] (−(b+α) v − bα (p − C))
            A[vel_, pos] = inv_m[:, None] * (-D - np.diag(lead * self.b * self.alpha))
            A[vel_, vel_] = inv_m[:, None] * (-B - np.diag(lead * (self.b + self.alpha)))
            c[vel_] = inv_m * (-E + lead * self.b * self.alpha * self.goals[:, a])
        self.A = A
        self.c = c
        self._nu_scale = self.nu_gain * self.avoids / self.mass  # g·[i avoids]/m_i

    # ---- state helpers

    def initial_state(self) -> np.ndarray:
        """y(0) in the layout [X, Y, VX, VY]."""
        return np.concatenate([self.q0[:, 0], self.q0[:, 1], self.v0[:, 0], self.v0[:, 1]])

    def unpack(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, v), each (n, 2), from y."""
        n = self.n
        q = np.stack([y[:n], y[n : 2 * n]], axis=1)
        v = np.stack([y[2 * n : 3 * n], y[3 * n :]], axis=1)
        return q, v

    # ---- the terms of the control law

    def formation_forces(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u_f, (n, 2), link by link: T = K((p_b − p_a) − L) + C(v_b − v_a), −T on b, +T on a."""
        u = np.zeros((self.n, 2))
        for a in (0, 1):
            o = self.orders[a]
            K, Cd, L = self.links[a]
            t = K * ((q[o[1:], a] - q[o[:-1], a]) - L) + Cd * (v[o[1:], a] - v[o[:-1], a])
            np.add.at(u[:, a], o[1:], -t)
            np.add.at(u[:, a], o[:-1], t)
        return u

    def attract_forces(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u_a, (n, 2): −(b+α) q̇ − bα e on co-leaders, 0 elsewhere."""
        e = q - self.goals
        u = -(self.b + self.alpha) * v - self.b * self.alpha * e
        return u * self.is_coleader[:, None]

    def sensed_sides(self, clearance: np.ndarray) -> np.ndarray:
        """The sides s_ik of the sensed obstacles (clearance ≤ ρ), 0 for the others; (n, m)."""
        if not np.isfinite(self.sensing_range):
            return self.sides
        return np.where(clearance <= self.sensing_range, self.sides, 0.0)

    def nu(self, q: np.ndarray) -> np.ndarray:
        """ν_i = g Σ_k [c_ik ≤ ρ] s_ik / max(d_ik, d_min) for agents that avoid, 0 for the
        others; (n,)."""
        if len(self.obs_radii) == 0 or self.nu_gain == 0.0:
            return np.zeros(self.n)
        rho = np.linalg.norm(q[:, None, :] - self.obs_centers[None, :, :], axis=2)  # (n, m)
        c = rho - self.obs_radii[None, :]
        d = np.maximum(np.abs(c), self.nu_d_min)
        return self.nu_gain * np.sum(self.sensed_sides(c) / d, axis=1) * self.avoids

    def _nu_and_grad(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ν (n,) and ∇_q ν (n, 2).

        ∂/∂q [s / d] = −s / d² · sgn(ρ − r) · (q − O)/ρ where d > d_min, and 0 where the
        floor is active (or ρ = 0, where the direction is undefined).
        """
        n = self.n
        if len(self.obs_radii) == 0 or self.nu_gain == 0.0:
            return np.zeros(n), np.zeros((n, 2))
        diff = q[:, None, :] - self.obs_centers[None, :, :]  # (n, m, 2)
        rho = np.linalg.norm(diff, axis=2)
        signed = rho - self.obs_radii[None, :]
        d_raw = np.abs(signed)
        d = np.maximum(d_raw, self.nu_d_min)
        sides = self.sensed_sides(signed)
        nu = self.nu_gain * np.sum(sides / d, axis=1) * self.avoids
        active = (d_raw > self.nu_d_min) & (rho > 0.0)
        safe_rho = np.where(rho > 0.0, rho, 1.0)
        coef = np.where(active, -sides / d**2 * np.sign(signed) / safe_rho, 0.0)  # (n, m)
        grad = self.nu_gain * np.einsum("nm,nmk->nk", coef, diff) * self.avoids[:, None]
        return nu, grad

    def regulate_forces(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u_r, (n, 2): ν R^⊥ with R = q̇ + α(q − C), v^⊥ = (−v_y, v_x)."""
        R = v + self.alpha * (q - self.goals)
        return self.nu(q)[:, None] * np.stack([-R[:, 1], R[:, 0]], axis=1)

    def controls(self, y: np.ndarray) -> np.ndarray:
        """Total control u_i = u_f + u_a + u_r, (n, 2), at state y."""
        q, v = self.unpack(np.asarray(y, dtype=float))
        return self.formation_forces(q, v) + self.attract_forces(q, v) + self.regulate_forces(q, v)

    # ---- the ODE

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """ẏ = A y + c + [0; 0; u_r,x/m; u_r,y/m].

        Written out on the flat layout (no (n, 2) reshuffling): this is the hot loop of Radau.
        """
        n = self.n
        dy = self.A @ y + self.c
        if self.avoids.any() and len(self.obs_radii) and self.nu_gain != 0.0:
            x, yy, vx, vy = y[:n], y[n : 2 * n], y[2 * n : 3 * n], y[3 * n :]
            ox, oy = self.obs_centers[:, 0], self.obs_centers[:, 1]
            rho = np.hypot(x[:, None] - ox[None, :], yy[:, None] - oy[None, :])  # (n, m)
            c = rho - self.obs_radii[None, :]
            d = np.maximum(np.abs(c), self.nu_d_min)
            # ν_i / m_i (0 if no avoid)
            nu_m = self._nu_scale * np.sum(self.sensed_sides(c) / d, axis=1)
            rx = vx + self.alpha * (x - self.goals[:, 0])
            ry = vy + self.alpha * (yy - self.goals[:, 1])
            dy[2 * n : 3 * n] -= nu_m * ry  # R^⊥ = (−R_y, R_x)
            dy[3 * n :] += nu_m * rx
        if np.isfinite(self.u_max):
            ax, ay = dy[2 * n : 3 * n], dy[3 * n :]
            norm = np.hypot(ax, ay)
            scale = np.where(norm > self.u_max, self.u_max / np.where(norm > 0, norm, 1.0), 1.0)
            dy[2 * n : 3 * n] = ax * scale
            dy[3 * n :] = ay * scale
        return dy

    def saturated(self, y: np.ndarray) -> np.ndarray:
        """Per robot: its unsaturated acceleration exceeds u_max at state y; (n,)."""
        if not np.isfinite(self.u_max):
            return np.zeros(self.n, dtype=bool)
        acc = self.controls(y) / self.mass[:, None]
        return np.linalg.norm(acc, axis=1) > self.u_max

    @property
    def jacobian(self):
        """The analytic Jacobian for the solver, or None (finite differences) when the
        actuator limit makes the right-hand side nonsmooth."""
        return self.jac if not np.isfinite(self.u_max) else None

    def rhs_direct(self, t: float, y: np.ndarray) -> np.ndarray:
        """The same ẏ, from the link-by-link forces (a check of the matrix form)."""
        q, v = self.unpack(np.asarray(y, dtype=float))
        acc = self.controls(y) / self.mass[:, None]
        if np.isfinite(self.u_max):
            norm = np.linalg.norm(acc, axis=1, keepdims=True)
            acc = acc * np.minimum(1.0, self.u_max / np.maximum(norm, 1e-300))
        return np.concatenate([v[:, 0], v[:, 1], acc[:, 0], acc[:, 1]])

    def jac(self, t: float, y: np.ndarray) -> np.ndarray:
        """∂ẏ/∂y: A plus, per avoiding agent i, the blocks of u_r/m_i.

        With J the 90° rotation (R^⊥ = J R) and R = v + α(q − C)::

            ∂u_r/∂q = R^⊥ (∇ν)ᵀ + α ν J,     ∂u_r/∂v = ν J
        """
        n = self.n
        Jm = self.A.copy()
        if not (self.avoids.any() and len(self.obs_radii) and self.nu_gain != 0.0):
            return Jm
        q, v = self.unpack(y)
        nu, grad = self._nu_and_grad(q)
        R = v + self.alpha * (q - self.goals)
        Rp = np.stack([-R[:, 1], R[:, 0]], axis=1)
        rot = np.array([[0.0, -1.0], [1.0, 0.0]])
        for i in np.flatnonzero(self.avoids):
            rows = [2 * n + i, 3 * n + i]
            cq = [i, n + i]
            cv = [2 * n + i, 3 * n + i]
            dq = np.outer(Rp[i], grad[i]) + self.alpha * nu[i] * rot
            dv = nu[i] * rot
            Jm[np.ix_(rows, cq)] += dq / self.mass[i]
            Jm[np.ix_(rows, cv)] += dv / self.mass[i]
        return Jm


def controls(model: ReferenceModel, y: np.ndarray) -> np.ndarray:
    """Total control u_i (n, 2) of ``model`` at state ``y`` (layout [X, Y, VX, VY])."""
    return model.controls(y)


# ---------------------------------------------------------------------------- solving


def reference_trajectory(
    scenario: dict,
    coleaders: Sequence[int] | None = None,
    duration: float | None = None,
    dt: float | None = None,
    rtol: float = 1e-9,
    atol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, ReferenceModel]:
    """Solve the closed loop with Radau; return (t, positions, velocities, model).

    t = k·dt, k = 0..floor(duration/dt + 1e-9); positions, velocities: (T+1, n, 2).
    ``duration`` and ``dt`` default to the scenario's ``sim`` values.
    """
    model = ReferenceModel(scenario, coleaders)
    sim = scenario["sim"]
    duration = float(sim["duration"] if duration is None else duration)
    dt = float(sim["dt"] if dt is None else dt)
    t = sample_times(duration, dt)
    y0 = model.initial_state()
    if len(t) == 1:
        ys = y0[:, None]
    else:
        sol = solve_ivp(
            model.rhs,
            (0.0, float(t[-1])),
            y0,
            method="Radau",
            t_eval=t,
            jac=model.jacobian,
            rtol=rtol,
            atol=atol,
        )
        if not sol.success:
            raise RuntimeError(f"Radau failed: {sol.message}")
        ys = sol.y
    n = model.n
    pos = np.stack([ys[:n].T, ys[n : 2 * n].T], axis=2)
    vel = np.stack([ys[2 * n : 3 * n].T, ys[3 * n :].T], axis=2)
    return t, pos, vel, model


def reference_rollout(
    scenario: dict,
    coleaders: Sequence[int] | None = None,
    duration: float | None = None,
    dt: float | None = None,
    rtol: float = 1e-9,
    atol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """(t, positions): the Radau solution sampled at t = k·dt, positions (T+1, n, 2)."""
    t, pos, _, _ = reference_trajectory(scenario, coleaders, duration, dt, rtol, atol)
    return t, pos


# ---------------------------------------------------------------------------- accuracy

#: A trajectory is judged up to the first time the reference comes this close to an
#: obstacle boundary (m): closer than that the pass is a contact, not a clearance.
CONTACT_MARGIN = 0.005
#: Resolution (s) at which the reference and the engine's dense output are compared.
JUDGE_STEP = 1e-3


def obstacle_clearance(model: ReferenceModel, positions: np.ndarray) -> np.ndarray:
    """The smallest obstacle clearance ‖q_i − O_k‖ − r_k of any agent at each time of
    ``positions`` (T, n, 2), in m (negative inside an obstacle)."""
    d = positions[:, :, None, :] - model.obs_centers[None, None]
    return (np.linalg.norm(d, axis=3) - model.obs_radii[None, None]).min(axis=(1, 2))


def dense_reference(
    scenario: dict,
    coleaders: Sequence[int] | None,
    times: np.ndarray,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    until_approach: bool = True,
) -> tuple[np.ndarray, np.ndarray, ReferenceModel]:
    """Radau positions at ``times`` (sorted, from 0), stopped at the first time an agent comes
    within :data:`CONTACT_MARGIN` of an obstacle boundary (found by root finding on the
    clearance, so between the ``times`` too). Returns (judged times, positions
    (len, n, 2), model): the times up to (excluding) that first approach. With
    ``until_approach=False`` the solve goes on to the last time, through every contact."""
    model = ReferenceModel(scenario, coleaders)
    events = None
    if len(model.obs_radii) and until_approach:

        def approach(_t: float, y: np.ndarray) -> float:
            q, _ = model.unpack(y)
            d = np.linalg.norm(q[:, None, :] - model.obs_centers[None, :, :], axis=2)
            return float((d - model.obs_radii[None, :]).min() - CONTACT_MARGIN)

        approach.terminal = True  # type: ignore[attr-defined]
        approach.direction = -1  # type: ignore[attr-defined]
        events = [approach]
    sol = solve_ivp(
        model.rhs,
        (0.0, float(times[-1])),
        model.initial_state(),
        method="Radau",
        t_eval=times,
        jac=model.jacobian,
        rtol=rtol,
        atol=atol,
        events=events,
    )
    if sol.status == -1:
        raise RuntimeError(f"Radau failed: {sol.message}")
    n = model.n
    pos = np.stack([sol.y[:n].T, sol.y[n : 2 * n].T], axis=2)
    return sol.t, pos, model
