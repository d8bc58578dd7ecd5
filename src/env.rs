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
//! | 8 + 6m … | m-th nearest obstacle (by clearance): O − q_j (/10 m, 2), r (/5 m), clearance ‖q_j − O‖ − r (/5 m), side s_jm, present (1/0) | |

use crate::dynamics::{Integrator, Model, Residual, State};
use crate::error::{Error, Result};
use crate::field::{self, FieldRng, FieldSpec, FormationSpec};
use crate::metrics::{Accumulator, Metrics, Sample};
use crate::scenario::{Controller, Scenario};
use crate::value::Value;
use rand::Rng;

/// Mixed into a reset seed to seed the episode-seed stream (decorrelates it from the field).
pub const STREAM_SALT: u64 = 0x9E37_79B9_7F4A_7C15;
/// Features per slot before the obstacles.
pub const OBS_BASE: usize = 8;
/// Features per observed obstacle.
pub const OBS_PER_OBSTACLE: usize = 6;
/// Every feature is clipped to [−OBS_BOUND, OBS_BOUND].
pub const OBS_BOUND: f32 = 10.0;
/// Reward terms, in `StepOut::terms` order.
pub const REWARD_TERMS: [&str; 6] = [
    "progress",
    "obstacle",
    "agent",
    "formation",
    "effort",
    "success",
];
/// Metric fields in vector form (see [`metrics_vector`]).
pub const METRIC_NAMES: [&str; 16] = [
    "final_goal_error",
    "min_pair_distance",
    "min_obstacle_clearance",
    "min_clearance_coleaders",
    "min_clearance_interior",
    "formation_error",
    "time_to_converge",
    "control_effort",
    "obstacle_contacts",
    "obstacle_contacts_coleaders",
    "obstacle_contacts_interior",
    "agent_contacts",
    "path_length",
    "duration",
    "substeps_total",
    "rejected_steps",
];

/// Number of metric fields.
pub const METRIC_COUNT: usize = METRIC_NAMES.len();

/// The metrics as a vector in [`METRIC_NAMES`] order (None → NaN).
pub fn metrics_vector(m: &Metrics) -> [f64; METRIC_COUNT] {
    [
        m.final_goal_error,
        m.min_pair_distance,
        m.min_obstacle_clearance,
        m.min_clearance_coleaders,
        m.min_clearance_interior,
        m.formation_error,
        m.time_to_converge.unwrap_or(f64::NAN),
        m.control_effort,
        m.obstacle_contacts as f64,
        m.obstacle_contacts_coleaders as f64,
        m.obstacle_contacts_interior as f64,
        m.agent_contacts as f64,
        m.path_length,
        m.duration,
        m.substeps_total as f64,
        m.rejected_steps as f64,
    ]
}

/// What the residual action acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// Δν per co-leader (1 number each).
    Nu,
    /// Acceleration residual per co-leader (2 numbers each).
    Accel,
}

impl ActionMode {
    /// Numbers per slot.
    pub fn width(self) -> usize {
        match self {
            ActionMode::Nu => 1,
            ActionMode::Accel => 2,
        }
    }
}

/// Reward weights: r = w_p (Φ_prev − Φ) − w_o·#agents in obstacles − w_a·#pairs in contact
/// − w_f·formation error − w_e·mean a² + w_s·[success], Φ = mean_i ‖q_i − C_i‖.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// w_p (1/m).
    pub progress: f64,
    /// w_o per agent inside an obstacle, per step.
    pub obstacle: f64,
    /// w_a per pair in contact, per step.
    pub agent: f64,
    /// w_f per metre of RMS formation deviation, per step.
    pub formation: f64,
    /// w_e per unit mean squared action, per step.
    pub effort: f64,
    /// w_s on success.
    pub success: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            progress: 1.0,
            obstacle: 1.0,
            agent: 1.0,
            formation: 0.1,
            effort: 0.01,
            success: 10.0,
        }
    }
}

/// Where episodes come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// The same scenario every episode.
    Fixed(Scenario),
    /// A random formation and field per episode.
    Random {
        /// Formation.
        formation: FormationSpec,
        /// Field.
        field: FieldSpec,
    },
}

