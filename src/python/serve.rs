//! `_core.Server`: the dm_env_rpc environment server (`crate::serve`) started from Python.
//! It serves on threads of its own, so Python keeps running (and the GIL is free) while it
//! serves.

use super::errors::{IntoPy, borrow, borrow_mut};
use crate::serve::{ServeConfig, Server};
use pyo3::IntoPyObjectExt;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::time::Duration;

/// A running environment server. `stop()` closes every stream with UNAVAILABLE after the
/// request it is serving, and waits for the connections to end.
#[pyclass(name = "Server", module = "fvsa_env._core")]
pub struct PyServer {
    inner: Option<Server>,
    address: String,
}

#[pymethods]
impl PyServer {
    #[new]
    #[pyo3(signature = (host="127.0.0.1", port=50051, max_worlds=64, threads=0, max_envs=65536,
        max_message_mb=256, idle_timeout=600.0, token=None, tls_cert=None, tls_key=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        host: &str,
        port: u16,
        max_worlds: usize,
        threads: usize,
        max_envs: usize,
        max_message_mb: usize,
        idle_timeout: f64,
        token: Option<String>,
        tls_cert: Option<Vec<u8>>,
        tls_key: Option<Vec<u8>>,
    ) -> PyResult<Self> {
        if !(idle_timeout.is_finite() && idle_timeout > 0.0 && idle_timeout < 1e9) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "idle_timeout: must be a number of seconds in (0, 1e9), got {idle_timeout}"
            )));
        }
        let tls = match (tls_cert, tls_key) {
            (Some(c), Some(k)) => Some((c, k)),
            (None, None) => None,
            _ => {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "tls_cert, tls_key: give both (PEM certificate chain and private key) or neither",
                ));
            }
        };
        let cfg = ServeConfig {
            host: host.into(),
            port,
            max_worlds,
            threads,
            max_envs,
            max_message_bytes: max_message_mb.saturating_mul(1 << 20),
            idle_timeout: Duration::from_secs_f64(idle_timeout),
            token,
            tls,
        };
        let server = py.detach(|| Server::start(cfg)).py()?;
        let a = server.address();
        let address = if a.is_ipv6() {
            format!("[{}]:{}", a.ip(), a.port())
        } else {
            a.to_string()
        };
        Ok(PyServer {
            inner: Some(server),
            address,
        })
    }

    /// "host:port" the server is bound to (the port chosen, when 0 was asked for).
    #[getter]
    fn address(slf: &Bound<'_, Self>) -> PyResult<String> {
        let me = borrow(slf)?;
        Ok(me.address.clone())
    }

    /// The bound port.
    #[getter]
    fn port(slf: &Bound<'_, Self>) -> PyResult<u16> {
        let me = borrow(slf)?;
        Ok(me.inner.as_ref().map_or(0, |s| s.address().port()))
    }

    /// Worlds alive now (0 once stopped).
    fn worlds(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.inner.as_ref().map_or(0, Server::worlds))
    }

    /// Whether it is still serving.
    #[getter]
    fn running(slf: &Bound<'_, Self>) -> PyResult<bool> {
        let me = borrow(slf)?;
        Ok(me.inner.as_ref().is_some_and(Server::is_running))
    }

    /// Stop serving (idempotent).
    fn stop(slf: &Bound<'_, Self>, py: Python<'_>) -> PyResult<()> {
        let mut me = borrow_mut(slf)?;
        match me.inner.take() {
            None => Ok(()),
            Some(mut s) => py
                .detach(move || s.stop())
                .map_err(|e| PyRuntimeError::new_err(e.to_string())),
        }
    }
}

/// A dm_env_rpc stream to a server, in Rust: `send(request_bytes) -> response_bytes`
/// (serialized `EnvironmentRequest` / `EnvironmentResponse`), the GIL released while the
/// request travels. The Python clients' fast transport.
#[pyclass(name = "Client", module = "fvsa_env._core")]
pub struct PyClient {
    inner: std::sync::Mutex<crate::serve::Client>,
}

