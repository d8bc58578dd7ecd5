//! The closed-loop system and its integrator.
//!
//! For every agent i (double integrator, eq. 1-2): m_i q̈_i = u_i with
//!
//! ```text
//! u_i = u_f,i                                  (chain spring-dampers, both axes)
//!     + [i co-leader] u_a,i                    (−(b+α) q̇_i − bα e_i)
//!     + [i avoids]    ν_i R_i^⊥                (ν = g Σ s/d, fixed sides)
//!     + [i co-leader] (Δν_i R_i^⊥ + m_i a_i)   (learned residual, zero-order hold)
//! ```
//!
//! Split: the linear part f (springs, dampers, attract law) is stiff (fast mode ≈ −4C/m ≈
//! −48000 s⁻¹ at the paper's K = 5500, C = 12000) and is treated implicitly; the rotation
//! term g = (ν + Δν) R^⊥ / m + a is treated explicitly. The scheme is the IMEX Runge–Kutta
//! ARS(2,2,2) of Ascher, Ruuth & Spiteri (1997): L-stable, stiffly accurate, second order;
//! γ = 1 − 1/√2, δ = 1 − 1/(2γ). Each implicit stage is one tridiagonal solve per axis,
//! in chain order, of
//!
//! ```text
//! (M + γh C_a + γ²h² K_a) V = M v* + γh F_a(x*, 0)
//! ```
//!
//! where C_a, K_a are the damping and stiffness Laplacians of the chain plus the co-leaders'
//! diagonal (b+α) and bα. Cost O(n) per substep, no allocation.
//!
//! Substeps: each substep is h = min(Δt/⌈Δt/h_max⌉, θ/ω, remaining), with ω = max_i |ν_i +
//! Δν_i|/m_i evaluated at the start of the substep and θ = `sim.rotation_step` (default
//! [`crate::scenario::DEFAULT_ROTATION_STEP`]): the explicit rotation of R_i by the ν term is
//! resolved to θ radians per substep; the stiff implicit part never needs to be resolved.
//! An agent inside an obstacle, or within 2 cm of a boundary, is
//! only kept stable ([`CONTACT_ROTATION_STEP`]): there ν ≈ g/d_min and accuracy has no meaning.

use crate::control;
use crate::error::{Error, Result};
use crate::formation::{self, Chain};
use crate::scenario::{AvoidMode, Obstacle, Scenario};

/// γ of ARS(2,2,2).
pub const GAMMA: f64 = 1.0 - std::f64::consts::FRAC_1_SQRT_2;
/// δ of ARS(2,2,2).
pub const DELTA: f64 = 1.0 - 1.0 / (2.0 * GAMMA);
/// An agent may move (MOTION_PER_ROTATION · θ) × its distance to the nearest boundary per
/// substep (ν changes as 1/d, so this bounds its relative change).
pub const MOTION_PER_ROTATION: f64 = 10.0;
/// θ used for an agent in (or about to be in) contact with an obstacle: stability only.
pub const CONTACT_ROTATION_STEP: f64 = 0.5;
/// Upper limit on substeps per control step (reached only when an agent grazes an obstacle
/// with a very large gain).
pub const MAX_SUBSTEPS: usize = 1 << 16;

/// The closed-loop model of one scenario, with everything precomputed.
#[derive(Debug, Clone)]
pub struct Model {
    /// n agents.
    pub n: usize,
    /// m_i.
    pub mass: Vec<f64>,
    /// 1/m_i.
    pub inv_mass: Vec<f64>,
    /// The X and Y chains.
    pub chains: [Chain; 2],
    /// Goals C_i per axis.
    pub goal: [Vec<f64>; 2],
    /// Desired shape minus its mean, per axis.
    pub rel_shape: [Vec<f64>; 2],
    /// Sorted co-leader indices.
    pub coleaders: Vec<usize>,
    /// Per agent: is a co-leader.
    pub is_coleader: Vec<bool>,
    /// Per agent: gets the analytic u_r.
    pub avoids: Vec<bool>,
    /// Agents for which the explicit term is evaluated (avoiders ∪ co-leaders).
    pub explicit: Vec<usize>,
    /// α.
    pub alpha: f64,
    /// b.
    pub b: f64,
    /// g.
    pub nu_gain: f64,
    /// d_min.
    pub nu_d_min: f64,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// s_ik, n × n_obs row-major (fixed at t0).
    pub sides: Vec<f64>,
    /// (b+α) on co-leaders, 0 elsewhere.
    damp_diag: Vec<f64>,
    /// bα on co-leaders, 0 elsewhere.
    spring_diag: Vec<f64>,
    /// Largest substep h_max.
    pub max_substep: f64,
    /// θ: the largest rotation of R (rad) by the explicit term in one substep.
    pub rotation_step: f64,
}

