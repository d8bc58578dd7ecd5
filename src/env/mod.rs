//! One RL episode on top of the engine: residual actions on the co-leaders, observations,
//! reward and termination. Knows nothing of Gymnasium; `fvsa_env.envs` wraps it.
//!
//! Actions (per co-leader slot, in [−1, 1], clipped): `Nu` — Δν_j = scale · a_j added to
//! the analytic ν_j (keeps the Lyapunov structure); `Accel` — an acceleration residual
//! scale · (a_x, a_y) (m/s²) added to u_j/m_j. Zero action = the analytic law exactly.
//!
//! Observation per slot (`OBS_BASE + OBS_PER_OBSTACLE·k` floats, each clipped to ±[`OBS_BOUND`]):
//!
//! | index | feature | scale |
//! |---|---|---|
//! | 0, 1 | goal error e_j = q_j − C_j | /10 m |
//! | 2, 3 | velocity q̇_j | /2 m/s |
//! | 4, 5 | R_j = q̇_j + α e_j | /10 m/s |
//! | 6 | analytic ν_j | asinh(ν)/4 |
//! | 7 | slot active (1) or padding (0) | — |
//! | 8 + 6m … | m-th nearest sensed obstacle (by clearance): O − q_j (/10 m, 2), r (/5 m), clearance ‖q_j − O‖ − r (/5 m), side s_jm, present (1/0) | |
//!
//! With `observation = "lidar"` the obstacle blocks are replaced by `lidar_rays` floats: ray
//! m at angle 2πm/rays (world frame) from the observed position, the distance to the first
//! obstacle boundary along it over `lidar_range`, in [0, 1] (1: nothing within range).
//!
//! With a sensing range ρ (`sensing_range`, `sensing.range`), an obstacle of clearance > ρ
//! is not sensed: it is neither in ν_j (index 6) nor among the nearest obstacles, whose
//! blocks past the sensed ones are padding (all zeros, present = 0).
//!
//! With `randomize_mass`, `randomize_spring` or `randomize_radius` above 1, each episode's
//! scenario ([`Env::scenario`]) holds its own drawn masses, link constants and obstacle
//! radii (see `randomize`): `simulate` of it replays the episode's zero-action trajectory.

mod batch;
mod config;
mod randomize;

pub use batch::{Batch, BatchOut};
pub use config::{
    ActionMode, DEFAULT_ACCEL_RESIDUAL_SCALE, DEFAULT_MAX_EPISODE_STEPS, DEFAULT_NU_RESIDUAL_SCALE,
    EnvConfig, RewardWeights, Source, env_defaults,
};

use crate::error::{Error, Result};
use crate::model::dynamics::{Model, Residual, State};
use crate::model::integrator::Integrator;
use crate::model::integrator::Lane;
use crate::model::metrics::{Accumulator, Metrics, Sample};
use crate::presets::{self, FieldRng};
use crate::scenario::Scenario;
use rand::Rng;

/// Mixed into a reset seed to seed the episode-seed stream (decorrelates it from the field).
pub const STREAM_SALT: u64 = 0x9E37_79B9_7F4A_7C15;
/// Mixed into an episode seed to seed the episode's perturbations (`config::Noise`).
pub const NOISE_SALT: u64 = 0xD1B5_4A32_D192_ED03;

/// The lidar of a robot at q: per ray m at angle 2πm/rays (world frame, from +x,
/// counter-clockwise), the distance to the first obstacle boundary along it over `range`,
/// in [0, 1] (1: nothing within range; 0 from inside an obstacle).
fn lidar(
    q: [f64; 2],
    obstacles: &[crate::geometry::Obstacle],
    rays: usize,
    range: f64,
    out: &mut [f32],
) {
    for (m, r) in out.iter_mut().enumerate() {
        let th = std::f64::consts::TAU * m as f64 / rays as f64;
        let d = [libm::cos(th), libm::sin(th)];
        let mut t_min = range;
        for o in obstacles {
            // |q + t d − O|² = r²: t² + 2 b t + c = 0, b = d·(q − O), c = |q − O|² − r²
            let w = [q[0] - o.center[0], q[1] - o.center[1]];
            let b = d[0] * w[0] + d[1] * w[1];
            let c = w[0] * w[0] + w[1] * w[1] - o.radius * o.radius;
            if c <= 0.0 {
                t_min = 0.0; // inside (or on) the circle
                break;
            }
            let disc = b * b - c;
            if b < 0.0 && disc >= 0.0 {
                t_min = t_min.min(-b - disc.sqrt());
            }
        }
        *r = (t_min / range) as f32;
    }
}

