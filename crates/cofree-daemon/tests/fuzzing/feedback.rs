//! Fuzz target `feedback`: the PiPER arm -> host decoder ([`CanFrame::new`] + [`decode`], the
//! driver's frame dispatch) on arbitrary CAN IDs and payloads, and the firmware-side encoders
//! (`feedback_encode`) on arbitrary values.
//!
//! Input format (`check_bytes`): byte 0 selects the mode.
//! - Even: frames, 11 bytes each: CAN ID (u16 little-endian, any value), DLC (low 4 bits,
//!   0..=15), 8 data bytes. Each frame is built and decoded; the valid ones then go, in
//!   order, through a [`PiperDriver`]'s `poll` (what the daemon does with a received burst).
//! - Odd: encoder calls, each one selector byte then the arguments as raw little-endian
//!   f64 / integers (any bit pattern: NaN, infinities, out-of-range values).
//!
//! Properties: nothing panics; `CanFrame::new` fails exactly for IDs above 0x7FF and more than
//! 8 bytes; a decoding error is true of the frame; every decoded frame encodes back to the
//! same bytes (its unused bytes zero) and decodes again to the same value, bit for bit; the
//! driver counts every frame as decoded, unknown or undecodable and keeps the decoded joint
//! angles; an encoder fails exactly for non-finite values, counts that do not fit the field
//! and motor numbers outside 1..=6, and otherwise gives frames that decode within half a
//! count of its arguments and re-encode to the same bytes.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use cofree_daemon::piper::protocol::codes::{
    ArmStatusCode, ControlMode, DragTeach, MotionStatus, MoveMode,
};
use cofree_daemon::piper::protocol::feedback_encode as enc;
use cofree_daemon::piper::protocol::units::{
    CENTI, DECI, DECIDEG_PER_RAD, MILLI, MILLIDEG_PER_RAD, UM_PER_M,
};
use cofree_daemon::piper::protocol::{
    ArmStatus, DriverHighSpeed, DriverLowSpeed, GripperFeedback, MotorLimits,
};
use cofree_daemon::piper::{
    CanFrame, CanTransport, DecodeError, DriverConfig, EncodeError, Feedback, FrameError,
    PiperDriver, TransportError, decode,
};

use super::engine::{EDGE_F64, Rng, Target, mutate_bytes};

/// Bytes of one frame record.
pub const FRAME_LEN: usize = 11;
/// Most records an input holds (longer inputs are cut).
pub const MAX_RECORDS: usize = 64;

/// A CAN bus carrying the fuzzed frames to the driver (what the arm "sent").
struct Burst(VecDeque<CanFrame>);

impl CanTransport for Burst {
    fn send(&mut self, _frame: &CanFrame) -> Result<(), TransportError> {
        Ok(())
    }
    fn recv(&mut self, _timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        Ok(self.0.pop_front())
    }
    fn name(&self) -> &str {
        "fuzz"
    }
}

/// `frame` with the data bytes from `from` on set to 0 (the encoders' unused bytes).
fn zeroed_from(frame: &CanFrame, from: usize) -> CanFrame {
    let mut f = *frame;
    for b in &mut f.data[from..] {
        *b = 0;
    }
    f
}

fn same(
    what: &str,
    frame: &CanFrame,
    expected: &CanFrame,
    got: Result<CanFrame, EncodeError>,
) -> Result<(), String> {
    match got {
        Ok(g) if g == *expected => Ok(()),
        Ok(g) => Err(format!(
            "{what}: frame {frame:?} decodes to a value that encodes to {g:?}, expected {expected:?}"
        )),
        Err(e) => Err(format!(
            "{what}: frame {frame:?} decodes to a value the encoder refuses: {e}"
        )),
    }
}