#[pymethods]
impl PyClient {
    #[new]
    #[pyo3(signature = (address, token=None, tls=false, tls_roots=None, timeout=10.0))]
    fn new(
        py: Python<'_>,
        address: String,
        token: Option<String>,
        tls: bool,
        tls_roots: Option<Vec<u8>>,
        timeout: f64,
    ) -> PyResult<Self> {
        if !(timeout.is_finite() && timeout > 0.0 && timeout < 1e9) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "timeout: must be a number of seconds in (0, 1e9), got {timeout}"
            )));
        }
        let cfg = crate::serve::ClientConfig {
            address,
            token,
            tls: (tls || tls_roots.is_some()).then_some(tls_roots),
            timeout: Duration::from_secs_f64(timeout),
        };
        let c = py.detach(|| crate::serve::Client::connect(&cfg)).py()?;
        Ok(PyClient {
            inner: std::sync::Mutex::new(c),
        })
    }

    /// Send one serialized request; returns the serialized response.
    fn send<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        request: &[u8],
    ) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        // the bytes go as they are: the server decodes and checks them
        let resp = roundtrip(slf, py, bytes::Bytes::copy_from_slice(request))?;
        Ok(pyo3::types::PyBytes::new(py, &resp))
    }

    /// One `StepRequest` of a single environment, assembled, sent and read here: the
    /// float32 `action` (uid 1; checked finite, naming the index, then clipped to
    /// [-1, 1] as the local env clips it) and the observations `uids`. Returns `(state,
    /// values)` with one value per uid, in order: a numpy array for a tensor with a shape,
    /// the Python scalar for a scalar tensor. Any other response (a refusal, a payload of
    /// another kind, a broadcast tensor) is returned as its serialized bytes for the
    /// caller's general path.
    fn step_values<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        action: numpy::PyReadonlyArray1<'py, f32>,
        uids: Vec<u64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        use crate::serve::proto::{
            EnvironmentRequest, EnvironmentResponse, StepRequest, Tensor, environment_request,
            environment_response, tensor::FloatArray, tensor::Payload,
        };
        use prost::Message;
        let a = action.as_slice()?;
        let mut data = Vec::with_capacity(a.len());
        for (i, &v) in a.iter().enumerate() {
            if !v.is_finite() {
                // the local engine's message for the same action
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "action[{i}]: must be finite, got {v}"
                )));
            }
            data.push(v.clamp(-1.0, 1.0));
        }
        let tensor = Tensor {
            shape: vec![a.len() as i32],
            payload: Some(Payload::Floats(FloatArray { array: data })),
        };
        let req = EnvironmentRequest {
            payload: Some(environment_request::Payload::Step(StepRequest {
                actions: std::iter::once((1, tensor)).collect(),
                requested_observations: uids.clone(),
            })),
        };
        let raw = roundtrip(slf, py, bytes::Bytes::from(req.encode_to_vec()))?;
        let general = |py: Python<'py>| Ok(pyo3::types::PyBytes::new(py, &raw).into_any());
        let Ok(EnvironmentResponse {
            payload: Some(environment_response::Payload::Step(step)),
        }) = EnvironmentResponse::decode(raw.clone())
        else {
            return general(py);
        };
        let mut values = Vec::with_capacity(uids.len());
        for u in &uids {
            let Some(t) = step.observations.get(u) else {
                return general(py);
            };
            let Some(v) = step_value(py, t)? else {
                return general(py);
            };
            values.push(v);
        }
        (step.state, values).into_bound_py_any(py)
    }

    /// Close the stream (idempotent).
    fn close(slf: &Bound<'_, Self>, py: Python<'_>) -> PyResult<()> {
        let me = borrow(slf)?;
        let inner = &me.inner;
        py.detach(|| inner.lock().unwrap_or_else(|p| p.into_inner()).close());
        Ok(())
    }
}

/// Send one serialized request on `slf`'s stream and wait for the serialized response, the
/// GIL released while it travels.
fn roundtrip(
    slf: &Bound<'_, PyClient>,
    py: Python<'_>,
    request: bytes::Bytes,
) -> PyResult<bytes::Bytes> {
    let me = borrow(slf)?;
    let inner = &me.inner;
    py.detach(|| {
        let mut c = inner.lock().unwrap_or_else(|p| p.into_inner());
        c.send_bytes(request)
    })
    .py()
}

/// A response tensor as [`PyClient::step_values`] gives it (`None`: a tensor the caller's
/// general path reads, such as a broadcast payload).
fn step_value<'py>(
    py: Python<'py>,
    t: &crate::serve::proto::Tensor,
) -> PyResult<Option<Bound<'py, PyAny>>> {
    use crate::serve::proto::tensor::Payload;
    use numpy::{IntoPyArray, PyArrayMethods};
    let shape: Option<Vec<usize>> = t.shape.iter().map(|&d| usize::try_from(d).ok()).collect();
    let Some(shape) = shape else {
        return Ok(None);
    };
    let size: usize = shape.iter().product();
    macro_rules! value {
        ($arr:expr) => {{
            let a = &$arr.array;
            if shape.is_empty() {
                if a.len() != 1 {
                    return Ok(None);
                }
                a[0].into_bound_py_any(py)?
            } else {
                if a.len() != size {
                    return Ok(None);
                }
                a.clone().into_pyarray(py).reshape(shape)?.into_any()
            }
        }};
    }
    Ok(Some(match t.payload.as_ref() {
        Some(Payload::Floats(x)) => value!(x),
        Some(Payload::Doubles(x)) => value!(x),
        Some(Payload::Bools(x)) => value!(x),
        Some(Payload::Int64s(x)) => value!(x),
        Some(Payload::Uint64s(x)) => value!(x),
        _ => return Ok(None),
    }))
}

/// Add the server class to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyServer>()?;
    m.add_class::<PyClient>()?;
    m.add(
        "SERVE_OBSERVATIONS",
        crate::serve::world::OBSERVATIONS.to_vec(),
    )?;
    m.add(
        "SERVE_WORLD_SETTINGS",
        crate::serve::world::WORLD_SETTINGS.to_vec(),
    )?;
    Ok(())
}
