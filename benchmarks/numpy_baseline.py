"""A plain numpy, batched, explicit implementation of the FVSA closed loop.

This is what a user would write without the engine: B scenarios stepped together as
(B, n) arrays per axis, the same equations as ``fvsa-model.md`` (and as
``fvsa_env.testing.reference``, whose conventions it reuses; the scenario dicts are parsed with
:class:`fvsa_env.testing.reference.ReferenceModel`, the hot loop below is written independently):

* u_f: link tensions T = K((p_σ(k) − p_σ(k−1)) − L) + C(v_σ(k) − v_σ(k−1)) in chain order
  (fancy indexing / ``np.take_along_axis``), −T on σ(k), +T on σ(k−1);
* u_a = −(b+α) q̇ − bα e on co-leaders;
* u_r = ν R^⊥ on the agents that avoid, ν = g Σ_k s_k / max(|‖q − O_k‖ − r_k|, d_min)
  with the sides s fixed at t = 0 (obstacle lists padded with s = 0 entries);
* an optional residual Δν per agent, held over the control step.

Integration is explicit: semi-implicit (symplectic) Euler, ``v += h a(q, v); q += h v``
(one force evaluation per substep), or Heun's RK2 (two). Both are stable on the negative
real axis only for h·|λ| ≤ 2, and the stiff chain (K = 5500, C = 12000) has a fast mode
near −4C/m = −48000 s⁻¹: h ≈ 4e-5 s, about 1200 substeps per 0.05 s control step.
:func:`linear_stability_substeps` gives the smallest stable N (h = dt/N) of the linear
part from the amplification matrix; :func:`empirical_stability_substeps` finds it by
running episodes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fvsa_env.testing.reference import ReferenceModel

__all__ = [
    "NumpyBatch",
    "empirical_stability_substeps",
    "linear_stability_substeps",
    "SCHEMES",
]

SCHEMES = ("symplectic", "heun")

#: a state is "diverged" when a speed exceeds this (m/s; physical speeds are a few m/s)
DIVERGED_SPEED = 1e3


class NumpyBatch:
    """B scenarios (all with the same n), stepped together with an explicit scheme.

    Parameters
    ----------
    scenarios:
        Canonical scenario dicts (``Scenario.to_dict()``), all with the same number of agents.
    substeps:
        N: explicit substeps per control step, h = dt / N.
    dt:
        Control step (s); default: the first scenario's ``sim.dt``.
    scheme:
        ``"symplectic"`` (semi-implicit Euler) or ``"heun"`` (RK2).
    """

    def __init__(
        self,
        scenarios: Sequence[dict],
        substeps: int,
        dt: float | None = None,
        scheme: str = "symplectic",
    ) -> None:
        if scheme not in SCHEMES:
            raise ValueError(f"scheme: must be one of {SCHEMES}, got {scheme!r}")
        if int(substeps) < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
        models = [ReferenceModel(d) for d in scenarios]
        if not models:
            raise ValueError("scenarios: need at least one")
        n = models[0].n
        if any(m.n != n for m in models):
            raise ValueError("scenarios: every scenario of a batch must have the same n")
        self.models = models
        self.B, self.n = len(models), n
        self.scheme = scheme
        self.dt = float(scenarios[0].get("sim", {}).get("dt", 0.05) if dt is None else dt)
        self.substeps = int(substeps)
        self.h = self.dt / self.substeps
        B = self.B

        def stack(f):
            return np.stack([np.asarray(f(m), dtype=float) for m in models])

        col = np.ones((B, 1))
        self.inv_m = 1.0 / stack(lambda m: m.mass)
        self.gx, self.gy = stack(lambda m: m.goals[:, 0]), stack(lambda m: m.goals[:, 1])
        self.alpha = stack(lambda m: [m.alpha]) * col
        lead = stack(lambda m: m.is_coleader.astype(float))
        # u_a as coefficients: −(b+α) v − bα (q − C), zero off the co-leaders
        self.damp = lead * stack(lambda m: [m.b + m.alpha])
        self.spring = lead * stack(lambda m: [m.b * m.alpha])

        # chains: per axis, order σ (B, n), its inverse, and K, C, L (B, n−1) in chain order
        self.chains = []
        for a in (0, 1):
            order = stack(lambda m, a=a: m.orders[a]).astype(np.intp)
            inv = np.argsort(order, axis=1)
            K = stack(lambda m, a=a: m.links[a][0])
            C = stack(lambda m, a=a: m.links[a][1])
            L = stack(lambda m, a=a: m.links[a][2])
            shared = bool((order == order[0]).all())
            self.chains.append((order, inv, K, C, L, shared))

        # avoiders: same count in every scenario → index arrays, else every agent (s = 0)
        counts = {int(m.avoids.sum()) for m in models}
        if len(counts) == 1:
            idx = np.stack([np.flatnonzero(m.avoids) for m in models]).astype(np.intp)
        else:
            idx = np.tile(np.arange(n, dtype=np.intp), (B, 1))
        self.av = idx  # (B, na)
        self.av_shared = bool((idx == idx[0]).all())
        self.av_flat = (np.arange(B)[:, None] * n + idx).ravel()
        na = idx.shape[1]
        m_max = max((len(m.obs_radii) for m in models), default=0)
        self.n_obstacles = m_max
        self.has_nu = na > 0 and m_max > 0
        ox = np.full((B, 1, max(m_max, 1)), 1e6)
        oy = np.full((B, 1, max(m_max, 1)), 1e6)
        rr = np.zeros((B, 1, max(m_max, 1)))
        sides = np.zeros((B, na, max(m_max, 1)))
        nu_scale = np.zeros((B, na))
        dmin = np.ones((B, 1, 1))
        for bi, m in enumerate(models):
            k = len(m.obs_radii)
            ox[bi, 0, :k] = m.obs_centers[:, 0]
            oy[bi, 0, :k] = m.obs_centers[:, 1]
            rr[bi, 0, :k] = m.obs_radii
            # s = 0 for padded obstacles and for agents that do not avoid
            sides[bi, :, :k] = m.sides[idx[bi]] * m.avoids[idx[bi], None]
            nu_scale[bi] = m.nu_gain / m.mass[idx[bi]]
            dmin[bi] = m.nu_d_min
        self.ox, self.oy, self.rr, self.sides, self.dmin = ox, oy, rr, sides, dmin
        self.nu_scale = nu_scale
        self.alpha_av = self.alpha  # (B, 1) broadcasts over the avoiders
        self.gx_av = np.take_along_axis(self.gx, idx, 1)
        self.gy_av = np.take_along_axis(self.gy, idx, 1)
        self.inv_m_av = np.take_along_axis(self.inv_m, idx, 1)
        self.reset()

    # ---------------------------------------------------------------- state

    def reset(self) -> None:
        """Back to every scenario's initial state (t = 0)."""
        self.x = np.stack([m.q0[:, 0] for m in self.models]).astype(float)
        self.y = np.stack([m.q0[:, 1] for m in self.models]).astype(float)
        self.vx = np.stack([m.v0[:, 0] for m in self.models]).astype(float)
        self.vy = np.stack([m.v0[:, 1] for m in self.models]).astype(float)
        self.t = 0.0
        self.dnu = np.zeros(self.av.shape)
        self._dnu_active = False

    @property
    def positions(self) -> np.ndarray:
        """(B, n, 2) positions now."""
        return np.stack([self.x, self.y], axis=2)

    def diverged(self) -> bool:
        """True if the state is non-finite or a speed exceeds :data:`DIVERGED_SPEED`."""
        s = np.maximum(np.abs(self.vx).max(), np.abs(self.vy).max())
        return not bool(np.isfinite(s) and s < DIVERGED_SPEED)

    # ---------------------------------------------------------------- physics

    def _chain_force(self, a: int, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        order, inv, K, C, L, shared = self.chains[a]
        if shared:  # one chain order for the whole batch: plain fancy indexing
            o = order[0]
            ps, vs = p[:, o], v[:, o]
        else:
            ps, vs = np.take_along_axis(p, order, 1), np.take_along_axis(v, order, 1)
        t = K * (np.diff(ps, axis=1) - L) + C * np.diff(vs, axis=1)  # (B, n−1)
        fs = np.empty_like(ps)
        fs[:, 0] = t[:, 0]
        fs[:, -1] = -t[:, -1]
        fs[:, 1:-1] = t[:, 1:] - t[:, :-1]
        if shared:
            return fs[:, inv[0]]
        return np.take_along_axis(fs, inv, 1)

    def accel(
        self, x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations (B, n) per axis of the closed loop at (q, v)."""
        fx = self._chain_force(0, x, vx) - self.damp * vx - self.spring * (x - self.gx)
        fy = self._chain_force(1, y, vy) - self.damp * vy - self.spring * (y - self.gy)
        ax = fx * self.inv_m
        ay = fy * self.inv_m
        if self.has_nu:
            if self.av_shared:
                i = self.av[0]
                xa, ya, vxa, vya = x[:, i], y[:, i], vx[:, i], vy[:, i]
            else:
                xa, ya = np.take_along_axis(x, self.av, 1), np.take_along_axis(y, self.av, 1)
                vxa = np.take_along_axis(vx, self.av, 1)
                vya = np.take_along_axis(vy, self.av, 1)
            dx = xa[:, :, None] - self.ox  # (B, na, m)
            dy = ya[:, :, None] - self.oy
            d = np.maximum(np.abs(np.sqrt(dx * dx + dy * dy) - self.rr), self.dmin)
            nu = self.nu_scale * (self.sides / d).sum(axis=2)  # ν/m, (B, na)
            if self._dnu_active:
                nu = nu + self.dnu * self.inv_m_av
            rx = vxa + self.alpha_av * (xa - self.gx_av)
            ry = vya + self.alpha_av * (ya - self.gy_av)
            if self.av_shared:
                ax[:, i] -= nu * ry  # R^⊥ = (−R_y, R_x)
                ay[:, i] += nu * rx
            else:
                ax.reshape(-1)[self.av_flat] -= (nu * ry).ravel()
                ay.reshape(-1)[self.av_flat] += (nu * rx).ravel()
        return ax, ay

    def substep(self) -> None:
        """One explicit substep of length h."""
        h = self.h
        if self.scheme == "symplectic":
            ax, ay = self.accel(self.x, self.y, self.vx, self.vy)
            self.vx += h * ax
            self.vy += h * ay
            self.x += h * self.vx
            self.y += h * self.vy
        else:  # Heun
            ax, ay = self.accel(self.x, self.y, self.vx, self.vy)
            x1, y1 = self.x + h * self.vx, self.y + h * self.vy
            vx1, vy1 = self.vx + h * ax, self.vy + h * ay
            bx, by = self.accel(x1, y1, vx1, vy1)
            self.x += 0.5 * h * (self.vx + vx1)
            self.y += 0.5 * h * (self.vy + vy1)
            self.vx += 0.5 * h * (ax + bx)
            self.vy += 0.5 * h * (ay + by)

    def step(self, dnu: np.ndarray | None = None) -> None:
        """One control step (N substeps), with Δν (B, n) held over it (None: zero)."""
        if dnu is None:
            self.dnu[...] = 0.0
            self._dnu_active = False
        else:
            dnu = np.broadcast_to(np.asarray(dnu, dtype=float), (self.B, self.n))
            self.dnu = np.take_along_axis(dnu, self.av, 1)
            self._dnu_active = bool(np.any(self.dnu))
        for _ in range(self.substeps):
            self.substep()
        self.t += self.dt

    def rollout(self, duration: float) -> tuple[np.ndarray, np.ndarray]:
        """From t = 0: (t (T+1,), positions (T+1, B, n, 2)) sampled every control step."""
        self.reset()
        steps = int(np.floor(duration / self.dt + 1e-9))
        pos = [self.positions]
        for _ in range(steps):
            self.step()
            pos.append(self.positions)
        return np.arange(steps + 1) * self.dt, np.stack(pos)


# -------------------------------------------------------------------- stability


def _linear_matrices(model: ReferenceModel, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """(M⁻¹K, M⁻¹C) of one axis: chain Laplacians plus the co-leaders' bα, (b+α)."""
    n = model.n
    o = model.orders[axis]
    K, C, _ = model.links[axis]
    lead = model.is_coleader.astype(float)
    Km = np.diag(lead * model.b * model.alpha)
    Cm = np.diag(lead * (model.b + model.alpha))
    for k in range(1, n):
        i, j = o[k - 1], o[k]
        for mat, w in ((Km, K[k - 1]), (Cm, C[k - 1])):
            mat[i, i] += w
            mat[j, j] += w
            mat[i, j] -= w
            mat[j, i] -= w
    inv_m = 1.0 / model.mass
    return inv_m[:, None] * Km, inv_m[:, None] * Cm


def amplification_radius(model: ReferenceModel, h: float, scheme: str = "symplectic") -> float:
    """Spectral radius of the scheme's one-substep map of the linear part (both axes)."""
    n = model.n
    eye = np.eye(n)
    worst = 0.0
    for a in (0, 1):
        Km, Cm = _linear_matrices(model, a)
        if scheme == "symplectic":
            # v1 = v0 − h(K x0 + C v0);  x1 = x0 + h v1     (state (x, v))
            G = np.block([[eye - h * h * Km, h * eye - h * h * Cm], [-h * Km, eye - h * Cm]])
        else:
            A = np.block([[np.zeros((n, n)), eye], [-Km, -Cm]])
            hA = h * A
            G = np.eye(2 * n) + hA + 0.5 * hA @ hA
        worst = max(worst, float(np.abs(np.linalg.eigvals(G)).max()))
    return worst


def linear_stability_substeps(
    scenarios: Sequence[dict], dt: float = 0.05, scheme: str = "symplectic"
) -> int:
    """Smallest N such that h = dt/N is linearly stable (radius ≤ 1) for every scenario.

    Starts from the explicit-Euler estimate N ≈ dt·|λ_max|/2 of the fastest eigenvalue λ_max
    of the linear part, then walks N up or down with the exact amplification matrix.
    """
    models = [ReferenceModel(d) for d in scenarios]

    def stable(N: int) -> bool:
        return all(amplification_radius(m, dt / N, scheme) <= 1.0 + 1e-12 for m in models)

    lam = 0.0
    for m in models:
        for a in (0, 1):
            Km, Cm = _linear_matrices(m, a)
            n = m.n
            A = np.block([[np.zeros((n, n)), np.eye(n)], [-Km, -Cm]])
            lam = max(lam, float(np.abs(np.linalg.eigvals(A)).max()))
    N = max(1, int(np.ceil(dt * lam / 2.0)))
    if stable(N):
        while N > 1 and stable(N - 1):
            N -= 1
        return N
    while not stable(N + 1):
        N += 1
    return N + 1


def _trial(scenarios: Sequence[dict], N: int, horizon: float, scheme: str) -> float | None:
    """Run the batch at h = dt/N for ``horizon`` s; the time it diverged, or None."""
    nb = NumpyBatch(scenarios, N, scheme=scheme)
    steps = int(round(horizon / nb.dt))
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps):
            nb.step()
            if nb.diverged():
                return (k + 1) * nb.dt
    return None


def empirical_stability_substeps(
    scenarios: Sequence[dict],
    horizon: float = 20.0,
    scheme: str = "symplectic",
    start: int | None = None,
    max_trials: int = 8,
    linear: int | None = None,
) -> dict:
    """The smallest N (largest h = dt/N) whose runs of ``horizon`` s stay bounded.

    Starts at ``start`` (default: ``linear``, the bound of :func:`linear_stability_substeps`,
    computed if not given), walks down in growing
    steps until a run diverges, then bisects. Returns a dict with ``substeps`` (the answer),
    ``linear`` (the linear bound), ``trials`` [(N, diverged_at or None)], ``horizon`` and
    ``resolved`` (False if the trial budget ran out before the boundary was bracketed).
    """
    dt = float(scenarios[0].get("sim", {}).get("dt", 0.05))
    lin = linear_stability_substeps(scenarios, dt, scheme) if linear is None else int(linear)
    N = lin if start is None else int(start)
    trials: list[tuple[int, float | None]] = []

    def run(k: int) -> bool:
        t = _trial(scenarios, k, horizon, scheme)
        trials.append((k, t))
        return t is None

    while not run(N):  # make sure the start is stable
        N = int(np.ceil(N * 1.1))
        if len(trials) >= max_trials:
            return {
                "substeps": None,
                "linear": lin,
                "trials": trials,
                "horizon": horizon,
                "resolved": False,
            }
    stable_n, unstable_n, step = N, None, 1
    while unstable_n is None and len(trials) < max_trials:
        cand = max(stable_n - step, 1)
        if run(cand):
            stable_n = cand
            step *= 4
            if cand == 1:
                break
        else:
            unstable_n = cand
    while unstable_n is not None and stable_n - unstable_n > 1 and len(trials) < max_trials:
        mid = (stable_n + unstable_n) // 2
        if run(mid):
            stable_n = mid
        else:
            unstable_n = mid
    resolved = unstable_n is not None and stable_n - unstable_n <= 1
    return {
        "substeps": stable_n,
        "linear": lin,
        "trials": trials,
        "horizon": horizon,
        "resolved": resolved,
    }
