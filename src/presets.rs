//! Random formations and obstacle fields, drawn from a seed with a named portable RNG
//! (PCG-XSL-RR 128/64, `rand_pcg::Pcg64`, seeded by `seed_from_u64`; trigonometry through the
//! pure-Rust `libm`), so a field is a function of its seed on every platform.
//!
//! ## Formation presets (`size` s = nearest-neighbour spacing scale, default 1 m)
//! | name | n (default) | shape |
//! |---|---|---|
//! | `pentagon` | 5 (fixed) | regular pentagon of circumradius s (the paper's five robots) |
//! | `wedge` | 5 | a V pointing +x: apex, then pairs at (−k·s·0.8, ±k·s·0.6) |
//! | `line` | 4 | abreast along y, spacing s (collinear: every agent is a co-leader) |
//! | `grid` | 9 | ⌈√n⌉ columns, spacing s (interior agents from n = 9) |
//! | `ring` | 8 | ⌈2n/3⌉ on a circle of radius R = max(s, s·n_out/2π·1.2), the rest on 0.45 R |
//! | `random` | 6 | n points in a disc of radius s·√n·0.75, pairwise ≥ 0.6 s apart |
//!
//! ## Field presets
//! Goal centroid uniform in [−2, 2]²; start centroid at distance U[d_min, d_max] from it in a
//! heading U[h_min, h_max]. Obstacles: centre at a fraction U[0.2, 0.8] along the start→goal
//! segment plus a lateral offset U[−w, w]; radius U[r_min, r_max]; rejected if any start or
//! goal agent position is within `margin` of it or it is within `min_gap` of another
//! obstacle (up to 200 tries each; a field may end with fewer obstacles, never more).
//!
//! | preset | obstacles | radius | lateral w | margin | min_gap | distance | duration |
//! |---|---|---|---|---|---|---|---|
//! | `empty` | 0 | — | — | — | — | 15–25 m | 30 s |
//! | `sparse` | 2 | 0.5–1.5 m | 2.5 m | 1.5 m | 0.5 m | 15–25 m | 30 s |
//! | `medium` | 4 | 0.5–1.5 m | 3 m | 1.5 m | 0.3 m | 15–25 m | 30 s |
//! | `dense` | 8 | 0.4–1.2 m | 4 m | 1.5 m | 0 m | 15–25 m | 30 s |
//! | `gap` | 2 | 1–2 m | (placed) | 1.5 m | — | 15–25 m | 30 s |
//!
//! Bounds: `n_obstacles` ≤ 1000 (and agents × obstacles ≤ 1e6); radius, lateral, margin,
//! min_gap and distance ≤ 1e6 m; |heading| ≤ 1e3 rad; gap_factor in [0, 1e3]; duration
//! ≤ 1e6 s; formation `size` ≤ 1e3 m, the formation within 1e5 m of its origin; the
//! `random` formation ≤ 2000 agents, the others ≤ 100 000.
//!
//! `gap` puts two obstacles at mid-path, one each side of the path, their boundaries a gap
//! of U[0.9, 1.3] × the formation's width (perpendicular to the path) apart (the paper's Fig. 5).

use crate::error::{Error, Result};
use crate::geometry::Obstacle;
use crate::model::formation;
use crate::scenario::limits;
use crate::scenario::value::Value;
use crate::scenario::{CoLeaders, Gains, PerAgent, PerLink, Scenario, Sim, Start};
use rand::RngExt;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::f64::consts::PI;

/// Largest |heading| of a field's heading range (rad).
pub const MAX_HEADING: f64 = 1e3;
/// Largest gap factor of the `gap` field.
pub const MAX_GAP_FACTOR: f64 = 1e3;
/// Largest obstacle count of a random field (each is placed by up to 200 tries).
pub const MAX_FIELD_OBSTACLES: usize = 1000;
/// Largest formation spacing `size` (m).
pub const MAX_FORMATION_SIZE: f64 = 1e3;
/// Largest |coordinate| of a preset formation before it is placed (m).
pub const MAX_FORMATION_EXTENT: f64 = 1e5;
/// Largest agent count of the `random` formation (placement by rejection is O(n²)).
pub const MAX_RANDOM_AGENTS: usize = 2000;

/// The named portable RNG of the project.
pub type FieldRng = Pcg64;

