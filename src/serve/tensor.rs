//! dm_env_rpc tensors: decoding (shape rules of the protocol, dtypes checked, never a
//! silent conversion) and encoding of the server's outputs.
//!
//! A tensor's `shape` is row-major; an empty shape is a scalar. One dimension may be −1
//! (its size follows from the payload), and a payload of one element is broadcast to the
//! whole shape — the rules of the protocol's reference implementation
//! (`dm_env_rpc.v1.tensor_utils.unpack_tensor`).

use super::proto::tensor::{
    BoolArray, DoubleArray, FloatArray, Int64Array, Payload, StringArray, Uint64Array,
};
use super::proto::tensor_spec::Value as SpecValue;
use super::proto::{DataType, Tensor, TensorSpec};
use crate::scenario::value::Value;

/// A decoding error: the message names the tensor (`what`).
pub type TensorResult<T> = std::result::Result<T, String>;

/// The protocol's data type of a payload (`None`: the tensor has no payload).
pub fn dtype_of(t: &Tensor) -> Option<DataType> {
    Some(match t.payload.as_ref()? {
        Payload::Floats(_) => DataType::Float,
        Payload::Doubles(_) => DataType::Double,
        Payload::Int8s(_) => DataType::Int8,
        Payload::Int32s(_) => DataType::Int32,
        Payload::Int64s(_) => DataType::Int64,
        Payload::Uint8s(_) => DataType::Uint8,
        Payload::Uint32s(_) => DataType::Uint32,
        Payload::Uint64s(_) => DataType::Uint64,
        Payload::Bools(_) => DataType::Bool,
        Payload::Strings(_) => DataType::String,
        Payload::Protos(_) => DataType::Proto,
    })
}

/// The number of elements in the payload.
fn payload_len(p: &Payload) -> usize {
    match p {
        Payload::Floats(a) => a.array.len(),
        Payload::Doubles(a) => a.array.len(),
        Payload::Int8s(a) => a.array.len(),
        Payload::Int32s(a) => a.array.len(),
        Payload::Int64s(a) => a.array.len(),
        Payload::Uint8s(a) => a.array.len(),
        Payload::Uint32s(a) => a.array.len(),
        Payload::Uint64s(a) => a.array.len(),
        Payload::Bools(a) => a.array.len(),
        Payload::Strings(a) => a.array.len(),
        Payload::Protos(a) => a.array.len(),
    }
}

/// Lower-case name of a data type, as numpy spells it.
pub fn dtype_name(d: DataType) -> &'static str {
    match d {
        DataType::InvalidDataType => "invalid",
        DataType::Float => "float32",
        DataType::Double => "float64",
        DataType::Int8 => "int8",
        DataType::Int32 => "int32",
        DataType::Int64 => "int64",
        DataType::Uint8 => "uint8",
        DataType::Uint32 => "uint32",
        DataType::Uint64 => "uint64",
        DataType::Bool => "bool",
        DataType::String => "string",
        DataType::Proto => "proto",
    }
}

/// The shape of `t` with its variable dimension resolved, and whether its single element is
/// broadcast. Checks: at most one −1, no other negative size, and a payload length that
/// matches the shape (or is 1: broadcast).
pub fn resolve_shape(t: &Tensor, what: &str) -> TensorResult<(Vec<usize>, bool)> {
    let len = t.payload.as_ref().map_or(0, payload_len);
    let mut var = None;
    let mut known: usize = 1;
    for (i, &d) in t.shape.iter().enumerate() {
        if d == -1 {
            if var.is_some() {
                return Err(format!(
                    "{what}: shape {:?} has more than one variable (-1) dimension",
                    t.shape
                ));
            }
            var = Some(i);
        } else if d < 0 {
            return Err(format!("{what}: shape {:?} has a negative size", t.shape));
        } else {
            known = known
                .checked_mul(d as usize)
                .ok_or_else(|| format!("{what}: shape {:?} is too large", t.shape))?;
        }
    }
    let mut shape: Vec<usize> = t.shape.iter().map(|&d| d.max(0) as usize).collect();
    if let Some(i) = var {
        if known == 0 || !len.is_multiple_of(known) {
            return Err(format!(
                "{what}: {len} values do not fill shape {:?}",
                t.shape
            ));
        }
        shape[i] = len / known;
        return Ok((shape, false));
    }
    if len == known {
        Ok((shape, false))
    } else if len == 1 {
        Ok((shape, true))
    } else {
        Err(format!(
            "{what}: {len} values do not match shape {:?} ({known} values)",
            t.shape
        ))
    }
}

