//! Host -> arm decoder: what the firmware reads from a command frame, for the simulated arm
//! ([`crate::sim`]). The inverse of the [`super::command`] encoders (tested to
//! round-trip through them); layouts from piper.md section 3.
//!
//! Decoded: 0x150, 0x151, 0x155-0x157, 0x159, 0x471, 0x472, 0x474, 0x477, 0x47A, 0x4AF.
//! Every other ID (Cartesian and MIT targets, 0x470, 0x475, 0x479, 0x47D, ...) is returned
//! as [`HostCommand::Unknown`].

use super::codes::{
    ControlMode, DragTeach, Feedback48x, GripperCode, InstallPose, MitMode, MotorLimitQuery,
    MoveMode, ParamQuery, ParamReset, Payload, QuickStop, TrajectoryCmd,
};
use super::command::{MotionCtrl1, ParamCommand};
use super::units::{DECIDEG_PER_RAD, MILLI, MILLIDEG_PER_RAD, UM_PER_M};
use super::{CanFrame, DecodeError, field, full_length, i16_at, i32_at, ids, u16_at};

/// "Leave this field unchanged" in 0x474.
const NO_CHANGE: u16 = 0x7FFF;
/// The confirmation byte (apply payload etc.).
const CONFIRM: u8 = 0xAE;

/// A decoded host -> arm frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum HostCommand {
    /// 0x150 motion control 1 (quick stop / resume, trajectory, drag teach).
    MotionCtrl1(MotionCtrl1),
    /// 0x151 motion control 2: mode selection.
    MotionCtrl2 {
        /// Byte 0: control mode.
        ctrl_mode: ControlMode,
        /// Byte 1: move mode.
        move_mode: MoveMode,
        /// Byte 2: speed percentage (0-100 from the SDK; the byte as received).
        speed_pct: u8,
        /// Byte 3: response mode.
        mit: MitMode,
        /// Byte 5: installation pose.
        install: InstallPose,
    },
    /// 0x155-0x157 targets of two joints.
    JointTargets {
        /// The joint of `angles_rad[0]`: 1 (0x155), 3 (0x156) or 5 (0x157).
        first_joint: u8,
        /// Targets of joints `first_joint` and `first_joint + 1`, in rad.
        angles_rad: [f64; 2],
    },
    /// 0x159 gripper command.
    Gripper {
        /// Total jaw opening target in m (signed as on the wire; the SDK sends >= 0).
        opening_m: f64,
        /// Gripping torque limit in N·m.
        effort_nm: f64,
        /// Byte 6: enable state.
        code: GripperCode,
        /// Byte 7 = 0xAE: make the current opening the gripper zero.
        set_zero: bool,
    },
    /// 0x471 motor enable / disable.
    MotorEnable {
        /// 1-6 one joint, 7 all joints, 0xFF all joints and the gripper (as received).
        motor: u8,
        /// `true` = enable (0x02), `false` = disable (0x01).
        enable: bool,
    },
    /// 0x472 query of one motor's limits.
    MotorLimitQuery {
        /// Motor number (as received).
        motor: u8,
        /// What is asked for.
        query: MotorLimitQuery,
    },
    /// 0x474 set one motor's angle limits and max speed (`None` = 0x7FFF, unchanged).
    SetMotorLimits {
        /// Motor number (as received).
        motor: u8,
        /// Max angle in rad.
        max_angle_rad: Option<f64>,
        /// Min angle in rad.
        min_angle_rad: Option<f64>,
        /// Max joint speed in rad/s.
        max_speed_rad_s: Option<f64>,
    },
    /// 0x477 parameter query / configuration.
    ParamConfig(ParamCommand),
    /// 0x47A collision-protection levels of joints 1-6 (as received).
    SetCollisionLevels {
        /// Levels, 0 = off.
        levels: [u8; 6],
    },
    /// 0x4AF firmware-version request.
    FirmwareVersionRequest,
    /// Any other frame.
    Unknown(CanFrame),
}

/// A byte that is 0 for "nothing" or else an enumerated value.
fn optional_field<T>(
    id: u16,
    name: &'static str,
    value: u8,
    from_code: fn(u8) -> Option<T>,
) -> Result<Option<T>, DecodeError> {
    if value == 0 {
        Ok(None)
    } else {
        field(id, name, value, from_code).map(Some)
    }
}

