//! The one mapping from the core's [`Error`] to Python exceptions. Exhaustive on purpose:
//! a new variant does not compile until it is mapped here.

use crate::error::Error;
use pyo3::PyErr;
use pyo3::exceptions::{
    PyConnectionError, PyMemoryError, PyOSError, PyPermissionError, PyTypeError, PyValueError,
};

/// Convert a core error into the Python exception that names the key and the value.
pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Type { .. } => PyTypeError::new_err(msg),
        Error::Memory { .. } => PyMemoryError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        Error::Connection { .. } => PyConnectionError::new_err(msg),
        Error::Unauthenticated { .. } => PyPermissionError::new_err(msg),
        Error::Value { .. }
        | Error::UnknownKey { .. }
        | Error::MissingKey { .. }
        | Error::Parse { .. } => PyValueError::new_err(msg),
    }
}

/// `?`-friendly extension.
pub trait IntoPy<T> {
    /// Map the error.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, Error> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(to_py)
    }
}