/// Re-encodes a decoded frame; `Ok` if it gives the frame back (unused bytes zero) and that
/// decodes to the same value.
fn round_trip(frame: &CanFrame, fb: &Feedback) -> Result<(), String> {
    let d = &frame.data;
    let pick = |frames: Result<[CanFrame; 3], EncodeError>, i: usize| frames.map(|f| f[i]);
    let checked = match *fb {
        Feedback::ArmStatus(s) => {
            // bytes 6 and 7 carry six joint flags in bits 0-5; bits 6 and 7 mean nothing
            let mut canonical = *frame;
            canonical.data[6] &= 0x3F;
            canonical.data[7] &= 0x3F;
            same("arm status", frame, &canonical, Ok(enc::arm_status(&s)))
        }
        Feedback::EndPoseXy { x_m, y_m } => same(
            "end pose xy",
            frame,
            frame,
            pick(enc::end_pose([x_m, y_m, 0.0], [0.0; 3]), 0),
        ),
        Feedback::EndPoseZRx { z_m, rx_rad } => same(
            "end pose z rx",
            frame,
            frame,
            pick(enc::end_pose([0.0, 0.0, z_m], [rx_rad, 0.0, 0.0]), 1),
        ),
        Feedback::EndPoseRyRz { ry_rad, rz_rad } => same(
            "end pose ry rz",
            frame,
            frame,
            pick(enc::end_pose([0.0; 3], [0.0, ry_rad, rz_rad]), 2),
        ),
        Feedback::JointAngles {
            first_joint,
            angles_rad,
        } => {
            if !matches!(first_joint, 1 | 3 | 5) {
                return Err(format!("frame {frame:?}: first joint {first_joint}"));
            }
            let i = usize::from(first_joint - 1);
            let mut q = [0.0; 6];
            q[i..i + 2].copy_from_slice(&angles_rad);
            same(
                "joint angles",
                frame,
                frame,
                pick(enc::joint_angles(q), i / 2),
            )
        }
        Feedback::Gripper(g) => same(
            "gripper",
            frame,
            &zeroed_from(frame, 7),
            enc::gripper_feedback(&g),
        ),
        Feedback::DriverHighSpeed(h) => same(
            "driver high speed",
            frame,
            frame,
            enc::driver_high_speed(&h),
        ),
        Feedback::DriverLowSpeed(l) => {
            same("driver low speed", frame, frame, enc::driver_low_speed(&l))
        }
        Feedback::MotorLimits(m) if (1..=6).contains(&m.motor) => same(
            "motor limits",
            frame,
            &zeroed_from(frame, 7),
            enc::motor_limits_reply(&m),
        ),
        Feedback::MotorLimits(m) => match enc::motor_limits_reply(&m) {
            Err(EncodeError::InvalidMotor { .. }) => Ok(()),
            other => Err(format!(
                "motor limits of motor {}: encoder gives {other:?}",
                m.motor
            )),
        },
        Feedback::MotorMaxAccel {
            motor,
            max_accel_rad_s2,
        } if (1..=6).contains(&motor) => same(
            "motor max accel",
            frame,
            &zeroed_from(frame, 3),
            enc::motor_accel_reply(motor, max_accel_rad_s2),
        ),
        Feedback::MotorMaxAccel {
            motor,
            max_accel_rad_s2,
        } => match enc::motor_accel_reply(motor, max_accel_rad_s2) {
            Err(EncodeError::InvalidMotor { .. }) => Ok(()),
            other => Err(format!(
                "max accel of motor {motor}: encoder gives {other:?}"
            )),
        },
        Feedback::CollisionLevels { levels } => same(
            "collision levels",
            frame,
            &zeroed_from(frame, 6),
            Ok(enc::collision_levels_reply(levels)),
        ),
        Feedback::SettingAck {
            acked_id,
            zero_set_ok,
        } => {
            let canonical = enc::setting_ack(acked_id, zero_set_ok);
            if d[1] <= 1 {
                same("setting ack", frame, &zeroed_from(frame, 2), Ok(canonical))
            } else {
                // byte 1 other than 0 / 1 reads as "not ok": the canonical frame says the same
                match decode(&canonical) {
                    Ok(again) if again == *fb => Ok(()),
                    other => Err(format!(
                        "setting ack {frame:?}: canonical {canonical:?} decodes to {other:?}"
                    )),
                }
            }
        }
        Feedback::TrajectoryPointAck { index } => {
            if d[0] == 0x50 && index == d[2] {
                Ok(())
            } else {
                Err(format!("trajectory point ack {index} from {frame:?}"))
            }
        }
        Feedback::Unknown(f) => {
            if f == *frame {
                Ok(())
            } else {
                Err(format!("unknown frame {frame:?} came back as {f:?}"))
            }
        }
        // a variant added later: decoding it is still checked for panics
        _ => Ok(()),
    };
    checked?;
    // the frame decodes the same way twice (no hidden state)
    match decode(frame) {
        Ok(again) if again == *fb => Ok(()),
        other => Err(format!(
            "frame {frame:?} decoded to {fb:?}, then to {other:?}"
        )),
    }
}

