//! Episode metrics, accumulated sample by sample (at every control step).
//!
//! | metric | definition |
//! |---|---|
//! | `final_goal_error` | max_i ‖q_i − C_i‖ at the last sample (m) |
//! | `min_pair_distance` | min over samples and pairs of ‖q_i − q_j‖ (m) |
//! | `min_obstacle_clearance` | min over samples, agents, obstacles of ‖q_i − O_k‖ − r_k (signed, m; +inf without obstacles) |
//! | `min_clearance_coleaders` / `_interior` | the same over co-leaders / interior agents only |
//! | `formation_error` | √(mean over samples of mean_i ‖(q_i − q̄) − (shape_i − mean shape)‖²) (m) |
//! | `time_to_converge` | first sample time after which max_i ‖q_i − C_i‖ < 0.05 m for good; None if never |
//! | `control_effort` | ∫ Σ_i ‖u_i‖² dt (trapezoid over samples) |
//! | `obstacle_contacts` | events: an (agent, obstacle) pair going from clearance > 0 to ≤ 0 |
//! | `agent_contacts` | events: a pair going from distance ≥ contact_distance to < contact_distance |
//! | `path_length` | mean over agents of Σ ‖q_i(t_{k+1}) − q_i(t_k)‖ (m) |
//!
//! Contacts are detected at the samples (every control step Δt), not between them.

use crate::dynamics::{Model, State};
use std::collections::HashSet;

/// Convergence tolerance of `time_to_converge` (m).
pub const CONVERGE_TOL: f64 = 0.05;

/// Aggregated metrics of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// See the module table.
    pub final_goal_error: f64,
    /// See the module table.
    pub min_pair_distance: f64,
    /// See the module table.
    pub min_obstacle_clearance: f64,
    /// See the module table.
    pub min_clearance_coleaders: f64,
    /// See the module table.
    pub min_clearance_interior: f64,
    /// See the module table.
    pub formation_error: f64,
    /// See the module table.
    pub time_to_converge: Option<f64>,
    /// See the module table.
    pub control_effort: f64,
    /// See the module table.
    pub obstacle_contacts: u64,
    /// Obstacle contact events of co-leaders.
    pub obstacle_contacts_coleaders: u64,
    /// Obstacle contact events of interior agents.
    pub obstacle_contacts_interior: u64,
    /// See the module table.
    pub agent_contacts: u64,
    /// See the module table.
    pub path_length: f64,
    /// Duration covered (s).
    pub duration: f64,
}

/// What one sample shows (used by the RL reward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Agents inside or on an obstacle now.
    pub agents_in_obstacle: u32,
    /// Pairs closer than the contact distance now.
    pub pairs_in_contact: u32,
    /// New obstacle contact events at this sample.
    pub new_obstacle_contacts: u32,
    /// New inter-agent contact events at this sample.
    pub new_agent_contacts: u32,
    /// Deepest penetration now (m, ≥ 0).
    pub max_penetration: f64,
    /// RMS formation deviation now (m).
    pub formation_error: f64,
    /// max_i ‖q_i − C_i‖ now.
    pub max_goal_error: f64,
    /// mean_i ‖q_i − C_i‖ now.
    pub mean_goal_error: f64,
    /// max_i ‖q̇_i‖ now.
    pub max_speed: f64,
    /// min clearance now.
    pub min_clearance: f64,
}

/// Accumulates [`Metrics`] over the samples of an episode.
#[derive(Debug, Clone)]
pub struct Accumulator {
    contact_distance: f64,
    samples: u64,
    t_last: f64,
    converged_since: Option<f64>,
    min_pair: f64,
    clear_co: f64,
    clear_in: f64,
    form_sq_sum: f64,
    effort: f64,
    prev_u2: Option<f64>,
    prev_t: f64,
    obs_events: u64,
    obs_events_co: u64,
    obs_events_in: u64,
    agent_events: u64,
    in_obstacle: Vec<bool>,
    pairs: HashSet<u64>,
    pairs_now: HashSet<u64>,
    sorted: Vec<usize>,
    prev_pos: Vec<[f64; 2]>,
    path: f64,
    last: Sample,
}

impl Accumulator {
    /// A fresh accumulator for `model`.
    pub fn new(model: &Model, contact_distance: f64) -> Self {
        Accumulator {
            contact_distance,
            samples: 0,
            t_last: 0.0,
            converged_since: None,
            min_pair: f64::INFINITY,
            clear_co: f64::INFINITY,
            clear_in: f64::INFINITY,
            form_sq_sum: 0.0,
            effort: 0.0,
            prev_u2: None,
            prev_t: 0.0,
            obs_events: 0,
            obs_events_co: 0,
            obs_events_in: 0,
            agent_events: 0,
            in_obstacle: vec![false; model.n * model.obstacles.len()],
            pairs: HashSet::new(),
            pairs_now: HashSet::new(),
            sorted: model.chains[0].order.clone(),
            prev_pos: Vec::new(),
            path: 0.0,
            last: Sample::default(),
        }
    }

