//! Stated bounds on every input, and the memory check done before a large allocation.
//!
//! A value outside its bound has no physical meaning for this model, and each bound keeps
//! the arithmetic finite: with coordinates within ±[`MAX_COORD`] squared distances stay far
//! from overflow, and the time and memory of an untrusted scenario are bounded by the counts
//! below (one control step costs O(agents × (1 + obstacles)); `simulate` stores
//! 6 floats per agent and sample and is checked against the available memory first).
//!
//! | quantity | bound |
//! |---|---|
//! | coordinates (shape, start, goal, obstacle centres) | \|x\| ≤ 1e6 m |
//! | initial velocities | \|v\| ≤ 1e4 m/s |
//! | lengths (obstacle radius, contact distance, d_min, sensing range, field distances) | ≤ 1e6 m (a sensing range may be +∞) |
//! | u_max | ≤ 1e9 m/s² (or +∞) |
//! | mass | 1e-6 … 1e6 kg |
//! | stiffness, damping | ≤ 1e9 N/m, N·s/m |
//! | α, b, nu_gain | ≤ 1e6 |
//! | agents | 2 … 100 000 |
//! | obstacles | ≤ 10 000, agents × obstacles ≤ 1e6 |
//! | desired points | pairwise ≥ 1e-9 m apart |
//! | dt | 1e-12 … 1 s |
//! | max_substep | dt / 1e6 … 1 s |
//! | rtol, atol | 1e-14 … 1 |
//! | duration | ≤ 1e6 s, duration / dt ≤ 1e8 steps |
//! | name | ≤ 1000 characters |
//! | nesting of a scenario / config value | ≤ 32 levels |

use crate::error::{Error, Result};

/// Largest |coordinate| (m).
pub const MAX_COORD: f64 = 1e6;
/// Largest |initial velocity component| (m/s).
pub const MAX_SPEED: f64 = 1e4;
/// Largest length: obstacle radius, contact distance, d_min, field distances (m).
pub const MAX_LENGTH: f64 = 1e6;
/// Largest finite actuator limit u_max (m/s²).
pub const MAX_ACCEL: f64 = 1e9;
/// Largest standard deviation of a perturbation (m, m/s, m/s² or action units).
pub const MAX_NOISE: f64 = 1e6;
/// Smallest mass (kg).
pub const MIN_MASS: f64 = 1e-6;
/// Largest mass (kg).
pub const MAX_MASS: f64 = 1e6;
/// Largest link stiffness (N/m) and damping (N·s/m).
pub const MAX_LINK: f64 = 1e9;
/// Largest α, b (1/s) and ν gain.
pub const MAX_GAIN: f64 = 1e6;
/// Largest number of agents.
pub const MAX_AGENTS: usize = 100_000;
/// Largest number of obstacles.
pub const MAX_OBSTACLES: usize = 10_000;
/// Largest agents × obstacles (the cost of one step and of the placement checks).
pub const MAX_AGENT_OBSTACLE_PAIRS: usize = 1_000_000;
/// Most integrator step attempts (accepted + rejected) in one control step; more is an error
/// (and `sim.max_substep` below dt / this is refused up front).
pub const MAX_SUBSTEPS: usize = 1_000_000;
/// Smallest distance between two desired points (m).
pub const MIN_SEPARATION: f64 = 1e-9;
/// Largest control / sampling step (s).
pub const MAX_DT: f64 = 1.0;
/// Smallest control step dt (s): the integrator's smallest substep
/// ([`crate::model::integrator::MIN_SUBSTEP`]). Below it the arithmetic reaches subnormal
/// numbers (dt = 5e-324 gave a NaN error norm) and no step has a physical meaning.
pub const MIN_DT: f64 = 1e-12;
/// Smallest integrator tolerance (rtol, atol): below it the error test asks for more than
/// double precision can give.
pub const MIN_TOL: f64 = 1e-14;
/// Largest integrator tolerance (rtol, atol).
pub const MAX_TOL: f64 = 1.0;
/// Largest episode duration (s).
pub const MAX_DURATION: f64 = 1e6;
/// Largest number of control steps of one episode (duration / dt).
pub const MAX_STEPS: f64 = 1e8;
/// Largest scenario name (characters).
pub const MAX_NAME_CHARS: usize = 1000;
/// Deepest nesting of a value tree.
#[cfg_attr(not(feature = "python"), allow(dead_code))]
pub const MAX_DEPTH: usize = 32;
/// Largest number of environments of one batch.
pub const MAX_ENVS: usize = 1_000_000;
/// Largest residual scale (Δν in kg/s, or m/s², per unit action).
pub const MAX_RESIDUAL_SCALE: f64 = 1e6;
/// Largest |reward weight|.
pub const MAX_REWARD_WEIGHT: f64 = 1e6;

