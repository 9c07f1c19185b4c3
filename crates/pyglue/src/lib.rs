//! Thin PyO3 bindings of `warp-core`: each function converts numpy arrays to slices, releases the GIL
//! (`py.detach`) around the core call, and maps `warp_core::Error` to a Python exception. No logic lives here.

use pyo3::prelude::*;

mod engine;
mod errors;
mod kernels;

#[pymodule(gil_used = false)]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    kernels::register(m)?;
    engine::register(m)?;
    Ok(())
}