/// The formation presets, by name.
pub const FORMATION_PRESETS: [&str; 6] = ["pentagon", "wedge", "line", "grid", "ring", "random"];
/// The field presets, by name.
pub const FIELD_PRESETS: [&str; 5] = ["empty", "sparse", "medium", "dense", "gap"];

/// A new RNG for `seed`.
pub fn rng(seed: u64) -> FieldRng {
    Pcg64::seed_from_u64(seed)
}

/// A formation: preset name or explicit shape, agent count, spacing.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationSpec {
    /// Preset name (`pentagon`, `wedge`, `line`, `grid`, `ring`, `random`) or `shape`.
    pub preset: String,
    /// Explicit shape when `preset == "shape"`.
    pub shape: Vec<[f64; 2]>,
    /// n (None = the preset's default).
    pub n: Option<usize>,
    /// Spacing s (m).
    pub size: f64,
}

impl FormationSpec {
    /// A preset with its defaults.
    pub fn preset(name: &str) -> Self {
        FormationSpec {
            preset: name.to_string(),
            shape: vec![],
            n: None,
            size: 1.0,
        }
    }
}

/// Parameters of a random obstacle field (see the module table).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSpec {
    /// Preset it started from.
    pub preset: String,
    /// Number of obstacles wanted.
    pub n_obstacles: usize,
    /// Radius range (m).
    pub radius: [f64; 2],
    /// Lateral half-width w of the corridor (m).
    pub lateral: f64,
    /// Clearance kept from every start and goal position (m).
    pub margin: f64,
    /// Minimum gap between obstacle boundaries (m).
    pub min_gap: f64,
    /// Start–goal distance range (m).
    pub distance: [f64; 2],
    /// Heading range of the start→goal direction (rad).
    pub heading: [f64; 2],
    /// Episode duration (s).
    pub duration: f64,
    /// Two obstacles with a gap near the formation's width.
    pub gap: bool,
    /// Gap range as a multiple of the formation width.
    pub gap_factor: [f64; 2],
}

impl FieldSpec {
    /// A field preset by name.
    pub fn preset(name: &str) -> Result<Self> {
        let base = FieldSpec {
            preset: name.to_string(),
            n_obstacles: 0,
            radius: [0.5, 1.5],
            lateral: 3.0,
            margin: 1.5,
            min_gap: 0.3,
            distance: [15.0, 25.0],
            heading: [-PI, PI],
            duration: 30.0,
            gap: false,
            gap_factor: [0.9, 1.3],
        };
        Ok(match name {
            "empty" => base,
            "sparse" => FieldSpec {
                n_obstacles: 2,
                lateral: 2.5,
                min_gap: 0.5,
                ..base
            },
            "medium" => FieldSpec {
                n_obstacles: 4,
                ..base
            },
            "dense" => FieldSpec {
                n_obstacles: 8,
                radius: [0.4, 1.2],
                lateral: 4.0,
                min_gap: 0.0,
                ..base
            },
            "gap" => FieldSpec {
                n_obstacles: 2,
                radius: [1.0, 2.0],
                gap: true,
                ..base
            },
            other => {
                return Err(Error::value(
                    "field",
                    format!(
                        "unknown field preset {other:?} (use {})",
                        FIELD_PRESETS.join(", ")
                    ),
                ));
            }
        })
    }