    /// The last sample's figures.
    pub fn last(&self) -> &Sample {
        &self.last
    }

    /// Obstacle contact events so far (what `finish().obstacle_contacts` reports).
    pub fn obstacle_contacts(&self) -> u64 {
        self.obs_events
    }

    /// Record the sample at time `s.t`; `u2` is Σ_i ‖u_i‖² at that sample.
    pub fn observe(&mut self, m: &Model, s: &State, u2: f64) -> Sample {
        let n = m.n;
        let mut out = Sample {
            min_clearance: f64::INFINITY,
            ..Sample::default()
        };
        // goal error, speed
        let mut max_err: f64 = 0.0;
        let mut sum_err = 0.0;
        for i in 0..n {
            let e = crate::control::norm(s.x[0][i] - m.goal[0][i], s.x[1][i] - m.goal[1][i]);
            max_err = max_err.max(e);
            sum_err += e;
            out.max_speed = out
                .max_speed
                .max(crate::control::norm(s.v[0][i], s.v[1][i]));
        }
        out.max_goal_error = max_err;
        out.mean_goal_error = sum_err / n as f64;
        if max_err >= CONVERGE_TOL {
            self.converged_since = None;
        } else if self.converged_since.is_none() {
            self.converged_since = Some(s.t);
        }
        // formation error
        let cx = s.x[0].iter().sum::<f64>() / n as f64;
        let cy = s.x[1].iter().sum::<f64>() / n as f64;
        let mut fe = 0.0;
        for i in 0..n {
            let dx = s.x[0][i] - cx - m.rel_shape[0][i];
            let dy = s.x[1][i] - cy - m.rel_shape[1][i];
            fe += dx * dx + dy * dy;
        }
        fe /= n as f64;
        self.form_sq_sum += fe;
        out.formation_error = fe.sqrt();
        // obstacles
        let k = m.obstacles.len();
        for i in 0..n {
            let mut inside = false;
            for (j, o) in m.obstacles.iter().enumerate() {
                let c = crate::control::norm(s.x[0][i] - o.center[0], s.x[1][i] - o.center[1])
                    - o.radius;
                out.min_clearance = out.min_clearance.min(c);
                if m.is_coleader[i] {
                    self.clear_co = self.clear_co.min(c);
                } else {
                    self.clear_in = self.clear_in.min(c);
                }
                let now = c <= 0.0;
                if now {
                    inside = true;
                    out.max_penetration = out.max_penetration.max(-c);
                    if !self.in_obstacle[i * k + j] {
                        out.new_obstacle_contacts += 1;
                        self.obs_events += 1;
                        if m.is_coleader[i] {
                            self.obs_events_co += 1;
                        } else {
                            self.obs_events_in += 1;
                        }
                    }
                }
                self.in_obstacle[i * k + j] = now;
            }
            out.agents_in_obstacle += inside as u32;
        }
        // pairs: sweep along x (insertion sort keeps the nearly sorted order cheap)
        let xs = &s.x[0];
        let order = &mut self.sorted;
        for a in 1..order.len() {
            let mut b = a;
            while b > 0 && xs[order[b - 1]] > xs[order[b]] {
                order.swap(b - 1, b);
                b -= 1;
            }
        }
        self.pairs_now.clear();
        let cd = self.contact_distance;
        let mut best = f64::INFINITY;
        for a in 0..n {
            let i = order[a];
            for &j in &order[a + 1..] {
                let dx = xs[j] - xs[i];
                if dx >= best.max(cd) {
                    break;
                }
                let d = crate::control::norm(dx, s.x[1][j] - s.x[1][i]);
                best = best.min(d);
                if d < cd {
                    let (lo, hi) = if i < j { (i, j) } else { (j, i) };
                    self.pairs_now.insert(((lo as u64) << 32) | hi as u64);
                }
            }
        }
        self.min_pair = self.min_pair.min(best);
        out.pairs_in_contact = self.pairs_now.len() as u32;
        out.new_agent_contacts = self.pairs_now.difference(&self.pairs).count() as u32;
        self.agent_events += out.new_agent_contacts as u64;
        std::mem::swap(&mut self.pairs, &mut self.pairs_now);
        // path length
        if self.prev_pos.is_empty() {
            self.prev_pos = (0..n).map(|i| s.pos(i)).collect();
        } else {
            let mut p = 0.0;
            for i in 0..n {
                let q = s.pos(i);
                p += crate::control::norm(q[0] - self.prev_pos[i][0], q[1] - self.prev_pos[i][1]);
                self.prev_pos[i] = q;
            }
            self.path += p / n as f64;
        }
        // effort (trapezoid)
        if let Some(prev) = self.prev_u2 {
            self.effort += 0.5 * (s.t - self.prev_t) * (prev + u2);
        }
        self.prev_u2 = Some(u2);
        self.prev_t = s.t;
        self.samples += 1;
        self.t_last = s.t;
        self.last = out;
        out
    }

