//! The tuned analytic gains of every preset.

use crate::scenario::Gains;
use crate::scenario::value::Value;

/// The tuned analytic gains, one entry per `formation/field` preset and a `default` entry
/// (`fvsa_env/models/tuned_gains.json`, written by `examples/sweep_gain.py` from validation
/// fields; embedded at build time, so rebuild after a sweep).
const TUNED_GAINS_JSON: &str = include_str!("../../fvsa_env/models/tuned_gains.json");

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
