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
//! Split: y = (x, v), y' = f_I(y) + f_E(y) with the linear part f_I = (v, (u_f + u_a)/m)
//! (springs, dampers, attract law) stiff — fast mode ≈ −4C/m ≈ −48000 s⁻¹ at the paper's
//! K = 5500, C = 12000 — and treated implicitly, and the rotation term
//! f_E = (0, (ν + Δν) R^⊥ / m + a) treated explicitly.
//!
//! The scheme is the additive Runge–Kutta pair ARK3(2)4L[2]SA of Kennedy & Carpenter (2003)
//! (ARKODE's default third-order ARK): an explicit first stage and three implicit stages
//! with the same diagonal γ ≈ 0.4359, L-stable and stiffly accurate, third order with an
//! embedded second-order solution ŷ. Each implicit stage is one tridiagonal solve per axis,
//! in chain order, of
//!
//! ```text
//! (M + γh C_a + γ²h² K_a) V = M v* + γh F_a(x*, 0),   X = x* + γh V
//! ```
//!
//! where (x*, v*) is the stage predictor and C_a, K_a are the damping and stiffness
//! Laplacians of the chain plus the co-leaders' diagonal (b+α) and bα. Cost O(n) per stage,
//! no allocation in the loop.
//!
//! Step size: the local error estimate y − ŷ is measured in the weighted RMS norm
//!
//! ```text
//! ‖err‖ = √( (1/4n) Σ_c (err_c / (atol + rtol · max(|y_n,c|, |y_n+1,c|)))² )
//! ```
//!
//! over every position and velocity component c (`sim.rtol`, `sim.atol`). A step is
//! accepted when ‖err‖ ≤ 1; the next step is h · clamp(0.9 ‖err_n‖^(−0.7/3) ‖err_n−1‖^(0.4/3),
//! 0.2, 5) (Gustafsson's PI controller, exponents over the embedded order + 1 = 3); a
//! rejected step is retried at h · clamp(0.9 ‖err‖^(−1/3), 0.1, 0.9). The step size is
//! carried from one control step to the next and bounded by `sim.max_substep`; steps land
//! exactly on the control step.
//!
//! Inside an obstacle the trajectory is a contact, where accuracy has no meaning (and ν, with
//! d floored at d_min = `controller.nu_d_min`, reaches g/d_min near the boundary): there the
//! substep is one of the globally stiffly accurate ARS(2,2,2) (Ascher, Ruuth & Spiteri
//! 1997), without error test, of ω·h ≤ [`CONTACT_ROTATION_STEP`] (ω = max_i |ν_i + Δν_i|/m_i,
//! the rate at which the explicit term turns R_i) and ‖q̇_i‖·h ≤ [`CONTACT_MOTION`]·d_i. Its new
//! state is its last implicit stage, so the large explicit term is passed through the stiff
//! chain before it reaches the velocities (the ARK pair's final explicit weights would apply
//! it directly and kick one agent against the dampers). The cost of a contact stays bounded
//! (≈ dt/h substeps per control step) and the scheme stable. Everywhere else the error test
//! alone sets the step. A control step that would need more than
//! [`MAX_SUBSTEPS`] attempts, or a step size below [`MIN_SUBSTEP`], is an error, never a
//! silent truncation.

use crate::control;
use crate::error::{Error, Result};
use crate::geometry::{self, Obstacle};
use crate::model::formation::{self, Chain};
use crate::scenario::{AvoidMode, Scenario};

/// The ARK3(2)4L[2]SA tableaux (Kennedy & Carpenter 2003, as tabulated by ARKODE).
pub mod tableau {
    /// Number of stages.
    pub const STAGES: usize = 4;
    /// γ: the diagonal of the implicit tableau.
    pub const GAMMA: f64 = 1767732205903.0 / 4055673282236.0;
    /// Nodes c.
    pub const C: [f64; 4] = [0.0, 1767732205903.0 / 2027836641118.0, 0.6, 1.0];
    /// Explicit tableau A^E (strictly lower).
    pub const AE: [[f64; 4]; 4] = [
        [0.0; 4],
        [1767732205903.0 / 2027836641118.0, 0.0, 0.0, 0.0],
        [
            5535828885825.0 / 10492691773637.0,
            788022342437.0 / 10882634858940.0,
            0.0,
            0.0,
        ],
        [
            6485989280629.0 / 16251701735622.0,
            -4246266847089.0 / 9704473918619.0,
            10755448449292.0 / 10357097424841.0,
            0.0,
        ],
    ];
    /// Implicit tableau A^I (lower triangular; the diagonal is γ from stage 2 on).
    pub const AI: [[f64; 4]; 4] = [
        [0.0; 4],
        [GAMMA, GAMMA, 0.0, 0.0],
        [
            2746238789719.0 / 10658868560708.0,
            -640167445237.0 / 6845629431997.0,
            GAMMA,
            0.0,
        ],
        [B[0], B[1], B[2], GAMMA],
    ];
    /// Weights b (both parts; the last row of A^I: stiffly accurate).
    pub const B: [f64; 4] = [
        1471266399579.0 / 7840856788654.0,
        -4482444167858.0 / 7529755066697.0,
        11266239266428.0 / 11593286722821.0,
        GAMMA,
    ];
    /// Embedded second-order weights b̂ (both parts).
    pub const BHAT: [f64; 4] = [
        2756255671327.0 / 12835298489170.0,
        -10771552573575.0 / 22201958757719.0,
        9247589265047.0 / 10645013368117.0,
        2193209047091.0 / 5459859503100.0,
    ];
}