/// Positions and velocities, structure of arrays: `x[a][i]`, `v[a][i]` for axis a.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Positions per axis.
    pub x: [Vec<f64>; 2],
    /// Velocities per axis.
    pub v: [Vec<f64>; 2],
    /// Time (s).
    pub t: f64,
}

impl State {
    /// Agent i's position.
    #[inline]
    pub fn pos(&self, i: usize) -> [f64; 2] {
        [self.x[0][i], self.x[1][i]]
    }
    /// Agent i's velocity.
    #[inline]
    pub fn vel(&self, i: usize) -> [f64; 2] {
        [self.v[0][i], self.v[1][i]]
    }
    /// True if every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.x
            .iter()
            .chain(self.v.iter())
            .all(|a| a.iter().all(|z| z.is_finite()))
    }
}

/// A residual held over one control step: Δν_i (added to ν_i) and an acceleration a_i.
/// Only co-leaders' entries are used.
#[derive(Debug, Clone, PartialEq)]
pub struct Residual {
    /// Δν per agent (1/s... same units as ν).
    pub dnu: Vec<f64>,
    /// Acceleration residual per axis per agent (m/s²).
    pub accel: [Vec<f64>; 2],
}

impl Residual {
    /// The zero residual (the analytic law) for n agents.
    pub fn zeros(n: usize) -> Self {
        Residual {
            dnu: vec![0.0; n],
            accel: [vec![0.0; n], vec![0.0; n]],
        }
    }
    /// Reset to zero.
    pub fn clear(&mut self) {
        self.dnu.iter_mut().for_each(|z| *z = 0.0);
        self.accel
            .iter_mut()
            .for_each(|a| a.iter_mut().for_each(|z| *z = 0.0));
    }
}

impl Model {
    /// Build the model of a validated scenario (sides s_ik from its start positions).
    pub fn new(s: &Scenario) -> Self {
        let n = s.n();
        let mass: Vec<f64> = (0..n).map(|i| s.mass.get(i)).collect();
        let chains = [
            Chain::new(&s.shape, 0, &s.stiffness, &s.damping),
            Chain::new(&s.shape, 1, &s.stiffness, &s.damping),
        ];
        let goals = s.goals();
        let m = s.shape_mean();
        let coleaders = formation::coleaders(&s.shape, &s.coleaders);
        let mut is_coleader = vec![false; n];
        for &j in &coleaders {
            is_coleader[j] = true;
        }
        let c = &s.controller;
        let avoids: Vec<bool> = match c.avoid {
            AvoidMode::Coleaders => is_coleader.clone(),
            AvoidMode::All => vec![true; n],
            AvoidMode::None => vec![false; n],
        };
        let explicit = (0..n).filter(|&i| avoids[i] || is_coleader[i]).collect();
        let start = s.start_positions();
        let mut sides = Vec::with_capacity(n * s.obstacles.len());
        for i in 0..n {
            for o in &s.obstacles {
                sides.push(control::side(goals[i], start[i], o.center));
            }
        }
        let damp_diag = (0..n)
            .map(|i| if is_coleader[i] { c.b + c.alpha } else { 0.0 })
            .collect();
        let spring_diag = (0..n)
            .map(|i| if is_coleader[i] { c.b * c.alpha } else { 0.0 })
            .collect();
        Model {
            n,
            inv_mass: mass.iter().map(|m| 1.0 / m).collect(),
            mass,
            chains,
            goal: [
                goals.iter().map(|g| g[0]).collect(),
                goals.iter().map(|g| g[1]).collect(),
            ],
            rel_shape: [
                s.shape.iter().map(|p| p[0] - m[0]).collect(),
                s.shape.iter().map(|p| p[1] - m[1]).collect(),
            ],
            coleaders,
            is_coleader,
            avoids,
            explicit,
            alpha: c.alpha,
            b: c.b,
            nu_gain: c.nu_gain,
            nu_d_min: c.nu_d_min,
            obstacles: s.obstacles.clone(),
            sides,
            damp_diag,
            spring_diag,
            max_substep: s.sim.max_substep,
            rotation_step: s.sim.rotation_step,
        }
    }

