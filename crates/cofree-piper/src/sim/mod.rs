//! A simulated PiPER firmware, one per arm, speaking the real CAN frames.
//!
//! [`SimPiper`] is pure and time-stepped: it reads no clock, [`SimPiper::receive`] takes a
//! host frame, [`SimPiper::advance_to`] moves simulated time on (in steps of at most 1 ms) and
//! queues the feedback frames that fall due, byte-exact as the firmware sends them. What it
//! models:
//!
//! - the enable sequence (0x471, motors report enabled on 0x261-0x266 byte 5 bit 6 after
//!   [`SimConfig::enable_delay_s`]) and mode selection (0x151): joint targets (0x155-0x157) are
//!   ignored until all six motors are enabled and the arm is in CAN command control, MOVE J;
//! - first-order tracking of the targets with time constant [`SimConfig::tau_s`], capped by
//!   the joint speed limit (times the 0x151 speed percentage in position-velocity mode) and
//!   clamped to the angle limits (a target outside them sets status 0x04 and the joint's limit
//!   bit, piper.md section 4.1);
//! - the gripper (0x159), the limit query (0x472 -> 0x473 / 0x47C), the collision-level query
//!   (0x477 -> 0x47B), 0x474 / 0x47A settings (acked on 0x476), the firmware version (0x4AF);
//! - quick stop / resume (0x150): stop holds the arm, resume clears errors and disables every
//!   motor (the real arm then falls, piper.md section 3.1);
//! - feedback at the real rates (piper.md section 1): 0x2A1-0x2A8 and 0x251-0x256 at 200 Hz,
//!   0x261-0x266 at 40 Hz, 3040 frames/s in all;
//! - injected faults ([`SimFaults`]): silence, an arm status code or control mode, collision
//!   protection tripped, emergency stop, per-joint communication and limit bits, driver
//!   over-temperature / over-current / error / stall flags, a gripper driver error, enable
//!   refused.
//!
//! Not modelled: gravity (a disabled joint holds its angle where the real arm falls), contact
//! forces, the Cartesian and MIT modes, ID offsets (0x470).
//!
//! [`SimBus`] runs a `SimPiper` on its own thread at 1 kHz on the real clock and hands out a
//! [`SimTransport`]: the daemon's `sim` backend. [`run_realtime`] does the same over any
//! [`CanTransport`] (the `cofree-simpiper` binary uses it on SocketCAN).

use std::collections::VecDeque;
use std::f64::consts::FRAC_PI_2;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use serde::{Deserialize, Serialize};

use crate::limits::{
    DEFAULT_JOINT_LIMITS, DEFAULT_MAX_ACCEL_RAD_S2, GRIPPER_MAX_OPENING_M, JointLimit,
};
use crate::protocol::codes::{
    ArmStatusCode, ControlMode, DragTeach, GripperCode, MitMode, MotionStatus, MotorLimitQuery,
    MoveMode, ParamQuery, ParamReset, QuickStop,
};
use crate::protocol::feedback_encode as enc;
use crate::protocol::{
    ArmStatus, CanFrame, DriverHighSpeed, DriverLowSpeed, DriverStatusBits, GripperFeedback,
    GripperStatusBits, HostCommand, MotorLimits, decode_command,
};
use crate::transport::{CanTransport, TransportError};

mod bus;
mod firmware;

pub use bus::{SimBus, SimHandle, SimRunStats, SimTransport, run_realtime};
pub use firmware::flange_pose;

