//! Writing: a [`Scenario`] back into its canonical value tree and text.

use super::parse::TextFormat;
use super::value::Value;
use super::*;
use crate::error::Result;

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

impl Scenario {
    /// The canonical text (every key, defaults filled in) in `format` ("toml" or "json").
    pub fn to_text(&self, format: &str) -> Result<String> {
        let v = self.to_value();
        Ok(match TextFormat::parse(format)? {
            TextFormat::Toml => v.to_toml_string(),
            TextFormat::Json => v.to_json_string(),
        })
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
        let mut sim = vec![
            ("duration", Value::Float(self.sim.duration)),
            ("dt", Value::Float(self.sim.dt)),
            ("max_substep", Value::Float(self.sim.max_substep)),
            ("rtol", Value::Float(self.sim.rtol)),
            ("atol", Value::Float(self.sim.atol)),
        ];
        if let Some(atol_v) = self.sim.atol_velocity {
            sim.push(("atol_velocity", Value::Float(atol_v)));
        }
        sim.push(("method", Value::Str(self.sim.method.name().into())));
        if self.sim.contact_tol_scale != DEFAULT_CONTACT_TOL_SCALE {
            sim.push((
                "contact_tol_scale",
                Value::Float(self.sim.contact_tol_scale),
            ));
        }
        if self.sim.contact_scheme != ContactScheme::default() {
            sim.push((
                "contact_scheme",
                Value::Str(self.sim.contact_scheme.name().into()),
            ));
        }
        sim.push(("contact_distance", Value::Float(self.sim.contact_distance)));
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
        ]);
        if self.sensing.range.is_finite() {
            top.push((
                "sensing",
                map(vec![("range", Value::Float(self.sensing.range))]),
            ));
        }
        if self.actuator.u_max.is_finite() {
            top.push((
                "actuator",
                map(vec![("u_max", Value::Float(self.actuator.u_max))]),
            ));
        }
        top.push(("sim", map(sim)));
        map(top)
    }
}