    /// The initial state of a scenario.
    pub fn initial_state(s: &Scenario) -> State {
        let p = s.start_positions();
        let v = s.start_velocities();
        State {
            x: [
                p.iter().map(|q| q[0]).collect(),
                p.iter().map(|q| q[1]).collect(),
            ],
            v: [
                v.iter().map(|q| q[0]).collect(),
                v.iter().map(|q| q[1]).collect(),
            ],
            t: 0.0,
        }
    }

    /// Agent i's sides s_ik, one per obstacle.
    #[inline]
    pub fn sides_of(&self, i: usize) -> &[f64] {
        let k = self.obstacles.len();
        &self.sides[i * k..(i + 1) * k]
    }

    /// The analytic ν_i at position q (0 for an agent without avoidance).
    #[inline]
    pub fn nu(&self, i: usize, q: [f64; 2]) -> f64 {
        if !self.avoids[i] || self.nu_gain == 0.0 {
            return 0.0;
        }
        self.nu_gain * control::nu_unit(q, &self.obstacles, self.sides_of(i), self.nu_d_min)
    }

    /// Linear forces F_a(x, v) of axis a (u_f + u_a), agent-indexed, written into `f`.
    pub fn linear_forces(&self, a: usize, x: &[f64], v: &[f64], f: &mut [f64]) {
        for i in 0..self.n {
            f[i] = -self.damp_diag[i] * v[i] - self.spring_diag[i] * (x[i] - self.goal[a][i]);
        }
        self.chains[a].add_forces(x, v, f);
    }

    /// Formation-keeping force u_f alone on axis a.
    pub fn formation_forces(&self, a: usize, x: &[f64], v: &[f64], f: &mut [f64]) {
        f.iter_mut().for_each(|z| *z = 0.0);
        self.chains[a].add_forces(x, v, f);
    }

    /// Explicit accelerations g(x, v) = ((ν + Δν) R^⊥)/m + a_res on both axes.
    pub fn explicit_accel(
        &self,
        x: &[Vec<f64>; 2],
        v: &[Vec<f64>; 2],
        r: &Residual,
        out: &mut [Vec<f64>; 2],
    ) {
        for &i in &self.explicit {
            let q = [x[0][i], x[1][i]];
            let (gx, gy) = self.explicit_of(i, q, [v[0][i], v[1][i]], self.nu(i, q), r);
            out[0][i] = gx;
            out[1][i] = gy;
        }
    }

    /// Agent i's explicit acceleration ((ν + Δν) R^⊥)/m + a_res, given its analytic ν.
    #[inline(always)]
    fn explicit_of(&self, i: usize, q: [f64; 2], v: [f64; 2], nu: f64, r: &Residual) -> (f64, f64) {
        let (mut nu, mut ax, mut ay) = (nu, 0.0, 0.0);
        if self.is_coleader[i] {
            nu += r.dnu[i];
            ax = r.accel[0][i];
            ay = r.accel[1][i];
        }
        let rx = v[0] + self.alpha * (q[0] - self.goal[0][i]);
        let ry = v[1] + self.alpha * (q[1] - self.goal[1][i]);
        (
            -nu * ry * self.inv_mass[i] + ax,
            nu * rx * self.inv_mass[i] + ay,
        )
    }

