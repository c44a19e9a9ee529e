//! Python bindings of dynslam-core: type conversion, GIL release around work, and error mapping.
//! No algorithm lives here.

use pyo3::prelude::*;

mod avoid;
mod convert;
mod detect;
mod geometry;
mod grid;
mod nav;
mod sim;
mod slam;

pyo3::create_exception!(
    dynslam._core,
    DynslamError,
    pyo3::exceptions::PyValueError,
    "An input that dynslam cannot use; the message names the input and the place."
);

/// Maps a core error to the Python exception raised for it.
pub(crate) fn to_py_err(err: dynslam_core::CoreError) -> PyErr {
    DynslamError::new_err(err.to_string())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DynslamError", m.py().get_type::<DynslamError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    avoid::register(m)?;
    detect::register(m)?;
    geometry::register(m)?;
    grid::register(m)?;
    nav::register(m)?;
    sim::register(m)?;
    slam::register(m)?;
    let testing = PyModule::new(m.py(), "testing")?;
    nav::register_testing(&testing)?;
    m.add_submodule(&testing)?;
    // An extension's submodule is an attribute only; registering it lets
    // `import dynslam._core.testing` (and stubtest) find it.
    m.py().import("sys")?.getattr("modules")?.set_item("dynslam._core.testing", &testing)?;
    Ok(())
}
