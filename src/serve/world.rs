//! A served world: one environment (dm_env semantics) or a native batch (vector-env
//! semantics), built from `CreateWorld` settings with the checks and messages of the Python
//! environments' keyword arguments.
//!
//! ## Sequences
//! Joining starts no episode. A `ResetRequest` resets (its `seed`, else on the world's
//! first episode the `seed` setting, else the episode-seed stream continues, as
//! `env.reset()` does locally); the next `StepRequest` then returns the first observation
//! (state RUNNING, its actions ignored). A first `StepRequest` with no reset before it resets
//! with the `seed` setting itself. With one environment, the step that ends an episode is
//! TERMINATED (success, or contact with `terminate_on_collision`) or INTERRUPTED (the time
//! limit `max_episode_steps`), and carries the terminal observation; the next step starts a
//! new sequence with the next episode of the stream. A batch world is always RUNNING: its
//! sub-environments reset themselves (NEXT_STEP autoreset, as the in-process vector env),
//! and per-environment `terminated`, `truncated` and `reset` tensors say where.

use super::proto::{ActionObservationSpecs, DataType, EnvironmentStateType, Tensor, TensorSpec};
use super::tensor::{self, TensorResult};
use crate::env::{
    Batch, DEFAULT_MAX_EPISODE_STEPS, Env, EnvConfig, REWARD_TERM_COUNT, StepOut, env_defaults,
};
use crate::error::Error;
use crate::model::metrics::{METRIC_COUNT, metrics_vector};
use crate::scenario::Scenario;
use crate::scenario::value::Value;
use crate::{AGENT_FEATURES, OBS_BOUND};
use std::collections::HashMap;
use std::sync::Arc;

/// Settings of `CreateWorld` besides the environment's keyword arguments.
pub const WORLD_SETTINGS: [&str; 4] = ["num_envs", "vector", "seed", "max_episode_steps"];

/// The gains the Python environments take as separate keywords; they form the engine's
/// `controller` table.
const GAIN_KEYS: [&str; 4] = ["nu_gain", "alpha", "b", "avoid"];

/// Keys that describe the random episodes and so cannot go with a fixed scenario.
const RANDOM_ONLY: [&str; 4] = ["formation", "field", "n_agents", "formation_size"];

/// The observation tensors of a world, in uid order (uid = index + 1).
pub const OBSERVATIONS: [&str; 15] = [
    "observation",
    "reward",
    "discount",
    "terminated",
    "truncated",
    "reset",
    "is_success",
    "collided",
    "episode_seed",
    "reward_terms",
    "metrics",
    "slot_agents",
    "agent_features",
    "episode_collided",
    "contacts_so_far",
];

/// The uid of the one action tensor, `action`.
pub const ACTION_UID: u64 = 1;

/// A request error: a google.rpc code, the message, and the Python exception class the
/// in-process environment raises for the same input (a client raises that one).
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// google.rpc.Code.
    pub code: i32,
    /// What is wrong, naming the field and the value.
    pub message: String,
    /// "ValueError", "TypeError", "MemoryError", … (sent as a status detail).
    pub exception: &'static str,
}

/// The type URL of the status detail that names the Python exception class.
pub const EXCEPTION_TYPE_URL: &str = "type.googleapis.com/fvsa_env.PythonException";

/// google.rpc codes the server answers with.
pub mod code {
    /// The request is malformed (a setting, a tensor).
    pub const INVALID_ARGUMENT: i32 = 3;
    /// No such world.
    pub const NOT_FOUND: i32 = 5;
    /// A world of that name exists (never: names are unique).
    pub const ALREADY_EXISTS: i32 = 6;
    /// A limit of the server (worlds, environments, memory).
    pub const RESOURCE_EXHAUSTED: i32 = 8;
    /// The request does not fit the stream's state (step before join, double join, …).
    pub const FAILED_PRECONDITION: i32 = 9;
    /// The request kind is not served (protocol extensions).
    pub const UNIMPLEMENTED: i32 = 12;
    /// The engine failed while stepping (for example tolerances that cannot be met).
    pub const INTERNAL: i32 = 13;
}