    /// Total control u_i (force) at a state, both axes, into `u` (n × 2 row-major).
    pub fn controls(&self, s: &State, r: &Residual, u: &mut [f64], ws: &mut [Vec<f64>; 2]) {
        for a in 0..2 {
            self.linear_forces(a, &s.x[a], &s.v[a], &mut ws[a]);
            for i in 0..self.n {
                u[2 * i + a] = ws[a][i];
            }
        }
        for w in ws.iter_mut() {
            w.iter_mut().for_each(|z| *z = 0.0);
        }
        self.explicit_accel(&s.x, &s.v, r, ws);
        for a in 0..2 {
            for i in 0..self.n {
                u[2 * i + a] += self.mass[i] * ws[a][i];
            }
        }
    }

    /// Explicit accelerations at (x, v) (as [`Model::explicit_accel`]) and, from the same pass
    /// over the obstacles, the largest rotation rate over θ, max_i ω_i/θ_i: the explicit term
    /// rotates R_i at ω_i = |ν_i + Δν_i|/m_i (bounded with Σ_k 1/d_k); θ_i = θ for agents
    /// clear of obstacles (accuracy) and [`CONTACT_ROTATION_STEP`] (stability only) for agents
    /// inside an obstacle or within `control::TOUCH_DISTANCE` of a boundary. ν also changes as
    /// the agent moves: it may move at most [`MOTION_PER_ROTATION`]·θ times its distance to
    /// the nearest boundary per substep. The next substep is h ≤ 1 / the returned rate.
    pub fn explicit_accel_and_rate(
        &self,
        x: &[Vec<f64>; 2],
        v: &[Vec<f64>; 2],
        r: &Residual,
        out: &mut [Vec<f64>; 2],
    ) -> f64 {
        let mut need: f64 = 0.0;
        let with_nu = self.nu_gain > 0.0 && !self.obstacles.is_empty();
        for &i in &self.explicit {
            let q = [x[0][i], x[1][i]];
            let (mut nu, mut bound, mut motion, mut touching) = (0.0, 0.0, 0.0, false);
            if self.avoids[i] && with_nu {
                let t = control::nu_terms(q, &self.obstacles, self.sides_of(i), self.nu_d_min);
                nu = self.nu_gain * t.signed;
                bound = self.nu_gain * t.abs;
                motion = control::norm(v[0][i], v[1][i]) * t.inv_max;
                touching = t.touching;
            }
            if self.is_coleader[i] {
                bound += r.dnu[i].abs();
            }
            let (gx, gy) = self.explicit_of(i, q, [v[0][i], v[1][i]], nu, r);
            out[0][i] = gx;
            out[1][i] = gy;
            let theta = if touching {
                CONTACT_ROTATION_STEP.max(self.rotation_step)
            } else {
                self.rotation_step
            };
            need = need
                .max(bound * self.inv_mass[i] / theta)
                .max(motion / (MOTION_PER_ROTATION * theta));
        }
        need
    }
}

/// A factorised tridiagonal matrix (Thomas algorithm), in chain order.
#[derive(Debug, Clone, Default)]
struct Tridiag {
    /// Sub/super-diagonal: off[i] couples chain positions i and i+1.
    off: Vec<f64>,
    /// c'_i of the forward sweep.
    cp: Vec<f64>,
    /// 1 / (diag_i − off_{i−1} c'_{i−1}).
    inv_denom: Vec<f64>,
}

impl Tridiag {
    /// Factorise M + γh C + γ²h² K of chain `ch` (with the diagonals) for substep h.
    fn factor(&mut self, model: &Model, ch: &Chain, gh: f64) {
        let n = model.n;
        let g2 = gh * gh;
        self.off.resize(n.saturating_sub(1), 0.0);
        self.cp.resize(n, 0.0);
        self.inv_denom.resize(n, 0.0);
        for k in 0..n.saturating_sub(1) {
            self.off[k] = -(gh * ch.c[k] + g2 * ch.k[k]);
        }
        for pos in 0..n {
            let i = ch.order[pos];
            let mut d = model.mass[i] + gh * model.damp_diag[i] + g2 * model.spring_diag[i];
            if pos > 0 {
                d -= self.off[pos - 1];
            }
            if pos + 1 < n {
                d -= self.off[pos];
            }
            if pos > 0 {
                d -= self.off[pos - 1] * self.cp[pos - 1];
            }
            self.inv_denom[pos] = 1.0 / d;
            self.cp[pos] = if pos + 1 < n { self.off[pos] / d } else { 0.0 };
        }
    }