    /// A field from a name or a table `{preset = "...", <key> = value, ...}`.
    pub fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Str(s) => Self::preset(s),
            Value::Map(items) => {
                let preset = match v.get("preset") {
                    Some(Value::Str(s)) => s.clone(),
                    None => "medium".to_string(),
                    Some(o) => return Err(Error::ty("field.preset", "a string", o.brief())),
                };
                let mut f = Self::preset(&preset)?;
                for (k, x) in items {
                    let key = format!("field.{k}");
                    let num = |x: &Value| -> Result<f64> {
                        match x {
                            Value::Int(i) => Ok(*i as f64),
                            Value::Float(f) if f.is_finite() => Ok(*f),
                            Value::Float(_) => Err(Error::value(
                                &key,
                                format!("must be finite, got {}", x.brief()),
                            )),
                            o => Err(Error::ty(&key, "a number", o.brief())),
                        }
                    };
                    let range = |x: &Value| -> Result<[f64; 2]> {
                        match x {
                            Value::List(l) if l.len() == 2 => {
                                let a = num(&l[0])?;
                                let b = num(&l[1])?;
                                if a > b {
                                    return Err(Error::value(
                                        &key,
                                        format!("range must have low <= high, got {}", x.brief()),
                                    ));
                                }
                                Ok([a, b])
                            }
                            o => Err(Error::ty(&key, "a range [low, high]", o.brief())),
                        }
                    };
                    let nonneg =
                        |z: f64| limits::within_incl(&key, z, 0.0, limits::MAX_LENGTH, "m");
                    // every bound keeps the draws finite: a range of width > f64::MAX panics
                    let bounded = |r: [f64; 2], lo: f64, hi: f64, unit: &str| -> Result<[f64; 2]> {
                        limits::within_incl(&format!("{key}[0]"), r[0], lo, hi, unit)?;
                        limits::within_incl(&format!("{key}[1]"), r[1], lo, hi, unit)?;
                        Ok(r)
                    };
                    match k.as_str() {
                        "preset" => {}
                        "n_obstacles" => match x {
                            Value::Int(i) if *i >= 0 && *i <= MAX_FIELD_OBSTACLES as i64 => {
                                f.n_obstacles = *i as usize
                            }
                            o => {
                                return Err(Error::value(
                                    &key,
                                    format!(
                                        "must be an integer in 0..={MAX_FIELD_OBSTACLES}, got {}",
                                        o.brief()
                                    ),
                                ));
                            }
                        },
                        "radius" => {
                            f.radius = bounded(range(x)?, 0.0, limits::MAX_LENGTH, "m")?;
                            if f.radius[0] <= 0.0 {
                                return Err(Error::value(
                                    &key,
                                    format!("radii must be > 0, got {}", x.brief()),
                                ));
                            }
                        }
                        "lateral" => f.lateral = nonneg(num(x)?)?,
                        "margin" => f.margin = nonneg(num(x)?)?,
                        "min_gap" => f.min_gap = nonneg(num(x)?)?,
                        "distance" => {
                            f.distance = bounded(range(x)?, 0.0, limits::MAX_LENGTH, "m")?;
                            if f.distance[0] <= 0.0 {
                                return Err(Error::value(
                                    &key,
                                    format!("distances must be > 0, got {}", x.brief()),
                                ));
                            }
                        }
                        "heading" => {
                            f.heading = bounded(range(x)?, -MAX_HEADING, MAX_HEADING, "rad")?
                        }
                        "duration" => {
                            f.duration = num(x)?;
                            if f.duration <= 0.0 {
                                return Err(Error::value(
                                    &key,
                                    format!("must be > 0, got {}", x.brief()),
                                ));
                            }
                            limits::within(&key, f.duration, 0.0, limits::MAX_DURATION, "s")?;
                        }
                        "gap_factor" => f.gap_factor = bounded(range(x)?, 0.0, MAX_GAP_FACTOR, "")?,
                        _ => {
                            return Err(Error::UnknownKey {
                                key,
                                allowed: vec![
                                    "preset",
                                    "n_obstacles",
                                    "radius",
                                    "lateral",
                                    "margin",
                                    "min_gap",
                                    "distance",
                                    "heading",
                                    "duration",
                                    "gap_factor",
                                ],
                            });
                        }
                    }
                }
                Ok(f)
            }
            o => Err(Error::ty("field", "a preset name or a table", o.brief())),
        }
    }
}

