//! Arm -> host decoder: one [`CanFrame`] in, one typed [`Feedback`] out, in SI units.
//!
//! Signedness follows the SDK's `DecodeMessage` (authoritative where its docs differ). Frames
//! with IDs this decoder does not know are returned as [`Feedback::Unknown`], not as errors,
//! so the caller can still count or log them.

use serde::Serialize;

use super::codes::{ArmStatusCode, ControlMode, DragTeach, MotionStatus, MoveMode};
use super::units::{CENTI, DECI, DECIDEG_PER_RAD, MILLI, MILLIDEG_PER_RAD, UM_PER_M};
use super::{CanFrame, field, full_length, i16_at, i32_at, ids, u16_at};

/// Why a frame with a known ID cannot be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The data length code differs from the layout's.
    #[error("frame 0x{id:03X} has DLC {len}, its layout needs {expected}")]
    WrongLength {
        /// The frame's CAN ID.
        id: u16,
        /// The DLC received.
        len: u8,
        /// The DLC the layout has.
        expected: u8,
    },
    /// An enumerated byte holds a value the protocol does not define.
    #[error("frame 0x{id:03X}: {field} = 0x{value:02X} is not a defined value")]
    InvalidValue {
        /// The frame's CAN ID.
        id: u16,
        /// Which field (e.g. "arm status").
        field: &'static str,
        /// The byte received.
        value: u8,
    },
}

/// A decoded arm -> host frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Feedback {
    /// 0x2A1 arm status.
    ArmStatus(ArmStatus),
    /// 0x2A2 flange position X, Y in m, base frame.
    EndPoseXy {
        /// X in m.
        x_m: f64,
        /// Y in m.
        y_m: f64,
    },
    /// 0x2A3 flange position Z in m and rotation RX in rad.
    EndPoseZRx {
        /// Z in m.
        z_m: f64,
        /// RX in rad (fixed-axis X-Y-Z: R = Rz(RZ) Ry(RY) Rx(RX)).
        rx_rad: f64,
    },
    /// 0x2A4 flange rotation RY, RZ in rad.
    EndPoseRyRz {
        /// RY in rad.
        ry_rad: f64,
        /// RZ in rad.
        rz_rad: f64,
    },
    /// 0x2A5-0x2A7 measured angles of two joints.
    JointAngles {
        /// The joint of `angles_rad[0]`: 1 (0x2A5), 3 (0x2A6) or 5 (0x2A7).
        first_joint: u8,
        /// Angles of joints `first_joint` and `first_joint + 1`, in rad.
        angles_rad: [f64; 2],
    },
    /// 0x2A8 gripper feedback.
    Gripper(GripperFeedback),
    /// 0x251-0x256 high-speed driver info of one joint.
    DriverHighSpeed(DriverHighSpeed),
    /// 0x261-0x266 low-speed driver info of one joint.
    DriverLowSpeed(DriverLowSpeed),
    /// 0x473 reply: angle limits and max speed of one motor.
    MotorLimits(MotorLimits),
    /// 0x47C reply: max acceleration of one motor.
    MotorMaxAccel {
        /// Motor 1..=6.
        motor: u8,
        /// Max acceleration in rad/s². The SDK docstring gives the unit as 0.001 rad/s², but
        /// the setting (0x475) uses 0.01 rad/s² (0-500 = 0-5 rad/s²); this decoder uses 0.01
        /// so that a value reads back as it was set.
        max_accel_rad_s2: f64,
    },
    /// 0x47B reply: collision-protection levels (0 = off, 1-8).
    CollisionLevels {
        /// Levels of joints 1-6.
        levels: [u8; 6],
    },
    /// 0x476 acknowledgement of a 0x47x setting.
    SettingAck {
        /// The acknowledged setting's ID (0x400 + byte 0, e.g. 0x475).
        acked_id: u16,
        /// Byte 1 = 0x01: a 0x475 set-zero succeeded.
        zero_set_ok: bool,
    },
    /// 0x476 with byte 0 = 0x50: a 0x150 trajectory point was received.
    TrajectoryPointAck {
        /// The point index N (byte 2).
        index: u8,
    },
    /// A frame whose ID this decoder does not know (including the control frames a master
    /// arm emits on a shared bus, and 0x478/0x47E/0x4AF replies).
    Unknown(CanFrame),
}

