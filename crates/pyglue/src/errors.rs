//! `warp_core::Error` → Python exceptions, and a guard so a Rust panic never crosses into Python.

use pyo3::PyErr;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use warp_core::Error;

pub fn to_py(e: Error) -> PyErr {
    match e {
        Error::InvalidArgument { .. } | Error::Parse { .. } => PyValueError::new_err(e.to_string()),
        Error::Io { .. } => PyOSError::new_err(e.to_string()),
    }
}

/// Run `f`, turning a panic into a `RuntimeError` instead of aborting the interpreter.
pub fn guard<T>(what: &str, f: impl FnOnce() -> warp_core::Result<T>) -> pyo3::PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r.map_err(to_py),
        Err(p) => {
            let msg = warp_core::error::panic_message(p.as_ref());
            Err(PyRuntimeError::new_err(format!("internal error in {what}: {msg}")))
        }
    }
}