impl FormationSpec {
    /// A formation from a preset name, an explicit n × 2 shape, or a table
    /// `{preset = "...", n = .., size = ..}`.
    pub fn from_value(v: &Value, n: Option<usize>) -> Result<Self> {
        let mut f = match v {
            Value::Str(s) => FormationSpec::preset(s),
            Value::List(rows) => {
                let mut shape = Vec::with_capacity(rows.len());
                for (i, r) in rows.iter().enumerate() {
                    match r {
                        Value::List(p) if p.len() == 2 => {
                            let mut q = [0.0; 2];
                            for a in 0..2 {
                                q[a] = match &p[a] {
                                    Value::Int(z) => *z as f64,
                                    Value::Float(z) if z.is_finite() => *z,
                                    Value::Float(z) => {
                                        return Err(Error::value(
                                            format!("formation[{i}][{a}]"),
                                            format!("must be finite, got {z}"),
                                        ));
                                    }
                                    o => {
                                        return Err(Error::ty(
                                            format!("formation[{i}][{a}]"),
                                            "a number",
                                            o.brief(),
                                        ));
                                    }
                                };
                            }
                            shape.push(q);
                        }
                        o => {
                            return Err(Error::value(
                                format!("formation[{i}]"),
                                format!("must be a pair [x, y], got {}", o.brief()),
                            ));
                        }
                    }
                }
                FormationSpec {
                    preset: "shape".into(),
                    shape,
                    n: None,
                    size: 1.0,
                }
            }
            Value::Map(_) => {
                let mut f = match v.get("preset") {
                    Some(Value::Str(s)) => FormationSpec::preset(s),
                    o => {
                        return Err(Error::ty(
                            "formation.preset",
                            "a preset name",
                            o.map(|x| x.brief()).unwrap_or("nothing".into()),
                        ));
                    }
                };
                if let Some(x) = v.get("n") {
                    match x {
                        Value::Int(i) if *i >= 2 => f.n = Some(*i as usize),
                        o => {
                            return Err(Error::value(
                                "formation.n",
                                format!("must be an integer >= 2, got {}", o.brief()),
                            ));
                        }
                    }
                }
                if let Some(x) = v.get("size") {
                    f.size = match x {
                        Value::Int(i) if *i > 0 => *i as f64,
                        Value::Float(z) if z.is_finite() && *z > 0.0 => *z,
                        o => {
                            return Err(Error::value(
                                "formation.size",
                                format!("must be a number > 0, got {}", o.brief()),
                            ));
                        }
                    };
                }
                if let Value::Map(items) = v {
                    for (k, _) in items {
                        if !["preset", "n", "size"].contains(&k.as_str()) {
                            return Err(Error::UnknownKey {
                                key: format!("formation.{k}"),
                                allowed: vec!["preset", "n", "size"],
                            });
                        }
                    }
                }
                f
            }
            o => {
                return Err(Error::ty(
                    "formation",
                    "a preset name, a shape or a table",
                    o.brief(),
                ));
            }
        };
        if n.is_some() {
            f.n = n;
        }
        Ok(f)
    }

