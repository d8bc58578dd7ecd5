//! The closed-loop system: the model of one scenario, its state, the residual and the
//! forces (agent order, one environment).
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
//! The integrator of this split, ARK3(2)4L\[2\]SA under error control with ARS(2,2,2)
//! substeps in contacts, is [`crate::model::integrator`]. Its local error estimate y − ŷ is
//! passed through the error filter (I − γh J_I)⁻¹, J_I the Jacobian of the implicit part
//! above (`LaneWork::filter_error` there), before the weighted RMS norm judges it: the
//! stiff chain modes, which the L-stable stages damp anyway, then do not shrink the step.
//!
//! The forces here, in agent order, are the scalar assembly; the integrator assembles the
//! same forces in chain order for L environments in SIMD lanes, and a test there compares
//! the two on random states.

use crate::control;
use crate::geometry::Obstacle;
use crate::model::formation::{self, Chain};
use crate::scenario::{AvoidMode, Scenario};

/// The closed-loop model of one scenario, with everything precomputed. Treat it as read-only
/// once built: integrators and lane groups keep its constants in their own layout, keyed by
/// [`Model::id`]; for other parameters build another model ([`Model::new`]).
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
    /// Sensing range ρ (m; +∞: unlimited): only obstacles of clearance ≤ ρ enter ν.
    pub sensing_range: f64,
    /// u_max (m/s²; +∞: unlimited): the bound on each robot's commanded acceleration.
    pub u_max: f64,
    /// (b+α) on co-leaders, 0 elsewhere.
    damp_diag: Vec<f64>,
    /// bα on co-leaders, 0 elsewhere.
    spring_diag: Vec<f64>,
    /// A number no other model of this process has (a copy keeps it): lane groups repack a
    /// lane when its model's identity changes.
    id: u64,
    /// Largest substep h_max (s).
    pub max_substep: f64,
    /// Relative tolerance of the local error test (`sim.rtol`, at most
    /// `SATURATED_TOL` = 1e-8 under an actuator limit, as are
    /// the two atols).
    pub rtol: f64,
    /// Absolute tolerance of the local error test's positions (m).
    pub atol: f64,
    /// Absolute tolerance of the local error test's velocities (m/s): `sim.atol_velocity`,
    /// or `sim.atol`.
    pub atol_velocity: f64,
    /// The integrator's embedded ARK pair (`sim.method`).
    pub method: crate::scenario::Method,
    /// The substeps inside obstacles (`sim.contact_scheme`).
    pub contact_scheme: crate::scenario::ContactScheme,
    /// The factor of every tolerance of the error test in a contact (`sim.contact_tol_scale`).
    pub contact_tol_scale: f64,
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
    /// Disturbance acceleration per axis per agent (m/s², every agent, not saturated by
    /// u_max; empty or zeros: none).
    pub force: [Vec<f64>; 2],
}

impl Residual {
    /// The zero residual (the analytic law) for n agents.
    pub fn zeros(n: usize) -> Self {
        Residual {
            dnu: vec![0.0; n],
            accel: [vec![0.0; n], vec![0.0; n]],
            force: [vec![], vec![]],
        }
    }
    /// Reset to zero.
    pub fn clear(&mut self) {
        self.dnu.iter_mut().for_each(|z| *z = 0.0);
        self.accel
            .iter_mut()
            .chain(self.force.iter_mut())
            .for_each(|a| a.iter_mut().for_each(|z| *z = 0.0));
    }
}

impl Model {
    /// Build the model of a validated scenario (sides s_ik from its start positions).
    pub fn new(s: &Scenario) -> Self {
        let n = s.n();
        // with an actuator limit the tolerances are at most SATURATED_TOL
        let tol_cap = if s.actuator.u_max.is_finite() {
            crate::scenario::SATURATED_TOL
        } else {
            f64::INFINITY
        };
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
            sensing_range: s.sensing.range,
            u_max: s.actuator.u_max,
            damp_diag,
            spring_diag,
            id: {
                static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
                NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            },
            max_substep: s.sim.max_substep,
            rtol: s.sim.rtol.min(tol_cap),
            atol: s.sim.atol.min(tol_cap),
            atol_velocity: s.sim.atol_velocity.unwrap_or(s.sim.atol).min(tol_cap),
            method: s.sim.method,
            contact_scheme: s.sim.contact_scheme,
            contact_tol_scale: s.sim.contact_tol_scale,
        }
    }

    /// The model's identity (see `id`).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// (b+α) on co-leaders, 0 elsewhere.
    pub(crate) fn damp_diag(&self, i: usize) -> f64 {
        self.damp_diag[i]
    }

    /// bα on co-leaders, 0 elsewhere.
    pub(crate) fn spring_diag(&self, i: usize) -> f64 {
        self.spring_diag[i]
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
    #[inline(always)]
    pub fn nu(&self, i: usize, q: [f64; 2]) -> f64 {
        if !self.avoids[i] || self.nu_gain == 0.0 {
            return 0.0;
        }
        let range = self.sensing_range.is_finite().then_some(self.sensing_range);
        self.nu_gain * control::nu_unit(q, &self.obstacles, self.sides_of(i), self.nu_d_min, range)
    }

    /// The sensing range ρ when it is limited.
    #[inline]
    pub fn range(&self) -> Option<f64> {
        self.sensing_range.is_finite().then_some(self.sensing_range)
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
        let residual = self.is_coleader[i].then(|| (r.dnu[i], r.accel[0][i], r.accel[1][i]));
        let goal = [self.goal[0][i], self.goal[1][i]];
        control::explicit_accel(nu, residual, q, v, goal, self.alpha, self.inv_mass[i])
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
        if self.u_max.is_finite() {
            // the actuators' saturated control: ‖u_i/m_i‖ ≤ u_max
            for i in 0..self.n {
                let a = crate::geometry::norm(u[2 * i], u[2 * i + 1]) * self.inv_mass[i];
                if a > self.u_max {
                    let k = self.u_max / a;
                    u[2 * i] *= k;
                    u[2 * i + 1] *= k;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::integrator::Integrator;
    use crate::scenario::*;
    use nalgebra::DMatrix;

    fn scenario(text: &str) -> Scenario {
        Scenario::from_toml_str(text).unwrap()
    }

    const PENTAGON: &str =
        "[formation]\nshape = [[0.0, 0.0], [1.0, 0.6], [2.1, -0.3], [0.6, 1.9], [1.5, 1.2]]\n";

    #[test]
    fn tableau_order_conditions() {
        use crate::model::integrator::tableau::*;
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
        // Two co-leaders inside an obstacle, with the ARS contact substeps: the control
        // step takes about dt / h_contact substeps (h_contact moves as the agents do; twice
        // that, +2 for the landing, at most) however tight the tolerances.
        let mut s = scenario("[formation]\nshape = [[0.0, 0.0], [1.0, 0.0]]\n");
        s.sim.contact_scheme = crate::scenario::ContactScheme::Ars;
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
        let (h_contact, touching) = crate::model::integrator::contact_bound(&m, &st, &r);
        assert!(touching);
        integ.step(&m, &mut st, &r, 0.05).unwrap();
        assert!(crate::model::integrator::contact_bound(&m, &st, &r).1);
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
                sensing: Default::default(),
                actuator: Default::default(),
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
                min_clear = min_clear.min(o.clearance([st.x[0][0], st.x[1][0]]));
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