/// Period of the 200 Hz feedback (0x2A1-0x2A8, 0x251-0x256), s (piper.md section 1).
pub const HIGH_RATE_PERIOD_S: f64 = 1.0 / 200.0;
/// Period of the 40 Hz feedback (0x261-0x266), s (piper.md section 1).
pub const LOW_RATE_PERIOD_S: f64 = 1.0 / 40.0;
/// Largest integration step, s.
const MAX_STEP_S: f64 = 1e-3;
/// A joint within this distance of its target counts as "reached" on 0x2A1 byte 4, rad.
const REACHED_TOL_RAD: f64 = 1e-3;
/// Torque constants, N·m per A: the SDK's effort estimate (piper.md section 4.4), 1.18125 for
/// joints 1-3, 0.95844 for joints 4-6. The sim reports current = torque / constant.
const TORQUE_PER_AMP: [f64; 6] = [1.18125, 1.18125, 1.18125, 0.95844, 0.95844, 0.95844];
/// Toy joint dynamics for the effort the sim reports: inertia (kg·m²) and viscous friction
/// (N·m·s/rad) seen by each motor. Not identified on an arm.
const INERTIA_KG_M2: [f64; 6] = [0.05, 0.08, 0.04, 0.01, 0.01, 0.005];
const VISCOUS_NM_S: [f64; 6] = [0.3, 0.4, 0.3, 0.1, 0.1, 0.05];
/// Gripper jaw speed limit, m/s (not documented; the URDFs give 1 m/s per finger, a real
/// gripper is far slower: 0.1 m/s total opening is used).
const GRIPPER_MAX_SPEED_M_S: f64 = 0.1;

/// SDK DH parameters (modified DH), firmware >= S-V1.6-3 (`dh_is_offset = 1`, piper.md
/// section 9.2): a (m), alpha (rad), d (m), theta offset (rad).
const DH: [(f64, f64, f64, f64); 6] = [
    (0.0, 0.0, 0.123, 0.0),
    (0.0, -FRAC_PI_2, 0.0, -172.22 * std::f64::consts::PI / 180.0),
    (0.28503, 0.0, 0.0, -102.78 * std::f64::consts::PI / 180.0),
    (-0.02198, FRAC_PI_2, 0.25075, 0.0),
    (0.0, -FRAC_PI_2, 0.0, 0.0),
    (0.0, FRAC_PI_2, 0.091, 0.0),
];

/// Why a simulation cannot start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("sim config: {field} = {value} is invalid: {why}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What is accepted.
        why: &'static str,
    },
    /// The simulation thread could not be started.
    #[error("cannot start the simulated PiPER thread: {0}")]
    Spawn(#[source] std::io::Error),
}

/// Configuration of one simulated arm; every field has a default (serde `default`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Time constant of the joint tracking (first-order lag), s. Default 0.05.
    pub tau_s: f64,
    /// Time constant of the gripper, s. Default 0.05.
    pub gripper_tau_s: f64,
    /// Angle and speed limits the firmware stores and reports on 0x473. Default: the SDK soft
    /// limits with 3 rad/s ([`DEFAULT_JOINT_LIMITS`]).
    pub joint_limits: [JointLimit; 6],
    /// Max joint accelerations reported on 0x47C, rad/s². Default 5.
    pub max_accel_rad_s2: [f64; 6],
    /// Whether the tracking also obeys `max_accel_rad_s2` (the real firmware does; off by
    /// default so the tracking is the plain first-order lag). Default false.
    pub limit_acceleration: bool,
    /// Collision-protection levels reported on 0x47B (0 = off, 1-8). The factory value is not
    /// documented (piper.md section 12). Default 1 for every joint.
    pub collision_levels: [u8; 6],
    /// Joint angles at power-up, rad. Default all 0 (the folded rest pose).
    pub initial_q_rad: [f64; 6],
    /// Gripper opening at power-up, m. Default 0.
    pub initial_gripper_m: f64,
    /// Time from a 0x471 enable to the motor reporting enabled, s. Default 0.02.
    pub enable_delay_s: f64,
    /// Bus voltage reported on 0x261-0x266, V. Default 24.
    pub bus_voltage_v: f64,
    /// Driver and motor temperature reported on 0x261-0x266, °C. Default 30.
    pub temperature_c: i8,
    /// Firmware version answered on 0x4AF. Default "S-V1.6-3".
    pub firmware_version: String,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            tau_s: 0.05,
            gripper_tau_s: 0.05,
            joint_limits: DEFAULT_JOINT_LIMITS,
            max_accel_rad_s2: [DEFAULT_MAX_ACCEL_RAD_S2; 6],
            limit_acceleration: false,
            collision_levels: [1; 6],
            initial_q_rad: [0.0; 6],
            initial_gripper_m: 0.0,
            enable_delay_s: 0.02,
            bus_voltage_v: 24.0,
            temperature_c: 30,
            firmware_version: "S-V1.6-3".to_owned(),
        }
    }
}