    /// Solve in place: `rhs` in chain order in, solution in chain order out.
    #[inline]
    fn solve(&self, rhs: &mut [f64]) {
        let n = rhs.len();
        rhs[0] *= self.inv_denom[0];
        for p in 1..n {
            rhs[p] = (rhs[p] - self.off[p - 1] * rhs[p - 1]) * self.inv_denom[p];
        }
        for p in (0..n - 1).rev() {
            rhs[p] -= self.cp[p] * rhs[p + 1];
        }
    }
}

/// The ARS(2,2,2) integrator with its workspace. Reuse one per model; no allocation per step.
#[derive(Debug, Clone)]
pub struct Integrator {
    fac: [Tridiag; 2],
    fac_h: f64,
    g1: [Vec<f64>; 2],
    g2: [Vec<f64>; 2],
    a2: [Vec<f64>; 2],
    x2: [Vec<f64>; 2],
    v2: [Vec<f64>; 2],
    xs: [Vec<f64>; 2],
    vs: [Vec<f64>; 2],
    rhs: Vec<f64>,
    /// Substeps taken by the last control step.
    pub last_substeps: usize,
    /// Substeps taken in total.
    pub total_substeps: u64,
}

fn zeros2(n: usize) -> [Vec<f64>; 2] {
    [vec![0.0; n], vec![0.0; n]]
}

impl Integrator {
    /// Workspace for a model of n agents.
    pub fn new(n: usize) -> Self {
        Integrator {
            fac: [Tridiag::default(), Tridiag::default()],
            fac_h: f64::NAN,
            g1: zeros2(n),
            g2: zeros2(n),
            a2: zeros2(n),
            x2: zeros2(n),
            v2: zeros2(n),
            xs: zeros2(n),
            vs: zeros2(n),
            rhs: vec![0.0; n],
            last_substeps: 0,
            total_substeps: 0,
        }
    }

    /// Implicit stage on axis a: given x*, v* (agent-indexed) solve
    /// (M + γhC + γ²h²K) V = M v* + γh F(x*, 0), then X = x* + γh V.
    fn implicit_stage(&mut self, m: &Model, a: usize, gh: f64, xout: &mut [f64], vout: &mut [f64]) {
        let ch = &m.chains[a];
        // F(x*, 0) into vout (as scratch), then rhs in chain order.
        for i in 0..m.n {
            vout[i] = -m.spring_diag[i] * (self.xs[a][i] - m.goal[a][i]);
        }
        ch.add_spring_forces(&self.xs[a], vout);
        for (p, &i) in ch.order.iter().enumerate() {
            self.rhs[p] = m.mass[i] * self.vs[a][i] + gh * vout[i];
        }
        self.fac[a].solve(&mut self.rhs);
        for (p, &i) in ch.order.iter().enumerate() {
            vout[i] = self.rhs[p];
            xout[i] = self.xs[a][i] + gh * self.rhs[p];
        }
    }

