//! `cofree._native.piper`: the PiPER CAN frame codec (`cofree_piper::
//! protocol`), byte for byte, for decoding candump logs and building frames in tests.

use cofree_piper::protocol::{
    self as proto, CanFrame, ControlMode, GripperCode, InstallPose, MitMode, MoveMode, QuickStop,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

type Frames<'py> = Vec<(u16, Bound<'py, PyBytes>)>;

fn frames<'py>(py: Python<'py>, fs: &[CanFrame]) -> Frames<'py> {
    fs.iter()
        .map(|f| (f.id, PyBytes::new(py, &f.data[..usize::from(f.len)])))
        .collect()
}

fn err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn code<T>(what: &str, v: u8, f: impl Fn(u8) -> Option<T>) -> PyResult<T> {
    f(v).ok_or_else(|| PyValueError::new_err(format!("{what}: undefined value {v:#04x}")))
}

/// 0x155-0x157 joint targets (MOVE J) from six angles in rad -> [(can_id, bytes)] x 3.
#[pyfunction]
fn encode_joint_targets<'py>(py: Python<'py>, q_rad: [f64; 6]) -> PyResult<Frames<'py>> {
    Ok(frames(py, &proto::joint_targets(q_rad).map_err(err)?))
}

/// 0x159 gripper: total jaw opening (m), torque limit (N m, 0-5), enable (else disable).
#[pyfunction]
#[pyo3(signature = (opening_m, effort_nm, enable=true))]
fn encode_gripper<'py>(
    py: Python<'py>,
    opening_m: f64,
    effort_nm: f64,
    enable: bool,
) -> PyResult<Frames<'py>> {
    let status = if enable {
        GripperCode::Enable
    } else {
        GripperCode::Disable
    };
    Ok(frames(
        py,
        &[proto::gripper(opening_m, effort_nm, status, false).map_err(err)?],
    ))
}

/// 0x151 motion control 2 (mode selection): byte codes as in the SDK's `MotionCtrl_2`
/// (ctrl_mode 0x01 = CAN command, move_mode 0x01 = MOVE J, speed 0-100 %, mit 0x00 / 0xAD,
/// install 0x00-0x03).
#[pyfunction]
#[pyo3(signature = (ctrl_mode, move_mode, speed_pct, mit=0, install=0))]
fn encode_motion_ctrl2<'py>(
    py: Python<'py>,
    ctrl_mode: u8,
    move_mode: u8,
    speed_pct: u8,
    mit: u8,
    install: u8,
) -> PyResult<Frames<'py>> {
    let f = proto::motion_ctrl2(
        code("ctrl_mode", ctrl_mode, ControlMode::from_code)?,
        code("move_mode", move_mode, MoveMode::from_code)?,
        speed_pct,
        code("mit", mit, MitMode::from_code)?,
        code("install", install, InstallPose::from_code)?,
    )
    .map_err(err)?;
    Ok(frames(py, &[f]))
}

/// 0x471 motor enable / disable: motor 1-6, 7 = all joints, 0xFF = all incl. the gripper.
/// Disabling drops the arm under gravity: for an operator, never an automatic reaction.
#[pyfunction]
fn encode_enable<'py>(py: Python<'py>, motor: u8, enable: bool) -> PyResult<Frames<'py>> {
    Ok(frames(py, &[proto::enable(motor, enable).map_err(err)?]))
}

/// 0x150 quick stop: 0x01 stop (the arm sinks slowly), 0x02 resume (clears errors, drops
/// motor power at once).
#[pyfunction]
fn encode_emergency_stop<'py>(py: Python<'py>, code_: u8) -> PyResult<Frames<'py>> {
    Ok(frames(
        py,
        &[proto::emergency_stop(code(
            "code",
            code_,
            QuickStop::from_code,
        )?)],
    ))
}

/// Decodes one arm -> host frame into a dict (`type` plus the fields, SI units).
#[pyfunction]
fn decode<'py>(py: Python<'py>, can_id: u32, data: &[u8]) -> PyResult<Bound<'py, PyAny>> {
    let frame = CanFrame::new(can_id, data).map_err(err)?;
    let fb = proto::decode(&frame).map_err(err)?;
    let text = serde_json::to_string(&fb).map_err(err)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// Registers the `piper` submodule.
pub fn register(parent: &Bound<'_, PyModule>) -> PyResult<()> {
    let m = PyModule::new(parent.py(), "piper")?;
    m.add_function(wrap_pyfunction!(encode_joint_targets, &m)?)?;
    m.add_function(wrap_pyfunction!(encode_gripper, &m)?)?;
    m.add_function(wrap_pyfunction!(encode_motion_ctrl2, &m)?)?;
    m.add_function(wrap_pyfunction!(encode_enable, &m)?)?;
    m.add_function(wrap_pyfunction!(encode_emergency_stop, &m)?)?;
    m.add_function(wrap_pyfunction!(decode, &m)?)?;
    parent.add_submodule(&m)?;
    Ok(())
}