impl Refusal {
    /// An INVALID_ARGUMENT refusal.
    pub fn invalid(message: impl Into<String>) -> Self {
        Refusal::new(code::INVALID_ARGUMENT, message)
    }
    /// A refusal with `code` (the exception: ValueError for a bad argument, KeyError for a
    /// missing world or property, RuntimeError otherwise; the engine's own errors keep
    /// their classes, see the `From<Error>` impl).
    pub fn new(code: i32, message: impl Into<String>) -> Self {
        Refusal {
            code,
            message: message.into(),
            exception: match code {
                code::INVALID_ARGUMENT => "ValueError",
                code::NOT_FOUND => "KeyError",
                _ => "RuntimeError",
            },
        }
    }
}

impl From<Error> for Refusal {
    /// The engine's errors: a memory shortfall is RESOURCE_EXHAUSTED, every other (a
    /// setting's type or value) INVALID_ARGUMENT; the message is the engine's own, as the
    /// Python environments raise it.
    fn from(e: Error) -> Self {
        let (code, exception) = match e {
            Error::Memory { .. } => (code::RESOURCE_EXHAUSTED, "MemoryError"),
            Error::Io { .. } | Error::Connection { .. } | Error::Unauthenticated { .. } => {
                (code::INTERNAL, "OSError")
            }
            Error::Type { .. } => (code::INVALID_ARGUMENT, "TypeError"),
            // the server installs no interrupt hook: never raised there
            Error::Interrupted => (code::INTERNAL, "RuntimeError"),
            Error::Value { .. }
            | Error::UnknownKey { .. }
            | Error::MissingKey { .. }
            | Error::Parse { .. } => (code::INVALID_ARGUMENT, "ValueError"),
        };
        Refusal {
            code,
            message: e.to_string(),
            exception,
        }
    }
}

/// Limits a world is built within.
#[derive(Debug, Clone, Copy)]
pub struct WorldLimits {
    /// Largest `num_envs` of one world.
    pub max_envs: usize,
    /// Threads a batch world steps with (0 = every core).
    pub threads: usize,
}

/// The engine of a world.
enum Engine {
    Single(Box<Env>),
    Batch(Box<Batch>),
}

/// What the next step does.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Next {
    /// Start a sequence: reset with the world's `seed` setting (nothing has run yet).
    FirstReset,
    /// Start a sequence with the episode already reset (by a `ResetRequest`).
    Start,
    /// Start a sequence with the stream's next episode (the last one ended).
    FollowingEpisode,
    /// Step.
    Step,
}

/// One world.
pub struct World {
    engine: Engine,
    num_envs: usize,
    vector: bool,
    obs_dim: usize,
    act_dim: usize,
    slots: usize,
    n_agents: usize,
    seed: Option<u64>,
    max_steps: Option<usize>,
    next: Next,
    specs: ActionObservationSpecs,
    /// The last step's outputs (single world), for the observations asked for.
    last: Option<StepOut>,
    steps: usize,
    batch_out: Option<crate::env::BatchOut>,
}

/// The settings of a `CreateWorld` request as the engine's configuration, the fixed
/// scenario and the world's own settings.
struct Parsed {
    cfg: EnvConfig,
    num_envs: usize,
    vector: bool,
    seed: Option<u64>,
    max_steps: Option<usize>,
}

fn allowed_settings() -> Vec<&'static str> {
    env_defaults()
        .into_iter()
        .map(|(k, _)| k)
        .chain(WORLD_SETTINGS)
        .collect()
}