/// Everything that defines an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvConfig {
    /// Episode source.
    pub source: Source,
    /// Gains for random scenarios (and for a fixed one when `override_controller`).
    pub controller: Controller,
    /// Apply `controller` to a fixed scenario too.
    pub override_controller: bool,
    /// Control step (s).
    pub dt: f64,
    /// Action mode.
    pub action_mode: ActionMode,
    /// Δν per unit action (Nu) or m/s² per unit action (Accel).
    pub residual_scale: f64,
    /// Obstacles observed per co-leader.
    pub k_obstacles: usize,
    /// Reward weights.
    pub weights: RewardWeights,
    /// Success: every agent within this of its goal (m)…
    pub goal_tolerance: f64,
    /// …and slower than this (m/s).
    pub speed_tolerance: f64,
    /// End the episode on any obstacle or inter-agent contact.
    pub terminate_on_collision: bool,
    /// Co-leader slots (fixed action/observation size; padding when fewer).
    pub slots: usize,
}

impl EnvConfig {
    /// Observation floats per slot.
    pub fn obs_per_slot(&self) -> usize {
        OBS_BASE + OBS_PER_OBSTACLE * self.k_obstacles
    }
    /// Observation floats.
    pub fn obs_dim(&self) -> usize {
        self.slots * self.obs_per_slot()
    }
    /// Action floats.
    pub fn act_dim(&self) -> usize {
        self.slots * self.action_mode.width()
    }
    /// Check the numbers.
    pub fn validate(&self) -> Result<()> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::value(k, format!("must be finite and > 0, got {v}")))
            }
        };
        pos("dt", self.dt)?;
        pos("goal_tolerance", self.goal_tolerance)?;
        pos("speed_tolerance", self.speed_tolerance)?;
        use crate::limits::{self, within};
        within("dt", self.dt, 0.0, limits::MAX_DT, "s")?;
        within(
            "goal_tolerance",
            self.goal_tolerance,
            0.0,
            limits::MAX_LENGTH,
            "m",
        )?;
        within(
            "speed_tolerance",
            self.speed_tolerance,
            0.0,
            limits::MAX_SPEED,
            "m/s",
        )?;
        limits::within_incl(
            "residual_scale",
            self.residual_scale,
            0.0,
            limits::MAX_RESIDUAL_SCALE,
            "",
        )?;
        let w = &self.weights;
        for (k, v) in [
            ("reward_weights.progress", w.progress),
            ("reward_weights.obstacle", w.obstacle),
            ("reward_weights.agent", w.agent),
            ("reward_weights.formation", w.formation),
            ("reward_weights.effort", w.effort),
            ("reward_weights.success", w.success),
        ] {
            within(
                k,
                v,
                -limits::MAX_REWARD_WEIGHT,
                limits::MAX_REWARD_WEIGHT,
                "",
            )?;
        }
        if self.slots > limits::MAX_AGENTS {
            return Err(Error::value(
                "slots",
                format!("must be at most {}, got {}", limits::MAX_AGENTS, self.slots),
            ));
        }
        if self.slots == 0 {
            return Err(Error::value("slots", "must be >= 1"));
        }
        Ok(())
    }
}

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
    /// Reward terms, [`REWARD_TERMS`] order.
    pub terms: [f64; 6],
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
    /// Agent index per slot (`usize::MAX` for padding).
    pub slots: Vec<usize>,
    /// Control steps taken in this episode.
    pub steps: usize,
    potential: f64,
    /// Seed the current scenario was drawn with.
    pub episode_seed: u64,
    u: Vec<f64>,
    ws: [Vec<f64>; 2],
    last: Sample,
}