/// Why a decoding error is wrong, if it is.
fn check_error(frame: &CanFrame, e: &DecodeError) -> Result<(), String> {
    if e.to_string().is_empty() {
        return Err(format!("{e:?} has no message"));
    }
    if let DecodeError::WrongLength { id, len, expected } = *e
        && (id != frame.id || len != frame.len || len == expected)
    {
        return Err(format!("{e:?} for frame {frame:?}"));
    }
    if let DecodeError::InvalidValue { id, value, .. } = *e
        && (id != frame.id || !frame.data.contains(&value))
    {
        return Err(format!("{e:?} for frame {frame:?}"));
    }
    Ok(())
}

fn check_frames(data: &[u8]) -> Result<(), String> {
    let mut bus = VecDeque::new();
    let (mut errors, mut unknown) = (0u64, 0u64);
    let mut q: [Option<f64>; 6] = [None; 6];
    for r in data.chunks_exact(FRAME_LEN).take(MAX_RECORDS) {
        let id = u32::from(u16::from_le_bytes([r[0], r[1]]));
        let len = usize::from(r[2] & 0x0F);
        let mut payload = r[3..3 + len.min(8)].to_vec();
        payload.resize(len, 0);
        let frame = match CanFrame::new(id, &payload) {
            Ok(f) => f,
            Err(FrameError::IdNotStandard { id: bad }) if id > 0x7FF && bad == id => continue,
            Err(FrameError::PayloadTooLong { id: i, len: n })
                if id <= 0x7FF && len > 8 && n == len && u32::from(i) == id =>
            {
                continue;
            }
            Err(e) => return Err(format!("CanFrame::new({id:#x}, {len} bytes) fails: {e:?}")),
        };
        if id > 0x7FF
            || len > 8
            || frame.payload() != payload.as_slice()
            || frame.data[len..].iter().any(|b| *b != 0)
        {
            return Err(format!(
                "CanFrame::new({id:#x}, {payload:?}) gives {frame:?}"
            ));
        }
        match decode(&frame) {
            Ok(fb) => {
                round_trip(&frame, &fb)?;
                match fb {
                    Feedback::Unknown(_) => unknown += 1,
                    Feedback::JointAngles {
                        first_joint,
                        angles_rad,
                    } => {
                        let i = usize::from(first_joint - 1);
                        q[i] = Some(angles_rad[0]);
                        q[i + 1] = Some(angles_rad[1]);
                    }
                    _ => {}
                }
            }
            Err(e) => {
                check_error(&frame, &e)?;
                errors += 1;
            }
        }
        bus.push_back(frame);
    }
    // the driver's dispatch of the same burst
    let n = bus.len() as u64;
    let mut driver = PiperDriver::new(Burst(bus), DriverConfig::default())
        .map_err(|e| format!("driver: {e}"))?;
    let mut taken = 0u64;
    loop {
        let got = driver
            .poll(Instant::now())
            .map_err(|e| format!("poll: {e}"))?;
        if got == 0 {
            break;
        }
        taken += got as u64;
    }
    let fb = driver.feedback();
    if taken != n || fb.frames != n || fb.decode_errors != errors || fb.unknown_frames != unknown {
        return Err(format!(
            "driver took {taken} of {n} frames, counts {} frames, {} errors (expected {errors}), {} unknown (expected {unknown})",
            fb.frames, fb.decode_errors, fb.unknown_frames
        ));
    }
    for (j, (&got, want)) in fb.joint_pos_rad.iter().zip(q).enumerate() {
        if got.to_bits() != want.unwrap_or(0.0).to_bits() {
            return Err(format!(
                "driver holds joint {} at {got}, the last decoded angle is {want:?}",
                j + 1
            ));
        }
    }
    Ok(())
}

