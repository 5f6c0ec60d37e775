//! Arm -> host encoders: the frames the PiPER firmware puts on the bus, byte-exact, for the
//! simulated arm ([`crate::sim`]). Each is the inverse of [`super::decode`] (tested to
//! round-trip through it); layouts from piper.md section 4.

use super::command::to_counts;
use super::feedback::{
    ArmStatus, DriverHighSpeed, DriverLowSpeed, DriverStatusBits, GripperFeedback,
    GripperStatusBits, MotorLimits,
};
use super::units::{CENTI, DECI, DECIDEG_PER_RAD, MILLI, MILLIDEG_PER_RAD, UM_PER_M};
use super::{CanFrame, EncodeError, ids};

/// Bits 0-5 of a byte from six joint flags, joint 1 first.
fn joint_bits(flags: [bool; 6]) -> u8 {
    flags.iter().enumerate().fold(
        0u8,
        |acc, (bit, on)| if *on { acc | (1 << bit) } else { acc },
    )
}

fn i32_pair(first: i32, second: i32) -> [u8; 8] {
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&first.to_be_bytes());
    data[4..].copy_from_slice(&second.to_be_bytes());
    data
}

impl GripperStatusBits {
    /// The byte 6 of 0x2A8 these bits make.
    pub const fn to_byte(&self) -> u8 {
        (self.under_voltage as u8)
            | (self.motor_over_temp as u8) << 1
            | (self.driver_over_current as u8) << 2
            | (self.driver_over_temp as u8) << 3
            | (self.sensor_fault as u8) << 4
            | (self.driver_error as u8) << 5
            | (self.enabled as u8) << 6
            | (self.homed as u8) << 7
    }
}

impl DriverStatusBits {
    /// The byte 5 of 0x261-0x266 these bits make.
    pub const fn to_byte(&self) -> u8 {
        (self.under_voltage as u8)
            | (self.motor_over_temp as u8) << 1
            | (self.driver_over_current as u8) << 2
            | (self.driver_over_temp as u8) << 3
            | (self.collision as u8) << 4
            | (self.driver_error as u8) << 5
            | (self.enabled as u8) << 6
            | (self.stall as u8) << 7
    }
}

/// 0x2A1 arm status (piper.md section 4.1).
pub fn arm_status(status: &ArmStatus) -> CanFrame {
    CanFrame::dlc8(
        ids::ARM_STATUS,
        [
            status.control_mode.code(),
            status.status.code(),
            status.move_mode.code(),
            status.teach.code(),
            status.motion.code(),
            status.trajectory_point,
            joint_bits(status.joint_limit_exceeded),
            joint_bits(status.joint_comm_fault),
        ],
    )
}

/// Names of the six measured joint angles, for errors.
const JOINT_FB: [&str; 6] = [
    "joint 1 angle",
    "joint 2 angle",
    "joint 3 angle",
    "joint 4 angle",
    "joint 5 angle",
    "joint 6 angle",
];

/// 0x2A5-0x2A7 measured joint angles in rad (0.001 deg on the wire, the SDK factor of
/// [`super::units::MILLIDEG_PER_RAD`]), in that order.
pub fn joint_angles(q_rad: [f64; 6]) -> Result<[CanFrame; 3], EncodeError> {
    let mut c = [0i32; 6];
    for ((count, q), quantity) in c.iter_mut().zip(q_rad).zip(JOINT_FB) {
        *count = to_counts(quantity, "rad", q, MILLIDEG_PER_RAD, i32::MIN, i32::MAX)?;
    }
    Ok([
        CanFrame::dlc8(ids::JOINT_FB_12, i32_pair(c[0], c[1])),
        CanFrame::dlc8(ids::JOINT_FB_12 + 1, i32_pair(c[2], c[3])),
        CanFrame::dlc8(ids::JOINT_FB_12 + 2, i32_pair(c[4], c[5])),
    ])
}

/// 0x2A2-0x2A4 flange pose: position in m (0.001 mm), fixed-axis X-Y-Z angles in rad
/// (0.001 deg), in that order (piper.md section 4.2).
pub fn end_pose(xyz_m: [f64; 3], rpy_rad: [f64; 3]) -> Result<[CanFrame; 3], EncodeError> {
    let len = |q, v| to_counts(q, "m", v, UM_PER_M, i32::MIN, i32::MAX);
    let ang = |q, v| to_counts(q, "rad", v, MILLIDEG_PER_RAD, i32::MIN, i32::MAX);
    Ok([
        CanFrame::dlc8(
            ids::END_POSE_FB_XY,
            i32_pair(len("flange x", xyz_m[0])?, len("flange y", xyz_m[1])?),
        ),
        CanFrame::dlc8(
            ids::END_POSE_FB_Z_RX,
            i32_pair(len("flange z", xyz_m[2])?, ang("flange rx", rpy_rad[0])?),
        ),
        CanFrame::dlc8(
            ids::END_POSE_FB_RY_RZ,
            i32_pair(ang("flange ry", rpy_rad[1])?, ang("flange rz", rpy_rad[2])?),
        ),
    ])
}