/// 0x2A1 arm status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ArmStatus {
    /// Byte 0: control mode.
    pub control_mode: ControlMode,
    /// Byte 1: arm status (faults, e-stop, teach states).
    pub status: ArmStatusCode,
    /// Byte 2: move-mode echo.
    pub move_mode: MoveMode,
    /// Byte 3: drag-teach state.
    pub teach: DragTeach,
    /// Byte 4: whether the target is reached.
    pub motion: MotionStatus,
    /// Byte 5: current offline-trajectory point.
    pub trajectory_point: u8,
    /// Byte 6 bits 0-5: joint 1-6 angle limit exceeded.
    pub joint_limit_exceeded: [bool; 6],
    /// Byte 7 bits 0-5: joint 1-6 communication fault.
    pub joint_comm_fault: [bool; 6],
}

/// 0x2A8 byte 6: gripper driver status bits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GripperStatusBits {
    /// Bit 0: supply under-voltage.
    pub under_voltage: bool,
    /// Bit 1: motor over-temperature.
    pub motor_over_temp: bool,
    /// Bit 2: driver over-current.
    pub driver_over_current: bool,
    /// Bit 3: driver over-temperature.
    pub driver_over_temp: bool,
    /// Bit 4: sensor fault.
    pub sensor_fault: bool,
    /// Bit 5: driver error.
    pub driver_error: bool,
    /// Bit 6: driver enabled.
    pub enabled: bool,
    /// Bit 7: homed (zero set).
    pub homed: bool,
}

/// 0x2A8 gripper feedback.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GripperFeedback {
    /// Total distance between the jaws in m.
    pub opening_m: f64,
    /// Gripping torque in N·m (signed).
    pub effort_nm: f64,
    /// Driver status.
    pub status: GripperStatusBits,
}

/// 0x251-0x256 high-speed driver info (about 200 Hz per joint).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriverHighSpeed {
    /// Joint 1..=6 (ID - 0x250).
    pub joint: u8,
    /// Output-shaft speed in rad/s.
    pub speed_rad_s: f64,
    /// Phase current in A. The SDK documents the field as unsigned but decodes it signed;
    /// this decoder follows the decoding (signed).
    pub current_a: f64,
    /// Bytes 4-7 as a signed count. The SDK doc says "rad" but the unit is unverified; use
    /// 0x2A5-0x2A7 for angles.
    pub position_raw: i32,
}

/// 0x261-0x266 byte 5: joint driver status bits (meanings after the 2024-07-25 firmware
/// change: bit 4 was "sensor", bit 7 "homed" before).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DriverStatusBits {
    /// Bit 0: supply under-voltage.
    pub under_voltage: bool,
    /// Bit 1: motor over-temperature.
    pub motor_over_temp: bool,
    /// Bit 2: driver over-current.
    pub driver_over_current: bool,
    /// Bit 3: driver over-temperature.
    pub driver_over_temp: bool,
    /// Bit 4: collision protection triggered.
    pub collision: bool,
    /// Bit 5: driver error.
    pub driver_error: bool,
    /// Bit 6: driver enabled (what the enable sequence waits for).
    pub enabled: bool,
    /// Bit 7: stall (locked-rotor) protection triggered.
    pub stall: bool,
}

/// 0x261-0x266 low-speed driver info (about 40 Hz per joint).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriverLowSpeed {
    /// Joint 1..=6 (ID - 0x260).
    pub joint: u8,
    /// Bus voltage in V.
    pub bus_voltage_v: f64,
    /// Driver temperature in °C.
    pub driver_temp_c: i16,
    /// Motor temperature in °C.
    pub motor_temp_c: i8,
    /// Driver status.
    pub status: DriverStatusBits,
    /// Bus current in A (always 0 on motors that do not measure it).
    pub bus_current_a: f64,
}

/// 0x473 reply: angle limits and max speed of one motor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorLimits {
    /// Motor 1..=6.
    pub motor: u8,
    /// Max angle in rad (0.1 deg on the wire).
    pub max_angle_rad: f64,
    /// Min angle in rad (0.1 deg on the wire).
    pub min_angle_rad: f64,
    /// Max joint speed in rad/s (0.001 rad/s on the wire).
    pub max_speed_rad_s: f64,
}