/// Reads little-endian values off an input; zeros once it is used up.
struct Args<'a>(&'a [u8]);

impl Args<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.bytes())
    }
    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }
}

/// Whether `v` encodes into a field of `[lo, hi]` counts at `scale`.
fn fits(v: f64, scale: f64, lo: f64, hi: f64) -> bool {
    v.is_finite() && (lo..=hi).contains(&(v * scale).round_ties_even())
}

const I32: (f64, f64) = (i32::MIN as f64, i32::MAX as f64);
const I16: (f64, f64) = (i16::MIN as f64, i16::MAX as f64);
const U16: (f64, f64) = (0.0, u16::MAX as f64);

/// Whether the decoded `got` is within half a count of `want`.
fn near(what: &str, want: f64, got: f64, scale: f64) -> Result<(), String> {
    let tol = 0.5 / scale * (1.0 + 1e-9) + want.abs() * 4.0 * f64::EPSILON;
    if (want - got).abs() <= tol {
        Ok(())
    } else {
        Err(format!(
            "{what}: {want} encoded and decoded as {got} (more than half a count off)"
        ))
    }
}

/// The frames of one encoder call, checked against the expectation; `Ok(None)` when it
/// refused (rightly).
fn encoded<const N: usize>(
    what: &str,
    expect_ok: bool,
    got: Result<[CanFrame; N], EncodeError>,
) -> Result<Option<[CanFrame; N]>, String> {
    match got {
        Ok(frames) if expect_ok => {
            for f in &frames {
                let fb =
                    decode(f).map_err(|e| format!("{what}: encoded {f:?} does not decode: {e}"))?;
                round_trip(f, &fb)?;
            }
            Ok(Some(frames))
        }
        Ok(frames) => Err(format!(
            "{what}: arguments out of range encoded to {frames:?}"
        )),
        Err(e) if !expect_ok && !e.to_string().is_empty() => Ok(None),
        Err(e) => Err(format!("{what}: refused encodable arguments: {e}")),
    }
}

fn one<T, E>(r: Result<T, E>) -> Result<[T; 1], E> {
    r.map(|f| [f])
}

