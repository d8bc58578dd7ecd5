//! Episode metrics, accumulated sample by sample (at every control step).
//!
//! | metric | definition |
//! |---|---|
//! | `final_goal_error` | max_i ‖q_i − C_i‖ at the last sample (m) |
//! | `min_pair_distance` | min over the trajectory and pairs of ‖q_i − q_j‖ (m) |
//! | `min_obstacle_clearance` | min over the trajectory, agents, obstacles of ‖q_i − O_k‖ − r_k (signed, m; +inf without obstacles) |
//! | `min_clearance_coleaders` / `_interior` | the same over co-leaders / interior agents only |
//! | `formation_error` | √(mean over samples of mean_i ‖(q_i − q̄) − (shape_i − mean shape)‖²) (m) |
//! | `time_to_converge` | first sample time after which max_i ‖q_i − C_i‖ < 0.05 m for good; None if never |
//! | `control_effort` | ∫ Σ_i ‖u_i‖² dt (trapezoid over samples) |
//! | `obstacle_contacts` | events: an (agent, obstacle) pair going from clearance > 0 to ≤ 0 |
//! | `agent_contacts` | events: a pair going from distance ≥ contact_distance to < contact_distance |
//! | `path_length` | mean over agents of Σ ‖q_i(t_{k+1}) − q_i(t_k)‖ over the samples (m) |
//! | `substeps_total` | integrator substeps accepted over the episode |
//! | `rejected_steps` | integrator substeps rejected by the error test over the episode |
//! | `saturated_fraction` | fraction of the simulated time in which some robot is saturated (‖a_i‖ > u_max): the accepted substeps whose start state has one, weighted by their length, over the duration; 0 with u_max = +∞ |
//!
//! Clearances, pair distances and contact events are taken over the whole trajectory, not
//! only at the samples: at every accepted integrator substep and at the minimum of the
//! substep's cubic Hermite interpolant of positions and velocities (the dense output). A
//! substep is examined only when a bound on how far the interpolant can move
//! (‖Δq‖ + (4/27)·h·(‖q̇_k‖ + ‖q̇_k+1‖), the largest value of the Hermite basis functions
//! being 4/27) allows it to reach a contact or a new minimum, so far-away agents cost
//! nothing. An excursion into an obstacle and out again within one substep counts as one
//! event.

use crate::geometry::{Cells, bounds, cmp_coord, dist, norm};
use crate::model::dynamics::{Model, State};
use crate::model::integrator::{Integrator, Trace};

/// Resolution (m) of the minima between samples: a substep is searched only if it could lower
/// a minimum by more than this (or reach a contact), so an agent hovering at the running
/// minimum distance does not trigger a search at every substep.
pub const MIN_RESOLUTION: f64 = 1e-6;
use std::collections::HashSet;

/// Convergence tolerance of `time_to_converge` (m).
pub const CONVERGE_TOL: f64 = 0.05;

/// A metric's value: a length or time, a count, or a time that may not exist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricValue {
    /// A real number.
    Real(f64),
    /// A count.
    Count(u64),
    /// A real number that may be absent (`time_to_converge` when it never converged).
    Maybe(Option<f64>),
}

impl MetricValue {
    /// As f64 (None → NaN).
    #[inline]
    pub fn as_f64(self) -> f64 {
        match self {
            MetricValue::Real(x) => x,
            MetricValue::Count(k) => k as f64,
            MetricValue::Maybe(x) => x.unwrap_or(f64::NAN),
        }
    }
}

impl From<f64> for MetricValue {
    fn from(x: f64) -> Self {
        MetricValue::Real(x)
    }
}
impl From<u64> for MetricValue {
    fn from(k: u64) -> Self {
        MetricValue::Count(k)
    }
}
impl From<Option<f64>> for MetricValue {
    fn from(x: Option<f64>) -> Self {
        MetricValue::Maybe(x)
    }
}

/// The kind name of a metric's type (see `METRIC_KINDS`).
pub trait MetricKind {
    /// "real", "count" or "maybe".
    const KIND: &'static str;
}
impl MetricKind for f64 {
    const KIND: &'static str = "real";
}
impl MetricKind for u64 {
    const KIND: &'static str = "count";
}
impl MetricKind for Option<f64> {
    const KIND: &'static str = "maybe";
}