/// 0x2A8 gripper feedback (piper.md section 4.3): opening in m (0.001 mm, i32), effort in
/// N·m (0.001 N·m, i16).
pub fn gripper_feedback(fb: &GripperFeedback) -> Result<CanFrame, EncodeError> {
    let opening = to_counts(
        "gripper opening",
        "m",
        fb.opening_m,
        UM_PER_M,
        i32::MIN,
        i32::MAX,
    )?;
    let effort = to_counts(
        "gripper effort",
        "N·m",
        fb.effort_nm,
        MILLI,
        i16::MIN,
        i16::MAX,
    )?;
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&opening.to_be_bytes());
    data[4..6].copy_from_slice(&effort.to_be_bytes());
    data[6] = fb.status.to_byte();
    Ok(CanFrame::dlc8(ids::GRIPPER_FB, data))
}

/// A joint number in 1..=6, or the error naming the frame.
fn check_joint(id: u16, joint: u8) -> Result<u16, EncodeError> {
    if (1..=6).contains(&joint) {
        Ok(u16::from(joint))
    } else {
        Err(EncodeError::InvalidMotor {
            id,
            motor: joint,
            allowed: "1..=6",
        })
    }
}

/// 0x251-0x256 high-speed driver info of one joint (piper.md section 4.4): speed in rad/s
/// (0.001 rad/s, i16), phase current in A (0.001 A, i16, signed as the SDK decodes it), the
/// raw position count as given.
pub fn driver_high_speed(info: &DriverHighSpeed) -> Result<CanFrame, EncodeError> {
    let joint = check_joint(ids::DRIVER_HIGH_SPEED_BASE + 1, info.joint)?;
    let speed = to_counts(
        "motor speed",
        "rad/s",
        info.speed_rad_s,
        MILLI,
        i16::MIN,
        i16::MAX,
    )?;
    let current = to_counts(
        "phase current",
        "A",
        info.current_a,
        MILLI,
        i16::MIN,
        i16::MAX,
    )?;
    let mut data = [0u8; 8];
    data[..2].copy_from_slice(&speed.to_be_bytes());
    data[2..4].copy_from_slice(&current.to_be_bytes());
    data[4..].copy_from_slice(&info.position_raw.to_be_bytes());
    Ok(CanFrame::dlc8(ids::DRIVER_HIGH_SPEED_BASE + joint, data))
}

/// 0x261-0x266 low-speed driver info of one joint (piper.md section 4.5): bus voltage in V
/// (0.1 V, u16), temperatures in °C, status bits, bus current in A (0.001 A, u16).
pub fn driver_low_speed(info: &DriverLowSpeed) -> Result<CanFrame, EncodeError> {
    let joint = check_joint(ids::DRIVER_LOW_SPEED_BASE + 1, info.joint)?;
    let voltage = to_counts("bus voltage", "V", info.bus_voltage_v, DECI, 0u16, u16::MAX)?;
    let current = to_counts(
        "bus current",
        "A",
        info.bus_current_a,
        MILLI,
        0u16,
        u16::MAX,
    )?;
    let mut data = [0u8; 8];
    data[..2].copy_from_slice(&voltage.to_be_bytes());
    data[2..4].copy_from_slice(&info.driver_temp_c.to_be_bytes());
    data[4..5].copy_from_slice(&info.motor_temp_c.to_be_bytes());
    data[5] = info.status.to_byte();
    data[6..].copy_from_slice(&current.to_be_bytes());
    Ok(CanFrame::dlc8(ids::DRIVER_LOW_SPEED_BASE + joint, data))
}

/// 0x473 reply to a 0x472 angle/speed query (piper.md section 4.6): angles in rad (0.1 deg,
/// i16), max speed in rad/s (0.001 rad/s, u16).
pub fn motor_limits_reply(limits: &MotorLimits) -> Result<CanFrame, EncodeError> {
    check_joint(ids::MOTOR_LIMIT_REPLY, limits.motor)?;
    let angle = |q, v| to_counts(q, "rad", v, DECIDEG_PER_RAD, i16::MIN, i16::MAX);
    let max = angle("max angle limit", limits.max_angle_rad)?;
    let min = angle("min angle limit", limits.min_angle_rad)?;
    let speed = to_counts(
        "max joint speed",
        "rad/s",
        limits.max_speed_rad_s,
        MILLI,
        0u16,
        u16::MAX,
    )?;
    let mut data = [0u8; 8];
    data[0] = limits.motor;
    data[1..3].copy_from_slice(&max.to_be_bytes());
    data[3..5].copy_from_slice(&min.to_be_bytes());
    data[5..7].copy_from_slice(&speed.to_be_bytes());
    Ok(CanFrame::dlc8(ids::MOTOR_LIMIT_REPLY, data))
}