/// Largest rotation ω·h (rad) of a substep in a contact (an agent inside an obstacle), where
/// only stability is kept.
pub const CONTACT_ROTATION_STEP: f64 = 0.5;
/// Largest motion of an agent in a contact substep, in units of its distance to the nearest
/// boundary.
pub const CONTACT_MOTION: f64 = 5.0;
/// γ of the ARS(2,2,2) scheme used for contact substeps.
const ARS_GAMMA: f64 = 1.0 - std::f64::consts::FRAC_1_SQRT_2;
/// δ of ARS(2,2,2).
const ARS_DELTA: f64 = 1.0 - 1.0 / (2.0 * ARS_GAMMA);
/// Most step attempts (accepted + rejected) in one control step; more is an error.
pub const MAX_SUBSTEPS: usize = 1_000_000;
/// Smallest step size (s) the controller may ask for outside a contact; below it, an error.
pub const MIN_SUBSTEP: f64 = 1e-12;
/// Safety factor of the step-size controller.
const SAFETY: f64 = 0.9;
/// PI controller exponents (Gustafsson): 0.7 and 0.4 over the embedded order + 1.
const K_I: f64 = 0.7 / 3.0;
const K_P: f64 = 0.4 / 3.0;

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
    /// Both axes in their chain's order, for the integrator.
    slots: [AxisSlots; 2],
    /// Largest substep h_max (s).
    pub max_substep: f64,
    /// Relative tolerance of the local error test.
    pub rtol: f64,
    /// Absolute tolerance of the local error test (m, m/s).
    pub atol: f64,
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

/// One axis of the model in its chain's order: entry p belongs to chain position p, agent
/// `Chain::order[p]`. The integrator keeps every per-axis array in this order, so that its
/// link-force loops and tridiagonal sweeps read contiguous memory without a gather, and the
/// sweeps of the two axes, of the same length, run side by side in one loop.
#[derive(Debug, Clone)]
struct AxisSlots {
    /// `slot[i]`: the chain position of agent i (the inverse of `Chain::order`).
    slot: Vec<usize>,
    /// m per chain position.
    mass: Vec<f64>,
    /// 1/m.
    inv_mass: Vec<f64>,
    /// (b+α) on co-leaders, 0 elsewhere.
    damp: Vec<f64>,
    /// bα on co-leaders, 0 elsewhere.
    spring: Vec<f64>,
    /// The goal's coordinate on this axis.
    goal: Vec<f64>,
}

impl AxisSlots {
    fn new(
        ch: &Chain,
        mass: &[f64],
        damp: &[f64],
        spring: &[f64],
        goals: &[[f64; 2]],
        a: usize,
    ) -> Self {
        let o = &ch.order;
        let mut slot = vec![0; o.len()];
        for (p, &i) in o.iter().enumerate() {
            slot[i] = p;
        }
        AxisSlots {
            slot,
            mass: o.iter().map(|&i| mass[i]).collect(),
            inv_mass: o.iter().map(|&i| 1.0 / mass[i]).collect(),
            damp: o.iter().map(|&i| damp[i]).collect(),
            spring: o.iter().map(|&i| spring[i]).collect(),
            goal: o.iter().map(|&i| goals[i][a]).collect(),
        }
    }
}

/// Where an axis array holds agent i's coordinate: agent-indexed ([`State`]) or in chain
/// order (the integrator's arrays, [`AxisSlots`]).
trait Layout {
    fn at(&self, a: usize, i: usize) -> usize;
}

struct ByAgent;

impl Layout for ByAgent {
    #[inline(always)]
    fn at(&self, _: usize, i: usize) -> usize {
        i
    }
}

struct BySlot<'m>(&'m [AxisSlots; 2]);

