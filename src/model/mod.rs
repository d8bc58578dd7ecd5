//! The closed-loop model and its integration: the virtual structure (chains and co-leaders),
//! the IMEX integrator, the metrics taken along a trajectory, and the analytic rollout.

pub mod dynamics;
pub mod formation;
pub mod integrator;
pub mod metrics;
pub mod sim;