fn check_encoders(data: &[u8]) -> Result<(), String> {
    let mut a = Args(data);
    let mut calls = 0;
    while !a.0.is_empty() && calls < 16 {
        calls += 1;
        match a.u8() % 10 {
            0 => {
                let q: [f64; 6] = std::array::from_fn(|_| a.f64());
                let ok = q.iter().all(|&v| fits(v, MILLIDEG_PER_RAD, I32.0, I32.1));
                if let Some(frames) = encoded("joint angles", ok, enc::joint_angles(q))? {
                    for (i, f) in frames.iter().enumerate() {
                        if let Ok(Feedback::JointAngles { angles_rad, .. }) = decode(f) {
                            near("joint angle", q[2 * i], angles_rad[0], MILLIDEG_PER_RAD)?;
                            near("joint angle", q[2 * i + 1], angles_rad[1], MILLIDEG_PER_RAD)?;
                        }
                    }
                }
            }
            1 => {
                let xyz: [f64; 3] = std::array::from_fn(|_| a.f64());
                let rpy: [f64; 3] = std::array::from_fn(|_| a.f64());
                let ok = xyz.iter().all(|&v| fits(v, UM_PER_M, I32.0, I32.1))
                    && rpy.iter().all(|&v| fits(v, MILLIDEG_PER_RAD, I32.0, I32.1));
                if let Some([f0, f1, f2]) = encoded("end pose", ok, enc::end_pose(xyz, rpy))? {
                    if let (
                        Ok(Feedback::EndPoseXy { x_m, y_m }),
                        Ok(Feedback::EndPoseZRx { z_m, rx_rad }),
                        Ok(Feedback::EndPoseRyRz { ry_rad, rz_rad }),
                    ) = (decode(&f0), decode(&f1), decode(&f2))
                    {
                        for (w, g) in [(xyz[0], x_m), (xyz[1], y_m), (xyz[2], z_m)] {
                            near("flange position", w, g, UM_PER_M)?;
                        }
                        for (w, g) in [(rpy[0], rx_rad), (rpy[1], ry_rad), (rpy[2], rz_rad)] {
                            near("flange angle", w, g, MILLIDEG_PER_RAD)?;
                        }
                    } else {
                        return Err(format!(
                            "end pose frames {f0:?} {f1:?} {f2:?} decode to other kinds"
                        ));
                    }
                }
            }
            2 => {
                let g = GripperFeedback {
                    opening_m: a.f64(),
                    effort_nm: a.f64(),
                    status: cofree_daemon::piper::protocol::GripperStatusBits::from_byte(a.u8()),
                };
                let ok = fits(g.opening_m, UM_PER_M, I32.0, I32.1)
                    && fits(g.effort_nm, MILLI, I16.0, I16.1);
                if let Some([f]) = encoded("gripper", ok, one(enc::gripper_feedback(&g)))? {
                    let Ok(Feedback::Gripper(back)) = decode(&f) else {
                        return Err(format!("gripper frame {f:?}"));
                    };
                    near("gripper opening", g.opening_m, back.opening_m, UM_PER_M)?;
                    near("gripper effort", g.effort_nm, back.effort_nm, MILLI)?;
                    if back.status != g.status {
                        return Err(format!(
                            "gripper status {:?} came back as {:?}",
                            g.status, back.status
                        ));
                    }
                }
            }
            3 => {
                let h = DriverHighSpeed {
                    joint: a.u8() % 8,
                    speed_rad_s: a.f64(),
                    current_a: a.f64(),
                    position_raw: i32::from_le_bytes(a.bytes()),
                };
                let ok = (1..=6).contains(&h.joint)
                    && fits(h.speed_rad_s, MILLI, I16.0, I16.1)
                    && fits(h.current_a, MILLI, I16.0, I16.1);
                if let Some([f]) =
                    encoded("driver high speed", ok, one(enc::driver_high_speed(&h)))?
                {
                    let Ok(Feedback::DriverHighSpeed(back)) = decode(&f) else {
                        return Err(format!("high-speed frame {f:?}"));
                    };
                    near("motor speed", h.speed_rad_s, back.speed_rad_s, MILLI)?;
                    near("phase current", h.current_a, back.current_a, MILLI)?;
                    if (back.joint, back.position_raw) != (h.joint, h.position_raw) {
                        return Err(format!("high-speed {h:?} came back as {back:?}"));
                    }
                }
            }
            4 => {
                let l = DriverLowSpeed {
                    joint: a.u8() % 8,
                    bus_voltage_v: a.f64(),
                    driver_temp_c: i16::from_le_bytes(a.bytes()),
                    motor_temp_c: i8::from_le_bytes(a.bytes()),
                    status: cofree_daemon::piper::protocol::DriverStatusBits::from_byte(a.u8()),
                    bus_current_a: a.f64(),
                };
                let ok = (1..=6).contains(&l.joint)
                    && fits(l.bus_voltage_v, DECI, U16.0, U16.1)
                    && fits(l.bus_current_a, MILLI, U16.0, U16.1);
                if let Some([f]) = encoded("driver low speed", ok, one(enc::driver_low_speed(&l)))?
                {
                    let Ok(Feedback::DriverLowSpeed(back)) = decode(&f) else {
                        return Err(format!("low-speed frame {f:?}"));
                    };
                    near("bus voltage", l.bus_voltage_v, back.bus_voltage_v, DECI)?;
                    near("bus current", l.bus_current_a, back.bus_current_a, MILLI)?;
                    if (
                        back.joint,
                        back.driver_temp_c,
                        back.motor_temp_c,
                        back.status,
                    ) != (l.joint, l.driver_temp_c, l.motor_temp_c, l.status)
                    {
                        return Err(format!("low-speed {l:?} came back as {back:?}"));
                    }
                }
            }
            5 => {
                let m = MotorLimits {
                    motor: a.u8() % 8,
                    max_angle_rad: a.f64(),
                    min_angle_rad: a.f64(),
                    max_speed_rad_s: a.f64(),
                };
                let ok = (1..=6).contains(&m.motor)
                    && fits(m.max_angle_rad, DECIDEG_PER_RAD, I16.0, I16.1)
                    && fits(m.min_angle_rad, DECIDEG_PER_RAD, I16.0, I16.1)
                    && fits(m.max_speed_rad_s, MILLI, U16.0, U16.1);
                if let Some([f]) = encoded("motor limits", ok, one(enc::motor_limits_reply(&m)))? {
                    let Ok(Feedback::MotorLimits(back)) = decode(&f) else {
                        return Err(format!("motor limits frame {f:?}"));
                    };
                    near(
                        "max angle",
                        m.max_angle_rad,
                        back.max_angle_rad,
                        DECIDEG_PER_RAD,
                    )?;
                    near(
                        "min angle",
                        m.min_angle_rad,
                        back.min_angle_rad,
                        DECIDEG_PER_RAD,
                    )?;
                    near("max speed", m.max_speed_rad_s, back.max_speed_rad_s, MILLI)?;
                }
            }
            6 => {
                let (motor, accel) = (a.u8() % 8, a.f64());
                let ok = (1..=6).contains(&motor) && fits(accel, CENTI, U16.0, U16.1);
                if let Some([f]) =
                    encoded("motor accel", ok, one(enc::motor_accel_reply(motor, accel)))?
                {
                    let Ok(Feedback::MotorMaxAccel {
                        max_accel_rad_s2, ..
                    }) = decode(&f)
                    else {
                        return Err(format!("accel frame {f:?}"));
                    };
                    near("max acceleration", accel, max_accel_rad_s2, CENTI)?;
                }
            }
            7 => {
                let b: [u8; 8] = a.bytes();
                if let (
                    Some(control_mode),
                    Some(status),
                    Some(move_mode),
                    Some(teach),
                    Some(motion),
                ) = (
                    ControlMode::from_code(b[0]),
                    ArmStatusCode::from_code(b[1]),
                    MoveMode::from_code(b[2]),
                    DragTeach::from_code(b[3]),
                    MotionStatus::from_code(b[4]),
                ) {
                    let s = ArmStatus {
                        control_mode,
                        status,
                        move_mode,
                        teach,
                        motion,
                        trajectory_point: b[5],
                        joint_limit_exceeded: std::array::from_fn(|i| b[6] & (1 << i) != 0),
                        joint_comm_fault: std::array::from_fn(|i| b[7] & (1 << i) != 0),
                    };
                    let f = enc::arm_status(&s);
                    if decode(&f) != Ok(Feedback::ArmStatus(s)) {
                        return Err(format!(
                            "arm status {s:?} encodes to {f:?} which decodes to {:?}",
                            decode(&f)
                        ));
                    }
                }
            }
            8 => {
                let levels: [u8; 6] = a.bytes();
                let f = enc::collision_levels_reply(levels);
                if decode(&f) != Ok(Feedback::CollisionLevels { levels }) {
                    return Err(format!("collision levels {levels:?} encode to {f:?}"));
                }
            }
            _ => {
                let id = u16::from_le_bytes(a.bytes());
                let ok = a.u8() & 1 != 0;
                let f = enc::setting_ack(id, ok);
                match decode(&f) {
                    Ok(Feedback::SettingAck {
                        acked_id,
                        zero_set_ok,
                    }) if acked_id == 0x400 | (id & 0xFF)
                        && zero_set_ok == ok
                        && id & 0xFF != 0x50 => {}
                    Ok(Feedback::TrajectoryPointAck { index: 0 }) if id & 0xFF == 0x50 => {}
                    other => return Err(format!("setting ack of {id:#x} decodes to {other:?}")),
                }
            }
        }
    }
    Ok(())
}