    /// One ARS(2,2,2) substep of length h; `self.g1` holds the explicit term at `s`.
    fn substep(&mut self, m: &Model, s: &mut State, r: &Residual, h: f64) {
        let gh = GAMMA * h;
        if self.fac_h != h {
            for a in 0..2 {
                self.fac[a].factor(m, &m.chains[a], gh);
            }
            self.fac_h = h;
        }
        // Stage 1: the explicit term at y_n is already in g1 (computed with the step size).
        // Stage 2.
        for a in 0..2 {
            for i in 0..m.n {
                self.xs[a][i] = s.x[a][i];
                self.vs[a][i] = s.v[a][i] + gh * self.g1[a][i];
            }
            let (mut x2, mut v2) = (
                std::mem::take(&mut self.x2[a]),
                std::mem::take(&mut self.v2[a]),
            );
            self.implicit_stage(m, a, gh, &mut x2, &mut v2);
            self.x2[a] = x2;
            self.v2[a] = v2;
        }
        m.explicit_accel(&self.x2, &self.v2, r, &mut self.g2);
        // Stage 3.
        let w = h * (1.0 - GAMMA);
        for a in 0..2 {
            m.linear_forces(a, &self.x2[a], &self.v2[a], &mut self.a2[a]);
            for i in 0..m.n {
                self.xs[a][i] = s.x[a][i] + w * self.v2[a][i];
                self.vs[a][i] = s.v[a][i]
                    + w * self.a2[a][i] * m.inv_mass[i]
                    + h * (DELTA * self.g1[a][i] + (1.0 - DELTA) * self.g2[a][i]);
            }
            let (mut x, mut v) = (std::mem::take(&mut s.x[a]), std::mem::take(&mut s.v[a]));
            self.implicit_stage(m, a, gh, &mut x, &mut v);
            s.x[a] = x;
            s.v[a] = v;
        }
        s.t += h;
    }

