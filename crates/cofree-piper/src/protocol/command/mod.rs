//! Host -> arm encoders: typed, validated arguments in SI units, byte-exact frames out.
//!
//! Each encoder produces what piper-sdk 0.6.2 puts on the bus for the same call, or an
//! [`EncodeError`] where the SDK raises (`ValueError`, `OverflowError`, `TypeError`) or where
//! the value cannot be represented (non-finite, outside the field, or equal to the 0x7FFF
//! "no change" marker).

use crate::protocol::codes::{
    ControlMode, DragTeach, Feedback48x, GripperCode, GripperStroke, IdOffset, InstallPose,
    LinkageRole, MasterHome, MitMode, MotorLimitQuery, MoveCPoint, MoveMode, ParamQuery,
    ParamReset, Payload, QuickStop, TrajectoryCmd,
};
use crate::protocol::units::{CENTI, DECIDEG_PER_RAD, MILLI, MILLIDEG_PER_RAD, UM_PER_M};
use crate::protocol::{CanFrame, ids};

mod config;

pub use config::*;

/// "Leave this field unchanged" in the u16/i16 fields of 0x474, 0x475 and 0x479.
const NO_CHANGE: u16 = 0x7FFF;
/// The largest settable count in a field that reserves [`NO_CHANGE`].
const NO_CHANGE_MINUS_1: u16 = NO_CHANGE - 1;
/// The confirmation byte of set-zero, apply-acceleration, clear-error and apply-payload.
const CONFIRM: u8 = 0xAE;

/// Why a command cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// A physical value is NaN or infinite.
    #[error("{quantity} is not finite ({value})")]
    NotFinite {
        /// What the value is (e.g. "joint 3 target").
        quantity: &'static str,
        /// The value given.
        value: f64,
    },
    /// A value lies outside what the field (or the SDK) accepts.
    #[error("{quantity} = {value} {unit} is outside [{min}, {max}] {unit}")]
    OutOfRange {
        /// What the value is (e.g. "gripper effort").
        quantity: &'static str,
        /// Unit of `value`, `min` and `max` (e.g. "rad", "N·m", "%").
        unit: &'static str,
        /// The value given.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// The motor number is not one the frame addresses.
    #[error("motor {motor} is not valid in frame 0x{id:03X} (allowed: {allowed})")]
    InvalidMotor {
        /// The frame's CAN ID.
        id: u16,
        /// The motor number given.
        motor: u8,
        /// The accepted motor numbers.
        allowed: &'static str,
    },
    /// The arm reports this control mode but 0x151 cannot select it.
    #[error(
        "control mode {mode:?} is feedback-only; 0x151 accepts standby, CAN, Ethernet, Wi-Fi \
         and offline trajectory"
    )]
    NotCommandable {
        /// The mode given.
        mode: ControlMode,
    },
}

/// `round(value * scale)` (ties to even, like Python's `round`) as a count in `min..=max`;
/// the error names the quantity with its range in API units.
pub(super) fn to_counts<T>(
    quantity: &'static str,
    unit: &'static str,
    value: f64,
    scale: f64,
    min: T,
    max: T,
) -> Result<T, EncodeError>
where
    T: Copy + Into<i64> + TryFrom<i64>,
{
    let (lo, hi) = (min.into(), max.into());
    let out_of_range = || EncodeError::OutOfRange {
        quantity,
        unit,
        value,
        min: lo as f64 / scale,
        max: hi as f64 / scale,
    };
    if !value.is_finite() {
        return Err(EncodeError::NotFinite { quantity, value });
    }
    let count = (value * scale).round_ties_even();
    if !(lo as f64..=hi as f64).contains(&count) {
        return Err(out_of_range());
    }
    T::try_from(count as i64).map_err(|_| out_of_range())
}

/// A count field that may carry [`NO_CHANGE`] instead of a value.
fn optional_u16(
    quantity: &'static str,
    unit: &'static str,
    value: Option<f64>,
    scale: f64,
    max: u16,
) -> Result<u16, EncodeError> {
    value.map_or(Ok(NO_CHANGE), |v| {
        to_counts(quantity, unit, v, scale, 0, max)
    })
}