    /// The desired shape; `rng` is used by `random` only.
    pub fn shape(&self, rng: &mut FieldRng) -> Result<Vec<[f64; 2]>> {
        let s = limits::within("formation_size", self.size, 0.0, MAX_FORMATION_SIZE, "m")?;
        let n = self.n;
        let check_n = |n: usize| -> Result<usize> {
            if !(2..=limits::MAX_AGENTS).contains(&n) {
                return Err(Error::value(
                    "n_agents",
                    format!("must be in 2..={}, got {n}", limits::MAX_AGENTS),
                ));
            }
            Ok(n)
        };
        Ok(match self.preset.as_str() {
            "shape" => {
                if let Some(n) = n
                    && n != self.shape.len()
                {
                    return Err(Error::value(
                        "n_agents",
                        format!(
                            "is {n} but the explicit shape has {} rows",
                            self.shape.len()
                        ),
                    ));
                }
                self.shape.clone()
            }
            "pentagon" => {
                if let Some(n) = n
                    && n != 5
                {
                    return Err(Error::value(
                        "n_agents",
                        format!("the pentagon preset has 5 agents, got {n}"),
                    ));
                }
                (0..5)
                    .map(|k| {
                        let a = PI / 2.0 + 2.0 * PI * k as f64 / 5.0;
                        [s * libm::cos(a), s * libm::sin(a)]
                    })
                    .collect()
            }
            "wedge" => {
                let n = check_n(n.unwrap_or(5))?;
                let mut v = vec![[0.0, 0.0]];
                for k in 1..n {
                    let row = k.div_ceil(2) as f64;
                    let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
                    v.push([-0.8 * s * row, sign * 0.6 * s * row]);
                }
                v
            }
            "line" => {
                let n = check_n(n.unwrap_or(4))?;
                (0..n).map(|k| [0.0, s * k as f64]).collect()
            }
            "grid" => {
                let n = check_n(n.unwrap_or(9))?;
                let cols = (n as f64).sqrt().ceil() as usize;
                (0..n)
                    .map(|k| [s * (k % cols) as f64, s * (k / cols) as f64])
                    .collect()
            }
            "ring" => {
                let n = check_n(n.unwrap_or(8))?;
                let n_out = (2 * n).div_ceil(3).max(3).min(n);
                let n_in = n - n_out;
                let r = (s * n_out as f64 / (2.0 * PI) * 1.2).max(s);
                let mut v: Vec<[f64; 2]> = (0..n_out)
                    .map(|k| {
                        let a = 2.0 * PI * k as f64 / n_out as f64;
                        [r * libm::cos(a), r * libm::sin(a)]
                    })
                    .collect();
                let ri = 0.45 * r;
                for k in 0..n_in {
                    let a = 2.0 * PI * (k as f64 + 0.5) / n_in.max(1) as f64 + 0.3;
                    let rr = if n_in == 1 { 0.0 } else { ri };
                    v.push([rr * libm::cos(a), rr * libm::sin(a)]);
                }
                v
            }
            "random" => {
                let n = check_n(n.unwrap_or(6))?;
                if n > MAX_RANDOM_AGENTS {
                    // placement by rejection is quadratic in n
                    return Err(Error::value(
                        "n_agents",
                        format!(
                            "the random preset places at most {MAX_RANDOM_AGENTS} agents, got {n}"
                        ),
                    ));
                }
                let radius = s * (n as f64).sqrt() * 0.75;
                let min_d = 0.6 * s;
                let mut v: Vec<[f64; 2]> = Vec::with_capacity(n);
                let mut tries = 0usize;
                while v.len() < n {
                    tries += 1;
                    if tries > 1000 * n {
                        return Err(Error::value(
                            "formation",
                            format!("could not place {n} random agents {min_d} m apart"),
                        ));
                    }
                    let p = [
                        rng.random_range(-radius..radius),
                        rng.random_range(-radius..radius),
                    ];
                    if crate::geometry::norm(p[0], p[1]) > radius {
                        continue;
                    }
                    if v.iter()
                        .all(|q| crate::geometry::norm(q[0] - p[0], q[1] - p[1]) >= min_d)
                    {
                        v.push(p);
                    }
                }
                v
            }
            other => {
                return Err(Error::value(
                    "formation",
                    format!(
                        "unknown formation preset {other:?} (use {}, or an explicit shape)",
                        FORMATION_PRESETS.join(", ")
                    ),
                ));
            }
        })
    }
}

fn width_across(shape: &[[f64; 2]], dir: [f64; 2]) -> f64 {
    let perp = [-dir[1], dir[0]];
    let proj: Vec<f64> = shape
        .iter()
        .map(|p| p[0] * perp[0] + p[1] * perp[1])
        .collect();
    let lo = proj.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = proj.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    hi - lo
}