/// 0x47C reply to a 0x472 acceleration query: max acceleration in rad/s² (0.01 rad/s², the
/// unit the decoder uses, see [`super::Feedback::MotorMaxAccel`]).
pub fn motor_accel_reply(motor: u8, max_accel_rad_s2: f64) -> Result<CanFrame, EncodeError> {
    check_joint(ids::MOTOR_ACCEL_REPLY, motor)?;
    let accel = to_counts(
        "max joint acceleration",
        "rad/s²",
        max_accel_rad_s2,
        CENTI,
        0u16,
        u16::MAX,
    )?;
    let mut data = [0u8; 8];
    data[0] = motor;
    data[1..3].copy_from_slice(&accel.to_be_bytes());
    Ok(CanFrame::dlc8(ids::MOTOR_ACCEL_REPLY, data))
}

/// 0x47B reply to a 0x477 collision-level query: the levels of joints 1-6 (0 = off).
pub fn collision_levels_reply(levels: [u8; 6]) -> CanFrame {
    let [a, b, c, d, e, f] = levels;
    CanFrame::dlc8(ids::COLLISION_REPLY, [a, b, c, d, e, f, 0, 0])
}

/// 0x476 acknowledgement of a 0x47x setting (byte 0 = low byte of `acked_id`, byte 1 = 0x01
/// if a 0x475 set-zero succeeded).
pub fn setting_ack(acked_id: u16, zero_set_ok: bool) -> CanFrame {
    let [_, low] = acked_id.to_be_bytes();
    CanFrame::dlc8(
        ids::SETTING_ACK,
        [low, u8::from(zero_set_ok), 0, 0, 0, 0, 0, 0],
    )
}