impl SimConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field, value: String, why| Err(SimError::Config { field, value, why });
        for (field, v) in [("tau_s", self.tau_s), ("gripper_tau_s", self.gripper_tau_s)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v.to_string(), "must be a positive number of seconds");
            }
        }
        if !(self.enable_delay_s.is_finite() && self.enable_delay_s >= 0.0) {
            return bad(
                "enable_delay_s",
                self.enable_delay_s.to_string(),
                "must be >= 0 s",
            );
        }
        for (l, q) in self.joint_limits.iter().zip(self.initial_q_rad) {
            if !(l.min_rad < l.max_rad && l.max_speed_rad_s > 0.0 && l.max_speed_rad_s.is_finite())
            {
                return bad(
                    "joint_limits",
                    format!("{l:?}"),
                    "needs min_rad < max_rad and 0 < max_speed_rad_s",
                );
            }
            if !l.contains(q) {
                return bad(
                    "initial_q_rad",
                    q.to_string(),
                    "must lie inside joint_limits",
                );
            }
        }
        if self
            .max_accel_rad_s2
            .iter()
            .any(|a| !(a.is_finite() && *a > 0.0))
        {
            return bad(
                "max_accel_rad_s2",
                format!("{:?}", self.max_accel_rad_s2),
                "must be positive",
            );
        }
        if self.collision_levels.iter().any(|l| *l > 8) {
            return bad(
                "collision_levels",
                format!("{:?}", self.collision_levels),
                "each 0-8",
            );
        }
        if !(0.0..=GRIPPER_MAX_OPENING_M).contains(&self.initial_gripper_m) {
            return bad(
                "initial_gripper_m",
                self.initial_gripper_m.to_string(),
                "must lie in [0, 0.07] m",
            );
        }
        Ok(())
    }
}

/// A set of joints 1..=6, written as a list of joint numbers (`[2, 5]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct JointSet(u8);

impl JointSet {
    /// No joint.
    pub const NONE: JointSet = JointSet(0);
    /// Every joint.
    pub const ALL: JointSet = JointSet(0x3F);

    /// The joints of `numbers` (1..=6); others are ignored.
    pub fn of(numbers: &[u8]) -> JointSet {
        JointSet(
            numbers
                .iter()
                .filter(|n| (1..=6).contains(*n))
                .fold(0, |m, n| m | (1 << (n - 1))),
        )
    }

    /// Whether joint index `i` (0..=5) is in the set.
    pub fn contains_index(self, i: usize) -> bool {
        i < 6 && self.0 & (1 << i) != 0
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// One flag per joint index.
    pub fn flags(self) -> [bool; 6] {
        std::array::from_fn(|i| self.contains_index(i))
    }

    /// The joint numbers, ascending.
    pub fn numbers(self) -> Vec<u8> {
        (1..=6u8).filter(|n| self.0 & (1 << (n - 1)) != 0).collect()
    }
}

impl Serialize for JointSet {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.numbers().serialize(s)
    }
}

impl<'de> Deserialize<'de> for JointSet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<u8>::deserialize(d)?;
        if let Some(bad) = v.iter().find(|n| !(1..=6).contains(*n)) {
            return Err(serde::de::Error::custom(format!(
                "joint numbers are 1..=6, got {bad}"
            )));
        }
        Ok(JointSet::of(&v))
    }
}