    /// Advance `s` by one control step dt with the residual held constant.
    ///
    /// Substeps: h = min(h_base, 1/rate, remaining) with h_base = dt/⌈dt/h_max⌉ and
    /// rate = [`Model::explicit_accel_and_rate`] at the start of each substep, so the explicit rotation
    /// is resolved wherever it is fast and the step lands exactly on dt.
    /// Errors if the state stops being finite (never expected for valid input).
    pub fn step(&mut self, m: &Model, s: &mut State, r: &Residual, dt: f64) -> Result<()> {
        let h_base = dt / (dt / m.max_substep - 1e-9).ceil().max(1.0);
        let t0 = s.t;
        let mut done = 0.0;
        let mut count = 0usize;
        while done < dt && count < MAX_SUBSTEPS {
            let rate = m.explicit_accel_and_rate(&s.x, &s.v, r, &mut self.g1);
            let mut h = h_base.min(dt - done);
            if rate * h > 1.0 {
                h = 1.0 / rate;
            }
            // avoid a sliver at the end
            if dt - done - h < 1e-6 * h_base {
                h = dt - done;
            }
            self.substep(m, s, r, h);
            done += h;
            count += 1;
        }
        s.t = t0 + dt;
        self.last_substeps = count;
        self.total_substeps += count as u64;
        if !s.is_finite() {
            return Err(Error::value(
                "state",
                format!("the simulation produced a non-finite state at t = {}", s.t),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::*;
    use nalgebra::DMatrix;

    fn scenario(text: &str) -> Scenario {
        Scenario::from_toml_str(text).unwrap()
    }

    const PENTAGON: &str =
        "[formation]\nshape = [[0.0, 0.0], [1.0, 0.6], [2.1, -0.3], [0.6, 1.9], [1.5, 1.2]]\n";

    #[test]
    fn chain_forces_equal_paper_matrices() {
        // u_f = −(B Ẋ + D X + E), D = ξᵀKξ, B = ξᵀCξ, E = ξᵀK(−ξ X_e), per axis.
        let mut s = scenario(PENTAGON);
        s.stiffness = PerLink::PerAxis {
            x: vec![1.0, 2.0, 3.0, 4.0],
            y: vec![5.0, 6.0, 7.0, 8.0],
        };
        s.damping = PerLink::PerAxis {
            x: vec![0.5, 0.25, 2.0, 1.5],
            y: vec![1.0, 3.0, 0.1, 0.7],
        };
        let m = Model::new(&s);
        let n = m.n;
        for a in 0..2 {
            let ch = &m.chains[a];
            let mut xi = DMatrix::<f64>::zeros(n - 1, n);
            for k in 1..n {
                xi[(k - 1, ch.order[k - 1])] = -1.0;
                xi[(k - 1, ch.order[k])] = 1.0;
            }
            let kk = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(ch.k.clone()));
            let cc = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(ch.c.clone()));
            let d = xi.transpose() * &kk * &xi;
            let b = xi.transpose() * &cc * &xi;
            let xe = nalgebra::DVector::from_iterator(n, s.shape.iter().map(|p| p[a]));
            let e = xi.transpose() * &kk * (-(&xi * &xe));
            let x = nalgebra::DVector::from_vec(vec![0.3, -1.2, 2.2, 0.1, 5.0]);
            let v = nalgebra::DVector::from_vec(vec![1.0, 0.2, -0.7, 0.4, -2.0]);
            let expect = -(&b * &v + &d * &x + &e);
            let mut f = vec![0.0; n];
            m.formation_forces(a, x.as_slice(), v.as_slice(), &mut f);
            for i in 0..n {
                assert!(
                    (f[i] - expect[i]).abs() < 1e-12,
                    "axis {a} agent {i}: {} vs {}",
                    f[i],
                    expect[i]
                );
            }
        }
    }

    #[test]
    fn internal_forces_sum_to_zero_and_centroid_drifts_uniformly() {
        let mut s = scenario(PENTAGON);
        s.coleaders = CoLeaders::List(vec![]);
        s.velocities = Some(vec![
            [0.3, -0.1],
            [0.5, 0.0],
            [0.1, 0.2],
            [0.9, 0.4],
            [0.2, 0.0],
        ]);
        s.start = Start::Positions(vec![
            [0.1, 0.0],
            [1.0, 0.9],
            [2.0, -0.3],
            [0.6, 2.1],
            [1.5, 1.0],
        ]);
        let m = Model::new(&s);
        let mut st = Model::initial_state(&s);
        let mut f = vec![0.0; m.n];
        for a in 0..2 {
            m.linear_forces(a, &st.x[a], &st.v[a], &mut f);
            assert!(f.iter().sum::<f64>().abs() < 1e-9);
        }
        let c0: Vec<f64> = (0..2).map(|a| st.x[a].iter().sum::<f64>() / 5.0).collect();
        let v0: Vec<f64> = (0..2).map(|a| st.v[a].iter().sum::<f64>() / 5.0).collect();
        let mut integ = Integrator::new(m.n);
        let r = Residual::zeros(m.n);
        for _ in 0..40 {
            integ.step(&m, &mut st, &r, 0.05).unwrap();
        }
        for a in 0..2 {
            let c = st.x[a].iter().sum::<f64>() / 5.0;
            assert!((c - (c0[a] + v0[a] * 2.0)).abs() < 1e-9, "axis {a}: {c}");
        }
    }

    #[test]
    fn desired_shape_at_rest_at_goal_is_an_equilibrium() {
        let mut s = scenario(PENTAGON);
        s.goal = [3.0, -2.0];
        s.start = Start::Center([3.0, -2.0]);
        s.obstacles = vec![Obstacle {
            center: [10.0, 10.0],
            radius: 1.0,
        }];
        let m = Model::new(&s);
        let mut st = Model::initial_state(&s);
        let st0 = st.clone();
        let mut integ = Integrator::new(m.n);
        let r = Residual::zeros(m.n);
        for _ in 0..100 {
            integ.step(&m, &mut st, &r, 0.05).unwrap();
        }
        for a in 0..2 {
            for i in 0..m.n {
                assert!((st.x[a][i] - st0.x[a][i]).abs() < 1e-10);
                assert!(st.v[a][i].abs() < 1e-10);
            }
        }
    }

    #[test]
    fn lemma1_eigenvalues_nonpositive_zero_ones_are_translations() {
        let s = scenario(PENTAGON);
        let m = Model::new(&s);
        let n = m.n;
        for a in 0..2 {
            // Z = (x, v); ẋ = v; v̇ = M⁻¹(−D x − B v)
            let mut amat = DMatrix::<f64>::zeros(2 * n, 2 * n);
            for i in 0..n {
                amat[(i, n + i)] = 1.0;
                let mut e = vec![0.0; n];
                e[i] = 1.0;
                let zero = vec![0.0; n];
                let mut fk = vec![0.0; n];
                let mut fc = vec![0.0; n];
                // column i of −D: spring force from unit displacement (rest lengths removed)
                let mut ch = m.chains[a].clone();
                ch.rest.iter_mut().for_each(|z| *z = 0.0);
                ch.add_forces(&e, &zero, &mut fk);
                ch.add_forces(&zero, &e, &mut fc);
                for r in 0..n {
                    amat[(n + r, i)] = fk[r] * m.inv_mass[r];
                    amat[(n + r, n + i)] = fc[r] * m.inv_mass[r];
                }
            }
            let ev = amat.complex_eigenvalues();
            let scale = 4.0 * 12000.0;
            let mut zero = 0;
            for z in ev.iter() {
                assert!(
                    z.re <= 1e-9 * scale,
                    "eigenvalue {z} has positive real part"
                );
                if z.norm() < 1e-6 * scale {
                    zero += 1;
                }
            }
            // translation: x = const (eigenvalue 0, and a Jordan partner) → 2 zero eigenvalues
            assert_eq!(zero, 2, "axis {a}: {ev:?}");
            // the fast mode is near −4C/m for the paper's values
            let fastest = ev.iter().map(|z| z.re).fold(0.0f64, f64::min);
            assert!(
                fastest < -0.5 * scale && fastest > -1.5 * scale,
                "{fastest}"
            );
        }
    }

    #[test]
    fn single_agent_converges_theorem2() {
        for (sx, sy) in [(-10.0, -7.0), (8.0, 3.0), (0.5, 12.0), (-6.0, 9.0)] {
            let s = Scenario {
                name: String::new(),
                shape: vec![[0.0, 0.0]],
                mass: PerAgent::Scalar(1.0),
                stiffness: PerLink::Scalar(5500.0),
                damping: PerLink::Scalar(12000.0),
                coleaders: CoLeaders::List(vec![0]),
                start: Start::Positions(vec![[sx, sy]]),
                velocities: None,
                goal: [0.0, 0.0],
                controller: Controller {
                    nu_gain: 5.0,
                    ..Controller::default()
                },
                obstacles: vec![Obstacle {
                    center: [sx * 0.5 + 0.2, sy * 0.5 - 0.3],
                    radius: 1.0,
                }],
                sim: Sim::default(),
            };
            let m = Model::new(&s);
            let mut st = Model::initial_state(&s);
            let mut integ = Integrator::new(1);
            let r = Residual::zeros(1);
            let mut min_clear = f64::INFINITY;
            for _ in 0..600 {
                integ.step(&m, &mut st, &r, 0.05).unwrap();
                let o = &s.obstacles[0];
                min_clear = min_clear.min(
                    crate::control::norm(st.x[0][0] - o.center[0], st.x[1][0] - o.center[1])
                        - o.radius,
                );
            }
            let err = crate::control::norm(st.x[0][0], st.x[1][0]);
            assert!(err < 1e-3, "start ({sx},{sy}): final error {err}");
            assert!(
                min_clear > 0.0,
                "start ({sx},{sy}): entered the obstacle ({min_clear})"
            );
        }
    }

    #[test]
    fn stable_at_large_control_steps() {
        let mut s = scenario(PENTAGON);
        s.start = Start::Center([-12.0, -9.0]);
        for dt in [0.01, 0.05, 0.1, 0.25] {
            let m = Model::new(&s);
            let mut st = Model::initial_state(&s);
            let mut integ = Integrator::new(m.n);
            let r = Residual::zeros(m.n);
            let steps = (20.0 / dt) as usize;
            for _ in 0..steps {
                integ.step(&m, &mut st, &r, dt).unwrap();
            }
            let err = (0..m.n)
                .map(|i| crate::control::norm(st.x[0][i] - m.goal[0][i], st.x[1][i] - m.goal[1][i]))
                .fold(0.0, f64::max);
            assert!(err < 0.05, "dt {dt}: error {err}");
        }
    }
}
