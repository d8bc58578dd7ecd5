//! # fvsa_env: the flexible virtual structure (FVSA) formation engine
//!
//! n planar agents, double integrators m_i q̈_i = u_i. Virtual spring-dampers chain them in
//! X order and in Y order (u_f = −(B Ẋ + D X + E), tridiagonal in chain order). The agents
//! on the convex hull of the desired shape (the co-leaders) also get the attract law
//! u_a = −(b+α) q̇ − bα e and the regulating term u_r = ν R^⊥ with ν = g Σ_k s_k/d_k that bends
//! their path around circular obstacles. The model, its conventions and the paper's
//! misprints are written out in fvsa-model.md; this crate follows it.
//!
//! The core has no Python in it; the PyO3 layer lives in `python/` behind the `python`
//! feature.
#![warn(missing_docs)]
// Numerical kernels walk several parallel arrays (x, v, goals, masses) with one index.
#![allow(clippy::needless_range_loop)]

//! ## Layout
//!
//! Lowest first; a module uses only the modules of the rows above its own (and `error`,
//! which every layer uses). A test (`tests/test_layers.py`) checks the `crate::` paths of
//! every module outside its unit tests against this table.
//!
//! | layer | module | what it owns |
//! |---|---|---|
//! | leaf | `error`, `simd`, `interrupt` | the error type; lane arithmetic ([`Simd`] levels chosen at run time); the stop flag that long loops poll (Ctrl-C) |
//! | geometry | `geometry` | norm, coordinate order, [`Obstacle`] |
//! | scenario | `scenario` (+ `value`, `limits`) | the scenario schema, its defaults, its parser and bounds |
//! | control | [`control`] | the co-leader law u_a, R, ν, u_r as pure functions |
//! | model | `model::formation`, `model::dynamics`, `model::integrator`, `model::metrics`, `model::sim` | chains and co-leaders; the model and its forces; its IMEX integrator (SIMD lanes across environments, one environment a group of one); metrics; the analytic rollout |
//! | presets | `presets` | seeded random formations and obstacle fields |
//! | env | `env` (+ `config`, `randomize`, `batch`) | one RL episode, its configuration and observation layout, the batch |
//! | serve | [`serve`] (feature `serve`, on by default) | the dm_env_rpc server: worlds of environments or batches over gRPC; its Rust client |
//! | python | `python` (feature `python`) | the PyO3 binding, nothing else |
//!
//! The public API is what this page re-exports.

pub mod control;
mod env;
mod error;
mod geometry;
mod interrupt;
mod model;
mod presets;
#[cfg(test)]
mod proptests;
mod scenario;
#[cfg(feature = "serve")]
pub mod serve;
mod simd;

#[cfg(feature = "python")]
mod python;

pub use env::{
    AGENT_FEATURES, ActionMode, Batch, DEFAULT_ACCEL_RESIDUAL_SCALE, DEFAULT_MAX_EPISODE_STEPS,
    DEFAULT_NU_RESIDUAL_SCALE, Env, EnvConfig, OBS_BASE, OBS_BOUND, OBS_OBSTACLE_FEATURES,
    OBS_PER_OBSTACLE, OBS_SLOT_FEATURES, REWARD_TERM_COUNT, REWARD_TERMS, RewardWeights, Source,
    StepOut, env_defaults, obs,
};
pub use error::{Error, Result};
pub use geometry::Obstacle;
pub use model::dynamics::{Model, Residual, State};
pub use model::formation::{Chain, coleaders};
pub use model::integrator::{
    ARK3, ARK4, ARK5, Integrator, MAX_STAGES, MAX_SUBSTEPS, MIN_SUBSTEP, Pair, Trace, tableau,
};
pub use model::metrics::{
    CONVERGE_TOL, METRIC_COUNT, METRIC_INFO, METRIC_KINDS, METRIC_NAMES, Metrics, metrics_vector,
};
pub use model::sim::{Dense, Rollout, simulate, simulate_dense};
pub use presets::{
    FIELD_PRESETS, FORMATION_PRESETS, FieldSpec, FormationSpec, obstacle_note, random_scenario,
    tuned_gains, tuned_presets,
};
pub use scenario::value::Value;
pub use scenario::{AvoidMode, CoLeaders, Gains, Method, PerAgent, PerLink, Scenario, Sim, Start};
pub use simd::Simd;