/// 0x4AF firmware-version reply: the 8 ASCII bytes of `version` (e.g. `"S-V1.6-3"`) in one
/// frame, padded with 0. The SDK concatenates 0x4AF replies and searches for "S-V" (piper.md
/// section 3.9); the real framing is not documented, one frame is the simplest that parses.
pub fn firmware_version_reply(version: &str) -> CanFrame {
    let mut data = [0u8; 8];
    for (byte, src) in data.iter_mut().zip(version.bytes()) {
        *byte = src;
    }
    CanFrame::dlc8(ids::FIRMWARE_VERSION, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::codes::{ArmStatusCode, ControlMode, DragTeach, MotionStatus, MoveMode};
    use crate::protocol::{Feedback, decode};

    #[test]
    fn arm_status_round_trips_with_every_bit() {
        let status = ArmStatus {
            control_mode: ControlMode::Can,
            status: ArmStatusCode::Collision,
            move_mode: MoveMode::J,
            teach: DragTeach::Off,
            motion: MotionStatus::NotReached,
            trajectory_point: 9,
            joint_limit_exceeded: [true, false, false, false, false, true],
            joint_comm_fault: [false, true, false, true, false, false],
        };
        let frame = arm_status(&status);
        assert_eq!(frame.data, [0x01, 0x07, 0x01, 0x00, 0x01, 9, 0x21, 0x0A]);
        assert_eq!(decode(&frame), Ok(Feedback::ArmStatus(status)));
    }

    #[test]
    fn joint_angles_round_trip_and_match_the_command_layout() {
        let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
        let frames = joint_angles(q).unwrap();
        // Same counts as the captured JointCtrl vector (piper.md section 8), IDs 0x2A5-0x2A7.
        assert_eq!(frames[0].id, 0x2A5);
        assert_eq!(
            frames[0].data,
            [0x00, 0x00, 0x16, 0x62, 0xFF, 0xFF, 0xD3, 0x3D]
        );
        assert_eq!(
            frames[2].data,
            [0x00, 0x00, 0x6F, 0xE8, 0xFF, 0xFF, 0x79, 0xB7]
        );
        let mut back = [f64::NAN; 6];
        for f in frames {
            let Ok(Feedback::JointAngles {
                first_joint,
                angles_rad,
            }) = decode(&f)
            else {
                panic!("0x{:03X} not joint angles", f.id)
            };
            let i = usize::from(first_joint - 1);
            back[i..i + 2].copy_from_slice(&angles_rad);
        }
        for (a, b) in q.iter().zip(back) {
            assert!((a - b).abs() < 1e-5);
        }
        assert!(joint_angles([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn end_pose_round_trips() {
        let frames = end_pose([0.057, -0.01, 0.215], [0.0, 1.4835, -0.5]).unwrap();
        let decoded: Vec<Feedback> = frames.iter().map(|f| decode(f).unwrap()).collect();
        match decoded.as_slice() {
            [
                Feedback::EndPoseXy { x_m, y_m },
                Feedback::EndPoseZRx { z_m, rx_rad },
                Feedback::EndPoseRyRz { ry_rad, rz_rad },
            ] => {
                assert!((x_m - 0.057).abs() < 1e-9 && (y_m + 0.01).abs() < 1e-9);
                assert!((z_m - 0.215).abs() < 1e-9 && rx_rad.abs() < 1e-9);
                assert!((ry_rad - 1.4835).abs() < 1e-5 && (rz_rad + 0.5).abs() < 1e-5);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn gripper_and_driver_frames_round_trip() {
        let g = GripperFeedback {
            opening_m: 0.035,
            effort_nm: -0.1,
            status: GripperStatusBits {
                enabled: true,
                homed: true,
                under_voltage: true,
                ..GripperStatusBits::default()
            },
        };
        let frame = gripper_feedback(&g).unwrap();
        assert_eq!(frame.data, [0, 0, 0x88, 0xB8, 0xFF, 0x9C, 0xC1, 0]);
        assert_eq!(decode(&frame), Ok(Feedback::Gripper(g)));

        let hs = DriverHighSpeed {
            joint: 4,
            speed_rad_s: -1.25,
            current_a: 2.5,
            position_raw: -1234,
        };
        let frame = driver_high_speed(&hs).unwrap();
        assert_eq!(frame.id, 0x254);
        assert_eq!(decode(&frame), Ok(Feedback::DriverHighSpeed(hs)));

        // The decoder's own test vector (feedback.rs), encoded back.
        let ls = DriverLowSpeed {
            joint: 3,
            bus_voltage_v: 24.0,
            driver_temp_c: -2,
            motor_temp_c: -5,
            status: DriverStatusBits::from_byte(0x94),
            bus_current_a: 1.5,
        };
        let frame = driver_low_speed(&ls).unwrap();
        assert_eq!(
            (frame.id, frame.data),
            (0x263, [0x00, 0xF0, 0xFF, 0xFE, 0xFB, 0x94, 0x05, 0xDC])
        );
        assert_eq!(decode(&frame), Ok(Feedback::DriverLowSpeed(ls)));
        assert!(driver_low_speed(&DriverLowSpeed { joint: 7, ..ls }).is_err());
    }

    #[test]
    fn status_bits_survive_every_byte() {
        for b in 0..=u8::MAX {
            assert_eq!(DriverStatusBits::from_byte(b).to_byte(), b);
            assert_eq!(GripperStatusBits::from_byte(b).to_byte(), b);
        }
    }

    #[test]
    fn replies_round_trip() {
        let frame = motor_limits_reply(&MotorLimits {
            motor: 1,
            max_angle_rad: 150f64.to_radians(),
            min_angle_rad: -150f64.to_radians(),
            max_speed_rad_s: 3.0,
        })
        .unwrap();
        // Same bytes as the 0x474 capture MotorAngleLimitMaxSpdSet(1, 1500, -1500, 3000).
        assert_eq!(frame.data, [0x01, 0x05, 0xDC, 0xFA, 0x24, 0x0B, 0xB8, 0x00]);
        let Ok(Feedback::MotorLimits(m)) = decode(&frame) else {
            panic!("not limits")
        };
        assert!((m.max_angle_rad - 150f64.to_radians()).abs() < 1e-9);
        assert!((m.max_speed_rad_s - 3.0).abs() < 1e-12);

        let frame = motor_accel_reply(2, 3.0).unwrap();
        assert_eq!(
            decode(&frame),
            Ok(Feedback::MotorMaxAccel {
                motor: 2,
                max_accel_rad_s2: 3.0
            })
        );
        assert_eq!(
            decode(&collision_levels_reply([1, 2, 3, 4, 5, 6])),
            Ok(Feedback::CollisionLevels {
                levels: [1, 2, 3, 4, 5, 6]
            })
        );
        assert_eq!(
            decode(&setting_ack(0x475, true)),
            Ok(Feedback::SettingAck {
                acked_id: 0x475,
                zero_set_ok: true
            })
        );
        assert_eq!(firmware_version_reply("S-V1.6-3").payload(), b"S-V1.6-3");
    }
}
