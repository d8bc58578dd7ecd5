//! The environment server: FVSA worlds over DeepMind's dm_env_rpc protocol (gRPC
//! bidirectional streaming, `dm_env_rpc/v1/dm_env_rpc.proto`), served by tonic.
//!
//! A world is one environment or a native batch ([`world`]); a stream creates, joins,
//! steps, resets and destroys worlds ([`service`]). No PyO3 here: the Python layer starts
//! and stops a [`Server`] like any other caller.

pub mod client;
pub mod proto;
pub mod service;
pub mod tensor;
pub mod world;

pub use client::{Client, ClientConfig};
pub use service::{ServeConfig, Server};

#[cfg(test)]
mod tests;