fn parse_settings(settings: &HashMap<String, Tensor>) -> Result<Parsed, Refusal> {
    let allowed = allowed_settings();
    // the first unknown setting in name order (a map has no order of its own)
    let mut names: Vec<&String> = settings.keys().collect();
    names.sort();
    if let Some(k) = names.iter().find(|k| !allowed.contains(&k.as_str())) {
        return Err(Refusal::invalid(format!(
            "CreateWorld got an unexpected setting '{k}' (allowed: {})",
            allowed.join(", ")
        )));
    }
    let bad = |e: String| Refusal::invalid(e);
    let count = |k: &str, min: i64| -> Result<Option<usize>, Refusal> {
        let Some(t) = settings.get(k) else {
            return Ok(None);
        };
        match tensor::setting_value(t, k).map_err(bad)? {
            Value::Int(i) if i >= min => Ok(Some(i as usize)),
            v => Err(Refusal::invalid(format!(
                "{k}: must be an int >= {min}, got {}",
                v.brief()
            ))),
        }
    };
    let num_envs = count("num_envs", 1)?.unwrap_or(1);
    let vector = match settings.get("vector") {
        None => num_envs > 1,
        Some(t) => match tensor::setting_value(t, "vector").map_err(bad)? {
            Value::Bool(b) => b,
            v => {
                return Err(Refusal::invalid(format!(
                    "vector: must be a bool, got {}",
                    v.brief()
                )));
            }
        },
    };
    if !vector && num_envs > 1 {
        return Err(Refusal::invalid(format!(
            "vector: a world of num_envs={num_envs} is a vector world, got vector=false"
        )));
    }
    let max_steps = match count("max_episode_steps", 0)? {
        None => Some(DEFAULT_MAX_EPISODE_STEPS),
        Some(0) => None,
        Some(m) => Some(m),
    };
    let seed = settings
        .get("seed")
        .map(|t| tensor::setting_u64(t, "seed"))
        .transpose()
        .map_err(bad)?;
    let scenario = match settings.get("scenario") {
        None => None,
        Some(t) => {
            let text = tensor::setting_text(t, "scenario").map_err(bad)?;
            let format = if text.trim_start().starts_with('{') {
                "json"
            } else {
                "toml"
            };
            Some(Scenario::from_text(text, format)?)
        }
    };
    let mut cfg: Vec<(String, Value)> = vec![];
    let mut controller: Vec<(String, Value)> = vec![];
    for (k, default) in env_defaults() {
        if k == "scenario" {
            continue;
        }
        let given = settings
            .get(k)
            .map(|t| tensor::setting_value(t, k))
            .transpose()
            .map_err(bad)?;
        if scenario.is_some() && RANDOM_ONLY.contains(&k) {
            if given.as_ref().is_some_and(|v| *v != Value::Null) {
                return Err(Refusal::invalid(format!(
                    "{k}: cannot be combined with a fixed scenario"
                )));
            }
            continue;
        }
        let v = given.unwrap_or(default);
        if v == Value::Null {
            continue;
        }
        if GAIN_KEYS.contains(&k) {
            controller.push((k.into(), v));
        } else {
            cfg.push((k.into(), v));
        }
    }
    if !controller.is_empty() {
        cfg.push(("controller".into(), Value::Map(controller)));
    }
    let cfg = EnvConfig::from_value(&Value::Map(cfg), scenario)?;
    Ok(Parsed {
        cfg,
        num_envs,
        vector,
        seed,
        max_steps,
    })
}

/// A seed from the process's random state (a world with no `seed` setting, as an unseeded
/// local environment draws one), below 2^62 like the local environments' first draw.
fn fresh_seed() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
    );
    h.finish() >> 2
}

