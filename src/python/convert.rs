//! Python objects ↔ the core's dynamic [`Value`].

use crate::error::Error;
use crate::scenario::limits;
use crate::scenario::value::Value;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// A container being converted: its pending children and the values done so far.
enum Frame<'py> {
    List {
        items: Vec<Bound<'py, PyAny>>,
        next: usize,
        out: Vec<Value>,
        path: String,
    },
    Map {
        items: Vec<(String, Bound<'py, PyAny>)>,
        next: usize,
        out: Vec<(String, Value)>,
        path: String,
    },
}

enum Node<'py> {
    Leaf(Value),
    Container(Frame<'py>),
}

fn child_path(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn node<'py>(obj: &Bound<'py, PyAny>, path: &str) -> Result<Node<'py>, Error> {
    if obj.is_none() {
        return Ok(Node::Leaf(Value::Null));
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Node::Leaf(Value::Bool(b.is_true())));
    }
    if obj.cast::<PyInt>().is_ok() {
        return match obj.extract::<i64>() {
            Ok(i) => Ok(Node::Leaf(Value::Int(i))),
            Err(_) => Err(Error::value(
                if path.is_empty() { "scenario" } else { path },
                format!("integer {obj} is out of range (64-bit signed)"),
            )),
        };
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(Node::Leaf(Value::Float(f.value())));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Node::Leaf(Value::Str(s.to_string())));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut items = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = match k.cast::<PyString>() {
                Ok(s) => s.to_string(),
                Err(_) => {
                    return Err(Error::ty(
                        if path.is_empty() { "scenario" } else { path },
                        "a table with string keys",
                        format!("key {k}"),
                    ));
                }
            };
            items.push((key, v));
        }
        return Ok(Node::Container(Frame::Map {
            out: Vec::with_capacity(items.len()),
            items,
            next: 0,
            path: path.to_string(),
        }));
    }
    let seq: Option<Vec<Bound<'py, PyAny>>> = if let Ok(l) = obj.cast::<PyList>() {
        Some(l.iter().collect())
    } else if let Ok(t) = obj.cast::<PyTuple>() {
        Some(t.iter().collect())
    } else {
        None
    };
    if let Some(items) = seq {
        return Ok(Node::Container(Frame::List {
            out: Vec::with_capacity(items.len()),
            items,
            next: 0,
            path: path.to_string(),
        }));
    }
    let tn = obj
        .get_type()
        .name()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into());
    Err(Error::ty(
        if path.is_empty() { "scenario" } else { path },
        "a number, string, list or table",
        format!("an object of type {tn}"),
    ))
}

/// Convert a Python object (dict/list/tuple/str/int/float/bool/None) to a [`Value`];
/// `path` names the key for error messages. Iterative, with at most
/// [`limits::MAX_DEPTH`] levels of nesting: a deep or self-referencing container is a
/// `ValueError` naming the place, never a stack overflow.
pub fn to_value(obj: &Bound<'_, PyAny>, path: &str) -> Result<Value, Error> {
    let mut stack = match node(obj, path)? {
        Node::Leaf(v) => return Ok(v),
        Node::Container(f) => vec![f],
    };
    loop {
        let top = stack
            .last_mut()
            .expect("the stack holds the root until it is done");
        let (child, child_path) = match top {
            Frame::List {
                items, next, path, ..
            } if *next < items.len() => {
                *next += 1;
                (items[*next - 1].clone(), format!("{path}[{}]", *next - 1))
            }
            Frame::Map {
                items, next, path, ..
            } if *next < items.len() => {
                *next += 1;
                let (k, v) = &items[*next - 1];
                (v.clone(), child_path(path, k))
            }
            _ => {
                // every child done: close this container and hand it to its parent
                let done = match stack.pop().expect("non-empty") {
                    Frame::List { out, .. } => Value::List(out),
                    Frame::Map { out, items, .. } => {
                        debug_assert_eq!(out.len(), items.len());
                        Value::Map(out)
                    }
                };
                match stack.last_mut() {
                    None => return Ok(done),
                    Some(parent) => push(parent, done),
                }
                continue;
            }
        };
        match node(&child, &child_path)? {
            Node::Leaf(v) => push(stack.last_mut().expect("non-empty"), v),
            Node::Container(f) => {
                if stack.len() >= limits::MAX_DEPTH {
                    let chars: Vec<char> = child_path.chars().collect();
                    let shown = if chars.len() > 100 {
                        let head: String = chars[..48].iter().collect();
                        let tail: String = chars[chars.len() - 48..].iter().collect();
                        format!("{head}...{tail}")
                    } else {
                        child_path
                    };
                    return Err(Error::value(
                        shown,
                        format!(
                            "nested deeper than {} levels (or a container that holds itself)",
                            limits::MAX_DEPTH
                        ),
                    ));
                }
                stack.push(f);
            }
        }
    }
}

fn push(parent: &mut Frame<'_>, v: Value) {
    match parent {
        Frame::List { out, .. } => out.push(v),
        Frame::Map {
            out, items, next, ..
        } => out.push((items[*next - 1].0.clone(), v)),
    }
}

/// An integer argument `name` in [lo, hi]: a `ValueError` naming it when out of range (also
/// beyond 64 bits), a `TypeError` when not an int (a bool is not an int here).
pub fn int_arg(obj: &Bound<'_, PyAny>, name: &str, lo: i128, hi: i128) -> PyResult<i128> {
    use pyo3::exceptions::{PyTypeError, PyValueError};
    let is_int = obj.cast::<PyInt>().is_ok() && obj.cast::<PyBool>().is_err();
    let value = if is_int {
        obj.extract::<i64>()
            .map(i128::from)
            .or_else(|_| obj.extract::<u64>().map(i128::from))
            .ok()
    } else {
        // numpy integers and other objects with __index__
        match obj.call_method0("__index__") {
            Ok(i) if obj.cast::<PyBool>().is_err() && obj.cast::<PyFloat>().is_err() => i
                .extract::<i64>()
                .map(i128::from)
                .or_else(|_| i.extract::<u64>().map(i128::from))
                .ok(),
            _ => {
                let tn = obj
                    .get_type()
                    .name()
                    .map(|s| s.to_string())
                    .unwrap_or_else(|_| "?".into());
                return Err(PyTypeError::new_err(format!(
                    "{name}: expected an int, got {tn}"
                )));
            }
        }
    };
    match value {
        Some(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(PyValueError::new_err(format!(
            "{name}: must be an int in [{lo}, {hi}], got {obj}"
        ))),
    }
}

/// Convert a [`Value`] to plain Python objects (dict, list, float, int, str, bool, None).
pub fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Int(i) => i.into_pyobject(py)?.into_any(),
        Value::Float(f) => PyFloat::new(py, *f).into_any(),
        Value::Str(s) => PyString::new(py, s).into_any(),
        Value::List(l) => {
            let items = l
                .iter()
                .map(|x| to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Map(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}