impl Layout for BySlot<'_> {
    #[inline(always)]
    fn at(&self, a: usize, i: usize) -> usize {
        self.0[a].slot[i]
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
        let damp_diag: Vec<f64> = (0..n)
            .map(|i| if is_coleader[i] { c.b + c.alpha } else { 0.0 })
            .collect();
        let spring_diag: Vec<f64> = (0..n)
            .map(|i| if is_coleader[i] { c.b * c.alpha } else { 0.0 })
            .collect();
        let slots =
            [0, 1].map(|a| AxisSlots::new(&chains[a], &mass, &damp_diag, &spring_diag, &goals, a));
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
            slots,
            max_substep: s.sim.max_substep,
            rtol: s.sim.rtol,
            atol: s.sim.atol,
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
            f[i] = control::attract(
                self.damp_diag[i],
                self.spring_diag[i],
                x[i],
                v[i],
                self.goal[a][i],
            );
        }
        self.chains[a].add_forces(x, v, f);
    }

    /// [`Model::linear_forces`] on arrays in chain order.
    #[inline]
    fn linear_forces_in_order(&self, a: usize, x: &[f64], v: &[f64], f: &mut [f64]) {
        let sl = &self.slots[a];
        for p in 0..self.n {
            f[p] = control::attract(sl.damp[p], sl.spring[p], x[p], v[p], sl.goal[p]);
        }
        self.chains[a].add_forces_in_order(x, v, f);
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
        self.explicit_accel_in(&ByAgent, x, v, r, out);
    }

    /// [`Model::explicit_accel`] on arrays of layout `l`.
    #[inline]
    fn explicit_accel_in<L: Layout>(
        &self,
        l: &L,
        x: &[Vec<f64>; 2],
        v: &[Vec<f64>; 2],
        r: &Residual,
        out: &mut [Vec<f64>; 2],
    ) {
        for &i in &self.explicit {
            let (jx, jy) = (l.at(0, i), l.at(1, i));
            let q = [x[0][jx], x[1][jy]];
            let (gx, gy) = self.explicit_of(i, q, [v[0][jx], v[1][jy]], self.nu(i, q), r);
            out[0][jx] = gx;
            out[1][jy] = gy;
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
        let r = control::combined_error(q, v, [self.goal[0][i], self.goal[1][i]], self.alpha);
        let u = control::regulate(nu, r);
        (u[0] * self.inv_mass[i] + ax, u[1] * self.inv_mass[i] + ay)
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
    /// over the obstacles, whether any agent is in contact (inside an obstacle or on its
    /// boundary) and the largest substep a contact allows: ω·h ≤
    /// [`CONTACT_ROTATION_STEP`] with ω = max_i |ν_i + Δν_i| / m_i (bounded with Σ_k 1/d_k: the
    /// rate at which the explicit term turns R_i), and ‖q̇_i‖·h ≤ [`CONTACT_MOTION`]·d_i (ν
    /// changes as 1/d_i: this bounds its relative change over the substep). Returns
    /// (that substep, touching).
    pub fn explicit_accel_and_rate(
        &self,
        x: &[Vec<f64>; 2],
        v: &[Vec<f64>; 2],
        r: &Residual,
        out: &mut [Vec<f64>; 2],
    ) -> (f64, bool) {
        self.explicit_accel_and_rate_in(&ByAgent, x, v, r, out)
    }

    /// [`Model::explicit_accel_and_rate`] on arrays of layout `l`.
    fn explicit_accel_and_rate_in<L: Layout>(
        &self,
        l: &L,
        x: &[Vec<f64>; 2],
        v: &[Vec<f64>; 2],
        r: &Residual,
        out: &mut [Vec<f64>; 2],
    ) -> (f64, bool) {
        let mut rate: f64 = 0.0;
        let mut touching = false;
        let with_nu = self.nu_gain > 0.0 && !self.obstacles.is_empty();
        for &i in &self.explicit {
            let (jx, jy) = (l.at(0, i), l.at(1, i));
            let q = [x[0][jx], x[1][jy]];
            let (mut nu, mut bound, mut motion) = (0.0, 0.0, 0.0);
            if self.avoids[i] && with_nu {
                let t = control::nu_terms(q, &self.obstacles, self.sides_of(i), self.nu_d_min);
                nu = self.nu_gain * t.signed;
                bound = self.nu_gain * t.abs;
                touching |= t.touching;
                motion = geometry::norm(v[0][jx], v[1][jy]) / t.nearest;
            }
            if self.is_coleader[i] {
                bound += r.dnu[i].abs();
            }
            let (gx, gy) = self.explicit_of(i, q, [v[0][jx], v[1][jy]], nu, r);
            out[0][jx] = gx;
            out[1][jy] = gy;
            rate = rate
                .max(bound * self.inv_mass[i] / CONTACT_ROTATION_STEP)
                .max(motion / CONTACT_MOTION);
        }
        (
            if rate > 0.0 {
                1.0 / rate
            } else {
                f64::INFINITY
            },
            touching,
        )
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
    /// Factorise M + γh C + γ²h² K of chain `ch` (with the diagonals `sl`) for substep h.
    fn factor(&mut self, sl: &AxisSlots, ch: &Chain, gh: f64) {
        let n = sl.mass.len();
        let g2 = gh * gh;
        self.off.resize(n.saturating_sub(1), 0.0);
        self.cp.resize(n, 0.0);
        self.inv_denom.resize(n, 0.0);
        for k in 0..n.saturating_sub(1) {
            self.off[k] = -(gh * ch.c[k] + g2 * ch.k[k]);
        }
        for pos in 0..n {
            let mut d = sl.mass[pos] + gh * sl.damp[pos] + g2 * sl.spring[pos];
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
}

/// Solve both axes' systems in place (right-hand sides in chain order in, solutions in
/// chain order out). The two Thomas sweeps are independent recurrences of the same length,
/// so they run in one loop, where each one's latency hides the other's; each is the
/// operations of the one-axis sweep in its order.
fn solve_both(fac: &[Tridiag; 2], rhs: &mut [Vec<f64>; 2], n: usize) {
    if n == 0 {
        return;
    }
    let [f0, f1] = fac;
    let [r0, r1] = rhs;
    let (r0, r1) = (&mut r0[..n], &mut r1[..n]);
    let (off0, off1) = (&f0.off[..n - 1], &f1.off[..n - 1]);
    let (inv0, inv1) = (&f0.inv_denom[..n], &f1.inv_denom[..n]);
    let (cp0, cp1) = (&f0.cp[..n], &f1.cp[..n]);
    let mut y0 = r0[0] * inv0[0];
    let mut y1 = r1[0] * inv1[0];
    r0[0] = y0;
    r1[0] = y1;
    for p in 1..n {
        y0 = (r0[p] - off0[p - 1] * y0) * inv0[p];
        y1 = (r1[p] - off1[p - 1] * y1) * inv1[p];
        r0[p] = y0;
        r1[p] = y1;
    }
    for p in (0..n - 1).rev() {
        y0 = r0[p] - cp0[p] * y0;
        y1 = r1[p] - cp1[p] * y1;
        r0[p] = y0;
        r1[p] = y1;
    }
}

/// The right-hand side of an implicit stage of axis `a`, in chain order, into `rhs`:
/// M v* + γh F_a(x*, 0), F_a(x, 0) = −bα(x − C) on co-leaders plus the chain's springs.
fn stage_rhs(m: &Model, a: usize, gh: f64, xs: &[f64], vs: &[f64], rhs: &mut [f64]) {
    let sl = &m.slots[a];
    let n = m.n;
    let rhs = &mut rhs[..n];
    for p in 0..n {
        rhs[p] = -sl.spring[p] * (xs[p] - sl.goal[p]);
    }
    m.chains[a].add_spring_forces_in_order(&xs[..n], rhs);
    for p in 0..n {
        rhs[p] = sl.mass[p] * vs[p] + gh * rhs[p];
    }
}

/// Where an implicit stage writes its (X, V): the stage slots or the new state.
#[derive(Clone, Copy)]
enum StageOut {
    Stage,
    NewState,
}

/// The accepted substeps of the last control step: the state at its start and after every
/// accepted substep, with the substep lengths. Positions and velocities are stored per axis,
/// state k at `x[a][k*n .. (k+1)*n]`. Between two stored states the trajectory is the cubic
/// Hermite interpolant of positions and velocities (the dense output used to find contacts
/// between samples).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Agents per state.
    pub n: usize,
    /// Substep lengths h_k (s), one per accepted substep.
    pub h: Vec<f64>,
    /// Positions per axis, states concatenated.
    pub x: [Vec<f64>; 2],
    /// Velocities per axis, states concatenated.
    pub v: [Vec<f64>; 2],
}

impl Trace {
    /// Number of stored states (accepted substeps + 1).
    pub fn states(&self) -> usize {
        self.h.len() + usize::from(!self.x[0].is_empty())
    }
    fn clear(&mut self, n: usize) {
        self.n = n;
        self.h.clear();
        for a in 0..2 {
            self.x[a].clear();
            self.v[a].clear();
        }
    }
    fn push(&mut self, s: &State) {
        for a in 0..2 {
            self.x[a].extend_from_slice(&s.x[a]);
            self.v[a].extend_from_slice(&s.v[a]);
        }
    }
    /// Agent i's position and velocity in stored state k.
    #[inline]
    pub fn at(&self, k: usize, i: usize) -> ([f64; 2], [f64; 2]) {
        let j = k * self.n + i;
        ([self.x[0][j], self.x[1][j]], [self.v[0][j], self.v[1][j]])
    }
}

/// The ARK3(2)4L[2]SA integrator with its workspace and step-size controller. Reuse one per
/// model (its step size carries over between control steps); no allocation per step once
/// the trace has grown to the longest control step. Its per-axis arrays are in chain order
/// (see [`AxisSlots`]); the state is gathered into that order at the start of a control
/// step and written back to the agent-indexed [`State`] after every accepted substep.
#[derive(Debug, Clone)]
pub struct Integrator {
    fac: [Tridiag; 2],
    fac_h: f64,
    /// Stage velocities V_j (the position part of f_I), per stage and axis.
    kv: [[Vec<f64>; 2]; 4],
    /// Stage implicit accelerations (u_f + u_a)/m at Y_j.
    ki: [[Vec<f64>; 2]; 4],
    /// Stage explicit accelerations at Y_j.
    ke: [[Vec<f64>; 2]; 4],
    /// The state y_n.
    x0: [Vec<f64>; 2],
    v0: [Vec<f64>; 2],
    xs: [Vec<f64>; 2],
    vs: [Vec<f64>; 2],
    xst: [Vec<f64>; 2],
    vst: [Vec<f64>; 2],
    xn: [Vec<f64>; 2],
    vn: [Vec<f64>; 2],
    /// Right-hand sides of the two axes' tridiagonal solves.
    rhs: [Vec<f64>; 2],
    /// Step size proposed by the controller for the next substep (NaN before the first).
    h_next: f64,
    /// Error norm of the last accepted substep (PI controller memory).
    err_prev: f64,
    /// Substeps accepted in the last control step.
    pub last_substeps: usize,
    /// Substeps rejected in the last control step.
    pub last_rejected: usize,
    /// Substeps accepted in total.
    pub total_substeps: u64,
    /// Substeps rejected in total.
    pub total_rejected: u64,
    /// The last control step's accepted substeps.
    pub trace: Trace,
}

fn zeros2(n: usize) -> [Vec<f64>; 2] {
    [vec![0.0; n], vec![0.0; n]]
}

/// The next substep for a wanted size and the time `rem` left in the control step: the rest
/// if the wanted size reaches it, half the rest if it would leave a sliver, the wanted size
/// otherwise. The flag says whether the wanted size was cut.
fn land(want: f64, rem: f64) -> (f64, bool) {
    if want >= rem * (1.0 - 1e-9) {
        (rem, want > rem)
    } else if want > 0.5 * rem {
        (0.5 * rem, true)
    } else {
        (want, false)
    }
}

impl Integrator {
    /// Workspace for a model of n agents.
    pub fn new(n: usize) -> Self {
        let st = || [zeros2(n), zeros2(n), zeros2(n), zeros2(n)];
        Integrator {
            fac: [Tridiag::default(), Tridiag::default()],
            fac_h: f64::NAN,
            kv: st(),
            ki: st(),
            ke: st(),
            x0: zeros2(n),
            v0: zeros2(n),
            xs: zeros2(n),
            vs: zeros2(n),
            xst: zeros2(n),
            vst: zeros2(n),
            xn: zeros2(n),
            vn: zeros2(n),
            rhs: zeros2(n),
            h_next: f64::NAN,
            err_prev: 1.0,
            last_substeps: 0,
            last_rejected: 0,
            total_substeps: 0,
            total_rejected: 0,
            trace: Trace::default(),
        }
    }

    /// The implicit stage of both axes from the predictor (`xs`, `vs`):
    /// (M + γhC_a + γ²h²K_a) V = M v* + γh F_a(x*, 0), X = x* + γh V, into `into`.
    fn solve_stage(&mut self, m: &Model, gh: f64, into: StageOut) {
        let n = m.n;
        for a in 0..2 {
            stage_rhs(m, a, gh, &self.xs[a], &self.vs[a], &mut self.rhs[a]);
        }
        solve_both(&self.fac, &mut self.rhs, n);
        let (xout, vout) = match into {
            StageOut::Stage => (&mut self.xst, &mut self.vst),
            StageOut::NewState => (&mut self.xn, &mut self.vn),
        };
        for a in 0..2 {
            let (rhs, xs) = (&self.rhs[a][..n], &self.xs[a][..n]);
            let (xo, vo) = (&mut xout[a][..n], &mut vout[a][..n]);
            for p in 0..n {
                vo[p] = rhs[p];
                xo[p] = xs[p] + gh * rhs[p];
            }
        }
    }

    /// Factorise M + γh C_a + γ²h² K_a for the product gh = γh (cached).
    fn factor(&mut self, m: &Model, gh: f64) {
        if self.fac_h != gh {
            for a in 0..2 {
                self.fac[a].factor(&m.slots[a], &m.chains[a], gh);
            }
            self.fac_h = gh;
        }
    }

    /// The error estimate e = (e_x, e_v) in (xs, vs), both axes, replaced by
    /// (I − γh J_I)⁻¹ e, J_I the Jacobian of the implicit part. The embedded solution is A-
    /// but not L-stable, so the raw difference y − ŷ keeps a share of the stiff chain modes
    /// (≈ −4C/m) that the L-stable solution itself damps; the filter (Shampine's, as in
    /// Hairer & Wanner's RADAU5) removes it and leaves the non-stiff error unchanged to
    /// leading order. With J_I = [[0, I], [−M⁻¹K_a, −M⁻¹C_a]] it is the same tridiagonal
    /// solve as a stage: (M + γhC_a + γ²h²K_a) ẽ_v = M e_v − γh K_a e_x, ẽ_x = e_x + γh ẽ_v.
    fn filter_error(&mut self, m: &Model, gh: f64) {
        let n = m.n;
        for a in 0..2 {
            let sl = &m.slots[a];
            let (ex, ev, rhs) = (&self.xs[a][..n], &self.vs[a][..n], &mut self.rhs[a][..n]);
            for p in 0..n {
                rhs[p] = -sl.spring[p] * ex[p];
            }
            m.chains[a].add_stiffness_forces_in_order(ex, rhs);
            for p in 0..n {
                rhs[p] = sl.mass[p] * ev[p] + gh * rhs[p];
            }
        }
        solve_both(&self.fac, &mut self.rhs, n);
        for a in 0..2 {
            let rhs = &self.rhs[a][..n];
            let (ex, ev) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
            ev.copy_from_slice(rhs);
            for p in 0..n {
                ex[p] += gh * rhs[p];
            }
        }
    }

    /// One substep of the globally stiffly accurate IMEX scheme ARS(2,2,2) (Ascher, Ruuth &
    /// Spiteri 1997), used in contacts: its new state is its last implicit stage, so a large
    /// explicit acceleration (ν saturated at g/d_min) is always passed through the stiff
    /// chain before it reaches the velocities. `self.ke[0]` holds the explicit term at y_n.
    /// The result goes to (xn, vn).
    fn contact_substep(&mut self, m: &Model, r: &Residual, h: f64) {
        let n = m.n;
        let gh = ARS_GAMMA * h;
        self.factor(m, gh);
        for a in 0..2 {
            for p in 0..n {
                self.xs[a][p] = self.x0[a][p];
                self.vs[a][p] = self.v0[a][p] + gh * self.ke[0][a][p];
            }
        }
        self.solve_stage(m, gh, StageOut::Stage);
        let mut g2 = std::mem::take(&mut self.ke[1]);
        m.explicit_accel_in(&BySlot(&m.slots), &self.xst, &self.vst, r, &mut g2);
        self.ke[1] = g2;
        let w = h * (1.0 - ARS_GAMMA);
        for a in 0..2 {
            m.linear_forces_in_order(a, &self.xst[a], &self.vst[a], &mut self.ki[1][a]);
            let inv_mass = &m.slots[a].inv_mass;
            for p in 0..n {
                self.xs[a][p] = self.x0[a][p] + w * self.vst[a][p];
                self.vs[a][p] = self.v0[a][p]
                    + w * self.ki[1][a][p] * inv_mass[p]
                    + h * (ARS_DELTA * self.ke[0][a][p] + (1.0 - ARS_DELTA) * self.ke[1][a][p]);
            }
        }
        self.solve_stage(m, gh, StageOut::NewState);
    }

    /// Stage 1 (explicit) at y_n: V_1 = v_n, the linear accelerations, and the explicit
    /// term with the contact flag and the largest contact substep.
    fn first_stage(&mut self, m: &Model, r: &Residual) -> (f64, bool) {
        for a in 0..2 {
            self.kv[0][a].copy_from_slice(&self.v0[a]);
            m.linear_forces_in_order(a, &self.x0[a], &self.v0[a], &mut self.ki[0][a]);
            let inv_mass = &m.slots[a].inv_mass;
            for p in 0..m.n {
                self.ki[0][a][p] *= inv_mass[p];
            }
        }
        m.explicit_accel_and_rate_in(&BySlot(&m.slots), &self.x0, &self.v0, r, &mut self.ke[0])
    }

    /// One attempted substep of length h from y_n (stage 1 already evaluated): writes the
    /// candidate into (xn, vn) and returns the WRMS norm of its error estimate.
    fn attempt(&mut self, m: &Model, r: &Residual, h: f64) -> f64 {
        use tableau::{AE, AI, B, BHAT, GAMMA, STAGES};
        let gh = GAMMA * h;
        self.factor(m, gh);
        let n = m.n;
        for st in 1..STAGES {
            for a in 0..2 {
                // predictor: x* = x_n + h Σ_j a^I_sj V_j, v* = v_n + h Σ_j (a^E_sj g_j + a^I_sj f_j)
                let (xs, vs) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
                xs.fill(0.0);
                vs.fill(0.0);
                for j in 0..st {
                    let (ci, ce) = (AI[st][j], AE[st][j]);
                    let (kv, ke, ki) = (
                        &self.kv[j][a][..n],
                        &self.ke[j][a][..n],
                        &self.ki[j][a][..n],
                    );
                    for i in 0..n {
                        xs[i] += ci * kv[i];
                        vs[i] += ce * ke[i] + ci * ki[i];
                    }
                }
                let (x0, v0) = (&self.x0[a][..n], &self.v0[a][..n]);
                for i in 0..n {
                    xs[i] = x0[i] + h * xs[i];
                    vs[i] = v0[i] + h * vs[i];
                }
            }
            self.solve_stage(m, gh, StageOut::Stage);
            let inv_gh = 1.0 / gh;
            for a in 0..2 {
                let (vst, vs) = (&self.vst[a][..n], &self.vs[a][..n]);
                let (kv, ki) = (&mut self.kv[st][a][..n], &mut self.ki[st][a][..n]);
                for i in 0..n {
                    kv[i] = vst[i];
                    ki[i] = (vst[i] - vs[i]) * inv_gh;
                }
            }
            let mut ke = std::mem::take(&mut self.ke[st]);
            m.explicit_accel_in(&BySlot(&m.slots), &self.xst, &self.vst, r, &mut ke);
            self.ke[st] = ke;
        }
        for a in 0..2 {
            // the new state into (xn, vn) and the raw estimate y − ŷ into (xs, vs)
            let (xn, vn) = (&mut self.xn[a][..n], &mut self.vn[a][..n]);
            let (ex, ev) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
            xn.fill(0.0);
            vn.fill(0.0);
            ex.fill(0.0);
            ev.fill(0.0);
            for j in 0..STAGES {
                let (b, d) = (B[j], B[j] - BHAT[j]);
                let (kv, ke, ki) = (
                    &self.kv[j][a][..n],
                    &self.ke[j][a][..n],
                    &self.ki[j][a][..n],
                );
                for i in 0..n {
                    let acc = ke[i] + ki[i];
                    xn[i] += b * kv[i];
                    vn[i] += b * acc;
                    ex[i] += d * kv[i];
                    ev[i] += d * acc;
                }
            }
            let (x0, v0) = (&self.x0[a][..n], &self.v0[a][..n]);
            for i in 0..n {
                xn[i] = x0[i] + h * xn[i];
                vn[i] = v0[i] + h * vn[i];
                ex[i] *= h;
                ev[i] *= h;
            }
        }
        // filtered through (I − γh J_I)⁻¹ (see `filter_error`)
        self.filter_error(m, gh);
        // summed agent by agent, axis after axis
        let mut sum = 0.0;
        for a in 0..2 {
            for &p in &m.slots[a].slot {
                let wx = m.atol + m.rtol * self.x0[a][p].abs().max(self.xn[a][p].abs());
                let wv = m.atol + m.rtol * self.v0[a][p].abs().max(self.vn[a][p].abs());
                let (ex, ev) = (self.xs[a][p] / wx, self.vs[a][p] / wv);
                sum += ex * ex + ev * ev;
            }
        }
        (sum / (4 * n) as f64).sqrt()
    }

    /// Advance `s` by one control step dt with the residual held constant, under error
    /// control (see the module documentation). The accepted substeps are left in
    /// [`Integrator::trace`].
    ///
    /// Errors if a step size would fall below [`MIN_SUBSTEP`] outside a contact, if the
    /// control step needs more than [`MAX_SUBSTEPS`] attempts, or if the state stops being
    /// finite; the state is then left at the last accepted substep.
    pub fn step(&mut self, m: &Model, s: &mut State, r: &Residual, dt: f64) -> Result<()> {
        let t0 = s.t;
        let n = m.n;
        if dt / m.max_substep > MAX_SUBSTEPS as f64 {
            return Err(Error::value(
                "sim.max_substep",
                format!(
                    "{:e} s would need more than {MAX_SUBSTEPS} integrator substeps per control \
                     step of {dt} s: raise it to at least {:e} s",
                    m.max_substep,
                    dt / MAX_SUBSTEPS as f64
                ),
            ));
        }
        self.trace.clear(n);
        self.trace.push(s);
        for a in 0..2 {
            for (p, &i) in m.chains[a].order.iter().enumerate() {
                self.x0[a][p] = s.x[a][i];
                self.v0[a][p] = s.v[a][i];
            }
        }
        if self.h_next.is_nan() || self.h_next <= 0.0 {
            self.h_next = m.max_substep.min(dt);
        }
        let mut done = 0.0;
        let (mut accepted, mut rejected) = (0usize, 0usize);
        while done < dt {
            let (h_contact, touching) = self.first_stage(m, r);
            if touching {
                // a contact: one ARS(2,2,2) substep, stability only, no error test
                let rem = dt - done;
                let (h, _) = land(h_contact.min(m.max_substep), rem);
                self.contact_substep(m, r, h);
                done = self.accept(m, s, t0, h, rem, done, dt);
                accepted += 1;
                if accepted + rejected >= MAX_SUBSTEPS {
                    self.finish_counts(accepted, rejected);
                    return Err(Error::value(
                        "sim.max_substep",
                        format!(
                            "the control step from t = {t0} needed more than {MAX_SUBSTEPS} \
                             integrator substeps in a contact (ν + Δν too large for dt = {dt} s)"
                        ),
                    ));
                }
                continue;
            }
            let mut retried = false;
            loop {
                if accepted + rejected >= MAX_SUBSTEPS {
                    self.finish_counts(accepted, rejected);
                    return Err(Error::value(
                        "sim.max_substep",
                        format!(
                            "the control step from t = {t0} needed more than {MAX_SUBSTEPS} \
                             integrator substeps (max_substep = {:e} s, dt = {dt} s, rtol = {:e}, \
                             atol = {:e}): raise sim.max_substep, loosen sim.rtol / sim.atol, or \
                             reduce the residual",
                            m.max_substep, m.rtol, m.atol
                        ),
                    ));
                }
                let rem = dt - done;
                let (h, clipped) = land(self.h_next.min(m.max_substep), rem);
                let err = self.attempt(m, r, h);
                if err <= 1.0 {
                    let e = err.max(1e-10);
                    let mut fac = (SAFETY * e.powf(-K_I) * self.err_prev.powf(K_P)).clamp(0.2, 5.0);
                    if retried {
                        fac = fac.min(1.0);
                    }
                    let proposal = h * fac;
                    self.h_next = if clipped {
                        proposal.max(self.h_next)
                    } else {
                        proposal
                    };
                    self.err_prev = e;
                    done = self.accept(m, s, t0, h, rem, done, dt);
                    accepted += 1;
                    break;
                }
                rejected += 1;
                retried = true;
                let fac = if err.is_finite() {
                    (SAFETY * err.powf(-1.0 / 3.0)).clamp(0.1, 0.9)
                } else {
                    0.1
                };
                self.h_next = h * fac;
                if self.h_next < MIN_SUBSTEP {
                    self.finish_counts(accepted, rejected);
                    return Err(Error::value(
                        "sim.rtol",
                        format!(
                            "the integrator's step size fell below {MIN_SUBSTEP:e} s at t = {} \
                             (rtol = {:e}, atol = {:e}): the tolerances cannot be met; the state \
                             is probably diverging (error norm {err})",
                            s.t, m.rtol, m.atol
                        ),
                    ));
                }
            }
        }
        s.t = t0 + dt;
        self.finish_counts(accepted, rejected);
        if !s.is_finite() {
            return Err(Error::value(
                "state",
                format!("the simulation produced a non-finite state at t = {}", s.t),
            ));
        }
        Ok(())
    }

    /// Take the candidate (xn, vn) of a substep of length h as the new state, record it in
    /// the trace, and return the time done in the control step (exactly dt on its last one).
    #[allow(clippy::too_many_arguments)]
    fn accept(
        &mut self,
        m: &Model,
        s: &mut State,
        t0: f64,
        h: f64,
        rem: f64,
        done: f64,
        dt: f64,
    ) -> f64 {
        for a in 0..2 {
            std::mem::swap(&mut self.x0[a], &mut self.xn[a]);
            std::mem::swap(&mut self.v0[a], &mut self.vn[a]);
            for (p, &i) in m.chains[a].order.iter().enumerate() {
                s.x[a][i] = self.x0[a][p];
                s.v[a][i] = self.v0[a][p];
            }
        }
        let done = if h == rem { dt } else { done + h };
        s.t = t0 + done;
        self.trace.h.push(h);
        self.trace.push(s);
        done
    }

    fn finish_counts(&mut self, accepted: usize, rejected: usize) {
        self.last_substeps = accepted;
        self.last_rejected = rejected;
        self.total_substeps += accepted as u64;
        self.total_rejected += rejected as u64;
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
    fn tableau_order_conditions() {
        use tableau::*;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-11;
        for (name, a) in [("explicit", &AE), ("implicit", &AI)] {
            for i in 0..STAGES {
                let row: f64 = a[i].iter().sum();
                assert!(close(row, C[i]), "{name} row {i}: {row} vs c = {}", C[i]);
            }
            // third order: Σb = 1, Σbc = 1/2, Σbc² = 1/3, Σb(Ac) = 1/6
            let bc: f64 = (0..STAGES).map(|i| B[i] * C[i]).sum();
            let bc2: f64 = (0..STAGES).map(|i| B[i] * C[i] * C[i]).sum();
            let bac: f64 = (0..STAGES)
                .map(|i| B[i] * (0..STAGES).map(|j| a[i][j] * C[j]).sum::<f64>())
                .sum();
            assert!(close(B.iter().sum(), 1.0) && close(bc, 0.5), "{name}");
            assert!(close(bc2, 1.0 / 3.0) && close(bac, 1.0 / 6.0), "{name}");
            // embedded second order
            let bhc: f64 = (0..STAGES).map(|i| BHAT[i] * C[i]).sum();
            assert!(close(BHAT.iter().sum(), 1.0) && close(bhc, 0.5), "{name}");
        }
        // coupling conditions of third order: Σ b_i a^E_ij c_j = Σ b_i a^I_ij c_j = 1/6 (above)
        // and stiff accuracy: the last implicit row is b
        assert_eq!(AI[3], B);
    }

    #[test]
    fn step_lands_on_dt_and_counts_its_substeps() {
        let mut s = scenario(PENTAGON);
        s.start = Start::Center([-12.0, -9.0]);
        s.obstacles = vec![Obstacle {
            center: [-6.0, -4.0],
            radius: 0.8,
        }];
        s.controller.nu_gain = 20.0;
        let m = Model::new(&s);
        let mut st = Model::initial_state(&s);
        let mut integ = Integrator::new(m.n);
        let r = Residual::zeros(m.n);
        let mut total = 0;
        for k in 1..=100 {
            integ.step(&m, &mut st, &r, 0.05).unwrap();
            assert!((st.t - k as f64 * 0.05).abs() < 1e-12, "t = {}", st.t);
            let tr = &integ.trace;
            assert_eq!(tr.states(), integ.last_substeps + 1);
            let h: f64 = tr.h.iter().sum();
            assert!((h - 0.05).abs() < 1e-12, "substeps sum to {h}");
            assert!(
                tr.h.iter()
                    .all(|&h| h > 0.0 && h <= s.sim.max_substep * (1.0 + 1e-12))
            );
            // the last stored state is the state
            let (p, v) = tr.at(integ.last_substeps, 2);
            assert_eq!(p, st.pos(2));
            assert_eq!(v, st.vel(2));
            total += integ.last_substeps as u64;
        }
        assert_eq!(total, integ.total_substeps);
    }

    #[test]
    fn inside_an_obstacle_only_stability_is_kept() {
        // Two co-leaders inside an obstacle: the control step takes about dt / h_contact
        // substeps (h_contact moves as the agents do; twice that, +2 for the landing, at
        // most) however tight the tolerances.
        let mut s = scenario("[formation]\nshape = [[0.0, 0.0], [1.0, 0.0]]\n");
        s.start = Start::Center([-30.0, 0.0]);
        s.obstacles = vec![Obstacle {
            center: [10.0, 10.0],
            radius: 2.0,
        }];
        s.controller.nu_gain = 40.0;
        s.sim.rtol = 1e-12;
        s.sim.atol = 1e-12;
        let m = Model::new(&s);
        let mut st = Model::initial_state(&s);
        // put both agents 0.5 m inside the boundary, at rest
        st.x = [vec![10.0, 11.0], vec![11.5, 11.5]];
        let mut integ = Integrator::new(m.n);
        let r = Residual::zeros(m.n);
        // the first control step (the agents move ≤ 5 cm: still inside)
        let mut g1 = [vec![0.0; 2], vec![0.0; 2]];
        let (h_contact, touching) = m.explicit_accel_and_rate(&st.x, &st.v, &r, &mut g1);
        assert!(touching);
        integ.step(&m, &mut st, &r, 0.05).unwrap();
        assert!(m.explicit_accel_and_rate(&st.x, &st.v, &r, &mut g1).1);
        let bound = 2 * (0.05 / h_contact).ceil() as usize + 2;
        assert!(
            integ.last_substeps <= bound,
            "{} substeps, bound {bound}",
            integ.last_substeps
        );
        assert!(st.is_finite());
    }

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
                controller: Gains {
                    nu_gain: 5.0,
                    ..Gains::default()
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
                    crate::geometry::norm(st.x[0][0] - o.center[0], st.x[1][0] - o.center[1])
                        - o.radius,
                );
            }
            let err = crate::geometry::norm(st.x[0][0], st.x[1][0]);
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
                .map(|i| {
                    crate::geometry::norm(st.x[0][i] - m.goal[0][i], st.x[1][i] - m.goal[1][i])
                })
                .fold(0.0, f64::max);
            assert!(err < 0.05, "dt {dt}: error {err}");
        }
    }
}
