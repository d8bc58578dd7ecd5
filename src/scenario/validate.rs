//! Validation: the stated bounds of [`super::limits`], distinct desired points, and no start or
//! goal inside an obstacle; each error names the key that holds the value.

use super::*;
use crate::error::{Error, Result};

/// Every coordinate within ±[`limits::MAX_COORD`].
pub(super) fn check_coords(points: &[[f64; 2]], key: &str) -> Result<()> {
    for (i, p) in points.iter().enumerate() {
        for a in 0..2 {
            if p[a].is_nan() || p[a].abs() > limits::MAX_COORD {
                let k = if points.len() == 1 && !key.ends_with(']') && !key.contains("shape") {
                    format!("{key}[{a}]")
                } else {
                    format!("{key}[{i}][{a}]")
                };
                return Err(Error::value(
                    k,
                    format!(
                        "must be within [-{m}, {m}] m, got {x}",
                        m = limits::num(limits::MAX_COORD),
                        x = limits::num(p[a])
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Desired points pairwise at least [`limits::MIN_SEPARATION`] apart (−0.0 equals 0.0).
/// Expected O(n): each point is hashed to a grid cell of that size, and only the 3 × 3
/// cells around it can hold a point that close. The pair reported is the one with the
/// smallest later index, and for it the smallest earlier index.
pub(super) fn check_distinct(shape: &[[f64; 2]], key: &str) -> Result<()> {
    use std::collections::HashMap;
    let h = limits::MIN_SEPARATION;
    // coordinates are within ±1e6 m (checked first), so a cell index fits an i64
    let cell = |p: &[f64; 2]| ((p[0] / h).floor() as i64, (p[1] / h).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::with_capacity(shape.len());
    for (i, p) in shape.iter().enumerate() {
        let (cx, cy) = cell(p);
        let mut close: Option<usize> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(js) = grid.get(&(cx + dx, cy + dy)) {
                    for &j in js {
                        let q = &shape[j];
                        let d = crate::geometry::norm(p[0] - q[0], p[1] - q[1]);
                        if d < h && close.is_none_or(|c| j < c) {
                            close = Some(j);
                        }
                    }
                }
            }
        }
        if let Some(j) = close {
            let q = shape[j];
            let msg = if p[0] == q[0] && p[1] == q[1] {
                format!(
                    "agents {j} and {i} share the desired point [{}, {}]; desired points must be distinct",
                    p[0] + 0.0,
                    p[1] + 0.0
                )
            } else {
                format!(
                    "agents {j} and {i} have desired points [{}, {}] and [{}, {}] closer than {h:e} m; desired points must be distinct",
                    q[0], q[1], p[0], p[1]
                )
            };
            return Err(Error::value(key, msg));
        }
        grid.entry((cx, cy)).or_default().push(i);
    }
    Ok(())
}

/// Most pairs of agents in contact (closer than `sim.contact_distance`) that a desired
/// shape or a start layout may hold, per agent: [`CONTACT_PAIRS_PER_AGENT`] × n + 64.
pub const CONTACT_PAIRS_PER_AGENT: usize = 4;

/// Pairs of `points` that are surely in contact: the points are hashed to square cells of
/// side `cd`/2 (a cell's diagonal is below `cd`, so every pair within a cell is in contact),
/// and each cell of m points counts m(m−1)/2. A lower bound on the pairs in contact, which
/// grows as fast as they do (every pair in contact lies in a 5 × 5 block of cells); O(n)
/// expected. Returns the count and the fullest cell's first point.
fn pairs_surely_in_contact(points: &[[f64; 2]], cd: f64) -> (u64, usize, u64) {
    use std::collections::HashMap;
    let side = cd / 2.0;
    if side.is_nan() || side <= 0.0 || points.len() < 2 {
        return (0, 0, 0);
    }
    // coordinates within ±1e6 m, side ≥ the smallest positive double / 2: indices saturate
    // (`as i64`) rather than overflow, which only merges cells far beyond any coordinate
    let cell = |p: &[f64; 2]| ((p[0] / side).floor() as i64, (p[1] / side).floor() as i64);
    let mut grid: HashMap<(i64, i64), (u64, usize)> = HashMap::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        grid.entry(cell(p)).or_insert((0, i)).0 += 1;
    }
    let (mut pairs, mut worst, mut most) = (0u64, 0usize, 0u64);
    for &(m, first) in grid.values() {
        pairs += m * (m - 1) / 2;
        if m > most {
            (most, worst) = (m, first);
        }
    }
    (pairs, worst, most)
}

impl Scenario {
    /// Desired points and start positions not packed within the contact distance: more
    /// pairs surely in contact than [`CONTACT_PAIRS_PER_AGENT`] × n + 64 is an error. Robots
    /// closer than `sim.contact_distance` are in contact; a layout with many of them in
    /// contact at once has no physical meaning, and every pair in contact costs the metrics
    /// of every step (all n² of them for a shape packed within the contact distance).
    pub(super) fn check_contact_pairs(&self) -> Result<()> {
        let cd = self.sim.contact_distance;
        let n = self.n();
        let limit = (CONTACT_PAIRS_PER_AGENT * n + 64) as u64;
        let start = match &self.start {
            Start::Positions(p) => Some(p),
            Start::Center(_) => None,
        };
        for (key, points) in [
            ("formation.shape", Some(&self.shape)),
            ("start.positions", start),
        ] {
            let Some(points) = points else { continue };
            let (pairs, first, most) = pairs_surely_in_contact(points, cd);
            if pairs > limit {
                let p = points[first];
                return Err(Error::value(
                    key,
                    format!(
                        "at least {pairs} pairs of agents closer than sim.contact_distance = {} m \
                         (more than {limit}, {CONTACT_PAIRS_PER_AGENT} per agent + 64): {most} \
                         agents lie within {} m of each other around [{}, {}], robots in \
                         contact; spread the points or lower sim.contact_distance",
                        limits::num(cd),
                        limits::num(cd / 2.0 * std::f64::consts::SQRT_2),
                        p[0],
                        p[1]
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The stated bounds of [`crate::scenario::limits`], each error naming the key that holds the value.
    pub(super) fn check_bounds(&self) -> Result<()> {
        use limits::within;
        let n = self.n();
        match &self.mass {
            PerAgent::Scalar(m) => {
                within(
                    "formation.mass",
                    *m,
                    limits::MIN_MASS,
                    limits::MAX_MASS,
                    "kg",
                )?;
            }
            PerAgent::List(l) => {
                for (i, m) in l.iter().enumerate() {
                    let k = format!("formation.mass[{i}]");
                    within(&k, *m, limits::MIN_MASS, limits::MAX_MASS, "kg")?;
                }
            }
        }
        for (name, link) in [("stiffness", &self.stiffness), ("damping", &self.damping)] {
            match link {
                PerLink::Scalar(x) => {
                    within(&format!("formation.{name}"), *x, 0.0, limits::MAX_LINK, "")?;
                }
                PerLink::PerAxis { x, y } => {
                    for (axis, l) in [("x", x), ("y", y)] {
                        for (i, z) in l.iter().enumerate() {
                            let k = format!("formation.{name}.{axis}[{i}]");
                            within(&k, *z, 0.0, limits::MAX_LINK, "")?;
                        }
                    }
                }
            }
        }
        match &self.start {
            Start::Center(c) => check_coords(&[*c], "start.center")?,
            Start::Positions(p) => check_coords(p, "start.positions")?,
        }
        if let Some(v) = &self.velocities {
            for (i, q) in v.iter().enumerate() {
                for a in 0..2 {
                    let k = format!("start.velocities[{i}][{a}]");
                    limits::within_incl(&k, q[a], -limits::MAX_SPEED, limits::MAX_SPEED, "m/s")?;
                }
            }
        }
        check_coords(&[self.goal], "goal.center")?;
        let k = self.obstacles.len();
        if k > limits::MAX_OBSTACLES || n.saturating_mul(k) > limits::MAX_AGENT_OBSTACLE_PAIRS {
            return Err(Error::value(
                "obstacles",
                format!(
                    "{k} obstacles with {n} agents: at most {} obstacles and {} agent-obstacle pairs",
                    limits::MAX_OBSTACLES,
                    limits::MAX_AGENT_OBSTACLE_PAIRS
                ),
            ));
        }
        for (j, o) in self.obstacles.iter().enumerate() {
            check_coords(&[o.center], &format!("obstacles[{j}].center"))?;
            within(
                &format!("obstacles[{j}].radius"),
                o.radius,
                0.0,
                limits::MAX_LENGTH,
                "m",
            )?;
        }
        if self.sensing.range.is_finite() {
            within(
                "sensing.range",
                self.sensing.range,
                0.0,
                limits::MAX_LENGTH,
                "m",
            )?;
        }
        if self.actuator.u_max.is_finite() {
            within(
                "actuator.u_max",
                self.actuator.u_max,
                0.0,
                limits::MAX_ACCEL,
                "m/s²",
            )?;
        }
        self.sim.validate()
    }

    pub(super) fn check_obstacle_overlap(&self) -> Result<()> {
        let starts = self.start_positions();
        let goals = self.goals();
        for (k, o) in self.obstacles.iter().enumerate() {
            for i in 0..self.n() {
                for (what, p) in [("start", starts[i]), ("goal", goals[i])] {
                    if o.clearance(p) <= 0.0 {
                        let key = match (what, &self.start) {
                            ("start", Start::Positions(_)) => format!("start.positions[{i}]"),
                            ("start", Start::Center(_)) => "start.center".to_string(),
                            _ => "goal.center".to_string(),
                        };
                        return Err(Error::value(
                            key,
                            format!(
                                "agent {i}'s {what} position [{}, {}] lies inside or on obstacles[{k}] (center [{}, {}], radius {})",
                                p[0], p[1], o.center[0], o.center[1], o.radius
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

impl Sim {
    /// Check the settings of the `sim` section against their bounds (`limits`), each error
    /// naming its `sim.` key.
    pub fn validate(&self) -> Result<()> {
        let sim = self;
        limits::within("sim.duration", sim.duration, 0.0, limits::MAX_DURATION, "s")?;
        limits::within_incl("sim.dt", sim.dt, limits::MIN_DT, limits::MAX_DT, "s")?;
        limits::check_steps("sim.dt", sim.duration, sim.dt)?;
        limits::within("sim.max_substep", sim.max_substep, 0.0, limits::MAX_DT, "s")?;
        let min_h = sim.dt / limits::MAX_SUBSTEPS as f64;
        if sim.max_substep < min_h {
            return Err(Error::value(
                "sim.max_substep",
                format!(
                    "must be at least dt / {} = {} s (at most {} substeps per control step), \
                     got {}",
                    limits::MAX_SUBSTEPS,
                    limits::num(min_h),
                    limits::MAX_SUBSTEPS,
                    limits::num(sim.max_substep)
                ),
            ));
        }
        limits::within_incl("sim.rtol", sim.rtol, limits::MIN_TOL, limits::MAX_TOL, "")?;
        limits::within_incl("sim.atol", sim.atol, limits::MIN_TOL, limits::MAX_TOL, "")?;
        if let Some(atol_v) = sim.atol_velocity {
            limits::within_incl(
                "sim.atol_velocity",
                atol_v,
                limits::MIN_TOL,
                limits::MAX_TOL,
                "",
            )?;
        }
        limits::within_incl(
            "sim.contact_tol_scale",
            sim.contact_tol_scale,
            1e-3,
            1e6,
            "",
        )?;
        limits::within_incl(
            "sim.contact_distance",
            sim.contact_distance,
            0.0,
            limits::MAX_LENGTH,
            "m",
        )?;
        Ok(())
    }
}