/// Faults a test can inject; all off by default. Each firmware fault class of piper.md
/// section 4 has one: the arm status code and control mode of 0x2A1, its per-joint limit
/// and communication bits, the 0x261-0x266 driver flags, and the gripper's 0x2A8 flags.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct SimFaults {
    /// The arm sends nothing (feedback and replies): a cut cable or a dead controller.
    pub silent: bool,
    /// An arm status code reported on 0x2A1 byte 1 instead of the modelled one (reported
    /// only: the sim keeps moving; the daemon must react).
    pub status: Option<ArmStatusCode>,
    /// A control mode reported on 0x2A1 byte 0 instead of the one set by 0x151 (e.g.
    /// `teach`; reported only).
    pub control_mode: Option<ControlMode>,
    /// Collision protection tripped: 0x2A1 status 0x07, 0x261-0x266 byte 5 bit 4 on every
    /// joint, and the arm holds where it is while the fault is set.
    pub collision: bool,
    /// Emergency stop pressed: 0x2A1 status 0x01 and the arm holds where it is while the
    /// fault is set (as after 0x150 quick stop).
    pub emergency_stop: bool,
    /// Joints whose communication failed: 0x2A1 byte 7 bits and status 0x05 (reported only).
    pub comm_fault: JointSet,
    /// Joints beyond their angle limit: 0x2A1 byte 6 bits and status 0x04 (reported only).
    pub limit_exceeded: JointSet,
    /// Joints whose driver is over temperature: 0x261-0x266 byte 5 bits 1 and 3 (reported only).
    pub over_temperature: JointSet,
    /// Joints whose driver is over current: byte 5 bit 2 (reported only).
    pub over_current: JointSet,
    /// Joints whose driver reports an error: byte 5 bit 5 (reported only).
    pub driver_error: JointSet,
    /// Joints whose stall protection tripped: byte 5 bit 7 (reported only).
    pub stall: JointSet,
    /// The gripper driver reports an error: 0x2A8 byte 6 bit 5 (reported only).
    pub gripper_error: bool,
    /// The motors never report enabled (0x471 enable is ignored).
    pub refuse_enable: bool,
}

/// The simulation's true state (what a test compares the driver's feedback with).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimState {
    /// Simulated time, s.
    pub t_s: f64,
    /// Joint angles, rad.
    pub q_rad: [f64; 6],
    /// Joint speeds, rad/s.
    pub qd_rad_s: [f64; 6],
    /// Joint targets in use (clamped to the limits), rad.
    pub target_rad: [f64; 6],
    /// Gripper opening, m.
    pub gripper_m: f64,
    /// Gripper target, m.
    pub gripper_target_m: f64,
    /// Which motors are enabled.
    pub motors_enabled: [bool; 6],
    /// Whether the gripper driver is enabled.
    pub gripper_enabled: bool,
    /// Control mode set by 0x151.
    pub control_mode: ControlMode,
    /// Move mode set by 0x151.
    pub move_mode: MoveMode,
    /// Speed percentage set by 0x151.
    pub speed_pct: u8,
    /// Whether a quick stop (0x150 byte 0 = 0x01) holds the arm.
    pub emergency_stop: bool,
    /// The injected faults.
    pub faults: SimFaults,
    /// Host frames received, and how many of them could not be decoded.
    pub frames_received: u64,
    /// Host frames with a known ID that did not decode (wrong DLC, undefined value).
    pub bad_frames: u64,
}

/// One simulated PiPER firmware: pure, time-stepped, no clock reads.
#[derive(Debug, Clone)]
pub struct SimPiper {
    cfg: SimConfig,
    t_s: f64,
    q: [f64; 6],
    qd: [f64; 6],
    qdd: [f64; 6],
    target: [f64; 6],
    target_out_of_limits: [bool; 6],
    enabled: [bool; 6],
    enable_at: [Option<f64>; 6],
    gripper_m: f64,
    gripper_target_m: f64,
    gripper_enabled: bool,
    control_mode: ControlMode,
    move_mode: MoveMode,
    speed_pct: u8,
    mit: MitMode,
    estop: bool,
    faults: SimFaults,
    next_high_s: f64,
    next_low_s: f64,
    outbox: VecDeque<CanFrame>,
    frames_received: u64,
    bad_frames: u64,
}

