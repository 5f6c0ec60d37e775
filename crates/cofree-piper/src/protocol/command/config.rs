//! Configuration and parameter frames: enable, limits, joint and end-effector settings,
//! collision levels, parameter queries, linkage, teach pendant, firmware version, homing.

use super::*;

/// 0x471 motor enable / disable.
///
/// `motor`: 1-6 one joint, 7 all six joints, 0xFF all joints and the gripper. The SDK
/// docstrings call 7 "gripper", but its `EnableArm()` defaults to 7 for the whole arm and the
/// enable sequence confirms all six joints on 0x261-0x266; this codec documents 7 as all
/// joints. Disabling removes motor power at once (the arm falls).
pub fn enable(motor: u8, enable: bool) -> Result<CanFrame, EncodeError> {
    if motor != 0xFF {
        check_motor(
            ids::MOTOR_ENABLE,
            motor,
            7,
            "1..=6, 7 = all joints, 0xFF = all + gripper",
        )?;
    }
    let flag = if enable { 0x02 } else { 0x01 };
    Ok(CanFrame::dlc8(
        ids::MOTOR_ENABLE,
        [motor, flag, 0, 0, 0, 0, 0, 0],
    ))
}

/// 0x472 query one motor (1..=6): angle limits + max speed (reply 0x473) or max acceleration
/// (reply 0x47C).
pub fn query_motor_limits(motor: u8, query: MotorLimitQuery) -> Result<CanFrame, EncodeError> {
    let motor = check_motor(ids::MOTOR_LIMIT_QUERY, motor, 6, "1..=6")?;
    Ok(CanFrame::dlc8(
        ids::MOTOR_LIMIT_QUERY,
        [motor, query.code(), 0, 0, 0, 0, 0, 0],
    ))
}

/// 0x474 set one motor's (1..=6) angle limits in rad (0.1 deg on the wire) and max speed in
/// rad/s (0.001 rad/s, 0-3); `None` leaves a field unchanged (0x7FFF, firmware >= V1.5-2).
pub fn set_motor_limits(
    motor: u8,
    max_angle_rad: Option<f64>,
    min_angle_rad: Option<f64>,
    max_speed_rad_s: Option<f64>,
) -> Result<CanFrame, EncodeError> {
    let motor = check_motor(ids::MOTOR_LIMIT_SET, motor, 6, "1..=6")?;
    let angle = |quantity, value: Option<f64>| {
        value.map_or(Ok(NO_CHANGE.to_be_bytes()), |v| {
            // i16 counts; 0x7FFF is reserved for "no change".
            to_counts(quantity, "rad", v, DECIDEG_PER_RAD, i16::MIN, i16::MAX - 1)
                .map(i16::to_be_bytes)
        })
    };
    let max_angle = angle("max angle limit", max_angle_rad)?;
    let min_angle = angle("min angle limit", min_angle_rad)?;
    let speed = optional_u16("max joint speed", "rad/s", max_speed_rad_s, MILLI, 3_000)?;
    let mut data = [0u8; 8];
    data[0] = motor;
    data[1..3].copy_from_slice(&max_angle);
    data[3..5].copy_from_slice(&min_angle);
    data[5..7].copy_from_slice(&speed.to_be_bytes());
    Ok(CanFrame::dlc8(ids::MOTOR_LIMIT_SET, data))
}

/// 0x475 joint config of motor 1..=6 (7 = all): set the current position as zero, apply a
/// max acceleration in rad/s² (0.01 rad/s² on the wire, 0-5; `None` = unchanged), clear
/// the joint error. The arm acks on 0x476.
pub fn joint_config(
    motor: u8,
    set_zero: bool,
    max_accel_rad_s2: Option<f64>,
    clear_error: bool,
) -> Result<CanFrame, EncodeError> {
    let motor = check_motor(ids::JOINT_CONFIG, motor, 7, "1..=6, 7 = all joints")?;
    let accel = optional_u16(
        "max joint acceleration",
        "rad/s²",
        max_accel_rad_s2,
        CENTI,
        500,
    )?;
    let mut data = [0u8; 8];
    data[0] = motor;
    data[1] = if set_zero { CONFIRM } else { 0 };
    data[2] = if max_accel_rad_s2.is_some() {
        CONFIRM
    } else {
        0
    };
    data[3..5].copy_from_slice(&accel.to_be_bytes());
    data[5] = if clear_error { CONFIRM } else { 0 };
    Ok(CanFrame::dlc8(ids::JOINT_CONFIG, data))
}

/// 0x479 end-effector limits, each `None` = unchanged (0x7FFF), else 0.001 of the SI unit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EndLimits {
    /// Max linear velocity in m/s.
    pub max_linear_vel_m_s: Option<f64>,
    /// Max angular velocity in rad/s.
    pub max_angular_vel_rad_s: Option<f64>,
    /// Max linear acceleration in m/s².
    pub max_linear_acc_m_s2: Option<f64>,
    /// Max angular acceleration in rad/s².
    pub max_angular_acc_rad_s2: Option<f64>,
}

