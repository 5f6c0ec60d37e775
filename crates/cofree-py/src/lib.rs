//! Python bindings of the CoFree geometry core (`cofree._native`).
//!
//! Every batch call converts its inputs to float64 arrays, validates them (shape, NaN/inf),
//! releases the GIL and runs on rayon's thread pool (all cores), one workspace per thread.

mod convert;
mod pipeline;
mod piper;
mod risk_model;
mod robot;
mod wire;

use pyo3::prelude::*;

use pipeline::PyPipeline;
use risk_model::PyRiskModel;
use robot::PyRobot;

/// The shipped URDF and SRDF as text (for tools that load the model themselves).
#[pyfunction]
fn shipped_model_texts() -> (String, String) {
    (
        cofree_core::robot::PIPER_DUAL_URDF.to_owned(),
        cofree_core::robot::PIPER_DUAL_SRDF.to_owned(),
    )
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRobot>()?;
    m.add_class::<PyPipeline>()?;
    m.add_class::<PyRiskModel>()?;
    piper::register(m)?;
    wire::register(m)?;
    m.add_function(wrap_pyfunction!(shipped_model_texts, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline::candidate_actions, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // the allowed-contact model's closing threshold (docs/contact.md)
    m.add("CLOSING_M", cofree_core::clearance::CLOSING_M)?;
    Ok(())
}