/// The property on one input (format: module docs).
pub fn check_bytes(data: &[u8]) -> Result<(), String> {
    match data.split_first() {
        None => Ok(()),
        Some((mode, rest)) if mode & 1 == 0 => check_frames(rest),
        Some((_, rest)) => check_encoders(rest),
    }
}

/// Every ID the decoder knows, and some it does not.
const IDS: [u16; 32] = [
    0x2A1, 0x2A2, 0x2A3, 0x2A4, 0x2A5, 0x2A6, 0x2A7, 0x2A8, 0x251, 0x252, 0x253, 0x254, 0x255,
    0x256, 0x261, 0x262, 0x263, 0x264, 0x265, 0x266, 0x473, 0x476, 0x47B, 0x47C, 0x250, 0x257,
    0x260, 0x267, 0x4AF, 0x150, 0x7FF, 0x800,
];

/// The `feedback` target of the stable engine.
#[derive(Default)]
pub struct FeedbackTarget {
    frame_inputs: u64,
    encoder_inputs: u64,
}

fn push_frame(out: &mut Vec<u8>, f: &CanFrame) {
    out.extend_from_slice(&f.id.to_le_bytes());
    out.push(f.len);
    out.extend_from_slice(&f.data);
}

fn push_f64(rng: &mut Rng, out: &mut Vec<u8>, scale: f64, lim: f64) {
    // mostly in range, sometimes right at a count boundary, sometimes anything
    let v = match rng.below(8) {
        0 => *rng.pick(&EDGE_F64),
        1 => {
            ((lim * scale).round() + rng.range_f64(-1.0, 1.0)) / scale
                * if rng.one_in(2) { -1.0 } else { 1.0 }
        }
        2 => (rng.below(1 << 20) as f64 - (1 << 19) as f64 + 0.5) / scale,
        _ => rng.range_f64(-lim, lim),
    };
    out.extend_from_slice(&v.to_le_bytes());
}