impl World {
    /// Build a world from `CreateWorld` settings.
    pub fn create(
        settings: &HashMap<String, Tensor>,
        limits: WorldLimits,
    ) -> Result<Self, Refusal> {
        let p = parse_settings(settings)?;
        if p.num_envs > limits.max_envs {
            return Err(Refusal::new(
                code::RESOURCE_EXHAUSTED,
                format!(
                    "num_envs: this server serves at most {} environments per world, got {}",
                    limits.max_envs, p.num_envs
                ),
            ));
        }
        let (obs_dim, act_dim, slots) = (p.cfg.obs_dim(), p.cfg.act_dim(), p.cfg.slots);
        let engine = if !p.vector {
            Engine::Single(Box::new(Env::new(Arc::new(p.cfg))?))
        } else {
            Engine::Batch(Box::new(Batch::new(
                p.cfg,
                p.num_envs,
                limits.threads,
                p.max_steps,
            )?))
        };
        let n_agents = match &engine {
            Engine::Single(e) => e.scenario.n(),
            Engine::Batch(b) => b.env(0).scenario.n(),
        };
        let mut w = World {
            engine,
            num_envs: p.num_envs,
            vector: p.vector,
            obs_dim,
            act_dim,
            slots,
            n_agents,
            seed: p.seed,
            max_steps: p.max_steps,
            next: Next::FirstReset,
            specs: ActionObservationSpecs::default(),
            last: None,
            steps: 0,
            batch_out: None,
        };
        w.specs = w.build_specs();
        Ok(w)
    }

    /// The action and observation specs.
    pub fn specs(&self) -> &ActionObservationSpecs {
        &self.specs
    }

    /// Whether it is a vector world (batched tensors, autoreset).
    pub fn is_vector(&self) -> bool {
        self.vector
    }

