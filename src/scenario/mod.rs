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
//! | `sensing.range` | ρ | m | +∞ (unlimited) | agent j senses obstacle k while ‖q_j − O_k‖ − r_k ≤ ρ: only sensed obstacles enter ν_j and the observation |
//! | `actuator.u_max` | u_max | m/s² | +∞ (unlimited) | each robot's commanded acceleration a_i = u_i/m_i + a_res,i is saturated: a_i ← a_i · min(1, u_max/‖a_i‖) |
//! | `sim.duration` | — | s | 20.0 | samples t = 0, dt, …, duration |
//! | `sim.dt` | Δt | s | 0.05 | control / sampling step |
//! | `sim.max_substep` | h_max | s | 0.05 | largest integrator substep (upper bound of the step-size controller) |
//! | `sim.rtol` | rtol | — | 1e-6 | local error test: WRMS of err_c / (atol + rtol·\|y_c\|) ≤ 1 over positions and velocities |
//! | `sim.atol` | atol | m, m/s | 1e-6 | same (positions; velocities too unless `sim.atol_velocity`) |
//! | `sim.atol_velocity` | atol_v | m/s | atol | absolute tolerance of the velocity components in the same test |
//! | `sim.method` | — | — | `"ark4"` | the integrator's embedded ARK pair: `"ark3"` (ARK3(2)4L\[2\]SA), `"ark4"` (ARK4(3)6L\[2\]SA) or `"ark5"` (ARK5(4)8L\[2\]SA) |
//! | `sim.contact_scheme` | — | — | `"ark"` | the substeps while a robot is inside an obstacle: `"ark"` (the pair of `sim.method` with its error test, as everywhere) or `"ars"` (ARS(2,2,2) substeps of ω·h ≤ 0.5 without error test: bounded cost, the path inaccurate) |
//! | `sim.contact_tol_scale` | — | — | 10 | with `contact_scheme = "ark"`, every tolerance of the error test (rtol, atol, atol_velocity) is multiplied by it while a robot is inside an obstacle |
//! | `sim.contact_distance` | — | m | 0.1 | two agents closer than this are in contact |

pub mod limits;
mod parse;
mod validate;
pub mod value;
mod write;

use crate::geometry::Obstacle;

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

/// The integrator's embedded additive Runge–Kutta pair (`sim.method`; the tableaux and
/// what each one does are in [`Pair`](crate::Pair) and [`Integrator`](crate::Integrator)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Method {
    /// ARK3(2)4L\[2\]SA: 4 stages, third order, embedded second order.
    #[default]
    Ark3,
    /// ARK4(3)6L\[2\]SA: 6 stages, fourth order, embedded third order.
    Ark4,
    /// ARK5(4)8L\[2\]SA: 8 stages, fifth order, embedded fourth order.
    Ark5,
}

impl Method {
    /// Every method, in order.
    pub const ALL: [Method; 3] = [Method::Ark3, Method::Ark4, Method::Ark5];
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Method::Ark3 => "ark3",
            Method::Ark4 => "ark4",
            Method::Ark5 => "ark5",
        }
    }
    /// Parse a name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
    /// The method named `s`, given for `what`; an unknown name is an error naming both.
    pub fn named(what: &str, s: &str) -> crate::error::Result<Self> {
        by_name(&Self::ALL, Self::name, "integrator method", what, s)
    }
}

/// The value of `all` whose `name` is `s`, given for `what`; an unknown name is an error
/// naming `what`, the `kind` of value and every name, e.g. `unknown contact scheme "x" (use
/// "ark" or "ars")`.
fn by_name<T: Copy>(
    all: &[T],
    name: fn(T) -> &'static str,
    kind: &str,
    what: &str,
    s: &str,
) -> crate::error::Result<T> {
    all.iter().copied().find(|&v| name(v) == s).ok_or_else(|| {
        let names: Vec<String> = all.iter().map(|&v| format!("{:?}", name(v))).collect();
        let choices = match names.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
            _ => names.concat(),
        };
        crate::error::Error::value(what, format!("unknown {kind} {s:?} (use {choices})"))
    })
}

/// The substeps of a contact (`sim.contact_scheme`): while a robot is inside an obstacle,
/// where ν reaches g/d_min near the boundary and turns R^⊥ at up to g/(d_min·m) rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ContactScheme {
    /// `"ark"`: the pair of `sim.method` with its error test, as outside obstacles: the
    /// penetration depth and the path after a contact are as accurate as the rest of the
    /// trajectory, at the cost of resolving the pass through the boundary layer of ν.
    #[default]
    Ark,
    /// `"ars"`: ARS(2,2,2) substeps without error test, of ω·h ≤ 0.5 (ω = max_i |ν_i +
    /// Δν_i|/m_i) and ‖q̇_i‖·h ≤ 5·d_i: a bounded cost per contact, the path inside the
    /// obstacle and after it not under error control.
    Ars,
}

impl ContactScheme {
    /// Every scheme, in order.
    pub const ALL: [ContactScheme; 2] = [ContactScheme::Ark, ContactScheme::Ars];
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            ContactScheme::Ark => "ark",
            ContactScheme::Ars => "ars",
        }
    }
    /// The scheme named `s`, given for `what`; an unknown name is an error naming both.
    pub fn named(what: &str, s: &str) -> crate::error::Result<Self> {
        by_name(&Self::ALL, Self::name, "contact scheme", what, s)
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

/// What the robots sense, the scenario's `[sensing]` section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensing {
    /// Sensing range ρ (m) > 0, +∞ for unlimited: agent j senses obstacle k while its
    /// clearance ‖q_j − O_k‖ − r_k ≤ ρ.
    pub range: f64,
}