/// Largest number of frames kept for the host; older ones are dropped (a socket buffer).
const OUTBOX_CAPACITY: usize = 16_384;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::codes::InstallPose;
    use crate::protocol::command::{self as cmd, ParamCommand};
    use crate::protocol::{Feedback, decode, ids};

    fn sim() -> SimPiper {
        SimPiper::new(SimConfig::default()).unwrap()
    }

    fn decoded(sim: &mut SimPiper) -> Vec<Feedback> {
        sim.drain_frames()
            .iter()
            .map(|f| decode(f).unwrap())
            .collect()
    }

    /// Enables all motors and selects CAN / MOVE J at `speed` %.
    fn ready(sim: &mut SimPiper, speed: u8) {
        sim.receive(&cmd::enable(7, true).unwrap());
        sim.advance(0.05);
        sim.receive(
            &cmd::motion_ctrl2(
                ControlMode::Can,
                MoveMode::J,
                speed,
                MitMode::PositionVelocity,
                InstallPose::Unchanged,
            )
            .unwrap(),
        );
        sim.drain_frames();
    }

    fn send_q(sim: &mut SimPiper, q: [f64; 6]) {
        for f in cmd::joint_targets(q).unwrap() {
            sim.receive(&f);
        }
    }

    #[test]
    fn publishes_3040_frames_per_second_at_the_documented_rates() {
        let mut s = sim();
        s.advance_to(1.0);
        let frames = s.drain_frames();
        let count = |id: u16| frames.iter().filter(|f| f.id == id).count();
        // 200 Hz and 40 Hz over [0, 1] s, both ends included.
        for id in (0x2A1..=0x2A8).chain(0x251..=0x256) {
            assert!(
                (200..=201).contains(&count(id)),
                "0x{id:03X}: {}",
                count(id)
            );
        }
        for id in 0x261..=0x266 {
            assert!((40..=41).contains(&count(id)), "0x{id:03X}: {}", count(id));
        }
        assert!((3040..=3070).contains(&frames.len()), "{}", frames.len());
        assert!(frames.iter().all(|f| decode(f).is_ok()));
    }

    #[test]
    fn targets_are_ignored_until_enabled_and_in_can_joint_mode() {
        let mut s = sim();
        let goal = [0.3, 0.5, -0.4, 0.2, 0.1, -0.2];
        send_q(&mut s, goal);
        s.advance(0.5);
        assert_eq!(s.state().q_rad, [0.0; 6], "moved while disabled");

        s.receive(&cmd::enable(7, true).unwrap());
        s.advance(0.01);
        assert!(!s.state().motors_enabled[0], "enabled before the delay");
        s.advance(0.02);
        assert_eq!(s.state().motors_enabled, [true; 6]);
        send_q(&mut s, goal);
        s.advance(0.5);
        assert_eq!(s.state().q_rad, [0.0; 6], "moved in standby");

        ready(&mut s, 100);
        send_q(&mut s, goal);
        s.advance(1.0);
        for (q, g) in s.state().q_rad.iter().zip(goal) {
            assert!((q - g).abs() < 1e-3, "{q} vs {g}");
        }
    }

    #[test]
    fn tracking_is_first_order_with_the_configured_time_constant() {
        let mut s = sim();
        ready(&mut s, 100);
        // 0.1 rad step: initial speed 0.1/0.05 = 2 rad/s < 3 rad/s, so no speed clipping.
        send_q(&mut s, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
        s.advance(0.05);
        let q = s.state().q_rad[0];
        let expected = 0.1 * (1.0 - (-1.0f64).exp());
        assert!((q - expected).abs() < 1e-3, "{q} vs {expected}");
    }

    #[test]
    fn speed_and_position_limits_hold() {
        let mut s = sim();
        ready(&mut s, 100);
        send_q(&mut s, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mut max_speed: f64 = 0.0;
        for _ in 0..100 {
            s.advance(0.005);
            max_speed = max_speed.max(s.state().qd_rad_s[0].abs());
        }
        assert!(max_speed <= 3.0 + 1e-9, "{max_speed}");
        assert!(max_speed > 2.9, "{max_speed}");

        // 50 %: half the speed limit.
        let mut s = sim();
        ready(&mut s, 50);
        send_q(&mut s, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        s.advance(0.1);
        assert!(s.state().qd_rad_s[0] <= 1.5 + 1e-9);

        // Beyond J1's 2.6179 rad: clamped, status 0x04 and the joint's limit bit.
        let mut s = sim();
        ready(&mut s, 100);
        send_q(&mut s, [4.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        s.advance(3.0);
        assert!((s.state().q_rad[0] - 2.6179).abs() < 1e-6);
        let status = decoded(&mut s)
            .into_iter()
            .rev()
            .find_map(|f| match f {
                Feedback::ArmStatus(a) => Some(a),
                _ => None,
            })
            .unwrap();
        assert_eq!(status.status, ArmStatusCode::TargetExceedsLimit);
        assert!(status.joint_limit_exceeded[0] && !status.joint_limit_exceeded[1]);
        assert_eq!(status.motion, MotionStatus::Reached);
    }

    #[test]
    fn feedback_reports_the_true_state() {
        let mut s = sim();
        ready(&mut s, 100);
        send_q(&mut s, [0.2, 0.3, -0.3, 0.1, -0.1, 0.4]);
        s.receive(&cmd::gripper(0.04, 1.0, GripperCode::Enable, false).unwrap());
        s.advance(1.0);
        let truth = s.state();
        let mut q = [f64::NAN; 6];
        let mut enabled = [false; 6];
        let mut gripper = f64::NAN;
        let mut status = None;
        for f in decoded(&mut s) {
            match f {
                Feedback::JointAngles {
                    first_joint,
                    angles_rad,
                } => {
                    let i = usize::from(first_joint - 1);
                    q[i..i + 2].copy_from_slice(&angles_rad);
                }
                Feedback::DriverLowSpeed(l) => enabled[usize::from(l.joint - 1)] = l.status.enabled,
                Feedback::Gripper(g) => gripper = g.opening_m,
                Feedback::ArmStatus(a) => status = Some(a),
                _ => {}
            }
        }
        for (a, b) in q.iter().zip(truth.q_rad) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
        assert_eq!(enabled, [true; 6]);
        assert!((gripper - 0.04).abs() < 1e-4, "{gripper}");
        let status = status.unwrap();
        assert_eq!(
            (status.control_mode, status.move_mode, status.status),
            (ControlMode::Can, MoveMode::J, ArmStatusCode::Normal)
        );
    }

    #[test]
    fn answers_limit_and_collision_queries() {
        let mut s = sim();
        s.receive(&cmd::query_motor_limits(3, MotorLimitQuery::AngleAndMaxSpeed).unwrap());
        s.receive(&cmd::query_motor_limits(3, MotorLimitQuery::MaxAcceleration).unwrap());
        s.receive(&cmd::param_config(&ParamCommand {
            query: Some(ParamQuery::CollisionLevels),
            ..ParamCommand::default()
        }));
        let replies = decoded(&mut s);
        let Feedback::MotorLimits(l) = replies[0] else {
            panic!("{:?}", replies[0])
        };
        assert_eq!(l.motor, 3);
        // 0.1 deg resolution on the wire.
        assert!((l.min_angle_rad + 2.967).abs() < 1e-3 && l.max_angle_rad.abs() < 1e-3);
        assert!((l.max_speed_rad_s - 3.0).abs() < 1e-9);
        assert_eq!(
            replies[1],
            Feedback::MotorMaxAccel {
                motor: 3,
                max_accel_rad_s2: 5.0
            }
        );
        assert_eq!(replies[2], Feedback::CollisionLevels { levels: [1; 6] });
        // Settings change what is reported.
        s.receive(&cmd::collision_levels([0, 2, 2, 2, 2, 8]).unwrap());
        s.receive(&cmd::param_config(&ParamCommand {
            query: Some(ParamQuery::CollisionLevels),
            ..ParamCommand::default()
        }));
        let replies = decoded(&mut s);
        assert_eq!(
            replies[0],
            Feedback::SettingAck {
                acked_id: ids::COLLISION_SET,
                zero_set_ok: false
            }
        );
        assert_eq!(
            replies[1],
            Feedback::CollisionLevels {
                levels: [0, 2, 2, 2, 2, 8]
            }
        );
    }

    #[test]
    fn injected_faults_show_on_the_bus() {
        let mut s = sim();
        ready(&mut s, 100);
        s.set_faults(SimFaults {
            silent: true,
            ..SimFaults::default()
        });
        s.advance(0.1);
        s.receive(&cmd::firmware_version_request());
        assert!(s.drain_frames().is_empty(), "a silent arm sent frames");

        s.set_faults(SimFaults {
            collision: true,
            ..SimFaults::default()
        });
        send_q(&mut s, [0.5, 0.5, -0.5, 0.0, 0.0, 0.0]);
        s.advance(0.1);
        assert!(
            s.state().q_rad.iter().all(|q| q.abs() < 1e-12),
            "moved in a collision"
        );
        let fb = decoded(&mut s);
        assert!(fb.iter().any(|f| matches!(f,
            Feedback::ArmStatus(a) if a.status == ArmStatusCode::Collision)));
        assert!(fb.iter().any(|f| matches!(f,
            Feedback::DriverLowSpeed(l) if l.status.collision)));

        s.set_faults(SimFaults {
            status: Some(ArmStatusCode::JointCommFault),
            ..SimFaults::default()
        });
        s.advance(0.01);
        assert!(decoded(&mut s).iter().any(|f| matches!(f,
            Feedback::ArmStatus(a) if a.status == ArmStatusCode::JointCommFault)));

        let mut s = sim();
        s.set_faults(SimFaults {
            refuse_enable: true,
            ..SimFaults::default()
        });
        s.receive(&cmd::enable(0xFF, true).unwrap());
        s.advance(0.2);
        assert_eq!(s.state().motors_enabled, [false; 6]);
    }

    #[test]
    fn every_fault_kind_can_be_injected() {
        let mut s = sim();
        ready(&mut s, 100);
        let last_status = |s: &mut SimPiper| {
            decoded(s).into_iter().rev().find_map(|f| match f {
                Feedback::ArmStatus(a) => Some(a),
                _ => None,
            })
        };
        s.set_faults(SimFaults {
            emergency_stop: true,
            ..SimFaults::default()
        });
        send_q(&mut s, [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
        s.advance(0.1);
        assert!(
            s.state().q_rad[0].abs() < 1e-12,
            "moved in an emergency stop"
        );
        let a = last_status(&mut s).unwrap();
        assert_eq!(a.status, ArmStatusCode::EmergencyStop);

        s.set_faults(SimFaults {
            comm_fault: JointSet::of(&[2, 5]),
            limit_exceeded: JointSet::of(&[6]),
            control_mode: Some(ControlMode::Teach),
            ..SimFaults::default()
        });
        s.advance(0.01);
        let a = last_status(&mut s).unwrap();
        assert_eq!(a.status, ArmStatusCode::JointCommFault);
        assert_eq!(a.joint_comm_fault, [false, true, false, false, true, false]);
        assert_eq!(
            a.joint_limit_exceeded,
            [false, false, false, false, false, true]
        );
        assert_eq!(a.control_mode, ControlMode::Teach);

        s.set_faults(SimFaults {
            over_temperature: JointSet::of(&[1]),
            over_current: JointSet::of(&[2]),
            driver_error: JointSet::of(&[3]),
            stall: JointSet::of(&[4]),
            gripper_error: true,
            ..SimFaults::default()
        });
        s.advance(0.05);
        let fb = decoded(&mut s);
        let low = |j: u8| {
            fb.iter()
                .rev()
                .find_map(|f| match f {
                    Feedback::DriverLowSpeed(l) if l.joint == j => Some(l.status),
                    _ => None,
                })
                .unwrap()
        };
        assert!(low(1).motor_over_temp && low(1).driver_over_temp && !low(1).driver_over_current);
        assert!(low(2).driver_over_current && low(3).driver_error && low(4).stall);
        assert!(!low(5).driver_error && low(5).enabled);
        assert!(
            fb.iter()
                .any(|f| matches!(f, Feedback::Gripper(g) if g.status.driver_error))
        );
        // reported only: the arm still follows its targets
        send_q(&mut s, [0.2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        s.advance(0.5);
        assert!((s.state().q_rad[0] - 0.2).abs() < 0.01);
    }

    #[test]
    fn joint_sets_read_joint_numbers() {
        #[derive(Deserialize)]
        struct W {
            j: JointSet,
        }
        let w: W = toml::from_str("j = [1, 6]").unwrap();
        assert_eq!(w.j.numbers(), vec![1, 6]);
        assert_eq!(w.j.flags(), [true, false, false, false, false, true]);
        assert!(toml::from_str::<W>("j = [7]").is_err());
        assert_eq!(
            serde_json::to_string(&JointSet::ALL).unwrap(),
            "[1,2,3,4,5,6]"
        );
    }

    #[test]
    fn disable_and_resume_drop_the_motors() {
        let mut s = sim();
        ready(&mut s, 100);
        s.receive(&cmd::enable(7, false).unwrap());
        assert_eq!(s.state().motors_enabled, [false; 6]);
        ready(&mut s, 100);
        s.receive(&cmd::emergency_stop(QuickStop::Stop));
        assert!(s.state().emergency_stop);
        s.receive(&cmd::emergency_stop(QuickStop::Resume));
        let st = s.state();
        assert!(!st.emergency_stop && st.motors_enabled == [false; 6]);
        assert_eq!(st.control_mode, ControlMode::Standby);
    }

    #[test]
    fn flange_pose_at_zero_matches_the_sdk_fk() {
        // piper.md section 9.2: (56.128, 0, 213.266 mm, 0, 85 deg, 0) for DH offset 1.
        let (xyz, rpy) = flange_pose([0.0; 6]);
        assert!((xyz[0] - 0.056128).abs() < 2e-6, "{xyz:?}");
        assert!(
            xyz[1].abs() < 1e-9 && (xyz[2] - 0.213266).abs() < 2e-6,
            "{xyz:?}"
        );
        assert!(rpy[0].abs() < 1e-6 && rpy[2].abs() < 1e-6, "{rpy:?}");
        assert!((rpy[1].to_degrees() - 85.0).abs() < 1e-3, "{rpy:?}");
    }

    #[test]
    fn config_validation_names_the_field() {
        let err = SimPiper::new(SimConfig {
            tau_s: 0.0,
            ..SimConfig::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("tau_s"), "{err}");
        let cfg: SimConfig = serde_json::from_str(r#"{"tau_s": 0.1}"#).unwrap();
        assert_eq!(cfg.tau_s, 0.1);
        assert_eq!(cfg.joint_limits, DEFAULT_JOINT_LIMITS);
    }

    #[test]
    fn sim_bus_runs_on_the_real_clock() {
        let (bus, mut t) = SimBus::start("test", SimConfig::default()).unwrap();
        let start = Instant::now();
        let mut n = 0;
        while start.elapsed() < Duration::from_millis(200) {
            if t.recv(Duration::from_millis(10)).unwrap().is_some() {
                n += 1;
            }
        }
        // 3040 frames/s for 0.2 s; generous bounds for a loaded 2-core machine.
        assert!((300..=800).contains(&n), "{n} frames in 0.2 s");
        bus.handle().update_faults(|f| f.silent = true);
        while t.try_recv().unwrap().is_some() {}
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(t.try_recv().unwrap(), None, "silent sim still sends");
        t.send(&cmd::enable(7, true).unwrap()).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(bus.handle().state().motors_enabled, [true; 6]);
        drop(bus);
        // The thread is gone: the host end reports it.
        std::thread::sleep(Duration::from_millis(20));
        assert!(matches!(
            t.recv(Duration::from_millis(5)),
            Err(TransportError::Closed { .. })
        ));
    }
}
