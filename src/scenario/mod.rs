//! The scenario schema: what a user writes in a TOML or JSON file, validated.
//!
//! | key | symbol | units | default | enters |
//! |---|---|---|---|---|
//! | `formation.shape` | (X_i,e, Y_i,e) | m | required, n ≥ 2 rows | rest lengths L, goals C_i |
//! | `formation.mass` | m_i | kg | 1.0 | m_i q̈_i = u_i |
//! | `formation.stiffness` | K_{a,k} | N/m | 5500.0 | link tension T = K(Δp − L) + CΔv |
//! | `formation.damping` | C_{a,k} | N·s/m | 12000.0 | same |
//! | `formation.coleaders` | — | — | `"hull"` | which agents get u_a, u_r |
//! | `start.center` / `start.positions` | q_i(0) | m | center [0,0] | initial state |
//! | `start.velocities` | q̇_i(0) | m/s | zeros | initial state |
//! | `goal.center` | — | m | [0,0] | C_i = shape_i − mean(shape) + center |
//! | `controller.alpha` | α | 1/s | 1.0 | R = q̇ + α e, u_a = −(b+α)q̇ − bα e |
//! | `controller.b` | b | 1/s | 1.0 | same |
//! | `controller.nu_gain` | g | kg·m/s (ν in kg/s) | 1.0 | ν = g Σ s/d |
//! | `controller.avoid` | — | — | `"coleaders"` | who gets u_r = ν R^⊥ |
//! | `controller.nu_d_min` | d_min | m | 0.01 | d is floored at d_min so ν stays bounded |
//! | `obstacles[k].center`, `.radius` | O_k, r_k | m | none | d = |‖q − O‖ − r| |
//! | `sim.duration` | — | s | 20.0 | samples t = 0, dt, …, duration |
//! | `sim.dt` | Δt | s | 0.05 | control / sampling step |
//! | `sim.max_substep` | h_max | s | 0.05 | largest integrator substep (upper bound of the step-size controller) |
//! | `sim.rtol` | rtol | — | 1e-7 | local error test: WRMS of err_c / (atol + rtol·\|y_c\|) ≤ 1 over positions and velocities |
//! | `sim.atol` | atol | m, m/s | 1e-7 | same |
//! | `sim.contact_distance` | — | m | 0.1 | two agents closer than this are in contact |

pub mod limits;
pub mod value;

use crate::error::{Error, Result};
use crate::geometry::Obstacle;
use value::Value;

/// A number per agent, or one for all.
#[derive(Debug, Clone, PartialEq)]
pub enum PerAgent {
    /// One value for every agent.
    Scalar(f64),
    /// n values.
    List(Vec<f64>),
}

impl PerAgent {
    /// Value for agent i.
    pub fn get(&self, i: usize) -> f64 {
        match self {
            PerAgent::Scalar(v) => *v,
            PerAgent::List(l) => l[i],
        }
    }
}

/// A number per chain link, or one for all links.
#[derive(Debug, Clone, PartialEq)]
pub enum PerLink {
    /// The same value on every link of both chains.
    Scalar(f64),
    /// n−1 values per axis, in chain order (link k joins σ(k−1) and σ(k)).
    PerAxis {
        /// X chain.
        x: Vec<f64>,
        /// Y chain.
        y: Vec<f64>,
    },
}

impl PerLink {
    /// Value of link k on axis `axis` (0 = X, 1 = Y).
    pub fn get(&self, axis: usize, k: usize) -> f64 {
        match self {
            PerLink::Scalar(v) => *v,
            PerLink::PerAxis { x, y } => {
                if axis == 0 {
                    x[k]
                } else {
                    y[k]
                }
            }
        }
    }
}

/// How the co-leaders are chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum CoLeaders {
    /// Agents on the boundary of the convex hull of the shape (fvsa-model.md).
    Hull,
    /// Explicit agent indices.
    List(Vec<usize>),
}