/// An integer argument in `min..=max`.
fn check_range(
    quantity: &'static str,
    unit: &'static str,
    value: u8,
    min: u8,
    max: u8,
) -> Result<u8, EncodeError> {
    if (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(EncodeError::OutOfRange {
            quantity,
            unit,
            value: f64::from(value),
            min: f64::from(min),
            max: f64::from(max),
        })
    }
}

/// A motor number in `1..=last` (6 = joints only, 7 = joints or "all joints").
fn check_motor(id: u16, motor: u8, last: u8, allowed: &'static str) -> Result<u8, EncodeError> {
    if (1..=last).contains(&motor) {
        Ok(motor)
    } else {
        Err(EncodeError::InvalidMotor { id, motor, allowed })
    }
}

/// Two big-endian i32 in one payload (the layout of 0x152-0x157).
fn i32_pair(first: i32, second: i32) -> [u8; 8] {
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&first.to_be_bytes());
    data[4..].copy_from_slice(&second.to_be_bytes());
    data
}

/// Six i32 counts as three consecutive frames of two (0x152-0x154, 0x155-0x157).
fn i32_triple_frames(first_id: u16, counts: [i32; 6]) -> [CanFrame; 3] {
    let [a, b, c, d, e, f] = counts;
    [
        CanFrame::dlc8(first_id, i32_pair(a, b)),
        CanFrame::dlc8(first_id + 1, i32_pair(c, d)),
        CanFrame::dlc8(first_id + 2, i32_pair(e, f)),
    ]
}

/// 0x150 motion control 1, every field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotionCtrl1 {
    /// Byte 0: quick stop / resume.
    pub quick_stop: QuickStop,
    /// Byte 1: offline-trajectory command.
    pub trajectory: TrajectoryCmd,
    /// Byte 2: drag-teach command.
    pub drag_teach: DragTeach,
    /// Byte 3: trajectory point index N (the arm acks on 0x476 with byte 0 = 0x50, byte 2 = N).
    pub point_index: u8,
    /// Bytes 4-5: trajectory-package name index (the SDK never fills it).
    pub package_name_index: u16,
    /// Bytes 6-7: CRC16 of the trajectory package (the SDK never fills it).
    pub package_crc16: u16,
}

impl Default for MotionCtrl1 {
    /// All commands off, all indices 0 (an all-zero frame).
    fn default() -> Self {
        Self {
            quick_stop: QuickStop::Inactive,
            trajectory: TrajectoryCmd::Off,
            drag_teach: DragTeach::Off,
            point_index: 0,
            package_name_index: 0,
            package_crc16: 0,
        }
    }
}

/// 0x150 motion control 1.
pub fn motion_ctrl1(cmd: &MotionCtrl1) -> CanFrame {
    let mut data = [0u8; 8];
    data[0] = cmd.quick_stop.code();
    data[1] = cmd.trajectory.code();
    data[2] = cmd.drag_teach.code();
    data[3] = cmd.point_index;
    data[4..6].copy_from_slice(&cmd.package_name_index.to_be_bytes());
    data[6..8].copy_from_slice(&cmd.package_crc16.to_be_bytes());
    CanFrame::dlc8(ids::MOTION_CTRL_1, data)
}

/// 0x150 with only byte 0 set, as the SDK's `EmergencyStop(code)`: [`QuickStop::Stop`] lets
/// the arm sink slowly; [`QuickStop::Resume`] clears errors and drops motor power at once.
pub fn emergency_stop(code: QuickStop) -> CanFrame {
    motion_ctrl1(&MotionCtrl1 {
        quick_stop: code,
        ..MotionCtrl1::default()
    })
}

