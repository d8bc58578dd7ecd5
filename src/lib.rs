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

pub mod batch;
pub mod control;
pub mod dynamics;
pub mod env;
pub mod error;
pub mod field;
pub mod formation;
pub mod limits;
pub mod metrics;
#[cfg(test)]
mod proptests;
pub mod scenario;
pub mod sim;
pub mod value;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
pub use scenario::Scenario;
