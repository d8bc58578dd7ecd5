//! The environment's configuration: the kwargs of the Python envs, their defaults and their
//! checks. Every default lives here; the Python layer reads them from `_core`.

use super::{OBS_BASE, OBS_PER_OBSTACLE, REWARD_TERMS};
use crate::error::{Error, Result};
use crate::presets::{self, FieldSpec, FormationSpec};
use crate::scenario::value::Value;
use crate::scenario::{ContactScheme, Gains, Method, Scenario};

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
    pub fn act_per_slot(self) -> usize {
        match self {
            ActionMode::Nu => 1,
            ActionMode::Accel => 2,
        }
    }
}

/// Reward weights: r = w_p (Φ_prev − Φ) − w_o·#agents in obstacles − w_a·#pairs in contact
/// − w_f·formation error − w_e·mean a² + w_s·\[success\], Φ = mean_i ‖q_i − C_i‖.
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

/// The integrator settings an environment gives every episode's scenario (its `sim`
/// keyword argument): each one given replaces the scenario's `sim.<key>` (see
/// [`crate::scenario::Sim`]); None keeps the scenario's (a random field's: the defaults).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimSettings {
    /// `sim.max_substep` (s).
    pub max_substep: Option<f64>,
    /// `sim.rtol`.
    pub rtol: Option<f64>,
    /// `sim.atol` (m, and m/s unless `atol_velocity`).
    pub atol: Option<f64>,
    /// `sim.atol_velocity` (m/s).
    pub atol_velocity: Option<f64>,
    /// `sim.method`: the integrator's embedded ARK pair.
    pub method: Option<Method>,
    /// `sim.contact_scheme`: the substeps inside obstacles.
    pub contact_scheme: Option<ContactScheme>,
    /// `sim.contact_tol_scale`: the factor of the tolerances in a contact.
    pub contact_tol_scale: Option<f64>,
}

impl SimSettings {
    /// The keys of the `sim` keyword argument.
    pub const KEYS: [&'static str; 7] = [
        "max_substep",
        "rtol",
        "atol",
        "atol_velocity",
        "method",
        "contact_scheme",
        "contact_tol_scale",
    ];

    /// `sim` with these settings in it.
    pub fn apply(&self, sim: &mut crate::scenario::Sim) {
        if let Some(h) = self.max_substep {
            sim.max_substep = h;
        }
        if let Some(x) = self.rtol {
            sim.rtol = x;
        }
        if let Some(x) = self.atol {
            sim.atol = x;
        }
        if let Some(x) = self.atol_velocity {
            sim.atol_velocity = Some(x);
        }
        if let Some(m) = self.method {
            sim.method = m;
        }
        if let Some(c) = self.contact_scheme {
            sim.contact_scheme = c;
        }
        if let Some(x) = self.contact_tol_scale {
            sim.contact_tol_scale = x;
        }
    }

    fn from_value(v: &Value) -> Result<Self> {
        let Value::Map(items) = v else {
            return Err(Error::ty("sim", "a table", v.brief()));
        };
        let mut out = SimSettings::default();
        for (k, x) in items {
            let key = format!("sim.{k}");
            // the keys whose value is a name (None: the scenario's own)
            let name = || match x {
                Value::Null => Ok(None),
                Value::Str(s) => Ok(Some(s.as_str())),
                o => Err(Error::ty(&key, "a string", o.brief())),
            };
            if k == "method" {
                out.method = name()?.map(|s| Method::named(&key, s)).transpose()?;
                continue;
            }
            if k == "contact_scheme" {
                out.contact_scheme = name()?.map(|s| ContactScheme::named(&key, s)).transpose()?;
                continue;
            }
            let slot = match k.as_str() {
                "max_substep" => &mut out.max_substep,
                "rtol" => &mut out.rtol,
                "atol" => &mut out.atol,
                "atol_velocity" => &mut out.atol_velocity,
                "contact_tol_scale" => &mut out.contact_tol_scale,
                _ => {
                    return Err(Error::UnknownKey {
                        key,
                        allowed: Self::KEYS.to_vec(),
                    });
                }
            };
            if !matches!(x, Value::Null) {
                *slot = Some(cfg_num(x, &key)?);
            }
        }
        Ok(out)
    }
}