/// 0x151 motion control 2: mode selection, `speed_pct` in % (0-100). Byte 4 (offline
/// trajectory dwell) is 0. The demos resend this frame before every joint command.
pub fn motion_ctrl2(
    ctrl_mode: ControlMode,
    move_mode: MoveMode,
    speed_pct: u8,
    mit: MitMode,
    install: InstallPose,
) -> Result<CanFrame, EncodeError> {
    if !ctrl_mode.is_commandable() {
        return Err(EncodeError::NotCommandable { mode: ctrl_mode });
    }
    let speed = check_range("speed percentage", "%", speed_pct, 0, 100)?;
    let data = [
        ctrl_mode.code(),
        move_mode.code(),
        speed,
        mit.code(),
        0,
        install.code(),
        0,
        0,
    ];
    Ok(CanFrame::dlc8(ids::MOTION_CTRL_2, data))
}

/// Names of the six joint targets, for errors.
const JOINT_TARGET: [&str; 6] = [
    "joint 1 target",
    "joint 2 target",
    "joint 3 target",
    "joint 4 target",
    "joint 5 target",
    "joint 6 target",
];

/// 0x155-0x157 joint targets (MOVE J) from angles in rad, sent in that order.
///
/// Counts of 0.001 deg are `round(rad * 57295.7795)`, the SDK demos' factor (not Piper_ros's
/// 57324.840764, see [`super::units`]); each must fit an i32 (|q| < 37 480.96 rad). Joint
/// limits are not applied here (the SDK's optional `start_sdk_joint_limit` clamp has no
/// counterpart): checking them is the caller's job.
pub fn joint_targets(q_rad: [f64; 6]) -> Result<[CanFrame; 3], EncodeError> {
    let mut counts = [0i32; 6];
    for ((count, q), quantity) in counts.iter_mut().zip(q_rad).zip(JOINT_TARGET) {
        *count = to_counts(quantity, "rad", q, MILLIDEG_PER_RAD, i32::MIN, i32::MAX)?;
    }
    Ok(joint_target_counts(counts))
}

/// 0x155-0x157 joint targets from counts of 0.001 deg (the SDK's `JointCtrl`).
pub fn joint_target_counts(counts: [i32; 6]) -> [CanFrame; 3] {
    i32_triple_frames(ids::JOINT_TARGET_12, counts)
}

/// Names of the six flange-pose components, for errors.
const END_POSE: [&str; 6] = [
    "flange target x",
    "flange target y",
    "flange target z",
    "flange target rx",
    "flange target ry",
    "flange target rz",
];

/// 0x152-0x154 flange target (MOVE P / L / C): position in m (0.001 mm on the wire) and
/// fixed-axis X-Y-Z angles in rad (0.001 deg, same factor as joints), sent in that order.
pub fn end_pose_target(xyz_m: [f64; 3], rpy_rad: [f64; 3]) -> Result<[CanFrame; 3], EncodeError> {
    let [x, y, z] = xyz_m;
    let [rx, ry, rz] = rpy_rad;
    let fields = [
        (x, UM_PER_M, "m"),
        (y, UM_PER_M, "m"),
        (z, UM_PER_M, "m"),
        (rx, MILLIDEG_PER_RAD, "rad"),
        (ry, MILLIDEG_PER_RAD, "rad"),
        (rz, MILLIDEG_PER_RAD, "rad"),
    ];
    let mut counts = [0i32; 6];
    for ((count, (value, scale, unit)), quantity) in counts.iter_mut().zip(fields).zip(END_POSE) {
        *count = to_counts(quantity, unit, value, scale, i32::MIN, i32::MAX)?;
    }
    Ok(i32_triple_frames(ids::END_POSE_XY, counts))
}

/// 0x158 MOVE C point index: send after each 0x152-0x154 pose of a circular move.
pub fn move_c_point(point: MoveCPoint) -> CanFrame {
    CanFrame::dlc8(ids::MOVE_C_POINT, [point.code(), 0, 0, 0, 0, 0, 0, 0])
}