/// A standard normal number (Box–Muller on two uniform draws, with libm's functions: the
/// same bits on every platform).
fn gauss(rng: &mut FieldRng) -> f64 {
    use rand::RngExt;
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2)
}
/// The observation layout of one slot: its own block's features as (name, offset, width),
/// offsets from the slot's start. [`Env::observe`] writes them at these offsets, and the
/// Python package reads names and offsets from here (`_core.OBS_LAYOUT`).
pub const OBS_SLOT_FEATURES: &[(&str, usize, usize)] = &[
    ("goal_error", obs::GOAL_ERROR, 2),
    ("velocity", obs::VELOCITY, 2),
    ("combined_error", obs::COMBINED_ERROR, 2),
    ("nu", obs::NU, 1),
    ("active", obs::ACTIVE, 1),
];
/// The layout of one observed obstacle's block, as (name, offset, width), offsets from the
/// block's start (block m starts at `OBS_BASE + OBS_PER_OBSTACLE·m`).
pub const OBS_OBSTACLE_FEATURES: &[(&str, usize, usize)] = &[
    ("offset", obs::OFFSET, 2),
    ("radius", obs::RADIUS, 1),
    ("clearance", obs::CLEARANCE, 1),
    ("side", obs::SIDE, 1),
    ("present", obs::PRESENT, 1),
];
/// Features per slot before the obstacles.
pub const OBS_BASE: usize = 8;
/// Features per observed obstacle.
pub const OBS_PER_OBSTACLE: usize = 6;

/// Offsets of the observation's features (see [`OBS_SLOT_FEATURES`] and
/// [`OBS_OBSTACLE_FEATURES`]).
pub mod obs {
    /// Goal error e_j (2).
    pub const GOAL_ERROR: usize = 0;
    /// Velocity q̇_j (2).
    pub const VELOCITY: usize = 2;
    /// R_j = q̇_j + α e_j (2).
    pub const COMBINED_ERROR: usize = 4;
    /// The analytic ν_j (1).
    pub const NU: usize = 6;
    /// Slot active (1) or padding (0).
    pub const ACTIVE: usize = 7;
    /// Obstacle block: O − q_j (2).
    pub const OFFSET: usize = 0;
    /// Obstacle block: radius r (1).
    pub const RADIUS: usize = 2;
    /// Obstacle block: clearance ‖q_j − O‖ − r (1).
    pub const CLEARANCE: usize = 3;
    /// Obstacle block: side s_jm (1).
    pub const SIDE: usize = 4;
    /// Obstacle block: present (1) or empty (0).
    pub const PRESENT: usize = 5;
}
/// Every feature is clipped to [−OBS_BOUND, OBS_BOUND].
pub const OBS_BOUND: f32 = 10.0;
/// Observation scale of lengths: goal errors and obstacle offsets (m).
pub const OBS_LENGTH_SCALE: f64 = 10.0;
/// Observation scale of velocities (m/s).
pub const OBS_SPEED_SCALE: f64 = 2.0;
/// Observation scale of R = q̇ + α e (m/s).
pub const OBS_COMBINED_SCALE: f64 = 10.0;
/// Observation scale of asinh(ν).
pub const OBS_NU_SCALE: f64 = 4.0;
/// Observation scale of obstacle radii and clearances (m).
pub const OBS_SIZE_SCALE: f64 = 5.0;
/// Features per agent of [`Env::agent_features`].
pub const AGENT_FEATURES: usize = 4;
/// Reward terms, in `StepOut::terms` order.
pub const REWARD_TERMS: &[&str] = &[
    "progress",
    "obstacle",
    "agent",
    "formation",
    "effort",
    "success",
];
/// Number of reward terms.
pub const REWARD_TERM_COUNT: usize = REWARD_TERMS.len();
/// The outcome of one control step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOut {
    /// Sum of the terms.
    pub reward: f64,
    /// Success or (if enabled) collision.
    pub terminated: bool,
    /// Every agent at its goal and slow, with no obstacle contact in the episode.
    pub success: bool,
    /// Any contact (obstacle or inter-agent) at this step.
    pub collided: bool,
    /// Contact events (entries into contact, obstacle and inter-agent) in the episode so far.
    pub contacts: u64,
    /// Reward terms, [`REWARD_TERMS`] order.
    pub terms: [f64; REWARD_TERM_COUNT],
}