impl Default for Sensing {
    fn default() -> Self {
        Sensing {
            range: f64::INFINITY,
        }
    }
}

/// The robots' actuators, the scenario's `[actuator]` section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// u_max (m/s²) > 0, +∞ for unlimited: the bound on the norm of each robot's commanded
    /// acceleration (its whole control over its mass, residual included).
    pub u_max: f64,
}

impl Default for Actuator {
    fn default() -> Self {
        Actuator {
            u_max: f64::INFINITY,
        }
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
    /// Relative tolerance rtol > 0 of the local error test (see [`Integrator`](crate::Integrator)).
    pub rtol: f64,
    /// Absolute tolerance atol > 0 (m for positions, and m/s for velocities unless
    /// `atol_velocity` is given).
    pub atol: f64,
    /// Absolute tolerance of the velocities (m/s) > 0 in the local error test; None: `atol`.
    pub atol_velocity: Option<f64>,
    /// The integrator's embedded ARK pair.
    pub method: Method,
    /// The substeps taken while a robot is inside an obstacle.
    pub contact_scheme: ContactScheme,
    /// The factor (within [1e-3, 1e6]) of every tolerance of the error test (rtol, atol,
    /// atol_velocity) during a contact, with `contact_scheme` = `Ark`.
    pub contact_tol_scale: f64,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            duration: 20.0,
            dt: DEFAULT_DT,
            max_substep: DEFAULT_MAX_SUBSTEP,
            contact_distance: 0.1,
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
            atol_velocity: None,
            method: DEFAULT_METHOD,
            contact_scheme: ContactScheme::Ark,
            contact_tol_scale: DEFAULT_CONTACT_TOL_SCALE,
        }
    }
}

/// Default factor of the error test's tolerances during a contact (`sim.contact_tol_scale`):
/// with rtol = atol = 1e-6 a contact is integrated at 1e-5. Measured on 48 contact fields, two
/// per preset (`benchmarks/accuracy.py --contacts 2`), against the Radau reference over the
/// whole episode: at 10 every field keeps its penetration depth (worst 2.6 mm off) and its
/// path after the contact (worst 2.2 cm, within 5 % of its 1.0 m depth) within the contact
/// target of 1 cm or 5 % of the depth, at 4.33 substeps per control step where the ARS(2,2,2)
/// substeps take 3.89 (and miss the target on 18 of the 48: up to 31 cm in depth, 1.7 m in
/// the path). At 30: 47 of 48, 3.88 substeps; at 100: 43 of 48 (1.7 m off on one), 3.60.
pub const DEFAULT_CONTACT_TOL_SCALE: f64 = 10.0;

/// Default integrator method (`sim.method`).
pub const DEFAULT_METHOD: Method = Method::Ark4;

/// Default control step Δt (s): a scenario's `sim.dt`, a random scenario's and an
/// environment's `dt`.
pub const DEFAULT_DT: f64 = 0.05;

/// Default mass of every agent (kg), when `formation.mass` is not given.
pub const DEFAULT_MASS: f64 = 1.0;

/// Default link stiffness K (N/m, the paper's), when `formation.stiffness` is not given.
pub const DEFAULT_STIFFNESS: f64 = 5500.0;

/// Default link damping C (N·s/m, the paper's), when `formation.damping` is not given.
pub const DEFAULT_DAMPING: f64 = 12000.0;

/// Default relative tolerance of the integrator's local error test.
pub const DEFAULT_RTOL: f64 = 1e-6;

/// Default absolute tolerance of the integrator's local error test (m, m/s).
pub const DEFAULT_ATOL: f64 = 1e-6;

/// The largest rtol and atol (m, m/s) of the local error test under an actuator limit
/// (`actuator.u_max` finite): looser `sim.rtol`, `sim.atol` or `sim.atol_velocity` are
/// taken as this. Where a robot is saturated the chain's stiff forces are on the explicit
/// side and the error estimate is the raw one across the saturation's kink, which lets the
/// path drift at the default tolerance. Against the Radau reference, with ARK4(3)6L: fig3 at
/// u_max = 3 m/s² 0.51 m off at 1e-6, 1.6e-4 m at 1e-7; a pentagon/sparse field at u_max =
/// 4 m/s² 1.9e-3 m off at 1e-7, 1.6e-5 m at 1e-8 (13 004 substeps, where ARK3(2)4L at 1e-7
/// takes 23 057 for 7.8e-4 m).
pub const SATURATED_TOL: f64 = 1e-8;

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
    /// Sensing (written only when limited).
    pub sensing: Sensing,
    /// Actuator limits (written only when limited).
    pub actuator: Actuator,
    /// Simulation settings.
    pub sim: Sim,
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
    fn the_method_is_read_written_and_checked_by_name() {
        let base = "[formation]\nshape=[[0,0],[1,1]]\n[sim]\n";
        let s = Scenario::from_toml_str(&format!("{base}method = \"ark3\"\n")).unwrap();
        assert_eq!(s.sim.method, Method::Ark3);
        assert_eq!(Scenario::from_value(&s.to_value()).unwrap(), s);
        let d = Scenario::from_toml_str("[formation]\nshape=[[0,0],[1,1]]\n").unwrap();
        assert_eq!(d.sim.method, DEFAULT_METHOD);
        assert_eq!(DEFAULT_METHOD, Method::Ark4);
        let e = Scenario::from_toml_str(&format!("{base}method = \"rk45\"\n")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("sim.method") && msg.contains("\"rk45\""),
            "{msg}"
        );
        let e = Scenario::from_toml_str(&format!("{base}method = 4\n")).unwrap_err();
        assert!(e.to_string().contains("sim.method"), "{e}");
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