/// A number for a message: plain for moderate magnitudes, scientific otherwise.
pub fn num(x: f64) -> String {
    let a = x.abs();
    if a == 0.0 || (1e-3..1e5).contains(&a) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// `x` in [lo, hi] (in (0, hi] when `lo` is 0: the quantity must be positive), or a
/// [`Error::Value`] naming `key`, the value and the bound.
pub fn within(key: &str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<f64> {
    let ok_lo = if lo == 0.0 { x > 0.0 } else { x >= lo };
    if x.is_finite() && ok_lo && x <= hi {
        return Ok(x);
    }
    let u = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    let open = if lo == 0.0 { "(" } else { "[" };
    Err(Error::value(
        key,
        format!(
            "must be within {open}{}, {}]{u}, got {}",
            num(lo),
            num(hi),
            num(x)
        ),
    ))
}

/// `x` in [lo, hi], zero allowed at the low end, with the same message.
pub fn within_incl(key: &str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<f64> {
    if x.is_finite() && x >= lo && x <= hi {
        return Ok(x);
    }
    let u = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(Error::value(
        key,
        format!(
            "must be within [{}, {}]{u}, got {}",
            num(lo),
            num(hi),
            num(x)
        ),
    ))
}

/// Bytes of memory the system can still give (Linux: `MemAvailable`); None if unknown.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// Check that `bytes` (an estimate, possibly huge) can be allocated, before allocating:
/// more than the available memory, or a reservation the allocator refuses, is an
/// [`Error::Memory`] naming `what`. Never aborts.
pub fn check_memory(what: &str, bytes: f64) -> Result<()> {
    let fail = |why: String| {
        Err(Error::Memory {
            what: what.to_string(),
            message: why,
        })
    };
    if !(bytes.is_finite() && bytes < isize::MAX as f64) {
        return fail(format!(
            "needs {bytes:.3e} bytes, more than can be addressed"
        ));
    }
    if let Some(avail) = available_memory()
        && bytes > avail as f64
    {
        return fail(format!(
            "needs {:.3} GB but only {:.3} GB are available",
            bytes / 1e9,
            avail as f64 / 1e9
        ));
    }
    // A reservation touches no page; a refusal here is an error instead of an abort later.
    let mut probe: Vec<u8> = Vec::new();
    if probe.try_reserve_exact(bytes as usize).is_err() {
        return fail(format!(
            "needs {:.3} GB, which cannot be reserved",
            bytes / 1e9
        ));
    }
    Ok(())
}

/// Number of control steps ⌊duration/dt⌋ as a float (no integer overflow), checked
/// against [`MAX_STEPS`]; `key` names what to change.
pub fn check_steps(key: &str, duration: f64, dt: f64) -> Result<usize> {
    let steps = (duration / dt + 1e-9).floor();
    if !(steps.is_finite() && steps <= MAX_STEPS) {
        return Err(Error::value(
            key,
            format!(
                "duration {} s / dt {} s = {steps:.3e} steps, more than the limit of {MAX_STEPS:e}",
                num(duration),
                num(dt)
            ),
        ));
    }
    Ok(steps as usize)
}

/// What the memory of one environment of a batch depends on.
#[derive(Debug, Clone, Copy)]
pub struct EnvSize {
    /// Agents.
    pub agents: usize,
    /// Obstacles.
    pub obstacles: usize,
    /// Observation floats.
    pub obs_dim: usize,
    /// Action floats.
    pub act_dim: usize,
    /// Control steps of the longest episode (the replay log grows with them).
    pub episode_steps: f64,
    /// Substeps of a control step at least (dt / max_substep).
    pub substeps: f64,
}

/// Bytes of an environment of a batch apart from its agents' and obstacles' arrays: its
/// structs, the scenario's name and strings, hash tables and the allocator's overhead.
pub const ENV_FIXED_BYTES: f64 = 6144.0;
/// Bytes per agent: the scenario (shape, start, per-agent values), the model (goals, chain
/// orders and slots, masses, link constants, flags), state and residual, the metrics'
/// arrays (x order and ranks, travel bounds, two cell grids) and the controls' workspace,
/// with the allocator's rounding; measured, see `tests/test_resources.py`.
pub const AGENT_BYTES: f64 = 1100.0;
/// States the integrator's trace keeps room for between control steps (it gives back the
/// memory of more than twice as many, `Trace::trim`).
pub const TRACE_KEPT_STATES: usize = 8;
/// Bytes of one chunk of a control step's trace (4 MiB): a control step of more substeps
/// than this holds is taken in chunks, each read by the metrics (and the dense output)
/// before the next, so a trace never holds more (`Trace::chunk_states`).
pub const TRACE_CHUNK_BYTES: usize = 4 << 20;
/// States of a chunk at least, whatever the number of agents.
pub const TRACE_CHUNK_MIN_STATES: usize = 8;

/// The states of one chunk of a control step's trace for `n` agents: as many as
/// [`TRACE_CHUNK_BYTES`] hold (32 bytes per agent and state), at least
/// [`TRACE_CHUNK_MIN_STATES`].
pub fn trace_chunk_states(n: usize) -> usize {
    (TRACE_CHUNK_BYTES / (32 * n.max(1))).max(TRACE_CHUNK_MIN_STATES)
}
/// Bytes per agent of each state the integrator's trace keeps room for (positions and
/// velocities, two axes).
pub const TRACE_STATE_BYTES: f64 = 32.0;
/// Bytes per agent and obstacle: the sides s_ik (a float) and the contact flags.
pub const AGENT_OBSTACLE_BYTES: f64 = 24.0;

/// Estimated bytes of one environment of a batch: its arrays (per agent, per agent and
/// obstacle), the integrator's trace at the room it keeps between steps (or the states of
/// its shortest control step, if more, up to a chunk of [`TRACE_CHUNK_BYTES`]), the
/// observation in the three copies a step holds
/// (the batch's, the NumPy array, the previous step's), and the replay log of a whole
/// episode (4 bytes per action value, with the room of its doubling). A batch is checked
/// against the available memory with this before it is built; `tests/test_resources.py`
/// measures it against the resident memory.
pub fn env_bytes(e: &EnvSize) -> f64 {
    let n = e.agents as f64;
    // a control step of more substeps than a chunk holds is taken in chunks
    let chunk = trace_chunk_states(e.agents);
    let states = (e.substeps + 1.0)
        .max(2.0 * TRACE_KEPT_STATES as f64)
        .min(chunk as f64);
    ENV_FIXED_BYTES
        + AGENT_BYTES * n
        + AGENT_OBSTACLE_BYTES * n * e.obstacles as f64
        + TRACE_STATE_BYTES * n * states
        + 3.0 * 4.0 * e.obs_dim as f64
        + 2.0 * 4.0 * e.act_dim as f64 * e.episode_steps
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_reservations_are_errors_not_aborts() {
        assert!(check_memory("x", 1e30).is_err());
        assert!(check_memory("x", f64::NAN).is_err());
        assert!(check_memory("x", 4e18).is_err());
        assert!(check_memory("x", 1e6).is_ok());
    }

    #[test]
    fn step_counts_do_not_overflow() {
        assert!(check_steps("dt", 1e300, 1e-300).is_err());
        assert!(check_steps("dt", 1e9, 1e-12).is_err());
        assert_eq!(check_steps("dt", 20.0, 0.05).unwrap(), 400);
    }
}
