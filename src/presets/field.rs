//! Field presets: the spec of a random obstacle field and its parsing.

use super::*;
use crate::error::{Error, Result};
use crate::scenario::limits;
use crate::scenario::value::Value;
use std::f64::consts::PI;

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
                    // a length range whose low end is > 0 (radii, distances)
                    let positive = |x: &Value, what: &str| -> Result<[f64; 2]> {
                        let r = bounded(range(x)?, 0.0, limits::MAX_LENGTH, "m")?;
                        if r[0] <= 0.0 {
                            return Err(Error::value(
                                &key,
                                format!("{what} must be > 0, got {}", x.brief()),
                            ));
                        }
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
                        "radius" => f.radius = positive(x, "radii")?,
                        "lateral" => f.lateral = nonneg(num(x)?)?,
                        "margin" => f.margin = nonneg(num(x)?)?,
                        "min_gap" => f.min_gap = nonneg(num(x)?)?,
                        "distance" => f.distance = positive(x, "distances")?,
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