/// An action tensor as float32 values of exactly `shape`, each finite and within
/// [`lo`, `hi`]: the dtype must be float32 (no conversion), the shape must match (a variable
/// dimension and a broadcast single value are accepted, as the protocol defines them).
pub fn decode_f32(
    t: &Tensor,
    what: &str,
    shape: &[usize],
    lo: f32,
    hi: f32,
) -> TensorResult<Vec<f32>> {
    let Some(Payload::Floats(a)) = t.payload.as_ref() else {
        let got = dtype_of(t).map_or("no payload", dtype_name);
        return Err(format!("{what}: expected float32 values, got {got}"));
    };
    let (got_shape, broadcast) = resolve_shape(t, what)?;
    if got_shape != shape {
        return Err(format!(
            "{what}: expected shape {shape:?}, got {got_shape:?}"
        ));
    }
    let n: usize = shape.iter().product();
    let values = if broadcast {
        vec![a.array[0]; n]
    } else {
        a.array.clone()
    };
    if let Some((i, v)) = values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= lo && **v <= hi))
    {
        let idx = unravel(i, shape);
        return Err(format!(
            "{what}[{idx}]: must be finite and within [{lo}, {hi}], got {v}"
        ));
    }
    Ok(values)
}

/// "i, j" of flat index `k` in `shape`.
fn unravel(mut k: usize, shape: &[usize]) -> String {
    let mut idx = vec![0usize; shape.len()];
    for (d, &s) in shape.iter().enumerate().rev() {
        if s > 0 {
            idx[d] = k % s;
            k /= s;
        }
    }
    idx.iter()
        .map(|i| i.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// A setting as a [`Value`]: a scalar (shape `[]`, or one element) is a bool, integer,
/// number or string; a numeric array is a (nested) list, row-major. A string that holds a
/// JSON object (first non-blank character `{`) is that object: tables such as `field` or
/// `reward_weights` travel as JSON text, which a tensor cannot hold otherwise.
pub fn setting_value(t: &Tensor, key: &str) -> TensorResult<Value> {
    let Some(p) = t.payload.as_ref() else {
        return Err(format!("{key}: the tensor has no payload"));
    };
    let (shape, broadcast) = resolve_shape(t, key)?;
    let n: usize = shape.iter().product();
    let flat: Vec<Value> = match p {
        Payload::Floats(a) => a.array.iter().map(|&x| Value::Float(x as f64)).collect(),
        Payload::Doubles(a) => a.array.iter().map(|&x| Value::Float(x)).collect(),
        Payload::Int8s(a) => a
            .array
            .iter()
            .map(|&x| Value::Int(x as i8 as i64))
            .collect(),
        Payload::Int32s(a) => a.array.iter().map(|&x| Value::Int(x as i64)).collect(),
        Payload::Int64s(a) => a.array.iter().map(|&x| Value::Int(x)).collect(),
        Payload::Uint8s(a) => a.array.iter().map(|&x| Value::Int(x as i64)).collect(),
        Payload::Uint32s(a) => a.array.iter().map(|&x| Value::Int(x as i64)).collect(),
        Payload::Uint64s(a) => a
            .array
            .iter()
            .map(|&x| {
                i64::try_from(x)
                    .map(Value::Int)
                    .map_err(|_| format!("{key}: {x} is too large"))
            })
            .collect::<TensorResult<_>>()?,
        Payload::Bools(a) => a.array.iter().map(|&x| Value::Bool(x)).collect(),
        Payload::Strings(a) => a
            .array
            .iter()
            .map(|s| {
                if s.trim_start().starts_with('{') {
                    Value::from_json_str(s).map_err(|e| format!("{key}: {e}"))
                } else {
                    Ok(Value::Str(s.clone()))
                }
            })
            .collect::<TensorResult<_>>()?,
        Payload::Protos(_) => return Err(format!("{key}: proto tensors are not accepted")),
    };
    if shape.is_empty() || n == 1 && flat.len() == 1 && shape.iter().all(|&d| d == 1) {
        return Ok(flat.into_iter().next().expect("one element"));
    }
    let flat = if broadcast {
        vec![flat[0].clone(); n]
    } else {
        flat
    };
    Ok(nest(&flat, &shape))
}

/// Row-major nesting of `flat` into lists of `shape`.
fn nest(flat: &[Value], shape: &[usize]) -> Value {
    match shape {
        [] => flat[0].clone(),
        [_] => Value::List(flat.to_vec()),
        [d, rest @ ..] => {
            let step: usize = rest.iter().product();
            Value::List(
                (0..*d)
                    .map(|i| nest(&flat[i * step..(i + 1) * step], rest))
                    .collect(),
            )
        }
    }
}

/// The text of a string scalar setting (a scenario file's text).
pub fn setting_text<'a>(t: &'a Tensor, key: &str) -> TensorResult<&'a str> {
    match t.payload.as_ref() {
        Some(Payload::Strings(a)) if a.array.len() == 1 && t.shape.iter().all(|&d| d == 1) => {
            Ok(&a.array[0])
        }
        _ => Err(format!(
            "{key}: expected one string (the scenario as TOML or JSON text)"
        )),
    }
}