/// Where episodes come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// The same scenario every episode.
    Fixed(Box<Scenario>),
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
    pub controller: Gains,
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
    /// Integrator settings of every episode.
    pub sim: SimSettings,
    /// Sensing range ρ (m) of every episode's scenario, replacing its `sensing.range`
    /// (None: the scenario's own; +∞ for random ones).
    pub sensing_range: Option<f64>,
    /// Actuator limit u_max (m/s²) of every episode's scenario, replacing its
    /// `actuator.u_max` (None: the scenario's own; +∞ for random ones).
    pub u_max: Option<f64>,
    /// Perturbations drawn from the episode's own generator (all 0: none).
    pub noise: Noise,
    /// The lidar observation (`observation = "lidar"`): rays per co-leader and their range
    /// (m), in place of the k nearest obstacles; None: the nearest obstacles.
    pub lidar: Option<Lidar>,
    /// Per-episode randomization of the robots and obstacles (all factors 1: none).
    pub randomize: Randomize,
}

/// Per-episode randomization of the robots and obstacles: each a factor f ≥ 1 (1: off),
/// every value x of its kind drawn log-uniformly within [x/f, x·f], x·exp(U(−ln f, ln f)),
/// from the episode's own generator (seeded by its episode seed), so that an episode is
/// reproduced by its seed (see [`super::randomize`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Randomize {
    /// f of each robot's mass m_i, per robot.
    pub mass: f64,
    /// f of each link's stiffness K_{a,k} and damping C_{a,k}, per link of each axis's
    /// chain, K and C drawn apart.
    pub spring: f64,
    /// f of each obstacle's radius r_k, per obstacle (an obstacle's growth is capped so that
    /// it keeps at least half its clearance from every start and goal position).
    pub radius: f64,
}

impl Default for Randomize {
    fn default() -> Self {
        Randomize {
            mass: 1.0,
            spring: 1.0,
            radius: 1.0,
        }
    }
}

impl Randomize {
    /// True if any factor is above 1.
    pub fn any(&self) -> bool {
        self.mass > 1.0 || self.spring > 1.0 || self.radius > 1.0
    }
}

/// Largest randomization factor (a range of ×/÷ 10).
pub const MAX_RANDOMIZE_FACTOR: f64 = 10.0;

/// A lidar per co-leader: `rays` rays at angles 2πm/rays (m = 0, 1, …, from the +x axis,
/// counter-clockwise, world frame) from its position, each giving the distance to the first
/// obstacle boundary it meets, up to `range`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lidar {
    /// Rays (1 … 1024).
    pub rays: usize,
    /// Range (m) > 0.
    pub range: f64,
}

/// Default lidar rays per co-leader.
pub const DEFAULT_LIDAR_RAYS: usize = 16;
/// Default lidar range (m).
pub const DEFAULT_LIDAR_RANGE: f64 = 10.0;
/// Most lidar rays per co-leader.
pub const MAX_LIDAR_RAYS: usize = 1024;

/// The perturbations of an episode, each a standard deviation σ of a Gaussian (0: off),
/// drawn from the episode's own generator (seeded by its episode seed), so that an episode
/// is reproduced by its seed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// σ of the observed position of each co-leader (m), per axis and step: every
    /// position feature (goal error, R, ν, obstacle offsets and clearances) is of the noisy
    /// position.
    pub obs_position: f64,
    /// σ of the observed velocity of each co-leader (m/s), per axis and step (velocity, R).
    pub obs_velocity: f64,
    /// σ added to every action component (action units) after it is clipped to [−1, 1];
    /// the sum is clipped again.
    pub action: f64,
    /// σ of the disturbance acceleration on every robot (m/s²), per axis: piecewise
    /// constant, drawn anew every `disturbance_hold` and held over the control steps, an
    /// external force the actuator limit does not saturate.
    pub disturbance: f64,
    /// τ (s): how long a disturbance is held (rounded to whole control steps, at least one).
    pub disturbance_hold: f64,
    /// σ of the actuator noise on every robot (m/s²), per axis: an acceleration drawn anew
    /// every control step and held over it, added to the disturbance (an input of the
    /// substeps that the actuator limit does not saturate). Unlike `action`, its physical
    /// size is the same whatever a controller's action mode and residual scale.
    pub actuator: f64,
}

impl Noise {
    /// True if any perturbation is on.
    pub fn any(&self) -> bool {
        self.obs_position > 0.0
            || self.obs_velocity > 0.0
            || self.action > 0.0
            || self.disturbance > 0.0
            || self.actuator > 0.0
    }
}

