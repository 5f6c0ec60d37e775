//! `cofree._native.wire`: the chunk and status wire format of `cofree-wire` as data (constants,
//! payload layouts, code tables), from which `cofree.vla` builds its `ctypes` structures.

use cofree_wire::layout::{self, Layout};
use cofree_wire::{GATE_STATES, REASONS, Rejection, gate_state_name, reason_name};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The wire constants by name (`CHUNK_MAGIC`, `STATUS_VERSION`, `FLAG_HOLD`, ...).
#[pyfunction]
fn constants(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let ints: [(&str, u64); 27] = [
        ("CHUNK_MAGIC", u64::from(cofree_wire::CHUNK_MAGIC)),
        ("STATUS_MAGIC", u64::from(cofree_wire::STATUS_MAGIC)),
        ("PROTOCOL_VERSION", u64::from(cofree_wire::PROTOCOL_VERSION)),
        ("STATUS_VERSION", u64::from(cofree_wire::STATUS_VERSION)),
        ("REJECTION_SLOTS", cofree_wire::REJECTION_SLOTS as u64),
        ("MAX_BEAMS", cofree_wire::MAX_BEAMS as u64),
        ("MAX_HORIZON", cofree_wire::MAX_HORIZON as u64),
        ("ACTION_WIDTH", cofree_wire::ACTION_WIDTH as u64),
        ("MAX_Z_DIM", cofree_wire::MAX_Z_DIM as u64),
        ("STATUS_DOF", cofree_wire::STATUS_DOF as u64),
        ("NO_SEQ", cofree_wire::NO_SEQ),
        ("MODE_CARTESIAN", u64::from(cofree_wire::MODE_CARTESIAN)),
        ("MODE_JOINT", u64::from(cofree_wire::MODE_JOINT)),
        ("FLAG_HOLD", u64::from(cofree_wire::FLAG_HOLD)),
        ("FLAG_FAULT", u64::from(cofree_wire::FLAG_FAULT)),
        ("FLAG_SHADOW", u64::from(cofree_wire::FLAG_SHADOW)),
        (
            "FLAG_FEEDBACK_LOST",
            u64::from(cofree_wire::FLAG_FEEDBACK_LOST),
        ),
        (
            "FLAG_LOG_DEGRADED",
            u64::from(cofree_wire::FLAG_LOG_DEGRADED),
        ),
        ("DEFAULT_MAX_SEQ_JUMP", cofree_wire::DEFAULT_MAX_SEQ_JUMP),
        ("OBJECTS_MAGIC", u64::from(cofree_wire::OBJECTS_MAGIC)),
        ("OBJECTS_VERSION", u64::from(cofree_wire::OBJECTS_VERSION)),
        ("OBJECT_NONE", u64::from(cofree_wire::OBJECT_NONE)),
        ("OBJECT_BOX", u64::from(cofree_wire::OBJECT_BOX)),
        ("OBJECT_SPHERE", u64::from(cofree_wire::OBJECT_SPHERE)),
        ("OBJECT_CYLINDER", u64::from(cofree_wire::OBJECT_CYLINDER)),
        ("OBJECT_CAPSULE", u64::from(cofree_wire::OBJECT_CAPSULE)),
        (
            "OBJECTS_FLAG_JOINED",
            u64::from(cofree_wire::OBJECTS_FLAG_JOINED),
        ),
    ];
    for (k, v) in ints {
        d.set_item(k, v)?;
    }
    d.set_item(
        "MAX_OBJECT_EXTENT_M",
        f64::from(cofree_wire::MAX_OBJECT_EXTENT_M),
    )?;
    d.set_item(
        "MAX_FUTURE_TOLERANCE_S",
        cofree_wire::MAX_FUTURE_TOLERANCE_S,
    )?;
    d.set_item(
        "DEFAULT_FUTURE_TOLERANCE_S",
        cofree_wire::DEFAULT_FUTURE_TOLERANCE_S,
    )?;
    Ok(d)
}

/// The layout of `"chunk"`, `"status"` or `"objects"`: `{type_name, size, align, fields: [{name, scalar,
/// dims, offset}]}`, fields in memory order, `scalar` one of u32, u64, f32, f64.
#[pyfunction]
fn payload_layout<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let l: &Layout = match name {
        "chunk" => &layout::CHUNK,
        "status" => &layout::STATUS,
        "objects" => &layout::OBJECTS,
        _ => {
            return Err(PyValueError::new_err(format!(
                "no payload {name:?} (chunk, status or objects)"
            )));
        }
    };
    let d = PyDict::new(py);
    d.set_item("type_name", l.type_name)?;
    d.set_item("size", l.size)?;
    d.set_item("align", l.align)?;
    let fields = PyList::empty(py);
    for f in l.fields {
        let fd = PyDict::new(py);
        fd.set_item("name", f.name)?;
        fd.set_item("scalar", f.scalar.name())?;
        fd.set_item("dims", f.dims.to_vec())?;
        fd.set_item("offset", f.offset)?;
        fields.append(fd)?;
    }
    d.set_item("fields", fields)?;
    Ok(d)
}

/// Gate state names by status code.
#[pyfunction]
fn gate_states() -> Vec<String> {
    GATE_STATES.iter().map(|s| gate_state_name(*s)).collect()
}

/// Decision reason names by status code.
#[pyfunction]
fn reasons() -> Vec<String> {
    REASONS.iter().map(|r| reason_name(*r)).collect()
}

/// Chunk rejection codes; a rejection's number is 1 + its index.
#[pyfunction]
fn rejections() -> Vec<&'static str> {
    Rejection::CODES.to_vec()
}

/// The statistics of each latency array of the status, in order.
#[pyfunction]
fn latency_stats() -> Vec<&'static str> {
    cofree_wire::LATENCY_STATS.to_vec()
}

/// Registers the `wire` submodule.
pub fn register(parent: &Bound<'_, PyModule>) -> PyResult<()> {
    let m = PyModule::new(parent.py(), "wire")?;
    m.add_function(wrap_pyfunction!(constants, &m)?)?;
    m.add_function(wrap_pyfunction!(payload_layout, &m)?)?;
    m.add_function(wrap_pyfunction!(gate_states, &m)?)?;
    m.add_function(wrap_pyfunction!(reasons, &m)?)?;
    m.add_function(wrap_pyfunction!(rejections, &m)?)?;
    m.add_function(wrap_pyfunction!(latency_stats, &m)?)?;
    parent.add_submodule(&m)?;
    Ok(())
}