/// The layouts this decoder knows, by ID.
#[derive(Debug, Clone, Copy)]
enum Layout {
    ArmStatus,
    EndPoseXy,
    EndPoseZRx,
    EndPoseRyRz,
    JointAngles { first_joint: u8 },
    Gripper,
    DriverHighSpeed { joint: u8 },
    DriverLowSpeed { joint: u8 },
    MotorLimits,
    SettingAck,
    CollisionLevels,
    MotorMaxAccel,
}

const HIGH_SPEED_FIRST: u16 = ids::DRIVER_HIGH_SPEED_BASE + 1;
const HIGH_SPEED_LAST: u16 = ids::DRIVER_HIGH_SPEED_BASE + 6;
const LOW_SPEED_FIRST: u16 = ids::DRIVER_LOW_SPEED_BASE + 1;
const LOW_SPEED_LAST: u16 = ids::DRIVER_LOW_SPEED_BASE + 6;
const JOINT_FB_LAST: u16 = ids::JOINT_FB_12 + 2;
/// 0x476 byte 0 of a trajectory-point acknowledgement (low byte of 0x150).
const TRAJECTORY_POINT_ACK: u8 = 0x50;

impl Layout {
    /// The layout of `id`, `None` for an ID the decoder does not know.
    fn of(id: u16) -> Option<Self> {
        // The offsets below are < 8 by the match arm, so the narrowing casts are exact.
        Some(match id {
            ids::ARM_STATUS => Self::ArmStatus,
            ids::END_POSE_FB_XY => Self::EndPoseXy,
            ids::END_POSE_FB_Z_RX => Self::EndPoseZRx,
            ids::END_POSE_FB_RY_RZ => Self::EndPoseRyRz,
            ids::JOINT_FB_12..=JOINT_FB_LAST => Self::JointAngles {
                first_joint: ((id - ids::JOINT_FB_12) * 2 + 1) as u8,
            },
            ids::GRIPPER_FB => Self::Gripper,
            HIGH_SPEED_FIRST..=HIGH_SPEED_LAST => Self::DriverHighSpeed {
                joint: (id - ids::DRIVER_HIGH_SPEED_BASE) as u8,
            },
            LOW_SPEED_FIRST..=LOW_SPEED_LAST => Self::DriverLowSpeed {
                joint: (id - ids::DRIVER_LOW_SPEED_BASE) as u8,
            },
            ids::MOTOR_LIMIT_REPLY => Self::MotorLimits,
            ids::SETTING_ACK => Self::SettingAck,
            ids::COLLISION_REPLY => Self::CollisionLevels,
            ids::MOTOR_ACCEL_REPLY => Self::MotorMaxAccel,
            _ => return None,
        })
    }
}

/// Bits 0-5 of a byte, joint 1 first.
fn joint_bits(byte: u8) -> [bool; 6] {
    std::array::from_fn(|bit| byte & (1 << bit) != 0)
}

impl GripperStatusBits {
    /// The bits of 0x2A8 byte 6.
    pub const fn from_byte(b: u8) -> Self {
        Self {
            under_voltage: b & 0x01 != 0,
            motor_over_temp: b & 0x02 != 0,
            driver_over_current: b & 0x04 != 0,
            driver_over_temp: b & 0x08 != 0,
            sensor_fault: b & 0x10 != 0,
            driver_error: b & 0x20 != 0,
            enabled: b & 0x40 != 0,
            homed: b & 0x80 != 0,
        }
    }
}

impl DriverStatusBits {
    /// The bits of 0x261-0x266 byte 5.
    pub const fn from_byte(b: u8) -> Self {
        Self {
            under_voltage: b & 0x01 != 0,
            motor_over_temp: b & 0x02 != 0,
            driver_over_current: b & 0x04 != 0,
            driver_over_temp: b & 0x08 != 0,
            collision: b & 0x10 != 0,
            driver_error: b & 0x20 != 0,
            enabled: b & 0x40 != 0,
            stall: b & 0x80 != 0,
        }
    }
}