/// An unsigned integer scalar setting (a seed: int64 ≥ 0 or uint64).
pub fn setting_u64(t: &Tensor, key: &str) -> TensorResult<u64> {
    let (shape, _) = resolve_shape(t, key)?;
    if shape.iter().product::<usize>() != 1 {
        return Err(format!("{key}: expected one integer, got shape {shape:?}"));
    }
    match t.payload.as_ref() {
        Some(Payload::Uint64s(a)) => Ok(a.array[0]),
        Some(Payload::Uint32s(a)) => Ok(a.array[0] as u64),
        Some(Payload::Uint8s(a)) => Ok(a.array[0] as u64),
        Some(Payload::Int64s(a)) => u64::try_from(a.array[0])
            .map_err(|_| format!("{key}: must be an int in [0, 2**64), got {}", a.array[0])),
        Some(Payload::Int32s(a)) => u64::try_from(a.array[0])
            .map_err(|_| format!("{key}: must be an int in [0, 2**64), got {}", a.array[0])),
        _ => Err(format!(
            "{key}: expected an integer, got {}",
            dtype_of(t).map_or("no payload", dtype_name)
        )),
    }
}

fn shape_i32(shape: &[usize]) -> Vec<i32> {
    shape.iter().map(|&d| d as i32).collect()
}

/// A float32 tensor.
pub fn f32_tensor(v: Vec<f32>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Floats(FloatArray { array: v })),
        shape: shape_i32(shape),
    }
}

/// A float64 tensor.
pub fn f64_tensor(v: Vec<f64>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Doubles(DoubleArray { array: v })),
        shape: shape_i32(shape),
    }
}

/// A bool tensor.
pub fn bool_tensor(v: Vec<bool>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Bools(BoolArray { array: v })),
        shape: shape_i32(shape),
    }
}

/// A uint64 tensor.
pub fn u64_tensor(v: Vec<u64>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Uint64s(Uint64Array { array: v })),
        shape: shape_i32(shape),
    }
}

/// An int64 tensor.
pub fn i64_tensor(v: Vec<i64>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Int64s(Int64Array { array: v })),
        shape: shape_i32(shape),
    }
}

/// A string tensor.
pub fn str_tensor(v: Vec<String>, shape: &[usize]) -> Tensor {
    Tensor {
        payload: Some(Payload::Strings(StringArray { array: v })),
        shape: shape_i32(shape),
    }
}

/// A tensor spec without bounds.
pub fn spec(name: &str, dtype: DataType, shape: &[usize]) -> TensorSpec {
    TensorSpec {
        name: name.into(),
        shape: shape_i32(shape),
        dtype: dtype as i32,
        min: None,
        max: None,
    }
}

/// A spec with scalar bounds: `lo` and `hi` are one-element payloads of its dtype.
fn bounded(
    name: &str,
    dtype: DataType,
    shape: &[usize],
    lo: super::proto::tensor_spec::value::Payload,
    hi: super::proto::tensor_spec::value::Payload,
) -> TensorSpec {
    TensorSpec {
        min: Some(SpecValue { payload: Some(lo) }),
        max: Some(SpecValue { payload: Some(hi) }),
        ..spec(name, dtype, shape)
    }
}