    /// Sub-environments of the world.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    fn batched(&self, shape: &[usize]) -> Vec<usize> {
        if !self.vector {
            shape.to_vec()
        } else {
            std::iter::once(self.num_envs)
                .chain(shape.iter().copied())
                .collect()
        }
    }

    fn build_specs(&self) -> ActionObservationSpecs {
        use tensor::{bounded_f32, bounded_f64, spec};
        let b = |s: &[usize]| self.batched(s);
        let obs: [TensorSpec; 15] = [
            bounded_f32("observation", &b(&[self.obs_dim]), -OBS_BOUND, OBS_BOUND),
            spec("reward", DataType::Double, &b(&[])),
            bounded_f64("discount", &b(&[]), 0.0, 1.0),
            spec("terminated", DataType::Bool, &b(&[])),
            spec("truncated", DataType::Bool, &b(&[])),
            spec("reset", DataType::Bool, &b(&[])),
            spec("is_success", DataType::Bool, &b(&[])),
            spec("collided", DataType::Bool, &b(&[])),
            spec("episode_seed", DataType::Uint64, &b(&[])),
            spec("reward_terms", DataType::Double, &b(&[REWARD_TERM_COUNT])),
            spec("metrics", DataType::Double, &b(&[METRIC_COUNT])),
            spec("slot_agents", DataType::Int64, &b(&[self.slots])),
            bounded_f32(
                "agent_features",
                &b(&[self.n_agents, AGENT_FEATURES]),
                -OBS_BOUND,
                OBS_BOUND,
            ),
            spec("episode_collided", DataType::Bool, &b(&[])),
            spec("contacts_so_far", DataType::Uint64, &b(&[])),
        ];
        ActionObservationSpecs {
            actions: HashMap::from([(
                ACTION_UID,
                bounded_f32("action", &b(&[self.act_dim]), -1.0, 1.0),
            )]),
            observations: obs
                .into_iter()
                .enumerate()
                .map(|(i, s)| (i as u64 + 1, s))
                .collect(),
        }
    }

    /// Reset the episode(s): with `seed`, that seed (sub-environment i gets seed + i);
    /// without, the `seed` setting on the first episode, else the stream's next. The next
    /// step returns the first observation.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(), Refusal> {
        let seed = match (seed, self.next) {
            (Some(s), _) => Some(s),
            (None, Next::FirstReset) => Some(self.seed.unwrap_or_else(fresh_seed)),
            (None, _) => None,
        };
        match &mut self.engine {
            Engine::Single(e) => e.reset(seed)?,
            Engine::Batch(b) => {
                b.reset(seed)?;
            }
        }
        self.next = Next::Start;
        self.steps = 0;
        self.last = None;
        self.batch_out = None;
        Ok(())
    }

    /// Parse, check and stage one step; returns the state. `actions` are ignored on the
    /// first step of a sequence (the protocol's rule); otherwise the `action` tensor, if
    /// given, must be float32, of the spec's shape, finite and within [−1, 1] (not given:
    /// the zero residual, the analytic law), and no other uid may be given.
    pub fn step(
        &mut self,
        actions: &HashMap<u64, Tensor>,
    ) -> Result<EnvironmentStateType, Refusal> {
        match self.next {
            Next::FirstReset => {
                self.reset(None)?;
                self.next = Next::Step;
                return Ok(EnvironmentStateType::Running);
            }
            Next::Start => {
                self.next = Next::Step;
                return Ok(EnvironmentStateType::Running);
            }
            Next::FollowingEpisode => {
                self.reset(None)?;
                self.next = Next::Step;
                return Ok(EnvironmentStateType::Running);
            }
            Next::Step => {}
        }
        let action = self.action(actions)?;
        match &mut self.engine {
            Engine::Single(e) => {
                let out = e.step(&action).map_err(|err| {
                    Refusal::new(code::INTERNAL, format!("the step failed: {err}"))
                })?;
                self.steps += 1;
                self.last = Some(out);
                let truncated = self.max_steps.is_some_and(|m| self.steps >= m);
                if out.terminated {
                    self.next = Next::FollowingEpisode;
                    Ok(EnvironmentStateType::Terminated)
                } else if truncated {
                    self.next = Next::FollowingEpisode;
                    Ok(EnvironmentStateType::Interrupted)
                } else {
                    Ok(EnvironmentStateType::Running)
                }
            }
            Engine::Batch(b) => {
                let out = b.step(&action).map_err(|err| {
                    Refusal::new(code::INTERNAL, format!("the step failed: {err}"))
                })?;
                self.batch_out = Some(out);
                Ok(EnvironmentStateType::Running)
            }
        }
    }

    fn action(&self, actions: &HashMap<u64, Tensor>) -> Result<Vec<f32>, Refusal> {
        if let Some(uid) = actions.keys().find(|&&u| u != ACTION_UID) {
            return Err(Refusal::invalid(format!(
                "actions: unknown action uid {uid} (the action is uid {ACTION_UID}, \"action\")"
            )));
        }
        let shape = self.batched(&[self.act_dim]);
        let Some(t) = actions.get(&ACTION_UID) else {
            // no action: the zero residual, i.e. the analytic law
            return Ok(vec![0.0; shape.iter().product()]);
        };
        tensor::decode_f32(t, "action", &shape, -1.0, 1.0).map_err(Refusal::invalid)
    }

    /// The observation tensor of `uid` after the last step (or the first observation).
    pub fn observe(&self, uid: u64) -> TensorResult<Tensor> {
        let name = uid
            .checked_sub(1)
            .and_then(|i| OBSERVATIONS.get(i as usize))
            .ok_or_else(|| format!("requested_observations: unknown observation uid {uid}"))?;
        let shape = |s: &[usize]| self.batched(s);
        Ok(match &self.engine {
            Engine::Single(e) => self.observe_single(e, name, &shape),
            Engine::Batch(b) => self.observe_batch(b, name, &shape),
        })
    }

    fn observe_single(
        &self,
        e: &Env,
        name: &str,
        shape: &dyn Fn(&[usize]) -> Vec<usize>,
    ) -> Tensor {
        use tensor::*;
        let last = self.last.unwrap_or_default();
        let ended = matches!(self.next, Next::FollowingEpisode);
        match name {
            "observation" => {
                let mut o = vec![0.0f32; self.obs_dim];
                e.observe(&mut o);
                f32_tensor(o, &shape(&[self.obs_dim]))
            }
            "reward" => f64_tensor(vec![last.reward], &[]),
            "discount" => f64_tensor(vec![if last.terminated { 0.0 } else { 1.0 }], &[]),
            "terminated" => bool_tensor(vec![last.terminated], &[]),
            "truncated" => bool_tensor(vec![ended && !last.terminated], &[]),
            "reset" => bool_tensor(vec![self.last.is_none()], &[]),
            "is_success" => bool_tensor(vec![last.success], &[]),
            "collided" => bool_tensor(vec![last.collided], &[]),
            "episode_seed" => u64_tensor(vec![e.episode_seed], &[]),
            "reward_terms" => f64_tensor(last.terms.to_vec(), &[REWARD_TERM_COUNT]),
            "metrics" => f64_tensor(metrics_vector(&e.metrics()).to_vec(), &[METRIC_COUNT]),
            "slot_agents" => i64_tensor(slot_agents(e), &[self.slots]),
            "episode_collided" => bool_tensor(vec![last.contacts > 0], &[]),
            "contacts_so_far" => u64_tensor(vec![last.contacts], &[]),
            _ => {
                let mut f = vec![0.0f32; self.n_agents * AGENT_FEATURES];
                e.agent_features(&mut f);
                f32_tensor(f, &[self.n_agents, AGENT_FEATURES])
            }
        }
    }

    fn observe_batch(
        &self,
        b: &Batch,
        name: &str,
        shape: &dyn Fn(&[usize]) -> Vec<usize>,
    ) -> Tensor {
        use tensor::*;
        let n = self.num_envs;
        let envs = || (0..n).map(|i| b.env(i));
        let out = self.batch_out.as_ref();
        let flags = |f: fn(&crate::env::BatchOut) -> &Vec<bool>, first: bool| {
            out.map_or_else(|| vec![first; n], |o| f(o).clone())
        };
        match name {
            "observation" => {
                let od = self.obs_dim;
                let o = match out {
                    Some(o) => o.obs.clone(),
                    None => {
                        let mut o = vec![0.0f32; n * od];
                        for (e, row) in envs().zip(o.chunks_exact_mut(od)) {
                            e.observe(row);
                        }
                        o
                    }
                };
                f32_tensor(o, &shape(&[od]))
            }
            "reward" => f64_tensor(out.map_or(vec![0.0; n], |o| o.reward.clone()), &[n]),
            "discount" => f64_tensor(
                out.map_or(vec![1.0; n], |o| {
                    o.terminated
                        .iter()
                        .map(|&t| if t { 0.0 } else { 1.0 })
                        .collect()
                }),
                &[n],
            ),
            "terminated" => bool_tensor(flags(|o| &o.terminated, false), &[n]),
            "truncated" => bool_tensor(flags(|o| &o.truncated, false), &[n]),
            "reset" => bool_tensor(flags(|o| &o.reset, true), &[n]),
            "is_success" => bool_tensor(flags(|o| &o.success, false), &[n]),
            "collided" => bool_tensor(flags(|o| &o.collided, false), &[n]),
            "episode_seed" => u64_tensor(envs().map(|e| e.episode_seed).collect(), &[n]),
            "reward_terms" => f64_tensor(
                out.map_or(vec![0.0; n * REWARD_TERM_COUNT], |o| o.terms.clone()),
                &[n, REWARD_TERM_COUNT],
            ),
            "metrics" => f64_tensor(
                out.map_or(vec![f64::NAN; n * METRIC_COUNT], |o| o.metrics.clone()),
                &[n, METRIC_COUNT],
            ),
            "slot_agents" => i64_tensor(envs().flat_map(slot_agents).collect(), &[n, self.slots]),
            "episode_collided" => bool_tensor(
                out.map_or(vec![false; n], |o| {
                    o.contacts.iter().map(|&c| c > 0).collect()
                }),
                &[n],
            ),
            "contacts_so_far" => u64_tensor(out.map_or(vec![0; n], |o| o.contacts.clone()), &[n]),
            _ => {
                let per = self.n_agents * AGENT_FEATURES;
                let mut f = vec![0.0f32; n * per];
                for (e, row) in envs().zip(f.chunks_exact_mut(per)) {
                    e.agent_features(row);
                }
                f32_tensor(f, &[n, self.n_agents, AGENT_FEATURES])
            }
        }
    }
}

