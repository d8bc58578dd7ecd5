//! `_core.Server`: the dm_env_rpc environment server (`crate::serve`) started from Python.
//! It serves on threads of its own, so Python keeps running (and the GIL is free) while it
//! serves.

use super::errors::{IntoPy, borrow, borrow_mut};
use crate::serve::{ServeConfig, Server};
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
        let me = borrow(slf)?;
        let inner = &me.inner;
        // the bytes go as they are: the server decodes and checks them
        let req = bytes::Bytes::copy_from_slice(request);
        let resp = py
            .detach(|| {
                let mut c = inner.lock().unwrap_or_else(|p| p.into_inner());
                c.send_bytes(req)
            })
            .py()?;
        Ok(pyo3::types::PyBytes::new(py, &resp))
    }

    /// Close the stream (idempotent).
    fn close(slf: &Bound<'_, Self>, py: Python<'_>) -> PyResult<()> {
        let me = borrow(slf)?;
        let inner = &me.inner;
        py.detach(|| inner.lock().unwrap_or_else(|p| p.into_inner()).close());
        Ok(())
    }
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