/// 0x159 gripper command.
///
/// `opening_m` is the total distance between the jaws in m (0.001 mm on the wire, >= 0);
/// `effort_nm` the gripping torque limit in N·m (0.001 N·m, 0-5 as the SDK accepts; Piper_ros
/// clamps to 0.5-3, which is a policy, not a wire limit); `set_zero` makes the current opening
/// the gripper zero (byte 7 = 0xAE).
pub fn gripper(
    opening_m: f64,
    effort_nm: f64,
    status: GripperCode,
    set_zero: bool,
) -> Result<CanFrame, EncodeError> {
    let opening = to_counts("gripper opening", "m", opening_m, UM_PER_M, 0, i32::MAX)?;
    let effort = to_counts("gripper effort", "N·m", effort_nm, MILLI, 0u16, 5_000)?;
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&opening.to_be_bytes());
    data[4..6].copy_from_slice(&effort.to_be_bytes());
    data[6] = status.code();
    data[7] = if set_zero { CONFIRM } else { 0 };
    Ok(CanFrame::dlc8(ids::GRIPPER_CTRL, data))
}

/// One joint's MIT command (0x15A-0x15F), in SI units; the arm needs 0x151 = MOVE M + 0xAD
/// before it. Each field is mapped linearly from its range onto an unsigned integer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitCommand {
    /// Target position in rad, within [`MitCommand::POS_RAD`].
    pub pos_rad: f64,
    /// Target velocity in rad/s, within [`MitCommand::VEL_RAD_S`].
    pub vel_rad_s: f64,
    /// Position gain (no unit given by the SDK; reference 10), within [`MitCommand::KP`].
    pub kp: f64,
    /// Velocity gain (reference 0.8), within [`MitCommand::KD`].
    pub kd: f64,
    /// Feed-forward torque in N·m, within [`MitCommand::TORQUE_NM`]; the SDK Q&A says the
    /// motor applies 4x the commanded value.
    pub torque_nm: f64,
}

impl MitCommand {
    /// Position range in rad (16 bits).
    pub const POS_RAD: (f64, f64) = (-12.5, 12.5);
    /// Velocity range in rad/s (12 bits).
    pub const VEL_RAD_S: (f64, f64) = (-45.0, 45.0);
    /// Position-gain range (12 bits).
    pub const KP: (f64, f64) = (0.0, 500.0);
    /// Velocity-gain range (12 bits).
    pub const KD: (f64, f64) = (-5.0, 5.0);
    /// Feed-forward torque range in N·m (8 bits). The SDK docstring says ±18 but its code
    /// maps ±8; the captured frames match ±8, which this codec uses.
    pub const TORQUE_NM: (f64, f64) = (-8.0, 8.0);
}

/// The SDK's `FloatToUint`: `int((x - min) * (2^bits - 1) / (max - min))`, truncating, with
/// `x` checked to lie in `[min, max]` (the SDK does not check; out-of-range values wrap).
fn mit_field(
    quantity: &'static str,
    unit: &'static str,
    value: f64,
    (min, max): (f64, f64),
    bits: u32,
) -> Result<u32, EncodeError> {
    if !value.is_finite() {
        return Err(EncodeError::NotFinite { quantity, value });
    }
    if !(min..=max).contains(&value) {
        return Err(EncodeError::OutOfRange {
            quantity,
            unit,
            value,
            min,
            max,
        });
    }
    let full_scale = f64::from((1u32 << bits) - 1);
    // In [0, full_scale] because value is in [min, max]; `as` truncates like Python's int().
    Ok(((value - min) * full_scale / (max - min)) as u32)
}