/// Who gets the avoidance term u_r = ν R^⊥.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AvoidMode {
    /// The co-leaders (the paper's default).
    Coleaders,
    /// Every agent.
    All,
    /// Nobody (ablation: ν = 0).
    None,
}

impl AvoidMode {
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            AvoidMode::Coleaders => "coleaders",
            AvoidMode::All => "all",
            AvoidMode::None => "none",
        }
    }
    /// Parse a name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "coleaders" => Some(AvoidMode::Coleaders),
            "all" => Some(AvoidMode::All),
            "none" => Some(AvoidMode::None),
            _ => None,
        }
    }
}

/// Initial positions.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// The shape placed with its centroid here.
    Center([f64; 2]),
    /// Explicit positions.
    Positions(Vec<[f64; 2]>),
}

/// The co-leader law's gains, the scenario's `[controller]` section (Theorems 1-3, eq. 31).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// α (1/s) > 0.
    pub alpha: f64,
    /// b (1/s) > 0.
    pub b: f64,
    /// g ≥ 0: ν = g Σ s/d.
    pub nu_gain: f64,
    /// Who gets u_r.
    pub avoid: AvoidMode,
    /// d_min (m) > 0: ν uses max(d, d_min).
    pub nu_d_min: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains {
            alpha: 1.0,
            b: 1.0,
            nu_gain: 1.0,
            avoid: AvoidMode::Coleaders,
            nu_d_min: 0.01,
        }
    }
}

impl Gains {
    /// Validate a `[controller]` table (at dotted key `ck`) on top of `base`: keys alpha, b,
    /// nu_gain, avoid, nu_d_min; the ones given replace `base`'s.
    pub fn from_value(c: &Value, ck: &str, base: Gains) -> Result<Gains> {
        let mut controller = base;
        check_keys(c, ck, &["alpha", "b", "nu_gain", "avoid", "nu_d_min"])?;
        if let Some((x, k)) = sub(c, ck, "alpha") {
            controller.alpha = positive(x, &k)?;
        }
        if let Some((x, k)) = sub(c, ck, "b") {
            controller.b = positive(x, &k)?;
        }
        if let Some((x, k)) = sub(c, ck, "nu_gain") {
            controller.nu_gain = nonneg(x, &k)?;
        }
        if let Some((x, k)) = sub(c, ck, "nu_d_min") {
            controller.nu_d_min = positive(x, &k)?;
        }
        if let Some((x, k)) = sub(c, ck, "avoid") {
            let s = string(x, &k)?;
            controller.avoid = AvoidMode::parse(s).ok_or_else(|| {
                Error::value(
                    &k,
                    format!("unknown avoid mode {s:?} (use \"coleaders\", \"all\" or \"none\")"),
                )
            })?;
        }
        let key = |name: &str| {
            if ck.is_empty() {
                name.to_string()
            } else {
                format!("{ck}.{name}")
            }
        };
        limits::within(
            &key("alpha"),
            controller.alpha,
            0.0,
            limits::MAX_GAIN,
            "1/s",
        )?;
        limits::within(&key("b"), controller.b, 0.0, limits::MAX_GAIN, "1/s")?;
        limits::within_incl(
            &key("nu_gain"),
            controller.nu_gain,
            0.0,
            limits::MAX_GAIN,
            "",
        )?;
        limits::within(
            &key("nu_d_min"),
            controller.nu_d_min,
            0.0,
            limits::MAX_LENGTH,
            "m",
        )?;
        Ok(controller)
    }
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim {
    /// Episode length (s) > 0.
    pub duration: f64,
    /// Control and sampling step Δt (s) > 0.
    pub dt: f64,
    /// Largest integrator substep h (s) > 0.
    pub max_substep: f64,
    /// Inter-agent contact distance (m) ≥ 0.
    pub contact_distance: f64,
    /// Relative tolerance rtol > 0 of the local error test (see [`crate::model::dynamics`]).
    pub rtol: f64,
    /// Absolute tolerance atol > 0 (m for positions, m/s for velocities).
    pub atol: f64,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            duration: 20.0,
            dt: 0.05,
            max_substep: DEFAULT_MAX_SUBSTEP,
            contact_distance: 0.1,
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
        }
    }
}