/// 0x479 set end-effector velocity/acceleration limits.
pub fn end_limits(limits: &EndLimits) -> Result<CanFrame, EncodeError> {
    let fields = [
        ("max linear velocity", "m/s", limits.max_linear_vel_m_s),
        (
            "max angular velocity",
            "rad/s",
            limits.max_angular_vel_rad_s,
        ),
        (
            "max linear acceleration",
            "m/s²",
            limits.max_linear_acc_m_s2,
        ),
        (
            "max angular acceleration",
            "rad/s²",
            limits.max_angular_acc_rad_s2,
        ),
    ];
    let mut data = [0u8; 8];
    for (chunk, (quantity, unit, value)) in data.chunks_exact_mut(2).zip(fields) {
        let count = optional_u16(quantity, unit, value, MILLI, NO_CHANGE_MINUS_1)?;
        chunk.copy_from_slice(&count.to_be_bytes());
    }
    Ok(CanFrame::dlc8(ids::END_LIMITS_SET, data))
}

/// Names of the six collision levels, for errors.
const COLLISION_LEVEL: [&str; 6] = [
    "collision level of joint 1",
    "collision level of joint 2",
    "collision level of joint 3",
    "collision level of joint 4",
    "collision level of joint 5",
    "collision level of joint 6",
];

/// 0x47A collision-protection level of joints 1-6, each 0-8 (0 = detection off; which end of
/// 1-8 is most sensitive is not documented). Read back with 0x477 -> 0x47B.
pub fn collision_levels(levels: [u8; 6]) -> Result<CanFrame, EncodeError> {
    let mut data = [0u8; 8];
    for ((byte, level), quantity) in data.iter_mut().zip(levels).zip(COLLISION_LEVEL) {
        *byte = check_range(quantity, "", level, 0, 8)?;
    }
    Ok(CanFrame::dlc8(ids::COLLISION_SET, data))
}

/// 0x477 parameter query / configuration; `Default` is an all-"nothing" frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamCommand {
    /// Byte 0: what to query, if anything.
    pub query: Option<ParamQuery>,
    /// Byte 1: what to reset to factory defaults, if anything.
    pub reset: Option<ParamReset>,
    /// Byte 2: periodic 0x481-0x486 feedback.
    pub feedback_48x: Feedback48x,
    /// Bytes 3-4: payload class to apply (byte 3 = 0xAE), if any; `None` sends byte 4 = 0x03
    /// ("invalid") as the SDK does.
    pub payload: Option<Payload>,
}

impl Default for ParamCommand {
    fn default() -> Self {
        Self {
            query: None,
            reset: None,
            feedback_48x: Feedback48x::NoChange,
            payload: None,
        }
    }
}

/// 0x477 parameter query / configuration (collision-level query, factory resets, 0x48x
/// feedback on/off, payload).
pub fn param_config(cmd: &ParamCommand) -> CanFrame {
    let (apply_payload, payload) = cmd.payload.map_or((0, 0x03), |p| (CONFIRM, p.code()));
    let data = [
        cmd.query.map_or(0, ParamQuery::code),
        cmd.reset.map_or(0, ParamReset::code),
        cmd.feedback_48x.code(),
        apply_payload,
        payload,
        0,
        0,
        0,
    ];
    CanFrame::dlc8(ids::PARAM_CONFIG, data)
}

/// 0x470 linkage role and ID offsets. A teach-input (master) arm ignores control frames, and
/// going back to follower needs a power cycle.
pub fn linkage_config(
    role: LinkageRole,
    feedback_offset: IdOffset,
    control_offset: IdOffset,
    target_offset: IdOffset,
) -> CanFrame {
    let data = [
        role.code(),
        feedback_offset.code(),
        control_offset.code(),
        target_offset.code(),
        0,
        0,
        0,
        0,
    ];
    CanFrame::dlc8(ids::LINKAGE_CONFIG, data)
}

/// 0x47D gripper / teach-pendant parameters (firmware >= V1.5-2): teach-pendant stroke scale
/// in % (100-200, master arm only), max stroke, teach-pendant friction (1-10, >= V1.5-8).
pub fn gripper_teach_params(
    teach_stroke_pct: u8,
    max_stroke: GripperStroke,
    friction: u8,
) -> Result<CanFrame, EncodeError> {
    let stroke = check_range(
        "teach-pendant stroke scale",
        "%",
        teach_stroke_pct,
        100,
        200,
    )?;
    let friction = check_range("teach-pendant friction", "", friction, 1, 10)?;
    Ok(CanFrame::dlc8(
        ids::GRIPPER_TEACH_SET,
        [stroke, max_stroke.code(), friction, 0, 0, 0, 0, 0],
    ))
}

/// 0x4AF firmware-version request (the reply text starts at "S-V", e.g. "S-V1.6-3").
pub fn firmware_version_request() -> CanFrame {
    CanFrame::dlc8(ids::FIRMWARE_VERSION, [0x01, 0, 0, 0, 0, 0, 0, 0])
}

/// 0x191 master-arm go-home request (firmware >= V1.7-4).
pub fn master_home(mode: MasterHome) -> CanFrame {
    let [a, b, c] = mode.bytes();
    CanFrame::dlc8(ids::MASTER_HOME, [a, b, c, 0, 0, 0, 0, 0])
}
