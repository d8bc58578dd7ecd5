//! Parsing: a value tree (from TOML or JSON) into a [`Scenario`], every key checked, errors
//! naming the dotted key and, for unknown keys, the allowed ones.

use super::validate::{check_coords, check_distinct};
use super::value::Value;
use super::*;
use crate::error::{Error, Result};
use crate::geometry::Obstacle;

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

/// A limit: a number > 0, or +∞ (`inf`) for none; NaN, zero and negatives are errors
/// naming the key and the value.
fn limit(v: &Value, key: &str) -> Result<f64> {
    let x = match v {
        Value::Int(i) => *i as f64,
        Value::Float(f) => *f,
        other => return Err(Error::ty(key, "a number", other.brief())),
    };
    if x > 0.0 {
        return Ok(x);
    }
    Err(Error::value(
        key,
        format!("must be > 0 (or inf for no limit), got {}", v.brief()),
    ))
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
        .map(|(i, r)| {
            // two finite numbers: no key to format (a row of a large shape costs a few ns)
            if let Value::List(l) = r
                && let [a, b] = l.as_slice()
                && let (Some(x), Some(y)) = (finite(a), finite(b))
            {
                return Ok([x, y]);
            }
            pair(r, &format!("{key}[{i}]"))
        })
        .collect()
}

/// A finite number as f64, None for anything else (the error comes from [`number`]).
#[inline]
fn finite(v: &Value) -> Option<f64> {
    let x = match v {
        Value::Int(i) => *i as f64,
        Value::Float(f) => *f,
        _ => return None,
    };
    x.is_finite().then_some(x)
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

/// The text formats of a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TextFormat {
    Toml,
    Json,
}

impl TextFormat {
    pub(super) fn parse(format: &str) -> Result<Self> {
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

impl Scenario {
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
                "sensing",
                "actuator",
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
        // the row count first: an oversized shape is refused before its rows are read
        if let Value::List(rows) = s
            && rows.len() > limits::MAX_AGENTS
        {
            return Err(Error::value(
                &sk,
                format!(
                    "has {} agents, more than the limit of {}",
                    rows.len(),
                    limits::MAX_AGENTS
                ),
            ));
        }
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
            None => PerAgent::Scalar(DEFAULT_MASS),
            Some((m @ Value::List(_), k)) => {
                PerAgent::List(positive_list(m, &k, n, "one per agent")?)
            }
            Some((m, k)) => PerAgent::Scalar(positive(m, &k)?),
        };
        let stiffness = match sub(f, &fk, "stiffness") {
            None => PerLink::Scalar(DEFAULT_STIFFNESS),
            Some((x, k)) => per_link(x, &k, n)?,
        };
        let damping = match sub(f, &fk, "damping") {
            None => PerLink::Scalar(DEFAULT_DAMPING),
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

        // sensing, actuator
        let mut sensing = Sensing::default();
        if let Some((s, sk)) = sub(v, "", "sensing") {
            check_keys(s, &sk, &["range"])?;
            if let Some((x, k)) = sub(s, &sk, "range") {
                sensing.range = limit(x, &k)?;
            }
        }
        let mut actuator = Actuator::default();
        if let Some((s, sk)) = sub(v, "", "actuator") {
            check_keys(s, &sk, &["u_max"])?;
            if let Some((x, k)) = sub(s, &sk, "u_max") {
                actuator.u_max = limit(x, &k)?;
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
                    "atol_velocity",
                    "method",
                    "contact_scheme",
                    "contact_tol_scale",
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
            if let Some((x, k)) = sub(s, &sk, "atol_velocity") {
                sim.atol_velocity = Some(positive(x, &k)?);
            }
            if let Some((x, k)) = sub(s, &sk, "contact_distance") {
                sim.contact_distance = nonneg(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "method") {
                let name = string(x, &k)?;
                sim.method = Method::named(&k, name)?;
            }
            if let Some((x, k)) = sub(s, &sk, "contact_tol_scale") {
                sim.contact_tol_scale = positive(x, &k)?;
            }
            if let Some((x, k)) = sub(s, &sk, "contact_scheme") {
                let name = string(x, &k)?;
                sim.contact_scheme = ContactScheme::named(&k, name)?;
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
            sensing,
            actuator,
            sim,
        };
        scn.check_bounds()?;
        scn.check_obstacle_overlap()?;
        scn.check_contact_pairs()?;
        Ok(scn)
    }
}