/// Draw a random scenario: formation, start, goal, obstacles. Gains are `controller`.
pub fn random_scenario(
    seed: u64,
    formation: &FormationSpec,
    field: &FieldSpec,
    controller: Gains,
) -> Result<Scenario> {
    let mut rng = rng(seed);
    let shape = formation.shape(&mut rng)?;
    let n = shape.len();
    let extent = shape
        .iter()
        .flat_map(|p| p.iter())
        .fold(0.0f64, |a, &x| a.max(x.abs()));
    if extent > MAX_FORMATION_EXTENT {
        return Err(Error::value(
            "formation_size",
            format!(
                "the {} formation of {n} agents at size {} m reaches {extent:e} m from its origin, more than {MAX_FORMATION_EXTENT:e} m",
                formation.preset, formation.size
            ),
        ));
    }
    if n.saturating_mul(field.n_obstacles) > limits::MAX_AGENT_OBSTACLE_PAIRS {
        return Err(Error::value(
            "field.n_obstacles",
            format!(
                "{} obstacles with {n} agents: more than {} agent-obstacle pairs",
                field.n_obstacles,
                limits::MAX_AGENT_OBSTACLE_PAIRS
            ),
        ));
    }
    let mean = {
        let (sx, sy) = shape
            .iter()
            .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
        [sx / n as f64, sy / n as f64]
    };
    let goal = [rng.random_range(-2.0..=2.0), rng.random_range(-2.0..=2.0)];
    let dist = rng.random_range(field.distance[0]..=field.distance[1]);
    let heading = rng.random_range(field.heading[0]..=field.heading[1]);
    let dir = [libm::cos(heading), libm::sin(heading)];
    let start = [goal[0] - dist * dir[0], goal[1] - dist * dir[1]];
    let place = |c: [f64; 2]| -> Vec<[f64; 2]> {
        shape
            .iter()
            .map(|p| [p[0] - mean[0] + c[0], p[1] - mean[1] + c[1]])
            .collect()
    };
    let pts: Vec<[f64; 2]> = place(start).into_iter().chain(place(goal)).collect();
    let clear_of_formations = |o: &Obstacle, margin: f64| {
        pts.iter().all(|p| {
            crate::geometry::norm(p[0] - o.center[0], p[1] - o.center[1]) - o.radius > margin
        })
    };
    let mut obstacles: Vec<Obstacle> = Vec::new();
    let perp = [-dir[1], dir[0]];
    if field.gap {
        let width = width_across(&shape, dir);
        let gap = width * rng.random_range(field.gap_factor[0]..=field.gap_factor[1]);
        let frac = rng.random_range(0.4..=0.6);
        let mid = [
            start[0] + frac * dist * dir[0],
            start[1] + frac * dist * dir[1],
        ];
        let shift = rng.random_range(-0.25..=0.25) * width;
        for sign in [-1.0, 1.0] {
            let r = rng.random_range(field.radius[0]..=field.radius[1]);
            let off = shift + sign * (gap / 2.0 + r);
            let o = Obstacle {
                center: [mid[0] + off * perp[0], mid[1] + off * perp[1]],
                radius: r,
            };
            if clear_of_formations(&o, field.margin) {
                obstacles.push(o);
            }
        }
    } else {
        for _ in 0..field.n_obstacles {
            for _try in 0..200 {
                let frac = rng.random_range(0.2..=0.8);
                let lat = if field.lateral > 0.0 {
                    rng.random_range(-field.lateral..=field.lateral)
                } else {
                    0.0
                };
                let r = rng.random_range(field.radius[0]..=field.radius[1]);
                let o = Obstacle {
                    center: [
                        start[0] + frac * dist * dir[0] + lat * perp[0],
                        start[1] + frac * dist * dir[1] + lat * perp[1],
                    ],
                    radius: r,
                };
                let apart = obstacles.iter().all(|q| {
                    crate::geometry::norm(q.center[0] - o.center[0], q.center[1] - o.center[1])
                        - q.radius
                        - o.radius
                        >= field.min_gap
                });
                if apart && clear_of_formations(&o, field.margin) {
                    obstacles.push(o);
                    break;
                }
            }
        }
    }
    let name = format!(
        "random seed={seed} formation={}{} field={}",
        formation.preset,
        formation.n.map(|n| format!(" n={n}")).unwrap_or_default(),
        field.preset
    );
    let dt = 0.05;
    let scn = Scenario {
        name,
        shape,
        mass: PerAgent::Scalar(1.0),
        stiffness: PerLink::Scalar(5500.0),
        damping: PerLink::Scalar(12000.0),
        coleaders: CoLeaders::Hull,
        start: Start::Center(start),
        velocities: None,
        goal,
        controller,
        obstacles,
        sim: Sim {
            duration: field.duration,
            dt,
            ..Sim::default()
        },
    };
    // Validate through the ordinary path so a random scenario is an ordinary one.
    Scenario::from_value(&scn.to_value())
}

/// Co-leader count of a formation spec (for fixed-size spaces); None if it varies by seed.
pub fn fixed_coleader_count(f: &FormationSpec) -> Option<usize> {
    if f.preset == "random" {
        return None;
    }
    let mut r = rng(0);
    f.shape(&mut r)
        .ok()
        .map(|s| formation::hull_boundary(&s).len())
}

/// The tuned analytic gains, one entry per `formation/field` preset and a `default` entry
/// (`fvsa_env/models/tuned_gains.json`, written by `examples/sweep_gain.py` from validation
/// fields; embedded at build time, so rebuild after a sweep).
const TUNED_GAINS_JSON: &str = include_str!("../fvsa_env/models/tuned_gains.json");

fn tuned_table() -> &'static Value {
    static TABLE: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        Value::from_json_str(TUNED_GAINS_JSON).expect("tuned_gains.json is valid JSON")
    })
}