/// Decodes one host -> arm frame; IDs not listed in the module docs give
/// [`HostCommand::Unknown`], a known ID with a DLC other than 8 or an undefined enumerated
/// byte gives a [`DecodeError`].
pub fn decode_command(frame: &CanFrame) -> Result<HostCommand, DecodeError> {
    let id = frame.id;
    let known = matches!(
        id,
        ids::MOTION_CTRL_1
            | ids::MOTION_CTRL_2
            | ids::GRIPPER_CTRL
            | ids::MOTOR_ENABLE
            | ids::MOTOR_LIMIT_QUERY
            | ids::MOTOR_LIMIT_SET
            | ids::PARAM_CONFIG
            | ids::COLLISION_SET
            | ids::FIRMWARE_VERSION
    ) || (ids::JOINT_TARGET_12..ids::JOINT_TARGET_12 + 3).contains(&id);
    if !known {
        return Ok(HostCommand::Unknown(*frame));
    }
    full_length(frame)?;
    let d = &frame.data;
    Ok(match id {
        ids::MOTION_CTRL_1 => HostCommand::MotionCtrl1(MotionCtrl1 {
            quick_stop: field(id, "quick stop", d[0], QuickStop::from_code)?,
            trajectory: field(id, "trajectory command", d[1], TrajectoryCmd::from_code)?,
            drag_teach: field(id, "drag teach", d[2], DragTeach::from_code)?,
            point_index: d[3],
            package_name_index: u16_at(d, 4),
            package_crc16: u16_at(d, 6),
        }),
        ids::MOTION_CTRL_2 => HostCommand::MotionCtrl2 {
            ctrl_mode: field(id, "control mode", d[0], ControlMode::from_code)?,
            move_mode: field(id, "move mode", d[1], MoveMode::from_code)?,
            speed_pct: d[2],
            mit: field(id, "MIT mode", d[3], MitMode::from_code)?,
            install: field(id, "install pose", d[5], InstallPose::from_code)?,
        },
        ids::GRIPPER_CTRL => HostCommand::Gripper {
            opening_m: f64::from(i32_at(d, 0)) / UM_PER_M,
            effort_nm: f64::from(u16_at(d, 4)) / MILLI,
            code: field(id, "gripper code", d[6], GripperCode::from_code)?,
            set_zero: d[7] == CONFIRM,
        },
        ids::MOTOR_ENABLE => HostCommand::MotorEnable {
            motor: d[0],
            enable: match d[1] {
                0x01 => false,
                0x02 => true,
                value => {
                    return Err(DecodeError::InvalidValue {
                        id,
                        field: "enable flag",
                        value,
                    });
                }
            },
        },
        ids::MOTOR_LIMIT_QUERY => HostCommand::MotorLimitQuery {
            motor: d[0],
            query: field(id, "limit query", d[1], MotorLimitQuery::from_code)?,
        },
        ids::MOTOR_LIMIT_SET => {
            let angle = |at| {
                let raw = i16_at(d, at);
                (raw.cast_unsigned() != NO_CHANGE).then(|| f64::from(raw) / DECIDEG_PER_RAD)
            };
            let speed = u16_at(d, 5);
            HostCommand::SetMotorLimits {
                motor: d[0],
                max_angle_rad: angle(1),
                min_angle_rad: angle(3),
                max_speed_rad_s: (speed != NO_CHANGE).then(|| f64::from(speed) / MILLI),
            }
        }
        ids::PARAM_CONFIG => HostCommand::ParamConfig(ParamCommand {
            query: optional_field(id, "parameter query", d[0], ParamQuery::from_code)?,
            reset: optional_field(id, "parameter reset", d[1], ParamReset::from_code)?,
            feedback_48x: field(id, "0x48x feedback", d[2], Feedback48x::from_code)?,
            payload: if d[3] == CONFIRM {
                Some(field(id, "payload", d[4], Payload::from_code)?)
            } else {
                None
            },
        }),
        ids::COLLISION_SET => HostCommand::SetCollisionLevels {
            levels: [d[0], d[1], d[2], d[3], d[4], d[5]],
        },
        ids::FIRMWARE_VERSION => HostCommand::FirmwareVersionRequest,
        _ => {
            // 0x155..=0x157 by the `known` check above: the offset is 0, 1 or 2.
            let first_joint = if id == ids::JOINT_TARGET_12 {
                1
            } else if id == ids::JOINT_TARGET_12 + 1 {
                3
            } else {
                5
            };
            HostCommand::JointTargets {
                first_joint,
                angles_rad: [
                    f64::from(i32_at(d, 0)) / MILLIDEG_PER_RAD,
                    f64::from(i32_at(d, 4)) / MILLIDEG_PER_RAD,
                ],
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::command::{
        collision_levels, emergency_stop, enable, firmware_version_request, gripper, joint_targets,
        motion_ctrl2, param_config, query_motor_limits, set_motor_limits,
    };

    #[test]
    fn encoded_commands_decode_to_their_arguments() {
        assert_eq!(
            decode_command(&enable(7, true).unwrap()),
            Ok(HostCommand::MotorEnable {
                motor: 7,
                enable: true
            })
        );
        assert_eq!(
            decode_command(&enable(0xFF, false).unwrap()),
            Ok(HostCommand::MotorEnable {
                motor: 0xFF,
                enable: false
            })
        );
        let mode = motion_ctrl2(
            ControlMode::Can,
            MoveMode::J,
            50,
            MitMode::Mit,
            InstallPose::Upright,
        )
        .unwrap();
        assert_eq!(
            decode_command(&mode),
            Ok(HostCommand::MotionCtrl2 {
                ctrl_mode: ControlMode::Can,
                move_mode: MoveMode::J,
                speed_pct: 50,
                mit: MitMode::Mit,
                install: InstallPose::Upright
            })
        );
        let Ok(HostCommand::MotionCtrl1(stop)) = decode_command(&emergency_stop(QuickStop::Stop))
        else {
            panic!("not 0x150")
        };
        assert_eq!(stop.quick_stop, QuickStop::Stop);
        assert_eq!(
            decode_command(&query_motor_limits(4, MotorLimitQuery::AngleAndMaxSpeed).unwrap()),
            Ok(HostCommand::MotorLimitQuery {
                motor: 4,
                query: MotorLimitQuery::AngleAndMaxSpeed
            })
        );
        assert_eq!(
            decode_command(&collision_levels([0, 1, 2, 3, 4, 8]).unwrap()),
            Ok(HostCommand::SetCollisionLevels {
                levels: [0, 1, 2, 3, 4, 8]
            })
        );
        let query = ParamCommand {
            query: Some(ParamQuery::CollisionLevels),
            ..ParamCommand::default()
        };
        assert_eq!(
            decode_command(&param_config(&query)),
            Ok(HostCommand::ParamConfig(query))
        );
        assert_eq!(
            decode_command(&firmware_version_request()),
            Ok(HostCommand::FirmwareVersionRequest)
        );
    }

    #[test]
    fn joint_targets_and_gripper_decode_in_si_units() {
        let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
        let mut back = [f64::NAN; 6];
        for frame in joint_targets(q).unwrap() {
            let Ok(HostCommand::JointTargets {
                first_joint,
                angles_rad,
            }) = decode_command(&frame)
            else {
                panic!("0x{:03X}", frame.id)
            };
            let i = usize::from(first_joint - 1);
            back[i..i + 2].copy_from_slice(&angles_rad);
        }
        for (a, b) in q.iter().zip(back) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let frame = gripper(0.035, 1.0, GripperCode::Enable, false).unwrap();
        let Ok(HostCommand::Gripper {
            opening_m,
            effort_nm,
            code,
            set_zero,
        }) = decode_command(&frame)
        else {
            panic!("not gripper")
        };
        assert!((opening_m - 0.035).abs() < 1e-12 && (effort_nm - 1.0).abs() < 1e-12);
        assert_eq!((code, set_zero), (GripperCode::Enable, false));
    }

    #[test]
    fn motor_limit_setting_keeps_no_change_fields_as_none() {
        let frame = set_motor_limits(6, None, None, Some(2.0)).unwrap();
        assert_eq!(
            decode_command(&frame),
            Ok(HostCommand::SetMotorLimits {
                motor: 6,
                max_angle_rad: None,
                min_angle_rad: None,
                max_speed_rad_s: Some(2.0)
            })
        );
        let frame = set_motor_limits(1, Some(1.0), Some(-1.0), None).unwrap();
        let Ok(HostCommand::SetMotorLimits {
            max_angle_rad: Some(max),
            min_angle_rad: Some(min),
            max_speed_rad_s: None,
            ..
        }) = decode_command(&frame)
        else {
            panic!("not limits")
        };
        assert!((max - 1.0).abs() < 1e-3 && (min + 1.0).abs() < 1e-3);
    }

    #[test]
    fn bad_frames_are_errors_and_other_ids_unknown() {
        let bad_flag = CanFrame::dlc8(0x471, [7, 3, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode_command(&bad_flag),
            Err(DecodeError::InvalidValue {
                id: 0x471,
                field: "enable flag",
                value: 3
            })
        );
        let short = CanFrame::new(0x151, &[1, 1]).unwrap();
        assert!(matches!(
            decode_command(&short),
            Err(DecodeError::WrongLength { id: 0x151, .. })
        ));
        let mit = CanFrame::dlc8(0x15A, [0; 8]);
        assert_eq!(decode_command(&mit), Ok(HostCommand::Unknown(mit)));
    }
}