/// Default relative tolerance of the integrator's local error test.
pub const DEFAULT_RTOL: f64 = 1e-7;

/// Default absolute tolerance of the integrator's local error test (m, m/s).
pub const DEFAULT_ATOL: f64 = 1e-7;

/// Default largest substep h_max of the integrator (s).
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.05;

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Free-form name.
    pub name: String,
    /// Desired configuration, n × 2.
    pub shape: Vec<[f64; 2]>,
    /// Masses.
    pub mass: PerAgent,
    /// Link stiffness K.
    pub stiffness: PerLink,
    /// Link damping C.
    pub damping: PerLink,
    /// Co-leader choice.
    pub coleaders: CoLeaders,
    /// Initial positions.
    pub start: Start,
    /// Initial velocities (None = zeros).
    pub velocities: Option<Vec<[f64; 2]>>,
    /// Desired centroid.
    pub goal: [f64; 2],
    /// Gains.
    pub controller: Gains,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Simulation settings.
    pub sim: Sim,
}

// ---------------------------------------------------------------- validation helpers

fn check_keys(v: &Value, key: &str, allowed: &[&'static str]) -> Result<()> {
    match v {
        Value::Map(items) => {
            for (k, _) in items {
                if !allowed.contains(&k.as_str()) {
                    let full = if key.is_empty() {
                        k.clone()
                    } else {
                        format!("{key}.{k}")
                    };
                    return Err(Error::UnknownKey {
                        key: full,
                        allowed: allowed.to_vec(),
                    });
                }
            }
            Ok(())
        }
        other => Err(Error::ty(key, "a table", other.brief())),
    }
}

fn sub<'a>(v: &'a Value, parent: &str, key: &str) -> Option<(&'a Value, String)> {
    let full = if parent.is_empty() {
        key.to_string()
    } else {
        format!("{parent}.{key}")
    };
    match v.get(key) {
        None | Some(Value::Null) => None,
        Some(x) => Some((x, full)),
    }
}

fn number(v: &Value, key: &str) -> Result<f64> {
    let x = match v {
        Value::Int(i) => *i as f64,
        Value::Float(f) => *f,
        other => return Err(Error::ty(key, "a number", other.brief())),
    };
    if !x.is_finite() {
        return Err(Error::value(
            key,
            format!("must be finite, got {}", v.brief()),
        ));
    }
    Ok(x)
}

fn positive(v: &Value, key: &str) -> Result<f64> {
    let x = number(v, key)?;
    if x <= 0.0 {
        return Err(Error::value(key, format!("must be > 0, got {}", v.brief())));
    }
    Ok(x)
}

fn nonneg(v: &Value, key: &str) -> Result<f64> {
    let x = number(v, key)?;
    if x < 0.0 {
        return Err(Error::value(
            key,
            format!("must be >= 0, got {}", v.brief()),
        ));
    }
    Ok(x)
}

fn list<'a>(v: &'a Value, key: &str) -> Result<&'a [Value]> {
    match v {
        Value::List(l) => Ok(l),
        other => Err(Error::ty(key, "a list", other.brief())),
    }
}

fn pair(v: &Value, key: &str) -> Result<[f64; 2]> {
    let l = list(v, key)?;
    if l.len() != 2 {
        return Err(Error::value(
            key,
            format!(
                "must be a pair [x, y], got {} ({} values)",
                v.brief(),
                l.len()
            ),
        ));
    }
    Ok([
        number(&l[0], &format!("{key}[0]"))?,
        number(&l[1], &format!("{key}[1]"))?,
    ])
}

fn pairs(v: &Value, key: &str) -> Result<Vec<[f64; 2]>> {
    list(v, key)?
        .iter()
        .enumerate()
        .map(|(i, r)| pair(r, &format!("{key}[{i}]")))
        .collect()
}