/// One episode at a time.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: std::sync::Arc<EnvConfig>,
    seeds: FieldRng,
    /// The current episode's scenario.
    pub scenario: Scenario,
    /// Its model.
    pub model: Model,
    /// The state.
    pub state: State,
    integ: Integrator,
    res: Residual,
    acc: Accumulator,
    /// Agent index per slot (`None` for a padding slot).
    pub slots: Vec<Option<usize>>,
    /// Control steps taken in this episode.
    pub steps: usize,
    potential: f64,
    /// Seed the current scenario was drawn with.
    pub episode_seed: u64,
    u: Vec<f64>,
    ws: [Vec<f64>; 2],
    last: Sample,
    /// The episode's perturbation generator (seeded by the episode seed).
    noise_rng: FieldRng,
    /// Per slot: the observation's position and velocity noise of this step (x, y, vx, vy).
    obs_noise: Vec<[f64; 4]>,
    /// Control steps the current disturbance is still held.
    hold_left: usize,
    /// The held disturbance per axis and agent (m/s²; empty: none).
    held: [Vec<f64>; 2],
}

impl Env {
    /// A new environment; it holds a first episode drawn from seed 0 until `reset`.
    pub fn new(cfg: std::sync::Arc<EnvConfig>) -> Result<Self> {
        cfg.validate()?;
        let scenario = Self::draw(&cfg, 0)?;
        let model = Model::new(&scenario);
        let mut env = Env {
            state: Model::initial_state(&scenario),
            integ: Integrator::new(scenario.n()),
            res: Residual::zeros(scenario.n()),
            acc: Accumulator::new(&model, scenario.sim.contact_distance),
            model,
            slots: vec![],
            steps: 0,
            potential: 0.0,
            episode_seed: 0,
            u: vec![],
            ws: [vec![], vec![]],
            last: Sample::default(),
            noise_rng: presets::rng(NOISE_SALT),
            obs_noise: vec![],
            hold_left: 0,
            held: [vec![], vec![]],
            seeds: presets::rng(0),
            scenario,
            cfg,
        };
        env.begin_episode();
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    fn draw(cfg: &EnvConfig, seed: u64) -> Result<Scenario> {
        let mut s = match &cfg.source {
            Source::Fixed(s) => {
                let mut s = (**s).clone();
                if cfg.override_controller {
                    s.controller = cfg.controller;
                }
                s
            }
            Source::Random { formation, field } => {
                presets::random_scenario(seed, formation, field, cfg.controller)?
            }
        };
        s.sim.dt = cfg.dt;
        cfg.sim.apply(&mut s.sim);
        if let Some(r) = cfg.sensing_range {
            s.sensing.range = r;
        }
        if let Some(u) = cfg.u_max {
            s.actuator.u_max = u;
        }
        randomize::randomize(&mut s, &cfg.randomize, seed);
        let n_co = crate::model::formation::coleaders(&s.shape, &s.coleaders).len();
        if n_co > cfg.slots {
            return Err(Error::value(
                "slots",
                format!(
                    "the scenario has {n_co} co-leaders but the env has {} slots",
                    cfg.slots
                ),
            ));
        }
        Ok(s)
    }

    /// Build the model of the current scenario and begin its episode.
    fn start_episode(&mut self) -> Result<()> {
        self.model = Model::new(&self.scenario);
        self.begin_episode();
        Ok(())
    }

    /// Begin an episode of the current scenario and model: initial state, fresh integrator
    /// and metrics, slots, the first sample.
    fn begin_episode(&mut self) {
        let s = &self.scenario;
        let n = s.n();
        self.state = Model::initial_state(s);
        if self.u.len() != 2 * n {
            self.res = Residual::zeros(n);
            self.u = vec![0.0; 2 * n];
            self.ws = [vec![0.0; n], vec![0.0; n]];
        } else {
            self.res.clear();
        }
        let chunk = self.integ.chunk_states;
        self.integ = Integrator::new(n);
        self.integ.chunk_states = chunk;
        self.acc = Accumulator::new(&self.model, s.sim.contact_distance);
        self.slots.clear();
        self.slots
            .extend(self.model.coleaders.iter().map(|&i| Some(i)));
        self.slots.resize(self.cfg.slots, None);
        self.steps = 0;
        self.begin_noise();
        self.model
            .controls(&self.state, &self.res, &mut self.u, &mut self.ws);
        let u2 = self.u.iter().map(|z| z * z).sum();
        self.last = self.acc.observe(&self.model, &self.state, u2);
        self.potential = self.last.mean_goal_error;
    }

    /// The episode's perturbations from its seed: the generator, the first observation's
    /// noise, the first disturbance. Nothing is drawn when every σ is 0.
    fn begin_noise(&mut self) {
        let nz = self.cfg.noise;
        self.obs_noise.clear();
        self.hold_left = 0;
        self.res.force = [vec![], vec![]];
        self.held = [vec![], vec![]];
        if !nz.any() {
            return;
        }
        self.noise_rng = presets::rng(self.episode_seed ^ NOISE_SALT);
        self.obs_noise.resize(self.cfg.slots, [0.0; 4]);
        if nz.disturbance > 0.0 {
            self.new_disturbance();
        }
        self.draw_obs_noise();
    }

    /// A new disturbance on every robot (agent order, x then y), held for
    /// round(`disturbance_hold` / dt) control steps (at least one).
    fn new_disturbance(&mut self) {
        let nz = self.cfg.noise;
        let n = self.model.n;
        for a in 0..2 {
            self.held[a].resize(n, 0.0);
        }
        for i in 0..n {
            for a in 0..2 {
                self.held[a][i] = nz.disturbance * gauss(&mut self.noise_rng);
            }
        }
        self.hold_left = ((nz.disturbance_hold / self.cfg.dt).round() as usize).max(1);
    }

    /// The next control step's disturbance: the held one, or a new one when it has been
    /// held for its control steps (the first one is drawn at the reset and held from the
    /// first step on).
    fn draw_disturbance(&mut self) {
        if self.cfg.noise.disturbance <= 0.0 {
            return;
        }
        if self.hold_left == 0 {
            self.new_disturbance();
        }
        self.hold_left -= 1;
    }

    /// The external acceleration of the next control step on every robot: the held
    /// disturbance plus, with `actuator_noise`, a new draw per axis and robot (agent order,
    /// x then y).
    fn draw_force(&mut self) {
        let nz = self.cfg.noise;
        self.draw_disturbance();
        let n = self.model.n;
        for a in 0..2 {
            self.res.force[a].resize(n, 0.0);
        }
        for i in 0..n {
            for a in 0..2 {
                let held = self.held[a].get(i).copied().unwrap_or(0.0);
                self.res.force[a][i] = if nz.actuator > 0.0 {
                    held + nz.actuator * gauss(&mut self.noise_rng)
                } else {
                    held
                };
            }
        }
    }

    /// The observation noise of the current state.
    fn draw_obs_noise(&mut self) {
        let nz = self.cfg.noise;
        if nz.obs_position <= 0.0 && nz.obs_velocity <= 0.0 {
            return;
        }
        for k in 0..self.obs_noise.len() {
            let mut z = [0.0; 4];
            for (j, zj) in z.iter_mut().enumerate() {
                let sigma = if j < 2 {
                    nz.obs_position
                } else {
                    nz.obs_velocity
                };
                if sigma > 0.0 {
                    *zj = sigma * gauss(&mut self.noise_rng);
                }
            }
            self.obs_noise[k] = z;
        }
    }

    /// Start a new episode. With a seed s, the episode is field s — the scenario of
    /// `fvsa_env.Scenario.random(s, …)` — and the stream of later episode seeds restarts from
    /// s. Without a seed, the episode seed is the stream's next number mapped into
    /// [2^62, 2^63) (it still fits an int64), so streamed (training) fields never coincide with
    /// explicitly seeded ones below 2^62.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        self.episode_seed = match seed {
            Some(s) => {
                self.seeds = presets::rng(s ^ STREAM_SALT);
                s
            }
            None => (self.seeds.next_u64() >> 2) | (1 << 62),
        };
        self.scenario = Self::draw(&self.cfg, self.episode_seed)?;
        self.start_episode()
    }

    /// Go to the episode that `reset(base)` (None: a new environment) followed by `draws`
    /// calls of `reset(None)` reaches, without drawing the fields in between: the state a
    /// copy of the environment needs before it replays the episode's actions.
    pub fn reset_after(&mut self, base: Option<u64>, draws: u64) -> Result<()> {
        match (base, draws) {
            (Some(s), 0) => return self.reset(Some(s)),
            (None, 0) => return Ok(()),
            (Some(s), _) => self.seeds = presets::rng(s ^ STREAM_SALT),
            (None, _) => self.seeds = presets::rng(0),
        }
        for _ in 1..draws {
            self.seeds.next_u64();
        }
        self.reset(None)
    }

    /// Write the observation (`obs_dim` floats).
    pub fn observe(&self, out: &mut [f32]) {
        let cfg = &*self.cfg;
        let per = cfg.obs_per_slot();
        let m = &self.model;
        let st = &self.state;
        let k = cfg.k_obstacles;
        let n_obs = m.obstacles.len();
        let clip = |z: f64| (z as f32).clamp(-OBS_BOUND, OBS_BOUND);
        // nearest-k scratch on the stack (k ≤ 64): no allocation per step
        let mut best = [(0.0f64, 0usize); 65];
        for (slot, &i) in self.slots.iter().enumerate() {
            let o = &mut out[slot * per..(slot + 1) * per];
            let Some(i) = i else {
                o.iter_mut().for_each(|z| *z = 0.0);
                continue;
            };
            let (mut q, mut v) = (st.pos(i), st.vel(i));
            if let Some(z) = self.obs_noise.get(slot) {
                q = [q[0] + z[0], q[1] + z[1]];
                v = [v[0] + z[2], v[1] + z[3]];
            }
            let e = [q[0] - m.goal[0][i], q[1] - m.goal[1][i]];
            o[obs::GOAL_ERROR] = clip(e[0] / OBS_LENGTH_SCALE);
            o[obs::GOAL_ERROR + 1] = clip(e[1] / OBS_LENGTH_SCALE);
            o[obs::VELOCITY] = clip(v[0] / OBS_SPEED_SCALE);
            o[obs::VELOCITY + 1] = clip(v[1] / OBS_SPEED_SCALE);
            let r = crate::control::combined_error(q, v, [m.goal[0][i], m.goal[1][i]], m.alpha);
            o[obs::COMBINED_ERROR] = clip(r[0] / OBS_COMBINED_SCALE);
            o[obs::COMBINED_ERROR + 1] = clip(r[1] / OBS_COMBINED_SCALE);
            o[obs::NU] = clip(m.nu(i, q).asinh() / OBS_NU_SCALE);
            o[obs::ACTIVE] = 1.0;
            let mut len = 0usize;
            for (j, ob) in m.obstacles.iter().enumerate() {
                let c = ob.clearance(q);
                // beyond the sensing range: not observed (its block stays padding)
                if c > m.sensing_range {
                    continue;
                }
                let mut pos = len;
                while pos > 0 && c < best[pos - 1].0 {
                    pos -= 1;
                }
                if pos < k {
                    let end = len.min(k - 1);
                    best.copy_within(pos..end, pos + 1);
                    best[pos] = (c, j);
                    len = (len + 1).min(k);
                }
            }
            if let Some(l) = cfg.lidar {
                let rays = &mut o[OBS_BASE..OBS_BASE + l.rays];
                lidar(q, &m.obstacles, l.rays, l.range, rays);
                continue;
            }
            let sides = &m.sides[i * n_obs..(i + 1) * n_obs];
            for slot_o in 0..k {
                let f = &mut o[OBS_BASE + OBS_PER_OBSTACLE * slot_o
                    ..OBS_BASE + OBS_PER_OBSTACLE * (slot_o + 1)];
                match (slot_o < len).then(|| best[slot_o]) {
                    Some((c, j)) => {
                        let ob = &m.obstacles[j];
                        f[obs::OFFSET] = clip((ob.center[0] - q[0]) / OBS_LENGTH_SCALE);
                        f[obs::OFFSET + 1] = clip((ob.center[1] - q[1]) / OBS_LENGTH_SCALE);
                        f[obs::RADIUS] = clip(ob.radius / OBS_SIZE_SCALE);
                        f[obs::CLEARANCE] = clip(c / OBS_SIZE_SCALE);
                        f[obs::SIDE] = sides[j] as f32;
                        f[obs::PRESENT] = 1.0;
                    }
                    None => f.iter_mut().for_each(|z| *z = 0.0),
                }
            }
        }
    }

    /// Every agent's goal error and velocity, scaled and clipped as in [`Env::observe`]:
    /// [`AGENT_FEATURES`] floats per agent (e_x, e_y, q̇_x, q̇_y), agent order (the extra
    /// part of the PettingZoo env's global state).
    pub fn agent_features(&self, out: &mut [f32]) {
        let clip = |z: f64| (z as f32).clamp(-OBS_BOUND, OBS_BOUND);
        let (m, st) = (&self.model, &self.state);
        for (i, o) in out.chunks_exact_mut(AGENT_FEATURES).enumerate() {
            o[0] = clip((st.x[0][i] - m.goal[0][i]) / OBS_LENGTH_SCALE);
            o[1] = clip((st.x[1][i] - m.goal[1][i]) / OBS_LENGTH_SCALE);
            o[2] = clip(st.v[0][i] / OBS_SPEED_SCALE);
            o[3] = clip(st.v[1][i] / OBS_SPEED_SCALE);
        }
    }

    /// Validate an action: finite, right length. Errors name the index and value.
    pub fn check_action(&self, action: &[f32]) -> Result<()> {
        let want = self.cfg.act_dim();
        if action.len() != want {
            return Err(Error::value(
                "action",
                format!("must have {want} values, got {}", action.len()),
            ));
        }
        if let Some((i, a)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(Error::value(
                format!("action[{i}]"),
                format!("must be finite, got {a}"),
            ));
        }
        Ok(())
    }

    /// Advance one control step with `action` (checked, then clipped to [−1, 1]).
    pub fn step(&mut self, action: &[f32]) -> Result<StepOut> {
        let effort = self.begin_step(action)?;
        self.integrate()?;
        Ok(self.end_step(effort))
    }

    /// The first part of [`Env::step`]: check the action and hold it as the residual;
    /// returns its effort term.
    pub(crate) fn begin_step(&mut self, action: &[f32]) -> Result<f64> {
        self.check_action(action)?;
        let cfg = &*self.cfg;
        let w = cfg.action_mode.act_per_slot();
        let scale = cfg.residual_scale;
        let sigma = cfg.noise.action;
        let rng = &mut self.noise_rng;
        // the action as it acts: clipped, then with its noise (drawn for every component of
        // the active slots, in slot order) and clipped again (a client that clips the
        // action before sending it gets the same)
        let mut act = |k: usize| -> f64 {
            let a = (action[k] as f64).clamp(-1.0, 1.0);
            if sigma > 0.0 {
                (a + sigma * gauss(rng)).clamp(-1.0, 1.0)
            } else {
                a
            }
        };
        let mut effort = 0.0;
        let mut active = 0usize;
        for (slot, &i) in self.slots.iter().enumerate() {
            let Some(i) = i else {
                continue;
            };
            active += 1;
            match cfg.action_mode {
                ActionMode::Nu => {
                    let a = act(slot);
                    self.res.dnu[i] = scale * a;
                    effort += a * a;
                }
                ActionMode::Accel => {
                    let ax = act(slot * w);
                    let ay = act(slot * w + 1);
                    self.res.accel[0][i] = scale * ax;
                    self.res.accel[1][i] = scale * ay;
                    effort += ax * ax + ay * ay;
                }
            }
        }
        effort /= (active.max(1) * w) as f64;
        if self.cfg.noise.disturbance > 0.0 || self.cfg.noise.actuator > 0.0 {
            self.draw_force();
        }
        Ok(effort)
    }

    /// The environment's share of a lane group's integration (see [`Env::begin_step`]).
    pub(crate) fn lane(&mut self) -> Lane<'_> {
        Lane {
            model: &self.model,
            state: &mut self.state,
            res: &self.res,
            integ: &mut self.integ,
        }
    }

    /// The integration of [`Env::step`], alone (between [`Env::begin_step`] and
    /// [`Env::end_step`]).
    ///
    /// A control step taken in chunks (a long one: `Trace::chunk_states`) has its chunks
    /// read by the metrics as they fill; the last one is read by [`Env::end_step`].
    pub(crate) fn integrate(&mut self) -> Result<()> {
        let (model, acc) = (&self.model, &mut self.acc);
        self.integ
            .step_streamed(model, &mut self.state, &self.res, self.cfg.dt, |integ| {
                acc.observe_chunk(model, integ);
                Ok(())
            })
    }

    /// Give up a control step paused in a lane group (its batch step failed): the state
    /// stays at its last accepted substep, and the next step starts a control step.
    pub(crate) fn cancel_chunks(&mut self) {
        self.integ.cancel_paused();
    }

    /// Read the full chunk of a control step paused in a lane group (see
    /// [`Env::integrate`]); true if there was one, and the step goes on in the next call.
    pub(crate) fn read_chunk(&mut self) -> bool {
        if !self.integ.is_paused() {
            return false;
        }
        self.acc.observe_chunk(&self.model, &self.integ);
        true
    }

    /// The last part of [`Env::step`], after the integration: the sample, its metrics and
    /// the reward.
    pub(crate) fn end_step(&mut self, effort: f64) -> StepOut {
        self.draw_obs_noise();
        let cfg = &*self.cfg;
        let dt = cfg.dt;

        self.steps += 1;
        self.state.t = self.steps as f64 * dt;
        self.model
            .controls(&self.state, &self.res, &mut self.u, &mut self.ws);
        let u2 = self.u.iter().map(|z| z * z).sum();
        let s = self
            .acc
            .observe_step(&self.model, &self.state, u2, &self.integ);
        // the metrics have read the step's substeps: a long trace gives its memory back
        self.integ.trace.trim();
        self.last = s;
        let wts = &cfg.weights;
        let reached = s.max_goal_error < cfg.goal_tolerance && s.max_speed < cfg.speed_tolerance;
        let collided = s.agents_in_obstacle > 0 || s.pairs_in_contact > 0;
        let clean = self.acc.obstacle_contacts() == 0;
        let mut terms = [
            wts.progress * (self.potential - s.mean_goal_error),
            -wts.obstacle * s.agents_in_obstacle as f64,
            -wts.agent * s.pairs_in_contact as f64,
            -wts.formation * s.formation_error,
            -wts.effort * effort,
            0.0,
        ];
        if reached && clean {
            terms[5] = wts.success;
        }
        self.potential = s.mean_goal_error;
        StepOut {
            reward: terms.iter().sum(),
            terminated: reached || (cfg.terminate_on_collision && collided),
            success: reached && clean,
            collided,
            contacts: self.acc.contacts(),
            terms,
        }
    }

    /// The episode's metrics so far.
    pub fn metrics(&self) -> Metrics {
        self.acc.finish()
    }

    /// The last sample's figures.
    pub fn last_sample(&self) -> &Sample {
        &self.last
    }

    /// Integrator substeps of the last control step.
    pub fn last_substeps(&self) -> usize {
        self.integ.last_substeps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layout tables cover each block exactly: features in offset order, each starting
    /// where the one before ends, the own block OBS_BASE wide and an obstacle block
    /// OBS_PER_OBSTACLE wide.
    #[test]
    fn observation_layout_tiles_its_blocks() {
        for (features, width) in [
            (OBS_SLOT_FEATURES, OBS_BASE),
            (OBS_OBSTACLE_FEATURES, OBS_PER_OBSTACLE),
        ] {
            let mut end = 0;
            for &(name, offset, w) in features {
                assert_eq!(offset, end, "{name} starts at {offset}, expected {end}");
                end = offset + w;
            }
            assert_eq!(end, width);
        }
    }
}
