//! Checks the codec against `tests/data/piper_vectors.json`, the byte vectors shared with the
//! Python side: every encode entry byte-exactly (or its expected error kind), every decode
//! entry field by field.
// Test-only module (declared `#[cfg(test)] mod vectors;`).
#![cfg(test)]

use std::path::PathBuf;

use serde::Deserialize;
use serde_json::Value;

use super::*;

/// One call of the encoder API, as written in the vector file (`"fn"` names the function).
#[derive(Debug, Deserialize)]
#[serde(tag = "fn", rename_all = "snake_case")]
enum Call {
    Enable {
        motor: u8,
        enable: bool,
    },
    MotionCtrl2 {
        ctrl_mode: ControlMode,
        move_mode: MoveMode,
        speed_pct: u8,
        mit: MitMode,
        install: InstallPose,
    },
    JointTargets {
        q_rad: [f64; 6],
    },
    JointTargetCounts {
        counts: [i32; 6],
    },
    Gripper {
        opening_m: f64,
        effort_nm: f64,
        status: GripperCode,
        set_zero: bool,
    },
    EndPoseTarget {
        xyz_m: [f64; 3],
        rpy_rad: [f64; 3],
    },
    MoveCPoint {
        point: MoveCPoint,
    },
    EmergencyStop {
        code: QuickStop,
    },
    JointMit {
        joint: u8,
        pos_rad: f64,
        vel_rad_s: f64,
        kp: f64,
        kd: f64,
        torque_nm: f64,
    },
    JointConfig {
        motor: u8,
        set_zero: bool,
        max_accel_rad_s2: Option<f64>,
        clear_error: bool,
    },
    SetMotorLimits {
        motor: u8,
        max_angle_rad: Option<f64>,
        min_angle_rad: Option<f64>,
        max_speed_rad_s: Option<f64>,
    },
    CollisionLevels {
        levels: [u8; 6],
    },
    ParamConfig {
        query: Option<ParamQuery>,
        reset: Option<ParamReset>,
        feedback_48x: Option<Feedback48x>,
        payload: Option<Payload>,
    },
    EndLimits {
        max_linear_vel_m_s: Option<f64>,
        max_angular_vel_rad_s: Option<f64>,
        max_linear_acc_m_s2: Option<f64>,
        max_angular_acc_rad_s2: Option<f64>,
    },
    LinkageConfig {
        role: LinkageRole,
        feedback_offset: IdOffset,
        control_offset: IdOffset,
        target_offset: IdOffset,
    },
    GripperTeachParams {
        teach_stroke_pct: u8,
        max_stroke: GripperStroke,
        friction: u8,
    },
    FirmwareVersionRequest,
    MasterHome {
        mode: MasterHome,
    },
    QueryMotorLimits {
        motor: u8,
        query: MotorLimitQuery,
    },
}

impl Call {
    fn run(self) -> Result<Vec<CanFrame>, EncodeError> {
        Ok(match self {
            Self::Enable { motor, enable: on } => vec![enable(motor, on)?],
            Self::MotionCtrl2 {
                ctrl_mode,
                move_mode,
                speed_pct,
                mit,
                install,
            } => {
                vec![motion_ctrl2(ctrl_mode, move_mode, speed_pct, mit, install)?]
            }
            Self::JointTargets { q_rad } => joint_targets(q_rad)?.to_vec(),
            Self::JointTargetCounts { counts } => joint_target_counts(counts).to_vec(),
            Self::Gripper {
                opening_m,
                effort_nm,
                status,
                set_zero,
            } => {
                vec![gripper(opening_m, effort_nm, status, set_zero)?]
            }
            Self::EndPoseTarget { xyz_m, rpy_rad } => end_pose_target(xyz_m, rpy_rad)?.to_vec(),
            Self::MoveCPoint { point } => vec![move_c_point(point)],
            Self::EmergencyStop { code } => vec![emergency_stop(code)],
            Self::JointMit {
                joint,
                pos_rad,
                vel_rad_s,
                kp,
                kd,
                torque_nm,
            } => {
                vec![joint_mit(
                    joint,
                    &MitCommand {
                        pos_rad,
                        vel_rad_s,
                        kp,
                        kd,
                        torque_nm,
                    },
                )?]
            }
            Self::JointConfig {
                motor,
                set_zero,
                max_accel_rad_s2,
                clear_error,
            } => {
                vec![joint_config(
                    motor,
                    set_zero,
                    max_accel_rad_s2,
                    clear_error,
                )?]
            }
            Self::SetMotorLimits {
                motor,
                max_angle_rad,
                min_angle_rad,
                max_speed_rad_s,
            } => {
                vec![set_motor_limits(
                    motor,
                    max_angle_rad,
                    min_angle_rad,
                    max_speed_rad_s,
                )?]
            }
            Self::CollisionLevels { levels } => vec![collision_levels(levels)?],
            Self::ParamConfig {
                query,
                reset,
                feedback_48x,
                payload,
            } => vec![param_config(&ParamCommand {
                query,
                reset,
                feedback_48x: feedback_48x.unwrap_or(Feedback48x::NoChange),
                payload,
            })],
            Self::EndLimits {
                max_linear_vel_m_s,
                max_angular_vel_rad_s,
                max_linear_acc_m_s2,
                max_angular_acc_rad_s2,
            } => vec![end_limits(&EndLimits {
                max_linear_vel_m_s,
                max_angular_vel_rad_s,
                max_linear_acc_m_s2,
                max_angular_acc_rad_s2,
            })?],
            Self::LinkageConfig {
                role,
                feedback_offset,
                control_offset,
                target_offset,
            } => {
                vec![linkage_config(
                    role,
                    feedback_offset,
                    control_offset,
                    target_offset,
                )]
            }
            Self::GripperTeachParams {
                teach_stroke_pct,
                max_stroke,
                friction,
            } => {
                vec![gripper_teach_params(
                    teach_stroke_pct,
                    max_stroke,
                    friction,
                )?]
            }
            Self::FirmwareVersionRequest => vec![firmware_version_request()],
            Self::MasterHome { mode } => vec![master_home(mode)],
            Self::QueryMotorLimits { motor, query } => vec![query_motor_limits(motor, query)?],
        })
    }
}