/// The one list of metrics: the struct's fields, [`METRIC_NAMES`] and
/// [`Metrics::entries`] all come from it, so their order and names cannot drift.
macro_rules! metrics {
    ($($(#[$doc:meta])* $name:ident: $ty:ty => ($unit:literal, $meaning:literal),)*) => {
        /// Aggregated metrics of one episode (the module table defines each).
        #[derive(Debug, Clone, PartialEq)]
        pub struct Metrics {
            $($(#[$doc])* pub $name: $ty,)*
        }

        /// Metric names, in the order of [`Metrics::entries`] and [`metrics_vector`].
        pub const METRIC_NAMES: &[&str] = &[$(stringify!($name)),*];

        /// (name, unit, one-line meaning) of every metric, in [`METRIC_NAMES`] order.
        pub const METRIC_INFO: &[(&str, &str, &str)] = &[$((stringify!($name), $unit, $meaning)),*];

        /// The kind of every metric, in [`METRIC_NAMES`] order: "real", "count" (an integer)
        /// or "maybe" (a real number or None), so that a row of [`metrics_vector`] (counts
        /// as exact floats, None as NaN) can be read back into the typed values.
        pub const METRIC_KINDS: &[&str] = &[$(<$ty as MetricKind>::KIND),*];

        impl Metrics {
            /// (name, value) of every metric, in [`METRIC_NAMES`] order.
            pub fn entries(&self) -> [(&'static str, MetricValue); METRIC_COUNT] {
                [$((stringify!($name), MetricValue::from(self.$name))),*]
            }
        }
    };
}

metrics! {
    /// max_i ‖q_i − C_i‖ at the last sample (m).
    final_goal_error: f64 => ("m", "max_i |q_i - C_i| at the end"),
    /// Smallest pair distance (m).
    min_pair_distance: f64 => ("m", "min |q_i - q_j| over the run"),
    /// Smallest signed obstacle clearance (m).
    min_obstacle_clearance: f64 => ("m", "min |q_i - O_k| - r_k over the run (< 0: inside)"),
    /// The same over co-leaders (m).
    min_clearance_coleaders: f64 => ("m", "the same, co-leaders only"),
    /// The same over interior agents (m).
    min_clearance_interior: f64 => ("m", "the same, interior agents only"),
    /// RMS deviation from the desired shape (m).
    formation_error: f64 => ("m", "RMS deviation of the relative shape over the run"),
    /// Time after which the goal error stays below [`CONVERGE_TOL`] (s).
    time_to_converge: Option<f64> => ("s", "first time after which every agent stays within 5 cm of C_i"),
    /// ∫ Σ_i ‖u_i‖² dt.
    control_effort: f64 => ("N^2 s", "integral of sum_i |u_i|^2 dt"),
    /// Obstacle contact events.
    obstacle_contacts: u64 => ("", "events: an agent entering an obstacle"),
    /// Obstacle contact events of co-leaders.
    obstacle_contacts_coleaders: u64 => ("", "the same, co-leaders"),
    /// Obstacle contact events of interior agents.
    obstacle_contacts_interior: u64 => ("", "the same, interior agents"),
    /// Agent contact events.
    agent_contacts: u64 => ("", "events: a pair closer than sim.contact_distance"),
    /// Mean path length (m).
    path_length: f64 => ("m", "mean distance travelled per agent"),
    /// Duration covered (s).
    duration: f64 => ("s", "simulated time"),
    /// Integrator substeps accepted.
    substeps_total: u64 => ("", "integrator substeps accepted"),
    /// Integrator substeps rejected by the error test.
    rejected_steps: u64 => ("", "integrator substeps rejected by the error test"),
    /// Fraction of the simulated time during which some robot's commanded acceleration is
    /// saturated at u_max (0 without a limit).
    saturated_fraction: f64 => ("", "fraction of the time any robot is saturated at u_max"),
}

/// Number of metrics.
pub const METRIC_COUNT: usize = METRIC_NAMES.len();

/// The metrics as a vector in [`METRIC_NAMES`] order (None → NaN).
pub fn metrics_vector(m: &Metrics) -> [f64; METRIC_COUNT] {
    m.entries().map(|(_, v)| v.as_f64())
}

/// What one sample shows (used by the RL reward). The contact figures cover the control
/// step that ended at this sample, between samples included.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Agents inside or on an obstacle at any time during the step (or now).
    pub agents_in_obstacle: u32,
    /// Pairs closer than the contact distance at any time during the step (or now).
    pub pairs_in_contact: u32,
    /// New obstacle contact events during the step.
    pub new_obstacle_contacts: u32,
    /// New inter-agent contact events during the step.
    pub new_agent_contacts: u32,
    /// Deepest penetration during the step (m, ≥ 0).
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
    /// Per agent: its position in `sorted`.
    rank: Vec<u32>,
    /// Candidate pairs of the between-sample sweep, as (rank, rank) packed in a u64.
    candidates: Vec<u64>,
    /// Cell index of the agents at the samples (closest pair, pairs in contact).
    cells: Cells,
    /// Cell index of the agents at the start of a control step (pairs between samples).
    cells_step: Cells,
    prev_pos: Vec<[f64; 2]>,
    path: f64,
    last: Sample,
    substeps: u64,
    rejected: u64,
    /// Time (s) with a robot saturated.
    saturated: f64,
    /// Per agent: its travel bound over the current control step (m).
    reach: Vec<f64>,
    /// Per agent: touched an obstacle during the current control step.
    touched: Vec<bool>,
    /// Pairs in contact at some time during the current control step.
    pairs_step: HashSet<u64>,
    /// The current control step's chunks so far (see [`Accumulator::observe_chunk`]):
    /// obstacle events, deepest penetration, pair events, and whether any was read.
    step_obs_events: u32,
    step_pen: f64,
    step_pair_events: u32,
    step_open: bool,
    /// Pairs the between-sample sweep found in contact at the trace's last state.
    pairs_end: HashSet<u64>,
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
            rank: vec![0; model.n],
            candidates: Vec::new(),
            cells: Cells::new(),
            cells_step: Cells::new(),
            prev_pos: Vec::new(),
            path: 0.0,
            last: Sample::default(),
            substeps: 0,
            rejected: 0,
            saturated: 0.0,
            reach: vec![0.0; model.n],
            touched: vec![false; model.n],
            pairs_step: HashSet::new(),
            step_obs_events: 0,
            step_pen: 0.0,
            step_pair_events: 0,
            step_open: false,
            pairs_end: HashSet::new(),
        }
    }

    /// Obstacle contact events so far (what `finish().obstacle_contacts` reports).
    pub fn obstacle_contacts(&self) -> u64 {
        self.obs_events
    }

    /// Contact events so far, obstacle and inter-agent (`finish()`'s `obstacle_contacts +
    /// agent_contacts`).
    pub fn contacts(&self) -> u64 {
        self.obs_events + self.agent_events
    }

    /// Record the sample at time `s.t` alone (the initial sample, or a state reached without
    /// the integrator); `u2` is Σ_i ‖u_i‖² at that sample.
    pub fn observe(&mut self, m: &Model, s: &State, u2: f64) -> Sample {
        self.sample(m, s, u2, false)
    }

    /// Record the sample at the end of a control step taken by `integ` (whose trace holds
    /// the step's substeps, ending at `s`): contacts and minima between the samples
    /// included, see the module documentation.
    pub fn observe_step(&mut self, m: &Model, s: &State, u2: f64, integ: &Integrator) -> Sample {
        self.between(m, integ);
        self.step_open = false;
        let (new_obs, pen, new_pairs) =
            (self.step_obs_events, self.step_pen, self.step_pair_events);
        if integ.last_substeps == 0 {
            return self.sample(m, s, u2, false);
        }
        let mut out = self.sample(m, s, u2, true);
        out.agents_in_obstacle = self.touched.iter().filter(|&&t| t).count() as u32;
        out.new_obstacle_contacts = new_obs;
        out.max_penetration = out.max_penetration.max(pen);
        for &p in &self.pairs {
            self.pairs_step.insert(p);
        }
        out.pairs_in_contact = self.pairs_step.len() as u32;
        out.new_agent_contacts = new_pairs;
        self.agent_events += new_pairs as u64;
        self.last = out;
        out
    }

    /// A full chunk of a control step taken in chunks (`Integrator::step_streamed`): its
    /// substeps between the samples are read as those of a whole step are, and the pairs in
    /// contact at its last state, found as at a sample, become the next chunk's start (a
    /// pair in contact there that was not at the chunk's start and that the sweep did not
    /// see, closer than the contact distance by less than [`MIN_RESOLUTION`], enters
    /// there). The control step's sample
    /// ([`Accumulator::observe_step`], after its last chunk) reports the whole step.
    pub fn observe_chunk(&mut self, m: &Model, integ: &Integrator) {
        self.between(m, integ);
        let tr = &integ.trace;
        let last = tr.states() - 1;
        let n = tr.n;
        let (xs, ys) = (&tr.x[0][last * n..], &tr.x[1][last * n..]);
        let best = self.closest_and_contacts(xs, ys);
        self.min_pair = self.min_pair.min(best);
        // in contact at the chunk's start, or seen in contact at its end by the sweep
        let (start, end) = (&self.pairs, &self.pairs_end);
        let entered: Vec<u64> = (self.pairs_now.iter())
            .filter(|p| !start.contains(p) && !end.contains(p))
            .copied()
            .collect();
        self.agent_events += entered.len() as u64;
        self.step_pair_events += entered.len() as u32;
        self.pairs_step.extend(entered);
        std::mem::swap(&mut self.pairs, &mut self.pairs_now);
    }

    /// The substeps between the samples that the trace holds (a control step, or a chunk
    /// of one): counts, contact events, minima, into the control step's figures.
    fn between(&mut self, m: &Model, integ: &Integrator) {
        let tr = &integ.trace;
        self.substeps += integ.chunk_substeps as u64;
        self.rejected += integ.chunk_rejected as u64;
        self.saturated += integ.chunk_saturated;
        if !self.step_open {
            self.step_open = true;
            self.touched.iter_mut().for_each(|t| *t = false);
            self.pairs_step.clear();
            (self.step_obs_events, self.step_pen, self.step_pair_events) = (0, 0.0, 0);
        }
        if tr.states() < 2 {
            return;
        }
        let (new_obs, pen) = self.between_obstacles(m, tr);
        let new_pairs = self.between_pairs(tr);
        self.step_obs_events += new_obs;
        self.step_pen = self.step_pen.max(pen);
        self.step_pair_events += new_pairs;
    }

    /// Obstacles between the samples of one control step (or chunk): events, minima, and
    /// the agents that touched (into `self.touched`, which also gets the agents inside at
    /// the end).
    fn between_obstacles(&mut self, m: &Model, tr: &Trace) -> (u32, f64) {
        let n = m.n;
        let k = m.obstacles.len();
        let states = tr.states();
        // travel bound of every agent over the step
        for i in 0..n {
            let (p0, _) = tr.at(0, i);
            let mut reach: f64 = 0.0;
            for s in 0..states - 1 {
                let (pa, va) = tr.at(s, i);
                let (pb, vb) = tr.at(s + 1, i);
                let r = substep_reach(pa, va, pb, vb, tr.h[s]);
                reach = reach.max(dist(pa, p0) + r);
            }
            self.reach[i] = reach;
        }
        let (mut events, mut pen) = (0u32, 0.0f64);
        for i in 0..n {
            let co = m.is_coleader[i];
            for (j, o) in m.obstacles.iter().enumerate() {
                let gmin = if co { self.clear_co } else { self.clear_in };
                let (p0, _) = tr.at(0, i);
                let c0 = o.clearance(p0);
                let lb = c0 - self.reach[i];
                let mut ins = self.in_obstacle[i * k + j];
                if lb > 0.0 && lb >= gmin - MIN_RESOLUTION && !ins {
                    continue; // cannot touch, cannot lower the minimum
                }
                let mut lo = f64::INFINITY;
                let mut ca = c0;
                for s in 0..states - 1 {
                    let (pa, va) = tr.at(s, i);
                    let (pb, vb) = tr.at(s + 1, i);
                    let cb = o.clearance(pb);
                    let r = substep_reach(pa, va, pb, vb, tr.h[s]);
                    let g = lo.min(gmin) - MIN_RESOLUTION;
                    let low = if (ca - r > 0.0 && ca - r >= g) || !turns(pa, va, pb, vb, o.center) {
                        ca.min(cb)
                    } else {
                        hermite_min_dist(pa, va, pb, vb, tr.h[s], o.center) - o.radius
                    };
                    lo = lo.min(low);
                    if low <= 0.0 {
                        self.touched[i] = true;
                        pen = pen.max(-low);
                        if !ins {
                            events += 1;
                            self.obs_events += 1;
                            if co {
                                self.obs_events_co += 1;
                            } else {
                                self.obs_events_in += 1;
                            }
                        }
                    }
                    ins = cb <= 0.0;
                    ca = cb;
                }
                if co {
                    self.clear_co = self.clear_co.min(lo);
                } else {
                    self.clear_in = self.clear_in.min(lo);
                }
                self.in_obstacle[i * k + j] = ins;
            }
        }
        (events, pen)
    }

    /// Pairs between the samples of one control step: events, the minimum distance, and the
    /// pairs in contact at some time (into `self.pairs_step`). Uses `self.reach`.
    fn between_pairs(&mut self, tr: &Trace) -> u32 {
        let states = tr.states();
        self.pairs_end.clear();
        let cd = self.contact_distance;
        let thr = cd.max(self.min_pair);
        let rmax = self.reach.iter().fold(0.0f64, |a, &b| a.max(b));
        self.pair_candidates(tr, thr, rmax);
        let order = &self.sorted;
        let mut events = 0u32;
        for &c in &self.candidates {
            let (i, j) = (order[(c >> 32) as usize], order[c as u32 as usize]);
            let (lo_i, hi_i) = if i < j { (i, j) } else { (j, i) };
            let key = ((lo_i as u64) << 32) | hi_i as u64;
            let mut inc = self.pairs.contains(&key);
            let diff = |s: usize| {
                let (p, v) = tr.at(s, i);
                let (q, w) = tr.at(s, j);
                ([p[0] - q[0], p[1] - q[1]], [v[0] - w[0], v[1] - w[1]])
            };
            let (mut da, mut dva) = diff(0);
            for s in 0..states - 1 {
                let (db, dvb) = diff(s + 1);
                let r = substep_reach(da, dva, db, dvb, tr.h[s]);
                let na = norm2(da);
                let low = if na - r >= cd.max(self.min_pair - MIN_RESOLUTION)
                    || !turns(da, dva, db, dvb, [0.0, 0.0])
                {
                    na.min(norm2(db))
                } else {
                    hermite_min_dist(da, dva, db, dvb, tr.h[s], [0.0, 0.0])
                };
                self.min_pair = self.min_pair.min(low);
                if low < cd {
                    self.pairs_step.insert(key);
                    if !inc {
                        events += 1;
                    }
                }
                inc = norm2(db) < cd;
                da = db;
                dva = dvb;
            }
            if inc {
                self.pairs_end.insert(key);
            }
        }
        events
    }

    /// The pairs the sweep along x of one control step examines, in its order, into
    /// `self.candidates` as (rank i, rank j) (ranks in x order at the step's start, in
    /// `self.sorted`): i before j in x order, closer in x than `thr + 2·rmax`, and possibly
    /// closer than `thr` during the step (start distance minus both travel bounds). The order
    /// matters: the minimum found so far decides how each pair is searched.
    ///
    /// Each such pair is closer than `thr + 2·rmax` (+ rounding, far below MIN_RESOLUTION), so
    /// cells of that side hold them all: O(n log n + P), P the pairs in adjacent cells.
    fn pair_candidates(&mut self, tr: &Trace, thr: f64, rmax: f64) {
        let n = tr.n;
        let xs = &tr.x[0][..n];
        let ys = &tr.x[1][..n];
        sort_by_x(&mut self.sorted, xs);
        for (a, &i) in self.sorted.iter().enumerate() {
            self.rank[i] = a as u32;
        }
        let reach = thr + 2.0 * rmax;
        self.cells_step.build(xs, ys, reach + MIN_RESOLUTION);
        let (rank, reach_of, cand) = (&self.rank, &self.reach, &mut self.candidates);
        cand.clear();
        self.cells_step.for_each_pair(|i, j| {
            let (i, j) = if rank[i] < rank[j] { (i, j) } else { (j, i) };
            if xs[j] - xs[i] >= reach {
                return;
            }
            let (pi, _) = tr.at(0, i);
            let (pj, _) = tr.at(0, j);
            if dist(pi, pj) - reach_of[i] - reach_of[j] >= thr - MIN_RESOLUTION {
                return;
            }
            cand.push(((rank[i] as u64) << 32) | rank[j] as u64);
        });
        cand.sort_unstable();
    }

    /// The closest distance between two agents at positions (xs, ys) (+inf for fewer than
    /// two), and the pairs closer than the contact distance (into `self.pairs_now`), from
    /// cells of a side that the closest distance is found at or below: every pair at most
    /// the side apart is in adjacent cells, so then the closest one is, and every pair in
    /// contact. Exact, in O(n log n + P), P the pairs in adjacent cells (O(n) at a side of
    /// the order of the closest distance, by packing).
    fn closest_and_contacts(&mut self, xs: &[f64], ys: &[f64]) -> f64 {
        let n = xs.len();
        let cd = self.contact_distance;
        self.pairs_now.clear();
        if n < 2 {
            return f64::INFINITY;
        }
        let mut side = first_side(&self.sorted, xs, ys, cd);
        loop {
            self.cells.build(xs, ys, side);
            let pairs = &mut self.pairs_now;
            pairs.clear();
            let mut best = f64::INFINITY;
            self.cells.for_each_pair(|i, j| {
                let d = norm(xs[j] - xs[i], ys[j] - ys[i]);
                best = best.min(d);
                if d < cd {
                    let (lo, hi) = if i < j { (i, j) } else { (j, i) };
                    pairs.insert(((lo as u64) << 32) | hi as u64);
                }
            });
            if best <= side {
                return best;
            }
            side *= 2.0; // no pair within the side: the closest is farther out
        }
    }

    fn sample(&mut self, m: &Model, s: &State, u2: f64, counted: bool) -> Sample {
        let n = m.n;
        let mut out = Sample {
            min_clearance: f64::INFINITY,
            ..Sample::default()
        };
        // goal error, speed
        let mut max_err: f64 = 0.0;
        let mut sum_err = 0.0;
        for i in 0..n {
            let e = crate::geometry::norm(s.x[0][i] - m.goal[0][i], s.x[1][i] - m.goal[1][i]);
            max_err = max_err.max(e);
            sum_err += e;
            out.max_speed = out
                .max_speed
                .max(crate::geometry::norm(s.v[0][i], s.v[1][i]));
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
                let c = o.clearance([s.x[0][i], s.x[1][i]]);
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
                    if !counted && !self.in_obstacle[i * k + j] {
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
            if counted && inside {
                self.touched[i] = true;
            }
        }
        // pairs: the closest distance and the pairs in contact
        let (xs, ys) = (&s.x[0], &s.x[1]);
        sort_by_x(&mut self.sorted, xs); // the between-sample sweep's order
        let best = self.closest_and_contacts(xs, ys);
        self.min_pair = self.min_pair.min(best);
        out.pairs_in_contact = self.pairs_now.len() as u32;
        if !counted {
            out.new_agent_contacts = self.pairs_now.difference(&self.pairs).count() as u32;
            self.agent_events += out.new_agent_contacts as u64;
        }
        std::mem::swap(&mut self.pairs, &mut self.pairs_now);
        // path length
        if self.prev_pos.is_empty() {
            self.prev_pos = (0..n).map(|i| s.pos(i)).collect();
        } else {
            let mut p = 0.0;
            for i in 0..n {
                let q = s.pos(i);
                p += crate::geometry::norm(q[0] - self.prev_pos[i][0], q[1] - self.prev_pos[i][1]);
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
            substeps_total: self.substeps,
            rejected_steps: self.rejected,
            saturated_fraction: if self.t_last > 0.0 {
                (self.saturated / self.t_last).min(1.0)
            } else {
                0.0
            },
        }
    }
}

/// Re-sort agent indices by x, stably (equal abscissae keep their order). The order of the
/// last sample is nearly sorted, so insertion sort finishes in O(n) swaps; past 8n swaps
/// (an order far from sorted, e.g. a rotated grid's columns) a merge sort takes over, which
/// gives the same order (insertion swaps only strictly inverted neighbours, so equal
/// abscissae keep their relative order either way): O(n log n) at worst.
fn sort_by_x(order: &mut [usize], xs: &[f64]) {
    let mut budget = 8 * order.len();
    for a in 1..order.len() {
        let mut b = a;
        while b > 0 && xs[order[b - 1]] > xs[order[b]] {
            order.swap(b - 1, b);
            b -= 1;
            if budget == 0 {
                order.sort_by(|&i, &j| cmp_coord(xs[i], xs[j]));
                return;
            }
            budget -= 1;
        }
    }
}

/// The first cell side of the closest-pair search of a sample: the contact distance, or,
/// if larger, the smaller of the closest distance between neighbours in x order (a real
/// pair distance, so the closest one is at most that: one round) and twice the side at
/// which the agents' bounding box holds one agent per cell (x neighbours far apart, e.g. in
/// a turned grid: a few agents per cell). The search doubles it until a pair within the
/// side shows up.
fn first_side(order: &[usize], xs: &[f64], ys: &[f64], cd: f64) -> f64 {
    let n = order.len();
    let mut upper = f64::INFINITY;
    for w in order.windows(2) {
        upper = upper.min(norm(xs[w[1]] - xs[w[0]], ys[w[1]] - ys[w[0]]));
    }
    let ([x0, x1], [y0, y1]) = bounds(xs, ys);
    let (w, h) = (x1 - x0, y1 - y0);
    let dense = ((w * h) / n as f64).sqrt().max(w.max(h) / n as f64);
    let side = cd.max(upper.min(2.0 * dense));
    if side > 0.0 {
        side
    } else {
        dense.max(f64::MIN_POSITIVE)
    }
}

#[inline]
fn norm2(d: [f64; 2]) -> f64 {
    norm(d[0], d[1])
}

/// A bound on how far the cubic Hermite interpolant of a substep of length h moves from its
/// start: ‖Δp‖ + (4/27)·h·(‖v_a‖ + ‖v_b‖).
#[inline]
fn substep_reach(pa: [f64; 2], va: [f64; 2], pb: [f64; 2], vb: [f64; 2], h: f64) -> f64 {
    dist(pa, pb) + (4.0 / 27.0) * h * (norm2(va) + norm2(vb))
}

/// Whether the distance to `o` along the substep falls at its start and rises at its end:
/// only then can its minimum lie strictly inside the substep (the interpolant of an accepted
/// substep turns by a small angle, so the squared distance along it is unimodal); otherwise
/// the minimum is at an end.
#[inline]
fn turns(pa: [f64; 2], va: [f64; 2], pb: [f64; 2], vb: [f64; 2], o: [f64; 2]) -> bool {
    let da = (pa[0] - o[0]) * va[0] + (pa[1] - o[1]) * va[1];
    let db = (pb[0] - o[0]) * vb[0] + (pb[1] - o[1]) * vb[1];
    da < 0.0 && db > 0.0
}

/// Cubic Hermite interpolant of a substep at s ∈ [0, 1].
#[inline]
pub fn hermite(pa: [f64; 2], va: [f64; 2], pb: [f64; 2], vb: [f64; 2], h: f64, s: f64) -> [f64; 2] {
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    [
        h00 * pa[0] + h10 * h * va[0] + h01 * pb[0] + h11 * h * vb[0],
        h00 * pa[1] + h10 * h * va[1] + h01 * pb[1] + h11 * h * vb[1],
    ]
}

/// The minimum over s ∈ [0, 1] of ‖H(s) − o‖ for the substep's Hermite interpolant H: nine
/// samples, then golden-section search around the best one.
pub fn hermite_min_dist(
    pa: [f64; 2],
    va: [f64; 2],
    pb: [f64; 2],
    vb: [f64; 2],
    h: f64,
    o: [f64; 2],
) -> f64 {
    let f = |s: f64| dist(hermite(pa, va, pb, vb, h, s), o);
    const K: usize = 8;
    let mut best = (f64::INFINITY, 0usize);
    for q in 0..=K {
        let d = f(q as f64 / K as f64);
        if d < best.0 {
            best = (d, q);
        }
    }
    let mut lo = (best.1.max(1) - 1) as f64 / K as f64;
    let mut hi = (best.1 + 1).min(K) as f64 / K as f64;
    const R: f64 = 0.618_033_988_749_894_8;
    let mut x1 = hi - R * (hi - lo);
    let mut x2 = lo + R * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..24 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - R * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + R * (hi - lo);
            f2 = f(x2);
        }
    }
    best.0.min(f1).min(f2)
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

    /// A model of n agents (an n-agent line: only n matters to the pair searches).
    fn model_n(n: usize) -> Model {
        let shape: Vec<String> = (0..n).map(|i| format!("[{}.0, 0.0]", i)).collect();
        let s = Scenario::from_toml_str(&format!(
            "[formation]\nshape = [{}]\n[start]\ncenter = [0.0, 5.0]\n",
            shape.join(", ")
        ))
        .unwrap();
        Model::new(&s)
    }

    /// xorshift64: uniform in [0, 1).
    fn uniform(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Point sets that stress a pair search: uniform, a grid (ties on both axes), a turned
    /// grid (x neighbours far apart), two far clusters, a line, coincident points.
    fn layouts(seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
        let mut r = seed | 1;
        let mut out = Vec::new();
        for n in [2usize, 3, 17, 100, 400] {
            let k = (n as f64).sqrt().ceil() as usize;
            let mut sets: Vec<Vec<[f64; 2]>> = vec![
                (0..n)
                    .map(|_| [uniform(&mut r) * 10.0, uniform(&mut r) * 10.0])
                    .collect(),
                (0..n)
                    .map(|i| [(i % k) as f64 * 0.5, (i / k) as f64 * 0.5])
                    .collect(),
                (0..n)
                    .map(|i| {
                        let (a, b) = ((i % k) as f64, (i / k) as f64);
                        let t: f64 = 0.01;
                        [a * t.cos() - b * t.sin(), a * t.sin() + b * t.cos()]
                    })
                    .collect(),
                (0..n)
                    .map(|i| {
                        let c = if i % 2 == 0 { 0.0 } else { 1e4 };
                        [c + uniform(&mut r) * 1e-3, uniform(&mut r) * 1e-3]
                    })
                    .collect(),
                (0..n).map(|i| [i as f64 * 0.3, 2.0]).collect(),
            ];
            let mut dup: Vec<[f64; 2]> =
                (0..n).map(|_| [uniform(&mut r), uniform(&mut r)]).collect();
            dup[n - 1] = dup[0];
            sets.push(dup);
            // small random motions of each (the nearly sorted orders of a rollout)
            for set in sets {
                out.push(split(&set));
                let moved: Vec<[f64; 2]> = set
                    .iter()
                    .map(|p| {
                        [
                            p[0] + 0.05 * (uniform(&mut r) - 0.5),
                            p[1] + 0.05 * (uniform(&mut r) - 0.5),
                        ]
                    })
                    .collect();
                out.push(split(&moved));
            }
        }
        out
    }

    fn split(set: &[[f64; 2]]) -> (Vec<f64>, Vec<f64>) {
        set.iter().map(|p| (p[0], p[1])).unzip()
    }

    #[test]
    fn closest_pair_and_contacts_equal_brute_force() {
        for (k, (xs, ys)) in layouts(7).into_iter().enumerate() {
            let n = xs.len();
            let m = model_n(n);
            for cd in [0.0, 0.1, 0.7, 50.0] {
                let mut acc = Accumulator::new(&m, cd);
                for _ in 0..2 {
                    // twice: the second build starts from the first one's order
                    sort_by_x(&mut acc.sorted, &xs);
                    let best = acc.closest_and_contacts(&xs, &ys);
                    let (mut want, mut pairs) = (f64::INFINITY, HashSet::new());
                    for i in 0..n {
                        for j in i + 1..n {
                            let d = norm(xs[j] - xs[i], ys[j] - ys[i]);
                            want = want.min(d);
                            if d < cd {
                                pairs.insert(((i as u64) << 32) | j as u64);
                            }
                        }
                    }
                    assert_eq!(best.to_bits(), want.to_bits(), "layout {k}, cd {cd}");
                    assert_eq!(acc.pairs_now, pairs, "layout {k}, cd {cd}");
                }
            }
        }
    }

    #[test]
    fn between_sample_candidates_equal_the_full_sweep() {
        let mut r = 99u64;
        for (k, (xs, ys)) in layouts(3).into_iter().enumerate() {
            let n = xs.len();
            let m = model_n(n);
            let mut acc = Accumulator::new(&m, 0.1);
            // a trace of one substep: the layout, then a small motion
            let mut tr = Trace {
                n,
                h: vec![0.01],
                x: [xs.clone(), ys.clone()],
                v: [vec![0.0; 2 * n], vec![0.0; 2 * n]],
            };
            for i in 0..n {
                tr.x[0].push(xs[i] + 0.01);
                tr.x[1].push(ys[i]);
            }
            for (thr, spread) in [(0.1, 0.0), (0.5, 0.02), (0.3, 0.3), (f64::INFINITY, 0.01)] {
                for i in 0..n {
                    acc.reach[i] = spread * uniform(&mut r);
                }
                let rmax = acc.reach.iter().fold(0.0f64, |a, &b| a.max(b));
                acc.pair_candidates(&tr, thr, rmax);
                // the sweep along x of every pair, in x order, without the early exit
                let order = acc.sorted.clone();
                let mut want = Vec::new();
                for a in 0..n {
                    for b in a + 1..n {
                        let (i, j) = (order[a], order[b]);
                        if xs[j] - xs[i] >= thr + 2.0 * rmax {
                            continue;
                        }
                        let d = dist([xs[i], ys[i]], [xs[j], ys[j]]);
                        if d - acc.reach[i] - acc.reach[j] >= thr - MIN_RESOLUTION {
                            continue;
                        }
                        want.push(((a as u64) << 32) | b as u64);
                    }
                }
                assert_eq!(acc.candidates, want, "layout {k}, thr {thr}");
                for w in order.windows(2) {
                    assert!(xs[w[0]] <= xs[w[1]]);
                }
            }
        }
    }

    #[test]
    fn sort_by_x_is_the_stable_sort_past_its_swap_budget() {
        let mut r = 5u64;
        for n in [1usize, 2, 50, 300] {
            // ties (a few distinct abscissae, ±0) and a reversed order (n² / 2 swaps)
            let xs: Vec<f64> = (0..n)
                .map(|i| match i % 4 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => (uniform(&mut r) * 5.0).floor(),
                })
                .collect();
            let mut rev: Vec<usize> = (0..n).rev().collect();
            let mut want = rev.clone();
            want.sort_by(|&i, &j| cmp_coord(xs[i], xs[j]));
            sort_by_x(&mut rev, &xs);
            assert_eq!(rev, want);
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
        let d = |a: [f64; 2], b: [f64; 2]| crate::geometry::norm(a[0] - b[0], a[1] - b[1]);
        let p0 =
            d([-0.5, 3.0], [6.5, 0.0]) + d([6.5, 0.0], [0.0, 0.0]) + d([0.0, 0.0], [-0.5, 0.0]);
        let p1 =
            d([0.5, 3.0], [9.5, 0.0]) + d([9.5, 0.0], [0.05, 0.0]) + d([0.05, 0.0], [0.5, 0.0]);
        assert!((r.path_length - (p0 + p1) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn hermite_interpolant_and_its_minimum() {
        // a cubic through (0,0) → (1,0) with end velocities: endpoints reproduced
        let (pa, va, pb, vb, h) = ([0.0, 0.0], [1.0, 2.0], [1.0, 0.0], [1.0, -2.0], 1.0);
        assert_eq!(hermite(pa, va, pb, vb, h, 0.0), pa);
        let e = hermite(pa, va, pb, vb, h, 1.0);
        assert!(dist(e, pb) < 1e-15);
        // the minimum distance to a point matches a fine scan, and is never above it
        let o = [0.5, 0.9];
        let scan = (0..=100_000)
            .map(|k| dist(hermite(pa, va, pb, vb, h, k as f64 / 1e5), o))
            .fold(f64::INFINITY, f64::min);
        let m = hermite_min_dist(pa, va, pb, vb, h, o);
        assert!(m <= scan + 1e-12 && m > scan - 1e-9, "{m} vs {scan}");
        // the reach bound holds along the curve
        let r = substep_reach(pa, va, pb, vb, h);
        for k in 0..=1000 {
            let q = hermite(pa, va, pb, vb, h, k as f64 / 1e3);
            assert!(dist(q, pa) <= r + 1e-12);
        }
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