impl EnvConfig {
    /// Observation floats per slot.
    pub fn obs_per_slot(&self) -> usize {
        match self.lidar {
            Some(l) => OBS_BASE + l.rays,
            None => OBS_BASE + OBS_PER_OBSTACLE * self.k_obstacles,
        }
    }
    /// Observation floats.
    pub fn obs_dim(&self) -> usize {
        self.slots * self.obs_per_slot()
    }
    /// Action floats.
    pub fn act_dim(&self) -> usize {
        self.slots * self.action_mode.act_per_slot()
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
        use crate::scenario::limits::{self, within};
        limits::within_incl("dt", self.dt, limits::MIN_DT, limits::MAX_DT, "s")?;
        // the episodes' scenarios get this dt: the same bound as a scenario file's sim.dt
        let duration = match &self.source {
            Source::Fixed(s) => s.sim.duration,
            Source::Random { field, .. } => field.duration,
        };
        limits::check_steps("dt", duration, self.dt)?;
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
        if let Some(r) = self.sensing_range {
            check_limit("sensing_range", r)?;
            if r.is_finite() {
                within("sensing_range", r, 0.0, limits::MAX_LENGTH, "m")?;
            }
        }
        let nz = &self.noise;
        for (k, v, unit) in [
            ("obs_noise_position", nz.obs_position, "m"),
            ("obs_noise_velocity", nz.obs_velocity, "m/s"),
            ("action_noise", nz.action, ""),
            ("disturbance_std", nz.disturbance, "m/s²"),
            ("actuator_noise", nz.actuator, "m/s²"),
        ] {
            limits::within_incl(k, v, 0.0, limits::MAX_NOISE, unit)?;
        }
        if nz.disturbance_hold.is_nan() || nz.disturbance_hold < 0.0 {
            return Err(Error::value(
                "disturbance_hold",
                format!(
                    "must be >= 0 s (0: one control step), got {}",
                    nz.disturbance_hold
                ),
            ));
        }
        limits::within_incl(
            "disturbance_hold",
            nz.disturbance_hold,
            0.0,
            limits::MAX_DURATION,
            "s",
        )?;
        let rz = &self.randomize;
        for (k, f) in [
            ("randomize_mass", rz.mass),
            ("randomize_spring", rz.spring),
            ("randomize_radius", rz.radius),
        ] {
            if !(f.is_finite() && (1.0..=MAX_RANDOMIZE_FACTOR).contains(&f)) {
                return Err(Error::value(
                    k,
                    format!(
                        "must be a factor within [1, {}] (1: not randomized), got {}",
                        limits::num(MAX_RANDOMIZE_FACTOR),
                        limits::num(f)
                    ),
                ));
            }
        }
        if let Some(l) = self.lidar {
            if l.rays == 0 || l.rays > MAX_LIDAR_RAYS {
                return Err(Error::value(
                    "lidar_rays",
                    format!("must be an integer in 1..={MAX_LIDAR_RAYS}, got {}", l.rays),
                ));
            }
            within("lidar_range", l.range, 0.0, limits::MAX_LENGTH, "m")?;
        }
        if let Some(u) = self.u_max {
            check_limit("u_max", u)?;
            if u.is_finite() {
                within("u_max", u, 0.0, limits::MAX_ACCEL, "m/s²")?;
            }
        }
        // the integrator settings against the scenario's bounds, at this dt
        let mut sim = match &self.source {
            Source::Fixed(s) => s.sim,
            Source::Random { field, .. } => crate::scenario::Sim {
                duration: field.duration,
                ..Default::default()
            },
        };
        sim.dt = self.dt;
        self.sim.apply(&mut sim);
        sim.validate()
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

/// A limit > 0, or +∞ for none (None leaves the scenario's own).
fn check_limit(key: &str, x: f64) -> Result<()> {
    if x > 0.0 {
        Ok(())
    } else {
        Err(Error::value(
            key,
            format!("must be > 0 (or inf or None for no limit), got {x}"),
        ))
    }
}

/// A limit kwarg: a number (any, checked by [`EnvConfig::validate`]), +∞ allowed.
fn cfg_limit(v: &Value, key: &str) -> Result<f64> {
    match v {
        Value::Int(i) => Ok(*i as f64),
        Value::Float(f) => Ok(*f),
        o => Err(Error::ty(key, "a number or None", o.brief())),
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
        const KEYS: [&str; 30] = [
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
            "sim",
            "sensing_range",
            "u_max",
            "obs_noise_position",
            "obs_noise_velocity",
            "action_noise",
            "disturbance_std",
            "disturbance_hold",
            "actuator_noise",
            "observation",
            "lidar_rays",
            "lidar_range",
            "randomize_mass",
            "randomize_spring",
            "randomize_radius",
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
        // a number kwarg (any value: `validate` checks it), `default` when not given
        let number_or = |k: &str, default: f64| -> Result<f64> {
            get(k)
                .map(|x| cfg_limit(x, k))
                .transpose()
                .map(|x| x.unwrap_or(default))
        };
        let n_agents = match get("n_agents") {
            None => None,
            Some(Value::Int(i)) if *i >= 2 => Some(*i as usize),
            Some(o @ Value::Int(_)) => {
                return Err(Error::value(
                    "n_agents",
                    format!("must be an integer >= 2, got {}", o.brief()),
                ));
            }
            Some(o) => return Err(Error::ty("n_agents", "an int", o.brief())),
        };
        // The law's base: a fixed scenario's own gains; for random fields the gains tuned for
        // the preset (by name), else the tuned table's default entry.
        let name = |k: &str, default: &'static str| match get(k) {
            None => Some(default),
            Some(Value::Str(x)) => Some(x.as_str()),
            Some(_) => None,
        };
        let mut controller = match &scenario {
            Some(s) => s.controller,
            None => presets::tuned_gains(
                name("formation", DEFAULT_FORMATION),
                name("field", DEFAULT_FIELD),
            ),
        };
        if let Some(c) = get("controller") {
            controller = Gains::from_value(c, "controller", controller)?;
        }
        let fixed = scenario.is_some();
        let source = match scenario {
            Some(s) => Source::Fixed(Box::new(s)),
            None => {
                let mut formation = FormationSpec::from_value(
                    get("formation").unwrap_or(&Value::Str(DEFAULT_FORMATION.into())),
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
                let field = FieldSpec::from_value(
                    get("field").unwrap_or(&Value::Str(DEFAULT_FIELD.into())),
                )?;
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
            None => DEFAULT_K_OBSTACLES,
            Some(Value::Int(i)) if *i >= 0 && *i <= 64 => *i as usize,
            Some(o) if !matches!(o, Value::Int(_)) => {
                return Err(Error::ty("k_obstacles", "an int", o.brief()));
            }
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
                Source::Fixed(s) => {
                    crate::model::formation::coleaders(&s.shape, &s.coleaders).len()
                }
                Source::Random { formation, .. } => {
                    match presets::fixed_coleader_count(formation) {
                        Some(c) => c,
                        None => {
                            let mut r = presets::rng(0);
                            formation.shape(&mut r)?.len()
                        }
                    }
                }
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
                .unwrap_or(DEFAULT_DT),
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
                .unwrap_or(DEFAULT_GOAL_TOLERANCE),
            speed_tolerance: get("speed_tolerance")
                .map(|x| cfg_num(x, "speed_tolerance"))
                .transpose()?
                .unwrap_or(DEFAULT_SPEED_TOLERANCE),
            terminate_on_collision: get("terminate_on_collision")
                .map(|x| cfg_bool(x, "terminate_on_collision"))
                .transpose()?
                .unwrap_or(false),
            slots,
            sim: match get("sim") {
                Some(v) => SimSettings::from_value(v)?,
                None => SimSettings::default(),
            },
            sensing_range: get("sensing_range")
                .map(|x| cfg_limit(x, "sensing_range"))
                .transpose()?,
            u_max: get("u_max").map(|x| cfg_limit(x, "u_max")).transpose()?,
            noise: {
                let sigma = |k: &str| number_or(k, 0.0);
                Noise {
                    obs_position: sigma("obs_noise_position")?,
                    obs_velocity: sigma("obs_noise_velocity")?,
                    action: sigma("action_noise")?,
                    disturbance: sigma("disturbance_std")?,
                    disturbance_hold: sigma("disturbance_hold")?,
                    actuator: sigma("actuator_noise")?,
                }
            },
            lidar: match get("observation") {
                None => None,
                Some(Value::Str(s)) if s == "nearest" => None,
                Some(Value::Str(s)) if s == "lidar" => Some(Lidar {
                    rays: match get("lidar_rays") {
                        None => DEFAULT_LIDAR_RAYS,
                        Some(Value::Int(i)) if *i >= 1 => *i as usize,
                        Some(o @ Value::Int(_)) => {
                            return Err(Error::value(
                                "lidar_rays",
                                format!(
                                    "must be an integer in 1..={MAX_LIDAR_RAYS}, got {}",
                                    o.brief()
                                ),
                            ));
                        }
                        Some(o) => return Err(Error::ty("lidar_rays", "an int", o.brief())),
                    },
                    range: get("lidar_range")
                        .map(|x| cfg_limit(x, "lidar_range"))
                        .transpose()?
                        .unwrap_or(DEFAULT_LIDAR_RANGE),
                }),
                Some(o) => {
                    return Err(Error::value(
                        "observation",
                        format!("must be \"nearest\" or \"lidar\", got {}", o.brief()),
                    ));
                }
            },
            randomize: {
                let factor = |k: &str| number_or(k, 1.0);
                Randomize {
                    mass: factor("randomize_mass")?,
                    spring: factor("randomize_spring")?,
                    radius: factor("randomize_radius")?,
                }
            },
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Default formation preset of the environments.
pub const DEFAULT_FORMATION: &str = "pentagon";
/// Default field preset of the environments.
pub const DEFAULT_FIELD: &str = "medium";
/// Default time limit of an episode, in control steps (30 s at the default dt): the
/// Gymnasium registration's, the vector envs', the adapters' and the benchmark's.
pub const DEFAULT_MAX_EPISODE_STEPS: usize = 600;
/// Default control step dt (s).
pub const DEFAULT_DT: f64 = crate::scenario::DEFAULT_DT;
/// Default number of observed obstacles per co-leader.
pub const DEFAULT_K_OBSTACLES: usize = 4;
/// Default success tolerance on every agent's goal error (m).
pub const DEFAULT_GOAL_TOLERANCE: f64 = crate::model::metrics::CONVERGE_TOL;
/// Default success tolerance on every agent's speed (m/s).
pub const DEFAULT_SPEED_TOLERANCE: f64 = 0.1;
/// Default Δν per unit action.
pub const DEFAULT_NU_RESIDUAL_SCALE: f64 = 10.0;
/// Default acceleration residual per unit action (m/s²).
pub const DEFAULT_ACCEL_RESIDUAL_SCALE: f64 = 2.0;

/// The keyword arguments of the Python environments, in their documented order, with their
/// defaults (`Null`: none, the engine decides: the preset's tuned gains, the action mode's
/// residual scale, the formation's own size). The Python layer reads this list; it holds no
/// default of its own.
pub fn env_defaults() -> Vec<(&'static str, Value)> {
    let s = |x: &str| Value::Str(x.into());
    vec![
        ("formation", s(DEFAULT_FORMATION)),
        ("n_agents", Value::Null),
        ("formation_size", Value::Null),
        ("field", s(DEFAULT_FIELD)),
        ("scenario", Value::Null),
        ("action_mode", s("nu")),
        ("residual_scale", Value::Null),
        ("dt", Value::Float(DEFAULT_DT)),
        ("nu_gain", Value::Null),
        ("alpha", Value::Null),
        ("b", Value::Null),
        ("avoid", Value::Null),
        ("reward_weights", Value::Null),
        ("terminate_on_collision", Value::Bool(false)),
        ("k_obstacles", Value::Int(DEFAULT_K_OBSTACLES as i64)),
        ("goal_tolerance", Value::Float(DEFAULT_GOAL_TOLERANCE)),
        ("speed_tolerance", Value::Float(DEFAULT_SPEED_TOLERANCE)),
        ("sim", Value::Null),
        ("sensing_range", Value::Null),
        ("u_max", Value::Null),
        ("obs_noise_position", Value::Float(0.0)),
        ("obs_noise_velocity", Value::Float(0.0)),
        ("action_noise", Value::Float(0.0)),
        ("disturbance_std", Value::Float(0.0)),
        ("disturbance_hold", Value::Float(0.0)),
        ("actuator_noise", Value::Float(0.0)),
        ("observation", Value::Str("nearest".into())),
        ("lidar_rays", Value::Int(DEFAULT_LIDAR_RAYS as i64)),
        ("lidar_range", Value::Float(DEFAULT_LIDAR_RANGE)),
        ("randomize_mass", Value::Float(1.0)),
        ("randomize_spring", Value::Float(1.0)),
        ("randomize_radius", Value::Float(1.0)),
    ]
}