/// The snake_case kind of an error, as the vector file names it.
fn encode_error_kind(err: &EncodeError) -> &'static str {
    match err {
        EncodeError::NotFinite { .. } => "not_finite",
        EncodeError::OutOfRange { .. } => "out_of_range",
        EncodeError::InvalidMotor { .. } => "invalid_motor",
        EncodeError::NotCommandable { .. } => "not_commandable",
    }
}

fn decode_error_kind(err: &DecodeError) -> &'static str {
    match err {
        DecodeError::WrongLength { .. } => "wrong_length",
        DecodeError::InvalidValue { .. } => "invalid_value",
    }
}

#[derive(Debug, Deserialize)]
struct EncodeVector {
    name: String,
    id: Option<String>,
    data: Option<String>,
    call: Value,
    error: Option<String>,
}

#[derive(Debug, Deserialize)]
struct DecodeVector {
    name: String,
    id: String,
    data: String,
    expect: Value,
}

#[derive(Debug, Deserialize)]
struct VectorFile {
    tolerance: f64,
    encode: Vec<EncodeVector>,
    decode: Vec<DecodeVector>,
}

fn load() -> VectorFile {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/piper_vectors.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn parse_id(id: &str) -> u16 {
    let hex = id
        .strip_prefix("0x")
        .unwrap_or_else(|| panic!("id {id} lacks 0x"));
    u16::from_str_radix(hex, 16).unwrap_or_else(|e| panic!("id {id}: {e}"))
}

fn parse_hex(data: &str) -> Vec<u8> {
    assert!(data.len().is_multiple_of(2), "odd hex length in {data}");
    (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap_or_else(|e| panic!("{data}: {e}")))
        .collect()
}

/// Whether `actual` matches `expected`: same shape and keys, numbers within `tol`.
fn matches(actual: &Value, expected: &Value, tol: f64) -> bool {
    match (actual, expected) {
        (Value::Number(a), Value::Number(e)) => match (a.as_f64(), e.as_f64()) {
            (Some(a), Some(e)) => (a - e).abs() <= tol,
            _ => false,
        },
        (Value::Array(a), Value::Array(e)) => {
            a.len() == e.len() && a.iter().zip(e).all(|(a, e)| matches(a, e, tol))
        }
        (Value::Object(a), Value::Object(e)) => {
            a.len() == e.len()
                && e.iter()
                    .all(|(k, e)| a.get(k).is_some_and(|a| matches(a, e, tol)))
        }
        _ => actual == expected,
    }
}

#[test]
fn every_encode_vector_is_reproduced_byte_exactly() {
    let file = load();
    let mut checked = 0;
    for v in &file.encode {
        let call: Call =
            serde_json::from_value(v.call.clone()).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        let result = call.run();
        if let Some(kind) = &v.error {
            let err = result.expect_err(&v.name);
            assert_eq!(encode_error_kind(&err), kind, "{}: {err}", v.name);
        } else {
            let frames = result.unwrap_or_else(|e| panic!("{}: {e}", v.name));
            let id = parse_id(
                v.id.as_deref()
                    .unwrap_or_else(|| panic!("{}: no id", v.name)),
            );
            let data = parse_hex(
                v.data
                    .as_deref()
                    .unwrap_or_else(|| panic!("{}: no data", v.name)),
            );
            let frame = frames
                .iter()
                .find(|f| f.id == id)
                .unwrap_or_else(|| panic!("{}: no frame 0x{id:03X}", v.name));
            assert_eq!(frame.len, 8, "{}", v.name);
            assert_eq!(frame.payload(), data.as_slice(), "{}", v.name);
        }
        checked += 1;
    }
    assert_eq!(checked, file.encode.len());
    assert!(checked >= 52, "only {checked} encode vectors");
}

#[test]
fn every_multi_frame_call_has_a_vector_per_frame() {
    let file = load();
    for v in file.encode.iter().filter(|v| v.error.is_none()) {
        let call: Call =
            serde_json::from_value(v.call.clone()).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        for frame in call.run().unwrap_or_else(|e| panic!("{}: {e}", v.name)) {
            let covered = file
                .encode
                .iter()
                .any(|w| w.call == v.call && w.id.as_deref().map(parse_id) == Some(frame.id));
            assert!(
                covered,
                "{}: frame 0x{:03X} has no vector",
                v.name, frame.id
            );
        }
    }
}

#[test]
fn every_decode_vector_gives_the_expected_message() {
    let file = load();
    for v in &file.decode {
        let frame = CanFrame::new(u32::from(parse_id(&v.id)), &parse_hex(&v.data)).unwrap();
        match (
            decode(&frame),
            v.expect.get("error").and_then(Value::as_str),
        ) {
            (Err(err), Some(kind)) => {
                assert_eq!(decode_error_kind(&err), kind, "{}: {err}", v.name)
            }
            (Ok(msg), None) => {
                let actual = serde_json::to_value(msg).unwrap();
                assert!(
                    matches(&actual, &v.expect, file.tolerance),
                    "{}:\n got {actual}\nwant {}",
                    v.name,
                    v.expect
                );
            }
            (got, want) => panic!("{}: got {got:?}, want error {want:?}", v.name),
        }
    }
    assert!(
        file.decode.len() >= 22,
        "only {} decode vectors",
        file.decode.len()
    );
}