/// A float32 spec with scalar bounds [lo, hi].
pub fn bounded_f32(name: &str, shape: &[usize], lo: f32, hi: f32) -> TensorSpec {
    use super::proto::tensor_spec::value::Payload::Floats;
    let v = |x: f32| Floats(FloatArray { array: vec![x] });
    bounded(name, DataType::Float, shape, v(lo), v(hi))
}

/// A float64 spec with scalar bounds [lo, hi].
pub fn bounded_f64(name: &str, shape: &[usize], lo: f64, hi: f64) -> TensorSpec {
    use super::proto::tensor_spec::value::Payload::Doubles;
    let v = |x: f64| Doubles(DoubleArray { array: vec![x] });
    bounded(name, DataType::Double, shape, v(lo), v(hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floats(v: Vec<f32>, shape: Vec<i32>) -> Tensor {
        Tensor {
            payload: Some(Payload::Floats(FloatArray { array: v })),
            shape,
        }
    }

    #[test]
    fn shapes_follow_the_protocol() {
        // exact, variable dimension, broadcast
        assert_eq!(
            decode_f32(&floats(vec![0.5, -0.5], vec![2]), "a", &[2], -1.0, 1.0).unwrap(),
            vec![0.5, -0.5]
        );
        assert_eq!(
            decode_f32(&floats(vec![0.5, -0.5], vec![-1]), "a", &[2], -1.0, 1.0).unwrap(),
            vec![0.5, -0.5]
        );
        assert_eq!(
            decode_f32(&floats(vec![0.25], vec![3]), "a", &[3], -1.0, 1.0).unwrap(),
            vec![0.25; 3]
        );
        // too many variable dimensions, extra dimension, wrong size
        assert!(decode_f32(&floats(vec![0.0; 4], vec![-1, -1]), "a", &[2, 2], -1.0, 1.0).is_err());
        assert!(decode_f32(&floats(vec![0.0; 2], vec![2, 1]), "a", &[2], -1.0, 1.0).is_err());
        assert!(decode_f32(&floats(vec![0.0; 3], vec![2]), "a", &[2], -1.0, 1.0).is_err());
    }

    #[test]
    fn actions_are_checked_not_clipped() {
        let e =
            decode_f32(&floats(vec![0.0, 1.5], vec![2]), "action", &[2], -1.0, 1.0).unwrap_err();
        assert!(e.contains("action[1]") && e.contains("1.5"), "{e}");
        let e = decode_f32(
            &floats(vec![f32::NAN, 0.0], vec![1, 2]),
            "action",
            &[1, 2],
            -1.0,
            1.0,
        )
        .unwrap_err();
        assert!(e.contains("action[0, 0]"), "{e}");
        let d = Tensor {
            payload: Some(Payload::Doubles(DoubleArray { array: vec![0.0] })),
            shape: vec![],
        };
        let e = decode_f32(&d, "action", &[1], -1.0, 1.0).unwrap_err();
        assert!(e.contains("float32") && e.contains("float64"), "{e}");
    }

    #[test]
    fn settings_become_values() {
        let s = str_tensor(vec!["ring".into()], &[]);
        assert_eq!(
            setting_value(&s, "formation").unwrap(),
            Value::Str("ring".into())
        );
        let j = str_tensor(vec![r#"{"preset": "dense", "n_obstacles": 3}"#.into()], &[]);
        let Value::Map(m) = setting_value(&j, "field").unwrap() else {
            panic!("a JSON object is a table")
        };
        assert_eq!(m.len(), 2);
        let shape = f64_tensor(vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0], &[3, 2]);
        let Value::List(rows) = setting_value(&shape, "formation").unwrap() else {
            panic!("an array is a list")
        };
        assert_eq!(rows.len(), 3);
        assert_eq!(
            rows[1],
            Value::List(vec![Value::Float(1.0), Value::Float(0.0)])
        );
        assert_eq!(setting_u64(&i64_tensor(vec![7], &[]), "seed").unwrap(), 7);
        assert!(setting_u64(&i64_tensor(vec![-1], &[]), "seed").is_err());
        assert!(setting_u64(&f64_tensor(vec![1.0], &[]), "seed").is_err());
    }
}