impl Target for FeedbackTarget {
    const NAME: &'static str = "feedback";
    const MAX_LEN: usize = 1 + FRAME_LEN * MAX_RECORDS;

    fn seeds(&self) -> Vec<Vec<u8>> {
        let mut frames = vec![0u8];
        let status = ArmStatus {
            control_mode: ControlMode::Can,
            status: ArmStatusCode::Normal,
            move_mode: MoveMode::J,
            teach: DragTeach::Off,
            motion: MotionStatus::Reached,
            trajectory_point: 0,
            joint_limit_exceeded: [false; 6],
            joint_comm_fault: [false; 6],
        };
        push_frame(&mut frames, &enc::arm_status(&status));
        for f in enc::joint_angles([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
            .into_iter()
            .flatten()
        {
            push_frame(&mut frames, &f);
        }
        for f in enc::end_pose([0.1, 0.2, 0.3], [0.0, 1.0, -1.0])
            .into_iter()
            .flatten()
        {
            push_frame(&mut frames, &f);
        }
        let g = GripperFeedback {
            opening_m: 0.04,
            effort_nm: -0.1,
            status: Default::default(),
        };
        for f in [
            enc::gripper_feedback(&g),
            enc::driver_high_speed(&DriverHighSpeed {
                joint: 2,
                speed_rad_s: 1.5,
                current_a: -0.5,
                position_raw: -7,
            }),
            enc::driver_low_speed(&DriverLowSpeed {
                joint: 6,
                bus_voltage_v: 24.0,
                driver_temp_c: 40,
                motor_temp_c: 35,
                status: Default::default(),
                bus_current_a: 1.0,
            }),
            enc::motor_limits_reply(&MotorLimits {
                motor: 3,
                max_angle_rad: 1.5,
                min_angle_rad: -1.5,
                max_speed_rad_s: 3.0,
            }),
            enc::motor_accel_reply(4, 5.0),
        ]
        .into_iter()
        .flatten()
        {
            push_frame(&mut frames, &f);
        }
        for f in [
            enc::collision_levels_reply([1, 2, 3, 4, 5, 6]),
            enc::setting_ack(0x475, true),
            enc::firmware_version_reply("S-V1.6-3"),
        ] {
            push_frame(&mut frames, &f);
        }
        let mut calls = vec![1u8];
        for sel in 0..10u8 {
            calls.push(sel);
            for v in [0.25f64, -0.5, 1.0, 0.001, 2.0, -3.0] {
                calls.extend_from_slice(&v.to_le_bytes());
            }
        }
        vec![frames, calls]
    }

    fn generate(&mut self, rng: &mut Rng, seeds: &[Vec<u8>], out: &mut Vec<u8>) {
        if rng.one_in(2) {
            // frames: known IDs with random or mutated bytes
            out.push(0);
            if rng.one_in(3) {
                out.extend_from_slice(&seeds[0][1..]);
            }
            for _ in 0..1 + rng.below(12) {
                let id = if rng.one_in(8) {
                    rng.u64() as u16
                } else {
                    *rng.pick(&IDS)
                };
                let len = if rng.one_in(6) {
                    rng.below(16) as u8
                } else {
                    8
                };
                let mut data = [0u8; 8];
                rng.fill(&mut data);
                if rng.one_in(2) {
                    // enumerated bytes near their defined values
                    for b in data.iter_mut().take(5) {
                        *b = rng.below(0x10) as u8;
                    }
                }
                let at = rng.below(out.len().saturating_sub(1) / FRAME_LEN + 1) * FRAME_LEN + 1;
                let mut rec = id.to_le_bytes().to_vec();
                rec.push(len);
                rec.extend_from_slice(&data);
                if at <= out.len() {
                    out.splice(at..at, rec);
                }
            }
        } else {
            // encoder calls with values in range, at count boundaries and anything
            out.push(1);
            for _ in 0..1 + rng.below(6) {
                let sel = rng.below(10) as u8;
                out.push(sel);
                let (scale, lim) = match sel {
                    0 => (MILLIDEG_PER_RAD, 37_480.0),
                    1 => (UM_PER_M, 2_147.0),
                    2 | 3 => (MILLI, 32.767),
                    4 => (DECI, 6_553.5),
                    5 => (DECIDEG_PER_RAD, 57.19),
                    6 => (CENTI, 655.35),
                    _ => (1.0, 255.0),
                };
                if matches!(sel, 3..=6) {
                    out.push(rng.below(8) as u8);
                }
                for _ in 0..6 {
                    push_f64(rng, out, scale, lim);
                }
            }
        }
        if rng.one_in(4) {
            mutate_bytes(rng, out, Self::MAX_LEN);
        }
        out.truncate(Self::MAX_LEN);
    }

    fn check(&mut self, data: &[u8]) -> Result<(), String> {
        if data.first().is_some_and(|m| m & 1 == 0) {
            self.frame_inputs += 1;
        } else {
            self.encoder_inputs += 1;
        }
        check_bytes(data)
    }

    fn summary(&self) -> String {
        format!(
            "{} frame bursts, {} encoder inputs",
            self.frame_inputs, self.encoder_inputs
        )
    }
}