fn pairs_n(v: &Value, key: &str, n: usize) -> Result<Vec<[f64; 2]>> {
    let p = pairs(v, key)?;
    if p.len() != n {
        return Err(Error::value(
            key,
            format!("must have one row per agent ({n}), got {} rows", p.len()),
        ));
    }
    Ok(p)
}

fn positive_list(v: &Value, key: &str, len: usize, what: &str) -> Result<Vec<f64>> {
    let l = list(v, key)?;
    if l.len() != len {
        return Err(Error::value(
            key,
            format!("must have {len} values ({what}), got {}", l.len()),
        ));
    }
    l.iter()
        .enumerate()
        .map(|(i, x)| positive(x, &format!("{key}[{i}]")))
        .collect()
}

fn string<'a>(v: &'a Value, key: &str) -> Result<&'a str> {
    match v {
        Value::Str(s) => Ok(s),
        other => Err(Error::ty(key, "a string", other.brief())),
    }
}

fn per_link(v: &Value, key: &str, n: usize) -> Result<PerLink> {
    match v {
        Value::Map(_) => {
            check_keys(v, key, &["x", "y"])?;
            let x = sub(v, key, "x").ok_or(Error::MissingKey {
                key: format!("{key}.x"),
            })?;
            let y = sub(v, key, "y").ok_or(Error::MissingKey {
                key: format!("{key}.y"),
            })?;
            Ok(PerLink::PerAxis {
                x: positive_list(x.0, &x.1, n - 1, "one per link, n-1, in X chain order")?,
                y: positive_list(y.0, &y.1, n - 1, "one per link, n-1, in Y chain order")?,
            })
        }
        Value::List(_) => Err(Error::ty(
            key,
            "a positive number or a table {x = [n-1 values], y = [n-1 values]}",
            v.brief(),
        )),
        _ => Ok(PerLink::Scalar(positive(v, key)?)),
    }
}