/// Decodes one arm -> host frame; unknown IDs give [`Feedback::Unknown`], a known ID with a
/// DLC other than 8 or an undefined enumerated byte gives a [`DecodeError`].
pub fn decode(frame: &CanFrame) -> Result<Feedback, DecodeError> {
    let id = frame.id;
    let Some(layout) = Layout::of(id) else {
        return Ok(Feedback::Unknown(*frame));
    };
    full_length(frame)?;
    let d = &frame.data;
    let angle = |at| f64::from(i32_at(d, at)) / MILLIDEG_PER_RAD;
    let length = |at| f64::from(i32_at(d, at)) / UM_PER_M;
    Ok(match layout {
        Layout::ArmStatus => Feedback::ArmStatus(ArmStatus {
            control_mode: field(id, "control mode", d[0], ControlMode::from_code)?,
            status: field(id, "arm status", d[1], ArmStatusCode::from_code)?,
            move_mode: field(id, "move mode", d[2], MoveMode::from_code)?,
            teach: field(id, "teach state", d[3], DragTeach::from_code)?,
            motion: field(id, "motion status", d[4], MotionStatus::from_code)?,
            trajectory_point: d[5],
            joint_limit_exceeded: joint_bits(d[6]),
            joint_comm_fault: joint_bits(d[7]),
        }),
        Layout::EndPoseXy => Feedback::EndPoseXy {
            x_m: length(0),
            y_m: length(4),
        },
        Layout::EndPoseZRx => Feedback::EndPoseZRx {
            z_m: length(0),
            rx_rad: angle(4),
        },
        Layout::EndPoseRyRz => Feedback::EndPoseRyRz {
            ry_rad: angle(0),
            rz_rad: angle(4),
        },
        Layout::JointAngles { first_joint } => Feedback::JointAngles {
            first_joint,
            angles_rad: [angle(0), angle(4)],
        },
        Layout::Gripper => Feedback::Gripper(GripperFeedback {
            opening_m: length(0),
            effort_nm: f64::from(i16_at(d, 4)) / MILLI,
            status: GripperStatusBits::from_byte(d[6]),
        }),
        Layout::DriverHighSpeed { joint } => Feedback::DriverHighSpeed(DriverHighSpeed {
            joint,
            speed_rad_s: f64::from(i16_at(d, 0)) / MILLI,
            current_a: f64::from(i16_at(d, 2)) / MILLI,
            position_raw: i32_at(d, 4),
        }),
        Layout::DriverLowSpeed { joint } => Feedback::DriverLowSpeed(DriverLowSpeed {
            joint,
            bus_voltage_v: f64::from(u16_at(d, 0)) / DECI,
            driver_temp_c: i16_at(d, 2),
            motor_temp_c: i8::from_be_bytes([d[4]]),
            status: DriverStatusBits::from_byte(d[5]),
            bus_current_a: f64::from(u16_at(d, 6)) / MILLI,
        }),
        Layout::MotorLimits => Feedback::MotorLimits(MotorLimits {
            motor: d[0],
            max_angle_rad: f64::from(i16_at(d, 1)) / DECIDEG_PER_RAD,
            min_angle_rad: f64::from(i16_at(d, 3)) / DECIDEG_PER_RAD,
            max_speed_rad_s: f64::from(u16_at(d, 5)) / MILLI,
        }),
        Layout::SettingAck if d[0] == TRAJECTORY_POINT_ACK => {
            Feedback::TrajectoryPointAck { index: d[2] }
        }
        Layout::SettingAck => Feedback::SettingAck {
            acked_id: 0x400 | u16::from(d[0]),
            zero_set_ok: d[1] == 0x01,
        },
        Layout::CollisionLevels => Feedback::CollisionLevels {
            levels: [d[0], d[1], d[2], d[3], d[4], d[5]],
        },
        Layout::MotorMaxAccel => Feedback::MotorMaxAccel {
            motor: d[0],
            max_accel_rad_s2: f64::from(u16_at(d, 1)) / CENTI,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::command::{joint_target_counts, joint_targets};
    use proptest::prelude::*;

    /// What the arm reports on 0x2A5-0x2A7 for targets on 0x155-0x157: the same two i32 of
    /// 0.001 deg per frame, at ID + 0x150.
    fn echo(frames: [CanFrame; 3]) -> [f64; 6] {
        let mut q = [f64::NAN; 6];
        for frame in frames {
            let echoed = CanFrame::dlc8(
                frame.id + (ids::JOINT_FB_12 - ids::JOINT_TARGET_12),
                frame.data,
            );
            match decode(&echoed) {
                Ok(Feedback::JointAngles {
                    first_joint,
                    angles_rad,
                }) => {
                    let i = usize::from(first_joint - 1);
                    q[i..i + 2].copy_from_slice(&angles_rad);
                }
                other => panic!("0x{:03X} decoded as {other:?}", echoed.id),
            }
        }
        q
    }

    #[test]
    fn joint_targets_echoed_on_feedback_decode_to_the_same_radians() {
        let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
        let back = echo(joint_targets(q).unwrap());
        for (a, b) in q.iter().zip(back) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn wrong_dlc_names_the_id_and_unknown_ids_are_not_errors() {
        let short = CanFrame::new(0x2A1, &[1, 0, 1, 0, 0, 0, 0]).unwrap();
        let err = decode(&short).unwrap_err();
        assert_eq!(
            err,
            DecodeError::WrongLength {
                id: 0x2A1,
                len: 7,
                expected: 8
            }
        );
        assert!(err.to_string().contains("0x2A1"), "{err}");
        let unknown = CanFrame::new(0x4AF, b"S-V").unwrap();
        assert_eq!(decode(&unknown), Ok(Feedback::Unknown(unknown)));
    }

    #[test]
    fn undefined_arm_status_value_is_an_error_naming_the_field() {
        let frame = CanFrame::dlc8(0x2A1, [0x01, 0x10, 0x01, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode(&frame),
            Err(DecodeError::InvalidValue {
                id: 0x2A1,
                field: "arm status",
                value: 0x10
            })
        );
    }

    #[test]
    fn status_bytes_decode_bit_by_bit() {
        let frame = CanFrame::dlc8(0x263, [0x00, 0xF0, 0xFF, 0xFE, 0xFB, 0x94, 0x05, 0xDC]);
        let Ok(Feedback::DriverLowSpeed(info)) = decode(&frame) else {
            panic!("not low-speed info")
        };
        assert_eq!(info.joint, 3);
        assert!((info.bus_voltage_v - 24.0).abs() < 1e-12);
        assert_eq!((info.driver_temp_c, info.motor_temp_c), (-2, -5));
        assert!((info.bus_current_a - 1.5).abs() < 1e-12);
        let s = info.status;
        assert!(s.stall && s.collision && s.driver_over_current && !s.enabled && !s.under_voltage);
        let gripper = CanFrame::dlc8(0x2A8, [0, 0, 0, 0, 0xFF, 0x9C, 0xC1, 0]);
        let Ok(Feedback::Gripper(g)) = decode(&gripper) else {
            panic!("not gripper")
        };
        assert!((g.effort_nm + 0.1).abs() < 1e-12);
        assert!(
            g.status.enabled && g.status.homed && g.status.under_voltage && !g.status.sensor_fault
        );
    }

    #[test]
    fn setting_ack_distinguishes_trajectory_points() {
        let ack = CanFrame::dlc8(0x476, [0x75, 0x01, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode(&ack),
            Ok(Feedback::SettingAck {
                acked_id: 0x475,
                zero_set_ok: true
            })
        );
        let point = CanFrame::dlc8(0x476, [0x50, 0x00, 0x11, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode(&point),
            Ok(Feedback::TrajectoryPointAck { index: 0x11 })
        );
    }

    proptest! {
        #[test]
        fn encodable_joint_targets_round_trip_within_1e_5_rad(
            q in proptest::array::uniform6(-37_000.0f64..37_000.0)
        ) {
            let back = echo(joint_targets(q).unwrap());
            for (a, b) in q.iter().zip(back) {
                // Quantisation is half a count, 0.5 / 57295.7795 = 8.7e-6 rad.
                prop_assert!((a - b).abs() <= 0.5 / MILLIDEG_PER_RAD + 1e-9, "{} vs {}", a, b);
            }
        }

        #[test]
        fn every_i32_count_survives_decode_then_encode(counts in proptest::array::uniform6(any::<i32>())) {
            let q = echo(joint_target_counts(counts));
            prop_assert_eq!(joint_targets(q).unwrap(), joint_target_counts(counts));
        }

        #[test]
        fn targets_beyond_i32_counts_are_rejected(
            magnitude in 37_481.0f64..1e12, negative in any::<bool>(), joint in 0usize..6
        ) {
            let mut q = [0.0; 6];
            q[joint] = if negative { -magnitude } else { magnitude };
            prop_assert!(joint_targets(q).is_err());
        }
    }
}