/// The presets with gains of their own in the tuned table (`formation/field` keys).
pub fn tuned_presets() -> Vec<String> {
    match tuned_table() {
        Value::Map(items) => items
            .iter()
            .map(|(k, _)| k.clone())
            .filter(|k| k != "default")
            .collect(),
        _ => vec![],
    }
}

/// The analytic law's gains (g, α, b) for a formation and field preset, by name: the
/// preset's entry of the tuned table, else its `default` entry (also for formations or
/// fields given as tables). ν's other settings are [`Gains::default`]'s.
pub fn tuned_gains(formation: Option<&str>, field: Option<&str>) -> Gains {
    let table = tuned_table();
    let key = match (formation, field) {
        (Some(f), Some(d)) => format!("{f}/{d}"),
        _ => String::new(),
    };
    let entry = table
        .get(&key)
        .or_else(|| table.get("default"))
        .expect("tuned_gains.json has a default entry");
    let num = |k: &str| match entry.get(k) {
        Some(Value::Float(x)) => *x,
        Some(Value::Int(i)) => *i as f64,
        _ => panic!("tuned_gains.json: {key}.{k} is not a number"),
    };
    Gains {
        nu_gain: num("nu_gain"),
        alpha: num("alpha"),
        b: num("b"),
        ..Gains::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_field() {
        for preset in ["empty", "sparse", "medium", "dense", "gap"] {
            let f = FieldSpec::preset(preset).unwrap();
            let a = random_scenario(7, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            let b = random_scenario(7, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            let c = random_scenario(8, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            assert_eq!(a, b);
            assert_ne!(a, c);
            assert!(a.name.starts_with("random seed=7 formation=pentagon"));
        }
    }

    #[test]
    fn obstacles_keep_their_margin_and_count() {
        let f = FieldSpec::preset("medium").unwrap();
        for seed in 0..50 {
            let s = random_scenario(seed, &FormationSpec::preset("grid"), &f, Gains::default())
                .unwrap();
            assert!(s.obstacles.len() <= 4);
            let pts: Vec<_> = s.start_positions().into_iter().chain(s.goals()).collect();
            for o in &s.obstacles {
                for p in &pts {
                    assert!(
                        crate::geometry::norm(p[0] - o.center[0], p[1] - o.center[1]) - o.radius
                            > f.margin
                    );
                }
            }
        }
    }

    #[test]
    fn presets_scale_to_many_agents() {
        for p in ["wedge", "line", "grid", "ring", "random"] {
            for n in [2usize, 3, 7, 50, 200] {
                let mut f = FormationSpec::preset(p);
                f.n = Some(n);
                let s = random_scenario(
                    1,
                    &f,
                    &FieldSpec::preset("sparse").unwrap(),
                    Gains::default(),
                )
                .unwrap();
                assert_eq!(s.n(), n, "{p} {n}");
            }
        }
    }

    #[test]
    fn portable_first_draws() {
        // The first draws of the named RNG, written down: a change of the algorithm, of its
        // seeding or of the float conversion changes every seeded field and fails here.
        use rand::Rng;
        let pinned: [(u64, [u64; 2], f64, f64); 2] = [
            (
                0,
                [2354861276966075475, 6411218084291373563],
                7.09750523336854e-1,
                -1.8442919527293267,
            ),
            (
                42,
                [4178418447715145737, 4410739922618931473],
                7.608334106867409e-1,
                1.1135862943260655e-1,
            ),
        ];
        for (seed, raw, x, y) in pinned {
            let mut r = rng(seed);
            assert_eq!([r.next_u64(), r.next_u64()], raw, "seed {seed}");
            // a half-open and a closed range, as the field draws use both
            assert_eq!(r.random_range(0.0..1.0), x, "seed {seed}");
            assert_eq!(r.random_range(-2.0..=2.0), y, "seed {seed}");
        }
    }

    #[test]
    fn tuned_gains_cover_every_preset_and_fall_back_to_default() {
        let d = tuned_gains(None, None);
        assert!(d.nu_gain > 0.0 && d.alpha > 0.0 && d.b > 0.0);
        for name in tuned_presets() {
            let (f, fd) = name.split_once('/').unwrap();
            let c = tuned_gains(Some(f), Some(fd));
            assert!(c.nu_gain >= 0.0 && c.alpha > 0.0 && c.b > 0.0, "{name}");
        }
        assert_eq!(tuned_gains(Some("pentagon"), Some("no-such-field")), d);
    }
}