/// Every coordinate within ±[`limits::MAX_COORD`].
fn check_coords(points: &[[f64; 2]], key: &str) -> Result<()> {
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
fn check_distinct(shape: &[[f64; 2]], key: &str) -> Result<()> {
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

fn point_value(p: [f64; 2]) -> Value {
    Value::List(vec![Value::Float(p[0]), Value::Float(p[1])])
}

fn points_value(p: &[[f64; 2]]) -> Value {
    Value::List(p.iter().map(|&q| point_value(q)).collect())
}

fn floats_value(v: &[f64]) -> Value {
    Value::List(v.iter().map(|&x| Value::Float(x)).collect())
}

fn map(items: Vec<(&str, Value)>) -> Value {
    Value::Map(items.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

/// The text formats of a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TextFormat {
    Toml,
    Json,
}

impl TextFormat {
    fn parse(format: &str) -> Result<Self> {
        match format {
            "toml" => Ok(TextFormat::Toml),
            "json" => Ok(TextFormat::Json),
            other => Err(Error::value(
                "format",
                format!("must be \"toml\" or \"json\", got {other:?}"),
            )),
        }
    }
}

impl Scenario {
    /// Number of agents n.
    pub fn n(&self) -> usize {
        self.shape.len()
    }

    /// Mean of the desired shape.
    pub fn shape_mean(&self) -> [f64; 2] {
        let n = self.n() as f64;
        let (sx, sy) = self
            .shape
            .iter()
            .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
        [sx / n, sy / n]
    }

    /// Desired final positions C_i = shape_i − mean(shape) + goal.
    pub fn goals(&self) -> Vec<[f64; 2]> {
        let m = self.shape_mean();
        self.shape
            .iter()
            .map(|p| [p[0] - m[0] + self.goal[0], p[1] - m[1] + self.goal[1]])
            .collect()
    }

    /// Initial positions q_i(0).
    pub fn start_positions(&self) -> Vec<[f64; 2]> {
        match &self.start {
            Start::Positions(p) => p.clone(),
            Start::Center(c) => {
                let m = self.shape_mean();
                self.shape
                    .iter()
                    .map(|p| [p[0] - m[0] + c[0], p[1] - m[1] + c[1]])
                    .collect()
            }
        }
    }

    /// Initial velocities q̇_i(0).
    pub fn start_velocities(&self) -> Vec<[f64; 2]> {
        self.velocities
            .clone()
            .unwrap_or_else(|| vec![[0.0, 0.0]; self.n()])
    }

    /// Number of control steps T = ⌊duration/dt⌋ (samples at t = 0, dt, …, T·dt).
    pub fn steps(&self) -> usize {
        (self.sim.duration / self.sim.dt + 1e-9).floor() as usize
    }

    /// Parse and validate TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        Self::from_value(&Value::from_toml_str(text)?)
    }

    /// Parse and validate JSON text.
    pub fn from_json_str(text: &str) -> Result<Self> {
        Self::from_value(&Value::from_json_str(text)?)
    }

    /// Parse and validate text in `format` ("toml" or "json").
    pub fn from_text(text: &str, format: &str) -> Result<Self> {
        match TextFormat::parse(format)? {
            TextFormat::Toml => Self::from_toml_str(text),
            TextFormat::Json => Self::from_json_str(text),
        }
    }

    /// The canonical text (every key, defaults filled in) in `format` ("toml" or "json").
    pub fn to_text(&self, format: &str) -> Result<String> {
        let v = self.to_value();
        Ok(match TextFormat::parse(format)? {
            TextFormat::Toml => v.to_toml_string(),
            TextFormat::Json => v.to_json_string(),
        })
    }

    /// Validate a value tree (see the module table for keys and defaults).
    pub fn from_value(v: &Value) -> Result<Self> {
        check_keys(
            v,
            "",
            &[
                "name",
                "formation",
                "start",
                "goal",
                "controller",
                "obstacles",
                "sim",
            ],
        )?;
        let name = match sub(v, "", "name") {
            Some((x, k)) => {
                let s = string(x, &k)?;
                if s.chars().count() > limits::MAX_NAME_CHARS {
                    return Err(Error::value(
                        k,
                        format!(
                            "has {} characters, more than the limit of {}",
                            s.chars().count(),
                            limits::MAX_NAME_CHARS
                        ),
                    ));
                }
                s.to_string()
            }
            None => String::new(),
        };

        // formation
        let (f, fk) = sub(v, "", "formation").ok_or(Error::MissingKey {
            key: "formation".into(),
        })?;
        check_keys(
            f,
            &fk,
            &["shape", "mass", "stiffness", "damping", "coleaders"],
        )?;
        let (s, sk) = sub(f, &fk, "shape").ok_or(Error::MissingKey {
            key: "formation.shape".into(),
        })?;
        let shape = pairs(s, &sk)?;
        let n = shape.len();
        if n < 2 {
            return Err(Error::value(
                sk,
                format!("needs at least 2 agents, got {n}"),
            ));
        }
        if n > limits::MAX_AGENTS {
            return Err(Error::value(
                &sk,
                format!(
                    "has {n} agents, more than the limit of {}",
                    limits::MAX_AGENTS
                ),
            ));
        }
        check_coords(&shape, &sk)?;
        check_distinct(&shape, &sk)?;
        let mass = match sub(f, &fk, "mass") {
            None => PerAgent::Scalar(1.0),
            Some((m @ Value::List(_), k)) => {
                PerAgent::List(positive_list(m, &k, n, "one per agent")?)
            }
            Some((m, k)) => PerAgent::Scalar(positive(m, &k)?),
        };
        let stiffness = match sub(f, &fk, "stiffness") {
            None => PerLink::Scalar(5500.0),
            Some((x, k)) => per_link(x, &k, n)?,
        };
        let damping = match sub(f, &fk, "damping") {
            None => PerLink::Scalar(12000.0),
            Some((x, k)) => per_link(x, &k, n)?,
        };
        let coleaders = match sub(f, &fk, "coleaders") {
            None => CoLeaders::Hull,
            Some((Value::Str(s), k)) => {
                if s == "hull" {
                    CoLeaders::Hull
                } else {
                    return Err(Error::value(
                        k,
                        format!("must be \"hull\" or a list of agent indices, got {s:?}"),
                    ));
                }
            }
            Some((l @ Value::List(_), k)) => {
                let items = list(l, &k)?;
                if items.is_empty() {
                    return Err(Error::value(k, "must name at least one agent, got []"));
                }
                let mut idx = Vec::with_capacity(items.len());
                for (j, it) in items.iter().enumerate() {
                    let kj = format!("{k}[{j}]");
                    let i = match it {
                        Value::Int(i) => *i,
                        other => return Err(Error::ty(kj, "an agent index (int)", other.brief())),
                    };
                    if i < 0 || i as usize >= n {
                        return Err(Error::value(
                            kj,
                            format!("agent index {i} is out of range 0..{}", n - 1),
                        ));
                    }
                    if idx.contains(&(i as usize)) {
                        return Err(Error::value(kj, format!("agent index {i} is repeated")));
                    }
                    idx.push(i as usize);
                }
                CoLeaders::List(idx)
            }
            Some((other, k)) => {
                return Err(Error::ty(
                    k,
                    "\"hull\" or a list of agent indices",
                    other.brief(),
                ));
            }
        };

        // start
        let (start, velocities) = match sub(v, "", "start") {
            None => (Start::Center([0.0, 0.0]), None),
            Some((st, stk)) => {
                check_keys(st, &stk, &["center", "positions", "velocities"])?;
                let c = sub(st, &stk, "center");
                let p = sub(st, &stk, "positions");
                let start = match (c, p) {
                    (Some(_), Some(_)) => {
                        return Err(Error::value(
                            stk,
                            "give either center or positions, not both",
                        ));
                    }
                    (Some((c, k)), None) => Start::Center(pair(c, &k)?),
                    (None, Some((p, k))) => Start::Positions(pairs_n(p, &k, n)?),
                    (None, None) => Start::Center([0.0, 0.0]),
                };
                let vel = match sub(st, &stk, "velocities") {
                    None => None,
                    Some((x, k)) => Some(pairs_n(x, &k, n)?),
                };
                (start, vel)
            }
        };

        // goal
        let goal = match sub(v, "", "goal") {
            None => [0.0, 0.0],
            Some((g, gk)) => {
                check_keys(g, &gk, &["center"])?;
                match sub(g, &gk, "center") {
                    None => [0.0, 0.0],
                    Some((c, k)) => pair(c, &k)?,
                }
            }
        };

        // controller
        let controller = match sub(v, "", "controller") {
            Some((c, ck)) => Gains::from_value(c, &ck, Gains::default())?,
            None => Gains::default(),
        };

        // obstacles
        let mut obstacles = Vec::new();
        if let Some((o, ok)) = sub(v, "", "obstacles") {
            for (i, ob) in list(o, &ok)?.iter().enumerate() {
                let key = format!("{ok}[{i}]");
                check_keys(ob, &key, &["center", "radius"])?;
                let (c, ck) = sub(ob, &key, "center").ok_or(Error::MissingKey {
                    key: format!("{key}.center"),
                })?;
                let (r, rk) = sub(ob, &key, "radius").ok_or(Error::MissingKey {
                    key: format!("{key}.radius"),
                })?;
                obstacles.push(Obstacle {
                    center: pair(c, &ck)?,
                    radius: positive(r, &rk)?,
                });
            }
        }

        // sim
        let mut sim = Sim::default();
        if let Some((s, sk)) = sub(v, "", "sim") {
            if let Some((x, k)) = sub(s, &sk, "rotation_step") {
                return Err(Error::value(
                    &k,
                    format!(
                        "no longer supported (got {}): the integrator's step size now follows \
                         its local error; set sim.rtol and sim.atol instead (defaults {:e} and {:e})",
                        x.brief(),
                        DEFAULT_RTOL,
                        DEFAULT_ATOL
                    ),
                ));
            }
            check_keys(
                s,
                &sk,
                &[
                    "duration",
                    "dt",
                    "max_substep",
                    "rtol",
                    "atol",
                    "contact_distance",
                ],
            )?;
            if let Some((x, k)) = sub(s, &sk, "duration") {
                sim.duration = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "dt") {
                sim.dt = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "max_substep") {
                sim.max_substep = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "rtol") {
                sim.rtol = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "atol") {
                sim.atol = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "contact_distance") {
                sim.contact_distance = nonneg(x, &k)?;
            }
            if sim.dt > sim.duration {
                return Err(Error::value(
                    "sim.dt",
                    format!(
                        "must not exceed sim.duration ({}), got {}",
                        sim.duration, sim.dt
                    ),
                ));
            }
        }

        let scn = Scenario {
            name,
            shape,
            mass,
            stiffness,
            damping,
            coleaders,
            start,
            velocities,
            goal,
            controller,
            obstacles,
            sim,
        };
        scn.check_bounds()?;
        scn.check_obstacle_overlap()?;
        Ok(scn)
    }

    /// The stated bounds of [`crate::scenario::limits`], each error naming the key that holds the value.
    fn check_bounds(&self) -> Result<()> {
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
        let sim = &self.sim;
        within("sim.duration", sim.duration, 0.0, limits::MAX_DURATION, "s")?;
        within("sim.dt", sim.dt, 0.0, limits::MAX_DT, "s")?;
        limits::check_steps("sim.dt", sim.duration, sim.dt)?;
        within("sim.max_substep", sim.max_substep, 0.0, limits::MAX_DT, "s")?;
        let min_h = sim.dt / crate::model::dynamics::MAX_SUBSTEPS as f64;
        if sim.max_substep < min_h {
            return Err(Error::value(
                "sim.max_substep",
                format!(
                    "must be at least dt / {} = {} s (at most {} substeps per control step), \
                     got {}",
                    crate::model::dynamics::MAX_SUBSTEPS,
                    limits::num(min_h),
                    crate::model::dynamics::MAX_SUBSTEPS,
                    limits::num(sim.max_substep)
                ),
            ));
        }
        limits::within_incl("sim.rtol", sim.rtol, limits::MIN_TOL, limits::MAX_TOL, "")?;
        limits::within_incl("sim.atol", sim.atol, limits::MIN_TOL, limits::MAX_TOL, "")?;
        limits::within_incl(
            "sim.contact_distance",
            sim.contact_distance,
            0.0,
            limits::MAX_LENGTH,
            "m",
        )?;
        Ok(())
    }

    fn check_obstacle_overlap(&self) -> Result<()> {
        let starts = self.start_positions();
        let goals = self.goals();
        for (k, o) in self.obstacles.iter().enumerate() {
            for i in 0..self.n() {
                for (what, p) in [("start", starts[i]), ("goal", goals[i])] {
                    let d = crate::geometry::norm(p[0] - o.center[0], p[1] - o.center[1]);
                    if d <= o.radius {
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

    /// The canonical value tree: every key, defaults filled in, the user's forms kept
    /// (a scalar mass stays a scalar). `from_value(to_value(s)) == s`.
    pub fn to_value(&self) -> Value {
        let mass = match &self.mass {
            PerAgent::Scalar(m) => Value::Float(*m),
            PerAgent::List(l) => floats_value(l),
        };
        let link = |p: &PerLink| match p {
            PerLink::Scalar(k) => Value::Float(*k),
            PerLink::PerAxis { x, y } => map(vec![("x", floats_value(x)), ("y", floats_value(y))]),
        };
        let coleaders = match &self.coleaders {
            CoLeaders::Hull => Value::Str("hull".into()),
            CoLeaders::List(l) => Value::List(l.iter().map(|&i| Value::Int(i as i64)).collect()),
        };
        let mut start = vec![match &self.start {
            Start::Center(c) => ("center", point_value(*c)),
            Start::Positions(p) => ("positions", points_value(p)),
        }];
        if let Some(v) = &self.velocities {
            start.push(("velocities", points_value(v)));
        }
        let c = &self.controller;
        let mut top = vec![];
        if !self.name.is_empty() {
            top.push(("name", Value::Str(self.name.clone())));
        }
        top.extend([
            (
                "formation",
                map(vec![
                    ("shape", points_value(&self.shape)),
                    ("mass", mass),
                    ("stiffness", link(&self.stiffness)),
                    ("damping", link(&self.damping)),
                    ("coleaders", coleaders),
                ]),
            ),
            ("start", map(start)),
            ("goal", map(vec![("center", point_value(self.goal))])),
            (
                "controller",
                map(vec![
                    ("alpha", Value::Float(c.alpha)),
                    ("b", Value::Float(c.b)),
                    ("nu_gain", Value::Float(c.nu_gain)),
                    ("avoid", Value::Str(c.avoid.name().into())),
                    ("nu_d_min", Value::Float(c.nu_d_min)),
                ]),
            ),
            (
                "obstacles",
                Value::List(
                    self.obstacles
                        .iter()
                        .map(|o| {
                            map(vec![
                                ("center", point_value(o.center)),
                                ("radius", Value::Float(o.radius)),
                            ])
                        })
                        .collect(),
                ),
            ),
            (
                "sim",
                map(vec![
                    ("duration", Value::Float(self.sim.duration)),
                    ("dt", Value::Float(self.sim.dt)),
                    ("max_substep", Value::Float(self.sim.max_substep)),
                    ("rtol", Value::Float(self.sim.rtol)),
                    ("atol", Value::Float(self.sim.atol)),
                    ("contact_distance", Value::Float(self.sim.contact_distance)),
                ]),
            ),
        ]);
        map(top)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
[formation]
shape = [[0.0, 0.0], [1.0, 0.6], [2.1, -0.3], [0.6, 1.9], [1.5, 1.2]]
[start]
center = [-12.0, -9.0]
[[obstacles]]
center = [-5.0, -3.5]
radius = 1.0
"#;

    #[test]
    fn parses_and_round_trips() {
        let s = Scenario::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(s.n(), 5);
        assert_eq!(s.stiffness, PerLink::Scalar(5500.0));
        let again = Scenario::from_value(&s.to_value()).unwrap();
        assert_eq!(s, again);
        let t = Scenario::from_toml_str(&s.to_value().to_toml_string()).unwrap();
        assert_eq!(s, t);
        let j = Scenario::from_json_str(&s.to_value().to_json_string()).unwrap();
        assert_eq!(s, j);
    }

    #[test]
    fn misspelt_key_is_an_error() {
        let e = Scenario::from_toml_str("[formation]\nshape=[[0,0],[1,1]]\nstifness=3.0\n")
            .unwrap_err();
        assert!(e.to_string().contains("formation.stifness"), "{e}");
    }

    #[test]
    fn nan_and_duplicates_are_errors() {
        let e = Scenario::from_toml_str("[formation]\nshape=[[0,0],[1,nan]]\n").unwrap_err();
        assert!(e.to_string().contains("formation.shape[1][1]"), "{e}");
        let e = Scenario::from_toml_str("[formation]\nshape=[[0,0],[0,0.0]]\n").unwrap_err();
        assert!(e.to_string().contains("share the desired point"), "{e}");
    }

    #[test]
    fn start_inside_obstacle_is_an_error() {
        let e = Scenario::from_toml_str(
            "[formation]\nshape=[[0,0],[1,1]]\n[start]\ncenter=[5,5]\n[[obstacles]]\ncenter=[5.5,5.5]\nradius=0.5\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("obstacles[0]"), "{e}");
    }
}