    /// The metrics so far.
    pub fn finish(&self) -> Metrics {
        Metrics {
            final_goal_error: self.last.max_goal_error,
            min_pair_distance: self.min_pair,
            min_obstacle_clearance: self.clear_co.min(self.clear_in),
            min_clearance_coleaders: self.clear_co,
            min_clearance_interior: self.clear_in,
            formation_error: if self.samples > 0 {
                (self.form_sq_sum / self.samples as f64).sqrt()
            } else {
                0.0
            },
            time_to_converge: self.converged_since,
            control_effort: self.effort,
            obstacle_contacts: self.obs_events,
            obstacle_contacts_coleaders: self.obs_events_co,
            obstacle_contacts_interior: self.obs_events_in,
            agent_contacts: self.agent_events,
            path_length: self.path,
            duration: self.t_last,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Two agents (both co-leaders), one obstacle of radius 1 at (10, 0); goals at (±0.5, 0).
    fn model() -> Model {
        let s = Scenario::from_toml_str(
            "[formation]\nshape = [[-0.5, 0.0], [0.5, 0.0]]\n[start]\ncenter = [0.0, 5.0]\n\
             [[obstacles]]\ncenter = [10.0, 0.0]\nradius = 1.0\n[sim]\ncontact_distance = 0.1\n",
        )
        .unwrap();
        Model::new(&s)
    }

    fn state(t: f64, p: [[f64; 2]; 2]) -> State {
        State {
            x: [vec![p[0][0], p[1][0]], vec![p[0][1], p[1][1]]],
            v: [vec![0.0, 0.0], vec![0.0, 0.0]],
            t,
        }
    }

    #[test]
    fn hand_made_rollout_gives_known_metrics() {
        let m = model();
        let mut acc = Accumulator::new(&m, 0.1);
        // t=0: far from goal; t=1: agent 1 inside the obstacle (clearance −0.5), agents 3 m
        // apart; t=2: agents 0.05 apart (contact), t=3 and t=4: at the goals.
        let traj = [
            state(0.0, [[-0.5, 3.0], [0.5, 3.0]]),
            state(1.0, [[6.5, 0.0], [9.5, 0.0]]),
            state(2.0, [[0.0, 0.0], [0.05, 0.0]]),
            state(3.0, [[-0.5, 0.0], [0.5, 0.0]]),
            state(4.0, [[-0.5, 0.0], [0.5, 0.0]]),
        ];
        let u2 = [4.0, 2.0, 0.0, 0.0, 0.0];
        for (s, &u) in traj.iter().zip(&u2) {
            acc.observe(&m, s, u);
        }
        let r = acc.finish();
        assert!((r.min_obstacle_clearance - (-0.5)).abs() < 1e-12, "{r:?}");
        assert_eq!(r.obstacle_contacts, 1);
        assert_eq!(r.obstacle_contacts_coleaders, 1);
        assert_eq!(r.obstacle_contacts_interior, 0);
        assert!(r.min_clearance_interior.is_infinite());
        assert!((r.min_pair_distance - 0.05).abs() < 1e-12);
        assert_eq!(r.agent_contacts, 1);
        assert_eq!(r.time_to_converge, Some(3.0));
        assert_eq!(r.final_goal_error, 0.0);
        // trapezoid: 0.5·1·(4+2) + 0.5·1·(2+0) = 4
        assert!((r.control_effort - 4.0).abs() < 1e-12);
        // formation error: relative shape deviations per sample
        // t0: 0; t1: agents at ±1.5 about the centroid → 1.0 each → 1; t2: ±0.025 → 0.475² ;
        let e2 = [0.0, 1.0, 0.475f64.powi(2), 0.0, 0.0];
        let want = (e2.iter().sum::<f64>() / 5.0).sqrt();
        assert!(
            (r.formation_error - want).abs() < 1e-12,
            "{} vs {want}",
            r.formation_error
        );
        // path length: mean over the two agents of the polyline lengths
        let d = |a: [f64; 2], b: [f64; 2]| crate::control::norm(a[0] - b[0], a[1] - b[1]);
        let p0 =
            d([-0.5, 3.0], [6.5, 0.0]) + d([6.5, 0.0], [0.0, 0.0]) + d([0.0, 0.0], [-0.5, 0.0]);
        let p1 =
            d([0.5, 3.0], [9.5, 0.0]) + d([9.5, 0.0], [0.05, 0.0]) + d([0.05, 0.0], [0.5, 0.0]);
        assert!((r.path_length - (p0 + p1) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn never_converging_gives_none_and_reentry_counts_twice() {
        let m = model();
        let mut acc = Accumulator::new(&m, 0.1);
        for (k, inside) in [false, true, false, true].iter().enumerate() {
            let x = if *inside { 9.5 } else { 7.0 };
            acc.observe(&m, &state(k as f64, [[-5.0, 0.0], [x, 0.0]]), 0.0);
        }
        let r = acc.finish();
        assert_eq!(r.time_to_converge, None);
        assert_eq!(r.obstacle_contacts, 2);
    }
}