/// 0x159 + `joint` (0x15A-0x15F): one joint's MIT command, `joint` in 1..=6.
///
/// Packing (MSB first): pos 16 bits, vel 12, kp 12, kd 12, torque 8, then a 4-bit check
/// value = XOR of bytes 0-6, low nibble.
pub fn joint_mit(joint: u8, cmd: &MitCommand) -> Result<CanFrame, EncodeError> {
    let joint = check_motor(ids::JOINT_MIT_BASE + 1, joint, 6, "1..=6 (0x15A-0x15F)")?;
    let pos = mit_field("MIT position", "rad", cmd.pos_rad, MitCommand::POS_RAD, 16)?;
    let vel = mit_field(
        "MIT velocity",
        "rad/s",
        cmd.vel_rad_s,
        MitCommand::VEL_RAD_S,
        12,
    )?;
    let kp = mit_field("MIT kp", "", cmd.kp, MitCommand::KP, 12)?;
    let kd = mit_field("MIT kd", "", cmd.kd, MitCommand::KD, 12)?;
    let torque = mit_field("MIT torque", "N·m", cmd.torque_nm, MitCommand::TORQUE_NM, 8)?;
    // Every shifted value below is masked to 8 bits, so the casts keep all information.
    let byte = |v: u32| (v & 0xFF) as u8;
    let mut data = [
        byte(pos >> 8),
        byte(pos),
        byte(vel >> 4),
        byte(((vel & 0xF) << 4) | (kp >> 8)),
        byte(kp),
        byte(kd >> 4),
        byte(((kd & 0xF) << 4) | (torque >> 4)),
        byte((torque & 0xF) << 4),
    ];
    let check = data[..7].iter().fold(0u8, |acc, b| acc ^ b) & 0x0F;
    data[7] |= check;
    Ok(CanFrame::dlc8(ids::JOINT_MIT_BASE + u16::from(joint), data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_ctrl1_places_every_field() {
        let frame = motion_ctrl1(&MotionCtrl1 {
            quick_stop: QuickStop::Inactive,
            trajectory: TrajectoryCmd::TransferFinished,
            drag_teach: DragTeach::GoToStart,
            point_index: 0x2A,
            package_name_index: 0x1234,
            package_crc16: 0xBEEF,
        });
        assert_eq!(
            frame,
            CanFrame::dlc8(0x150, [0x00, 0x08, 0x07, 0x2A, 0x12, 0x34, 0xBE, 0xEF])
        );
    }

    #[test]
    fn motion_ctrl2_rejects_feedback_only_modes_and_speed_over_100() {
        let ok = |mode| {
            motion_ctrl2(
                mode,
                MoveMode::J,
                100,
                MitMode::PositionVelocity,
                InstallPose::Unchanged,
            )
        };
        assert_eq!(
            ok(ControlMode::Teach),
            Err(EncodeError::NotCommandable {
                mode: ControlMode::Teach
            })
        );
        assert!(ok(ControlMode::Standby).is_ok());
        let err = motion_ctrl2(
            ControlMode::Can,
            MoveMode::J,
            101,
            MitMode::Mit,
            InstallPose::Unchanged,
        );
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "speed percentage",
                ..
            })
        ));
    }

    #[test]
    fn joint_targets_reject_non_finite_and_i32_overflow_naming_the_joint() {
        let mut q = [0.0; 6];
        q[2] = f64::NAN;
        assert!(matches!(
            joint_targets(q),
            Err(EncodeError::NotFinite {
                quantity: "joint 3 target",
                ..
            })
        ));
        q[2] = 0.0;
        q[5] = 40_000.0;
        let err = joint_targets(q).unwrap_err();
        assert!(matches!(
            err,
            EncodeError::OutOfRange {
                quantity: "joint 6 target",
                unit: "rad",
                ..
            }
        ));
        assert!(
            err.to_string().contains("joint 6 target = 40000 rad"),
            "{err}"
        );
    }

    #[test]
    fn joint_targets_round_ties_to_even_like_python() {
        // An exact half count cannot be written in rad, so check the rounding function itself.
        assert_eq!(to_counts("t", "", 2.5, 1.0, i32::MIN, i32::MAX), Ok(2));
        assert_eq!(to_counts("t", "", -3.5, 1.0, i32::MIN, i32::MAX), Ok(-4));
    }

    #[test]
    fn gripper_rejects_negative_opening_and_effort_over_5_nm() {
        let err = gripper(-0.001, 1.0, GripperCode::Enable, false);
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "gripper opening",
                ..
            })
        ));
        let err = gripper(0.01, 5.001, GripperCode::Enable, false);
        assert!(
            matches!(err, Err(EncodeError::OutOfRange { quantity: "gripper effort", max, .. }) if max == 5.0)
        );
        assert!(gripper(0.01, 5.0, GripperCode::Enable, false).is_ok());
    }

    #[test]
    fn motor_numbers_are_checked_per_frame() {
        assert!(enable(0, true).is_err());
        assert!(enable(8, true).is_err());
        assert!(enable(7, true).is_ok());
        assert!(enable(0xFF, false).is_ok());
        assert_eq!(
            query_motor_limits(7, MotorLimitQuery::MaxAcceleration),
            Err(EncodeError::InvalidMotor {
                id: 0x472,
                motor: 7,
                allowed: "1..=6"
            })
        );
        assert!(joint_config(7, false, None, true).is_ok());
        assert!(set_motor_limits(7, None, None, None).is_err());
        assert!(
            joint_mit(
                0,
                &MitCommand {
                    pos_rad: 0.0,
                    vel_rad_s: 0.0,
                    kp: 10.0,
                    kd: 0.8,
                    torque_nm: 0.0
                }
            )
            .is_err()
        );
    }

    #[test]
    fn mit_fields_outside_their_range_are_rejected() {
        let base = MitCommand {
            pos_rad: 0.0,
            vel_rad_s: 0.0,
            kp: 10.0,
            kd: 0.8,
            torque_nm: 0.0,
        };
        let err = joint_mit(
            1,
            &MitCommand {
                torque_nm: 8.5,
                ..base
            },
        );
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "MIT torque",
                ..
            })
        ));
        let err = joint_mit(
            1,
            &MitCommand {
                kp: f64::INFINITY,
                ..base
            },
        );
        assert!(matches!(
            err,
            Err(EncodeError::NotFinite {
                quantity: "MIT kp",
                ..
            })
        ));
        // The ends of every range encode to 0 and full scale.
        let low = joint_mit(
            1,
            &MitCommand {
                pos_rad: -12.5,
                vel_rad_s: -45.0,
                kp: 0.0,
                kd: -5.0,
                torque_nm: -8.0,
            },
        )
        .unwrap();
        assert_eq!(&low.data[..7], &[0; 7]);
        let high = joint_mit(
            1,
            &MitCommand {
                pos_rad: 12.5,
                vel_rad_s: 45.0,
                kp: 500.0,
                kd: 5.0,
                torque_nm: 8.0,
            },
        )
        .unwrap();
        assert_eq!(&high.data[..7], &[0xFF; 7]);
        // Torque low nibble 0xF, then the XOR of seven 0xFF bytes, low nibble 0xF.
        assert_eq!(high.data[7], 0xFF);
    }

    #[test]
    fn limit_fields_reserve_the_no_change_marker() {
        // 3276.7 deg would encode as 0x7FFF, which means "no change": rejected.
        let err = set_motor_limits(1, Some(3276.7_f64.to_radians()), None, None);
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "max angle limit",
                ..
            })
        ));
        let err = set_motor_limits(1, None, None, Some(3.001));
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "max joint speed",
                ..
            })
        ));
        let err = joint_config(1, false, Some(5.01), false);
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "max joint acceleration",
                ..
            })
        ));
        let err = end_limits(&EndLimits {
            max_linear_vel_m_s: Some(32.767),
            ..EndLimits::default()
        });
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "max linear velocity",
                ..
            })
        ));
    }

    #[test]
    fn collision_levels_above_8_are_rejected() {
        let err = collision_levels([0, 0, 0, 9, 0, 0]);
        assert!(matches!(
            err,
            Err(EncodeError::OutOfRange {
                quantity: "collision level of joint 4",
                ..
            })
        ));
    }

    #[test]
    fn param_config_defaults_to_an_invalid_payload_byte() {
        assert_eq!(
            param_config(&ParamCommand::default()).data,
            [0, 0, 0, 0, 3, 0, 0, 0]
        );
        let on = param_config(&ParamCommand {
            feedback_48x: Feedback48x::On,
            ..ParamCommand::default()
        });
        assert_eq!(on.data[2], 0x02);
    }

    #[test]
    fn gripper_teach_params_check_their_ranges() {
        assert!(gripper_teach_params(99, GripperStroke::Small70Mm, 1).is_err());
        assert!(gripper_teach_params(200, GripperStroke::Large100Mm, 11).is_err());
        assert!(gripper_teach_params(200, GripperStroke::Large100Mm, 10).is_ok());
    }
}