impl Env {
    /// A new environment; it holds a first episode drawn from seed 0 until `reset`.
    pub fn new(cfg: std::sync::Arc<EnvConfig>) -> Result<Self> {
        cfg.validate()?;
        let scenario = Self::draw(&cfg, 0)?;
        let mut env = Env {
            model: Model::new(&scenario),
            state: Model::initial_state(&scenario),
            integ: Integrator::new(scenario.n()),
            res: Residual::zeros(scenario.n()),
            acc: Accumulator::new(&Model::new(&scenario), scenario.sim.contact_distance),
            slots: vec![],
            steps: 0,
            potential: 0.0,
            episode_seed: 0,
            u: vec![],
            ws: [vec![], vec![]],
            last: Sample::default(),
            seeds: field::rng(0),
            scenario,
            cfg,
        };
        env.start_episode()?;
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    fn draw(cfg: &EnvConfig, seed: u64) -> Result<Scenario> {
        let mut s = match &cfg.source {
            Source::Fixed(s) => {
                let mut s = s.clone();
                if cfg.override_controller {
                    s.controller = cfg.controller;
                }
                s
            }
            Source::Random { formation, field } => {
                field::generate(seed, formation, field, cfg.controller)?
            }
        };
        s.sim.dt = cfg.dt;
        let n_co = crate::formation::coleaders(&s.shape, &s.coleaders).len();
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

    fn start_episode(&mut self) -> Result<()> {
        let s = &self.scenario;
        let n = s.n();
        self.model = Model::new(s);
        self.state = Model::initial_state(s);
        if self.u.len() != 2 * n {
            self.res = Residual::zeros(n);
            self.u = vec![0.0; 2 * n];
            self.ws = [vec![0.0; n], vec![0.0; n]];
        } else {
            self.res.clear();
        }
        self.integ = Integrator::new(n);
        self.acc = Accumulator::new(&self.model, s.sim.contact_distance);
        self.slots = self.model.coleaders.clone();
        self.slots.resize(self.cfg.slots, usize::MAX);
        self.steps = 0;
        self.model
            .controls(&self.state, &self.res, &mut self.u, &mut self.ws);
        let u2 = self.u.iter().map(|z| z * z).sum();
        self.last = self.acc.observe(&self.model, &self.state, u2);
        self.potential = self.last.mean_goal_error;
        Ok(())
    }

    /// Start a new episode. With a seed s, the episode is field s — the scenario of
    /// `fvsa_env.Scenario.random(s, …)` — and the stream of later episode seeds restarts from
    /// s. Without a seed, the episode seed is the stream's next number mapped into
    /// [2^62, 2^63) (it still fits an int64), so streamed (training) fields never coincide with
    /// explicitly seeded ones below 2^62.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        self.episode_seed = match seed {
            Some(s) => {
                self.seeds = field::rng(s ^ STREAM_SALT);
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
            (Some(s), _) => self.seeds = field::rng(s ^ STREAM_SALT),
            (None, _) => self.seeds = field::rng(0),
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
            if i == usize::MAX {
                o.iter_mut().for_each(|z| *z = 0.0);
                continue;
            }
            let q = st.pos(i);
            let v = st.vel(i);
            let e = [q[0] - m.goal[0][i], q[1] - m.goal[1][i]];
            o[0] = clip(e[0] / 10.0);
            o[1] = clip(e[1] / 10.0);
            o[2] = clip(v[0] / 2.0);
            o[3] = clip(v[1] / 2.0);
            o[4] = clip((v[0] + m.alpha * e[0]) / 10.0);
            o[5] = clip((v[1] + m.alpha * e[1]) / 10.0);
            o[6] = clip(m.nu(i, q).asinh() / 4.0);
            o[7] = 1.0;
            let mut len = 0usize;
            for (j, ob) in m.obstacles.iter().enumerate() {
                let c = crate::control::norm(q[0] - ob.center[0], q[1] - ob.center[1]) - ob.radius;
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
            let sides = &m.sides[i * n_obs..(i + 1) * n_obs];
            for slot_o in 0..k {
                let f = &mut o[OBS_BASE + OBS_PER_OBSTACLE * slot_o
                    ..OBS_BASE + OBS_PER_OBSTACLE * (slot_o + 1)];
                match (slot_o < len).then(|| best[slot_o]) {
                    Some((c, j)) => {
                        let ob = &m.obstacles[j];
                        f[0] = clip((ob.center[0] - q[0]) / 10.0);
                        f[1] = clip((ob.center[1] - q[1]) / 10.0);
                        f[2] = clip(ob.radius / 5.0);
                        f[3] = clip(c / 5.0);
                        f[4] = sides[j] as f32;
                        f[5] = 1.0;
                    }
                    None => f.iter_mut().for_each(|z| *z = 0.0),
                }
            }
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
        self.check_action(action)?;
        let cfg = &*self.cfg;
        let w = cfg.action_mode.width();
        let scale = cfg.residual_scale;
        let mut effort = 0.0;
        let mut active = 0usize;
        for (slot, &i) in self.slots.iter().enumerate() {
            if i == usize::MAX {
                continue;
            }
            active += 1;
            match cfg.action_mode {
                ActionMode::Nu => {
                    let a = (action[slot] as f64).clamp(-1.0, 1.0);
                    self.res.dnu[i] = scale * a;
                    effort += a * a;
                }
                ActionMode::Accel => {
                    let ax = (action[slot * w] as f64).clamp(-1.0, 1.0);
                    let ay = (action[slot * w + 1] as f64).clamp(-1.0, 1.0);
                    self.res.accel[0][i] = scale * ax;
                    self.res.accel[1][i] = scale * ay;
                    effort += ax * ax + ay * ay;
                }
            }
        }
        effort /= (active.max(1) * w) as f64;
        let dt = cfg.dt;
        self.integ
            .step(&self.model, &mut self.state, &self.res, dt)?;
        self.steps += 1;
        self.state.t = self.steps as f64 * dt;
        self.model
            .controls(&self.state, &self.res, &mut self.u, &mut self.ws);
        let u2 = self.u.iter().map(|z| z * z).sum();
        let s = self
            .acc
            .observe_step(&self.model, &self.state, u2, &self.integ);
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
        Ok(StepOut {
            reward: terms.iter().sum(),
            terminated: reached || (cfg.terminate_on_collision && collided),
            success: reached && clean,
            collided,
            terms,
        })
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

fn cfg_num(v: &Value, key: &str) -> Result<f64> {
    match v {
        Value::Int(i) => Ok(*i as f64),
        Value::Float(f) if f.is_finite() => Ok(*f),
        Value::Float(f) => Err(Error::value(key, format!("must be finite, got {f}"))),
        o => Err(Error::ty(key, "a number", o.brief())),
    }
}

fn cfg_bool(v: &Value, key: &str) -> Result<bool> {
    match v {
        Value::Bool(b) => Ok(*b),
        o => Err(Error::ty(key, "a bool", o.brief())),
    }
}

impl EnvConfig {
    /// Build from a table of keyword arguments (the Python env's kwargs, already merged with
    /// their defaults). `scenario` is the fixed scenario, if any (then `formation`/`field` are
    /// not used). Every key is checked; unknown ones are errors.
    pub fn from_value(v: &Value, scenario: Option<Scenario>) -> Result<Self> {
        const KEYS: [&str; 15] = [
            "formation",
            "n_agents",
            "field",
            "controller",
            "dt",
            "action_mode",
            "residual_scale",
            "k_obstacles",
            "reward_weights",
            "goal_tolerance",
            "speed_tolerance",
            "terminate_on_collision",
            "slots",
            "override_controller",
            "formation_size",
        ];
        let Value::Map(items) = v else {
            return Err(Error::ty("config", "a table", v.brief()));
        };
        for (k, _) in items {
            if !KEYS.contains(&k.as_str()) {
                return Err(Error::UnknownKey {
                    key: k.clone(),
                    allowed: KEYS.to_vec(),
                });
            }
        }
        let get = |k: &str| match v.get(k) {
            None | Some(Value::Null) => None,
            Some(x) => Some(x),
        };
        let n_agents = match get("n_agents") {
            None => None,
            Some(Value::Int(i)) if *i >= 2 => Some(*i as usize),
            Some(o) => {
                return Err(Error::value(
                    "n_agents",
                    format!("must be an integer >= 2, got {}", o.brief()),
                ));
            }
        };
        let mut controller = Controller {
            nu_gain: DEFAULT_NU_GAIN,
            ..Controller::default()
        };
        if let Some(c) = get("controller") {
            controller = Controller::from_value(c, "controller", controller)?;
        }
        let fixed = scenario.is_some();
        let source = match scenario {
            Some(s) => Source::Fixed(s),
            None => {
                let mut formation = FormationSpec::from_value(
                    get("formation").unwrap_or(&Value::Str("pentagon".into())),
                    n_agents,
                )?;
                if let Some(sz) = get("formation_size") {
                    formation.size = cfg_num(sz, "formation_size")?;
                    if formation.size <= 0.0 {
                        return Err(Error::value(
                            "formation_size",
                            format!("must be > 0, got {}", formation.size),
                        ));
                    }
                }
                let field =
                    FieldSpec::from_value(get("field").unwrap_or(&Value::Str("medium".into())))?;
                Source::Random { formation, field }
            }
        };
        let action_mode = match get("action_mode") {
            None => ActionMode::Nu,
            Some(Value::Str(s)) if s == "nu" => ActionMode::Nu,
            Some(Value::Str(s)) if s == "accel" => ActionMode::Accel,
            Some(o) => {
                return Err(Error::value(
                    "action_mode",
                    format!("must be \"nu\" or \"accel\", got {}", o.brief()),
                ));
            }
        };
        let mut weights = RewardWeights::default();
        if let Some(w) = get("reward_weights") {
            let Value::Map(ws) = w else {
                return Err(Error::ty("reward_weights", "a table", w.brief()));
            };
            for (k, x) in ws {
                let key = format!("reward_weights.{k}");
                let val = cfg_num(x, &key)?;
                match k.as_str() {
                    "progress" => weights.progress = val,
                    "obstacle" => weights.obstacle = val,
                    "agent" => weights.agent = val,
                    "formation" => weights.formation = val,
                    "effort" => weights.effort = val,
                    "success" => weights.success = val,
                    _ => {
                        return Err(Error::UnknownKey {
                            key,
                            allowed: REWARD_TERMS.to_vec(),
                        });
                    }
                }
            }
        }
        let k_obstacles = match get("k_obstacles") {
            None => 4,
            Some(Value::Int(i)) if *i >= 0 && *i <= 64 => *i as usize,
            Some(o) => {
                return Err(Error::value(
                    "k_obstacles",
                    format!("must be an integer in 0..=64, got {}", o.brief()),
                ));
            }
        };
        let slots = match get("slots") {
            Some(Value::Int(i)) if *i >= 1 => *i as usize,
            Some(o) => {
                return Err(Error::value(
                    "slots",
                    format!("must be an integer >= 1, got {}", o.brief()),
                ));
            }
            None => match &source {
                Source::Fixed(s) => crate::formation::coleaders(&s.shape, &s.coleaders).len(),
                Source::Random { formation, .. } => match field::fixed_coleader_count(formation) {
                    Some(c) => c,
                    None => {
                        let mut r = field::rng(0);
                        formation.shape(&mut r)?.len()
                    }
                },
            },
        };
        let cfg = EnvConfig {
            source,
            controller,
            override_controller: match get("override_controller") {
                Some(b) => cfg_bool(b, "override_controller")?,
                None => !fixed || get("controller").is_some(),
            },
            dt: get("dt")
                .map(|x| cfg_num(x, "dt"))
                .transpose()?
                .unwrap_or(0.05),
            action_mode,
            residual_scale: get("residual_scale")
                .map(|x| cfg_num(x, "residual_scale"))
                .transpose()?
                .unwrap_or(match action_mode {
                    ActionMode::Nu => DEFAULT_NU_RESIDUAL_SCALE,
                    ActionMode::Accel => DEFAULT_ACCEL_RESIDUAL_SCALE,
                }),
            k_obstacles,
            weights,
            goal_tolerance: get("goal_tolerance")
                .map(|x| cfg_num(x, "goal_tolerance"))
                .transpose()?
                .unwrap_or(crate::metrics::CONVERGE_TOL),
            speed_tolerance: get("speed_tolerance")
                .map(|x| cfg_num(x, "speed_tolerance"))
                .transpose()?
                .unwrap_or(0.1),
            terminate_on_collision: get("terminate_on_collision")
                .map(|x| cfg_bool(x, "terminate_on_collision"))
                .transpose()?
                .unwrap_or(false),
            slots,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Default ν gain g of the environments' analytic law (see the README's sweep).
pub const DEFAULT_NU_GAIN: f64 = 10.0;
/// Default Δν per unit action.
pub const DEFAULT_NU_RESIDUAL_SCALE: f64 = 10.0;
/// Default acceleration residual per unit action (m/s²).
pub const DEFAULT_ACCEL_RESIDUAL_SCALE: f64 = 2.0;