/// Agent index per slot, −1 for padding.
fn slot_agents(e: &Env) -> Vec<i64> {
    e.slots.iter().map(|s| s.map_or(-1, |i| i as i64)).collect()
}

/// The world's read-only properties (the protocol's properties extension), with their
/// meaning: what a client needs besides the specs, at any time after joining.
pub const PROPERTIES: [(&str, &str); 9] = [
    ("num_envs", "environments of the world"),
    ("n_agents", "robots of the formation"),
    ("n_slots", "co-leader slots of the action and observation"),
    ("obs_per_slot", "observation floats per slot"),
    ("act_per_slot", "action floats per slot"),
    (
        "horizon",
        "control steps of the current episode's scenario, floor(duration / dt)",
    ),
    (
        "slot_agents",
        "agent index of every slot in the current episode (-1: padding)",
    ),
    ("scenario", "the current episode's scenario as JSON text"),
    (
        "metrics",
        "the engine's metrics of the current episode so far (METRIC_NAMES order)",
    ),
];

impl World {
    fn envs(&self) -> Vec<&Env> {
        match &self.engine {
            Engine::Single(e) => vec![e],
            Engine::Batch(b) => (0..b.len()).map(|i| b.env(i)).collect(),
        }
    }

    /// The property `key` now.
    pub fn property(&self, key: &str) -> std::result::Result<Tensor, Refusal> {
        use tensor::*;
        let envs = self.envs();
        let per_env = |inner: &[usize]| self.batched(inner);
        let int = |v: usize| i64_tensor(vec![v as i64], &[]);
        Ok(match key {
            "num_envs" => int(self.num_envs),
            "n_agents" => int(self.n_agents),
            "n_slots" => int(self.slots),
            "obs_per_slot" => int(self.obs_dim / self.slots),
            "act_per_slot" => int(self.act_dim / self.slots),
            "horizon" => i64_tensor(
                envs.iter().map(|e| e.scenario.steps() as i64).collect(),
                &per_env(&[]),
            ),
            "slot_agents" => i64_tensor(
                envs.iter().flat_map(|e| slot_agents(e)).collect(),
                &per_env(&[self.slots]),
            ),
            "scenario" => str_tensor(
                envs.iter()
                    .map(|e| e.scenario.to_text("json"))
                    .collect::<crate::error::Result<Vec<_>>>()?,
                &per_env(&[]),
            ),
            "metrics" => f64_tensor(
                envs.iter()
                    .flat_map(|e| metrics_vector(&e.metrics()))
                    .collect(),
                &per_env(&[METRIC_COUNT]),
            ),
            _ => {
                return Err(Refusal::new(
                    code::NOT_FOUND,
                    format!(
                        "property {key:?}: no such property (properties: {})",
                        PROPERTIES.map(|(k, _)| k).join(", ")
                    ),
                ));
            }
        })
    }

    /// The spec of every property.
    pub fn property_specs(&self) -> Vec<(TensorSpec, &'static str)> {
        use tensor::spec;
        let b = |s: &[usize]| self.batched(s);
        PROPERTIES
            .iter()
            .map(|&(k, what)| {
                let s = match k {
                    "horizon" => spec(k, DataType::Int64, &b(&[])),
                    "slot_agents" => spec(k, DataType::Int64, &b(&[self.slots])),
                    "scenario" => spec(k, DataType::String, &b(&[])),
                    "metrics" => spec(k, DataType::Double, &b(&[METRIC_COUNT])),
                    _ => spec(k, DataType::Int64, &[]),
                };
                (s, what)
            })
            .collect()
    }
}
