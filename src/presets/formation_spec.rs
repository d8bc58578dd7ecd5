//! Formation presets: the spec (a name, an explicit shape or a table) and the shapes it draws.

use super::*;
use crate::error::{Error, Result};
use crate::scenario::limits;
use crate::scenario::value::Value;
use rand::RngExt;
use std::f64::consts::PI;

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
