//! The one mapping from the core's [`Error`] to Python exceptions. Exhaustive on purpose:
//! a new variant does not compile until it is mapped here.

use crate::error::Error;
use pyo3::exceptions::{
    PyConnectionError, PyKeyboardInterrupt, PyMemoryError, PyOSError, PyPermissionError,
    PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::{PyClass, PyErr};

/// Convert a core error into the Python exception that names the key and the value.
pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Type { .. } => PyTypeError::new_err(msg),
        Error::Memory { .. } => PyMemoryError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        Error::Connection { .. } => PyConnectionError::new_err(msg),
        Error::Unauthenticated { .. } => PyPermissionError::new_err(msg),
        Error::Interrupted => PENDING
            .with(|p| p.take())
            .unwrap_or_else(|| PyKeyboardInterrupt::new_err(())),
        Error::Value { .. }
        | Error::UnknownKey { .. }
        | Error::MissingKey { .. }
        | Error::Parse { .. } => PyValueError::new_err(msg),
    }
}

thread_local! {
    /// The exception the interpreter's signal handler raised during this thread's last
    /// interrupted call (KeyboardInterrupt for Ctrl-C), raised in place of
    /// [`Error::Interrupted`].
    static PENDING: std::cell::RefCell<Option<PyErr>> = const { std::cell::RefCell::new(None) };
}

/// The interrupt hook (`crate::interrupt`): run the interpreter's signal handlers (on the
/// main thread; elsewhere this does nothing) and stop the call if one raised.
pub fn check_signals() -> bool {
    Python::attach(|py| match py.check_signals() {
        Ok(()) => false,
        Err(e) => {
            PENDING.with(|p| *p.borrow_mut() = Some(e));
            true
        }
    })
}

/// `py.detach(f)` as a call that Ctrl-C interrupts (see `crate::interrupt`): `f` runs
/// without the GIL, and its long loops return [`Error::Interrupted`] within 0.1 s of SIGINT.
pub fn detach<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> T {
    py.detach(|| crate::interrupt::owned(f))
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

/// Borrow a Python object of one of the engine's classes for a call. Another thread's call
/// may hold it (a step or reset releases the GIL while it runs): that is a `RuntimeError`
/// naming the class, never a panic. Every method of the classes borrows through here or
/// [`borrow_mut`].
pub fn borrow<'py, T: PyClass>(slf: &Bound<'py, T>) -> PyResult<PyRef<'py, T>> {
    slf.try_borrow().map_err(|_| busy::<T>())
}

/// [`borrow`] for a call that changes the object.
pub fn borrow_mut<'py, T: PyClass<Frozen = pyo3::pyclass::boolean_struct::False>>(
    slf: &Bound<'py, T>,
) -> PyResult<PyRefMut<'py, T>> {
    slf.try_borrow_mut().map_err(|_| busy::<T>())
}

fn busy<T: PyClass>() -> PyErr {
    PyRuntimeError::new_err(format!(
        "{}: in use by another thread (a call on this object is running); call it from one \
         thread at a time",
        T::NAME
    ))
}
