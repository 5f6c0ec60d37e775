//! The PiPER driver for one arm on one [`CanTransport`]: start-up (feedback check, firmware
//! limit and collision-level readback, enable sequence, mode selection), a non-blocking
//! command stream, and the feedback state with loss detection.
//!
//! Start-up ([`PiperDriver::start`]) blocks for up to a few seconds and reads the clock; the
//! steady-state calls ([`PiperDriver::poll`], [`PiperDriver::feedback_age`],
//! [`PiperDriver::link_state`]) take `now` from the caller and never block.
//!
//! Safety: the driver never sends a motor disable (0x471 byte 1 = 0x01) or a reset (0x150
//! byte 0 = 0x02), both of which cut motor power and let the arm fall (piper.md sections 3.1,
//! 3.8, 11), except from [`PiperDriver::disable_motors`], which is for an operator only.

use std::collections::BTreeMap;
use std::fmt;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::limits::{DEFAULT_JOINT_LIMITS, GRIPPER_MAX_OPENING_M, JointLimit};
use super::protocol::codes::{
    ArmStatusCode, ControlMode, GripperCode, InstallPose, MitMode, MotorLimitQuery, MoveMode,
    ParamQuery,
};
use super::protocol::command::{self, ParamCommand};
use super::protocol::{
    ArmStatus, CanFrame, DriverLowSpeed, EncodeError, Feedback, GripperFeedback, MotorLimits,
    decode, ids,
};
use super::transport::{CanTransport, TransportError};

/// Torque constants of the SDK's effort estimate, N·m per A (piper.md section 4.4): 1.18125
/// for joints 1-3, 0.95844 for joints 4-6. (Firmware <= 1.8-2 reports J1-J3 a factor 4 low
/// per the SDK Q&A; not corrected here.)
const TORQUE_PER_AMP: [f64; 6] = [1.18125, 1.18125, 1.18125, 0.95844, 0.95844, 0.95844];
/// The frames whose age decides loss of feedback: arm status and the three joint frames.
const CORE_FEEDBACK_IDS: [u16; 4] = [
    ids::ARM_STATUS,
    ids::JOINT_FB_12,
    ids::JOINT_FB_12 + 1,
    ids::JOINT_FB_12 + 2,
];
/// Most frames one [`PiperDriver::poll`] drains (a 3040 frames/s bus gives ~100 per 33 ms).
const MAX_FRAMES_PER_POLL: usize = 8192;
/// Longest single receive wait inside the blocking start-up steps.
const PUMP_SLICE: Duration = Duration::from_millis(5);

/// What a firmware parameter that differs from the configuration does at start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MismatchPolicy {
    /// Refuse to start (nothing is enabled).
    #[default]
    Refuse,
    /// Log a warning per difference and start.
    Warn,
}

/// Driver configuration; every field has a default (serde `default`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriverConfig {
    /// Longest wait for the first complete feedback (0x2A1, 0x2A5-0x2A7), s. Default 1.
    pub startup_feedback_timeout_s: f64,
    /// Feedback older than this counts as lost, s. Default 0.05 (10 periods of the 200 Hz
    /// frames), so a loss is flagged within 100 ms even with a 30 Hz poll.
    pub feedback_timeout_s: f64,
    /// Longest wait for all six motors to report enabled, s. Default 5 (the ROS node's give-up
    /// time, piper.md section 5.1).
    pub enable_timeout_s: f64,
    /// Interval between 0x471 enable frames while waiting, s. Default 0.1 (the SDK demo
    /// resends every 10 ms, the ROS node every 1 s; section 5.1).
    pub enable_retry_interval_s: f64,
    /// Wait for each query reply (0x473, 0x47B), s. Default 0.1.
    pub query_timeout_s: f64,
    /// Tries per query before giving up. Default 3.
    pub query_attempts: u32,
    /// Longest wait for 0x2A1 to confirm CAN command control and MOVE J, s. Default 1.
    pub mode_timeout_s: f64,
    /// 0x151 speed percentage, 0-100. Default 100.
    pub speed_percent: u8,
    /// 0x151 byte 3 = 0xAD ("MIT" / high-follow: fast response, speed % ignored). Default
    /// false (position-velocity mode).
    pub high_follow: bool,
    /// Resend 0x151 before every joint command, as all SDK demos do (section 5.1 step 6).
    /// Default true.
    pub resend_mode: bool,
    /// Enable the gripper (0x159) during start. Default true.
    pub enable_gripper: bool,
    /// Gripping torque limit sent with every 0x159, N·m (0-5). Default 1 (the demos' 1000).
    pub gripper_effort_nm: f64,
    /// Joint limits the firmware must report (0x473), and the range joint targets are
    /// checked against. Default: the SDK soft limits, 3 rad/s ([`DEFAULT_JOINT_LIMITS`]).
    pub expected_joint_limits: [JointLimit; 6],
    /// Tolerance of the angle comparison, rad. Default 0.002 (the wire carries 0.1 deg =
    /// 0.0017 rad).
    pub limit_tolerance_rad: f64,
    /// Tolerance of the speed comparison, rad/s. Default 0.01.
    pub speed_tolerance_rad_s: f64,
    /// Collision-protection levels the firmware must report (0x47B); `None` reads and
    /// reports them without comparing. Default `None` (the factory value is undocumented).
    pub expected_collision_levels: Option<[u8; 6]>,
    /// What a difference between firmware and configuration does. Default `refuse`.
    pub on_mismatch: MismatchPolicy,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            startup_feedback_timeout_s: 1.0,
            feedback_timeout_s: 0.05,
            enable_timeout_s: 5.0,
            enable_retry_interval_s: 0.1,
            query_timeout_s: 0.1,
            query_attempts: 3,
            mode_timeout_s: 1.0,
            speed_percent: 100,
            high_follow: false,
            resend_mode: true,
            enable_gripper: true,
            gripper_effort_nm: 1.0,
            expected_joint_limits: DEFAULT_JOINT_LIMITS,
            limit_tolerance_rad: 0.002,
            speed_tolerance_rad_s: 0.01,
            expected_collision_levels: None,
            on_mismatch: MismatchPolicy::Refuse,
        }
    }
}

impl DriverConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DriverError> {
        let bad = |field, value: String, why| Err(DriverError::Config { field, value, why });
        for (field, v) in [
            (
                "startup_feedback_timeout_s",
                self.startup_feedback_timeout_s,
            ),
            ("feedback_timeout_s", self.feedback_timeout_s),
            ("enable_timeout_s", self.enable_timeout_s),
            ("enable_retry_interval_s", self.enable_retry_interval_s),
            ("query_timeout_s", self.query_timeout_s),
            ("mode_timeout_s", self.mode_timeout_s),
            ("limit_tolerance_rad", self.limit_tolerance_rad),
            ("speed_tolerance_rad_s", self.speed_tolerance_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 3600.0) {
                return bad(field, v.to_string(), "must be positive (and under an hour)");
            }
        }
        if self.query_attempts == 0 {
            return bad("query_attempts", "0".to_owned(), "must be at least 1");
        }
        if self.speed_percent > 100 {
            return bad(
                "speed_percent",
                self.speed_percent.to_string(),
                "must be 0-100",
            );
        }
        if !(0.0..=5.0).contains(&self.gripper_effort_nm) {
            return bad(
                "gripper_effort_nm",
                self.gripper_effort_nm.to_string(),
                "must be 0-5 N·m",
            );
        }
        for l in &self.expected_joint_limits {
            if !(l.min_rad < l.max_rad && l.max_speed_rad_s > 0.0) {
                return bad(
                    "expected_joint_limits",
                    format!("{l:?}"),
                    "needs min_rad < max_rad and max_speed_rad_s > 0",
                );
            }
        }
        if let Some(levels) = self.expected_collision_levels
            && levels.iter().any(|l| *l > 8)
        {
            return bad(
                "expected_collision_levels",
                format!("{levels:?}"),
                "each 0-8 (0 = off)",
            );
        }
        Ok(())
    }
}

/// One difference between the firmware's parameters and the configuration.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Mismatch {
    /// A joint limit (0x473) differs by more than the tolerance.
    JointLimit {
        /// Joint 1..=6.
        joint: u8,
        /// "min angle", "max angle" or "max speed".
        quantity: &'static str,
        /// Configured value (rad or rad/s).
        expected: f64,
        /// Firmware value (rad or rad/s).
        actual: f64,
        /// "rad" or "rad/s".
        unit: &'static str,
    },
    /// The collision-protection levels (0x47B) differ.
    CollisionLevels {
        /// Configured levels of joints 1-6.
        expected: [u8; 6],
        /// Firmware levels of joints 1-6.
        actual: [u8; 6],
    },
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::JointLimit {
                joint,
                quantity,
                expected,
                actual,
                unit,
            } => write!(
                f,
                "joint {joint} {quantity}: firmware {actual:.4} {unit}, configured {expected:.4} {unit}"
            ),
            Self::CollisionLevels { expected, actual } => write!(
                f,
                "collision-protection levels: firmware {actual:?}, configured {expected:?}"
            ),
        }
    }
}

fn list(mismatches: &[Mismatch]) -> String {
    mismatches
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// Why the driver could not do what was asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A command could not be encoded.
    #[error("cannot encode a command: {0}")]
    Encode(#[from] EncodeError),
    /// A configuration value is out of range.
    #[error("driver config: {field} = {value} is invalid: {why}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What is accepted.
        why: &'static str,
    },
    /// No (complete) feedback arrived at start.
    #[error(
        "no feedback from the arm on {bus} within {waited_s:.2} s (never seen: {missing}); is \
         the arm powered and the CAN interface up at 1 Mbit/s?"
    )]
    NoFeedback {
        /// Transport name.
        bus: String,
        /// How long it waited, s.
        waited_s: f64,
        /// The feedback IDs not seen.
        missing: String,
    },
    /// Not every motor reported enabled in time.
    #[error(
        "motors {not_enabled:?} did not report enabled (0x261-0x266 byte 5 bit 6) within \
         {waited_s:.2} s after {attempts} enable frames on {bus}"
    )]
    EnableTimeout {
        /// Transport name.
        bus: String,
        /// How long it waited, s.
        waited_s: f64,
        /// 0x471 frames sent.
        attempts: u32,
        /// Joints (1..=6) not reporting enabled.
        not_enabled: Vec<u8>,
    },
    /// A query got no reply.
    #[error("no reply to {what} on {bus} after {attempts} tries of {timeout_s} s each")]
    QueryTimeout {
        /// Transport name.
        bus: String,
        /// The query, e.g. "0x472 limits of motor 3 (reply 0x473)".
        what: String,
        /// Tries made.
        attempts: u32,
        /// Wait per try, s.
        timeout_s: f64,
    },
    /// The arm did not confirm the mode.
    #[error(
        "the arm on {bus} did not confirm CAN command control / MOVE J on 0x2A1 within \
         {waited_s:.2} s (last reported: {reported})"
    )]
    ModeNotConfirmed {
        /// Transport name.
        bus: String,
        /// How long it waited, s.
        waited_s: f64,
        /// The last reported control / move mode.
        reported: String,
    },
    /// The firmware's limits or collision levels differ from the configuration.
    #[error(
        "firmware parameters differ from the configuration (on_mismatch = \"refuse\", nothing \
         was enabled): {}",
        list(.mismatches)
    )]
    FirmwareMismatch {
        /// Every difference found.
        mismatches: Vec<Mismatch>,
    },
    /// A command before the arm is ready for it.
    #[error("cannot {action}: {why}")]
    NotReady {
        /// What was asked.
        action: &'static str,
        /// What is missing.
        why: &'static str,
    },
    /// A joint target outside the configured limits (or not finite).
    #[error("joint {joint} target {value_rad} rad is outside [{min_rad}, {max_rad}] rad")]
    TargetOutOfLimits {
        /// Joint 1..=6.
        joint: u8,
        /// The target given, rad.
        value_rad: f64,
        /// Lowest allowed, rad.
        min_rad: f64,
        /// Highest allowed, rad.
        max_rad: f64,
    },
    /// A gripper target outside its stroke (or not finite).
    #[error("gripper target {value_m} m is outside [0, {max_m}] m")]
    GripperOutOfRange {
        /// The target given, m.
        value_m: f64,
        /// Widest opening, m.
        max_m: f64,
    },
}

/// Everything the arm has reported, as last received.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeedbackState {
    /// Joint angles from 0x2A5-0x2A7, rad (0 until received).
    pub joint_pos_rad: [f64; 6],
    /// Output-shaft speeds from 0x251-0x256, rad/s.
    pub joint_speed_rad_s: [f64; 6],
    /// Phase currents from 0x251-0x256, A.
    pub joint_current_a: [f64; 6],
    /// Joint torques estimated from the currents as the SDK does (section 4.4), N·m.
    pub joint_effort_nm: [f64; 6],
    /// Last 0x2A8.
    pub gripper: Option<GripperFeedback>,
    /// Last 0x2A1.
    pub arm_status: Option<ArmStatus>,
    /// Last 0x261-0x266 per joint.
    pub low_speed: [Option<DriverLowSpeed>; 6],
    /// Last 0x473 per motor.
    pub motor_limits: [Option<MotorLimits>; 6],
    /// Last 0x47B.
    pub collision_levels: Option<[u8; 6]>,
    /// When each ID was last received (the caller's `now` of that poll).
    pub last_seen: BTreeMap<u16, Instant>,
    /// Frames received.
    pub frames: u64,
    /// Frames with a known ID that did not decode.
    pub decode_errors: u64,
    /// Frames with an ID the decoder does not know.
    pub unknown_frames: u64,
}

impl FeedbackState {
    /// Enabled bit (0x261-0x266 byte 5 bit 6) per joint; `false` until reported.
    pub fn motors_enabled(&self) -> [bool; 6] {
        std::array::from_fn(|i| self.low_speed[i].is_some_and(|l| l.status.enabled))
    }

    /// Whether collision protection has tripped: 0x2A1 status 0x07 or any 0x261-0x266 byte 5
    /// bit 4 (piper.md section 11).
    pub fn collision(&self) -> bool {
        self.arm_status
            .is_some_and(|s| s.status == ArmStatusCode::Collision)
            || self.low_speed.iter().flatten().any(|l| l.status.collision)
    }

    /// The arm status code, if 0x2A1 was received.
    pub fn status_code(&self) -> Option<ArmStatusCode> {
        self.arm_status.map(|s| s.status)
    }

    /// The gripper opening (total jaw distance), m.
    pub fn gripper_opening_m(&self) -> Option<f64> {
        self.gripper.map(|g| g.opening_m)
    }

    /// When `id` was last received.
    pub fn last_seen(&self, id: u16) -> Option<Instant> {
        self.last_seen.get(&id).copied()
    }

    /// Whether `id` was received after `since`.
    fn seen_after(&self, id: u16, since: Instant) -> bool {
        self.last_seen(id).is_some_and(|t| t > since)
    }

    /// Age of the stalest of `ids` at `now`; `None` if any was never received.
    pub fn age_of(&self, ids: &[u16], now: Instant) -> Option<Duration> {
        ids.iter()
            .map(|id| {
                self.last_seen(*id)
                    .map(|t| now.saturating_duration_since(t))
            })
            .try_fold(Duration::ZERO, |acc, age| age.map(|a| acc.max(a)))
    }

    /// Takes one received frame at time `now`.
    fn ingest(&mut self, frame: &CanFrame, now: Instant) {
        self.frames += 1;
        let feedback = match decode(frame) {
            Ok(Feedback::Unknown(_)) => {
                self.unknown_frames += 1;
                return;
            }
            Ok(f) => f,
            Err(_) => {
                self.decode_errors += 1;
                return;
            }
        };
        self.last_seen.insert(frame.id, now);
        match feedback {
            Feedback::ArmStatus(s) => self.arm_status = Some(s),
            Feedback::JointAngles {
                first_joint,
                angles_rad,
            } => {
                let i = usize::from(first_joint.saturating_sub(1)).min(4);
                self.joint_pos_rad[i..i + 2].copy_from_slice(&angles_rad);
            }
            Feedback::Gripper(g) => self.gripper = Some(g),
            Feedback::DriverHighSpeed(h) => {
                if let Some(i) = joint_index(h.joint) {
                    self.joint_speed_rad_s[i] = h.speed_rad_s;
                    self.joint_current_a[i] = h.current_a;
                    self.joint_effort_nm[i] = h.current_a * TORQUE_PER_AMP[i];
                }
            }
            Feedback::DriverLowSpeed(l) => {
                if let Some(i) = joint_index(l.joint) {
                    self.low_speed[i] = Some(l);
                }
            }
            Feedback::MotorLimits(m) => {
                if let Some(i) = joint_index(m.motor) {
                    self.motor_limits[i] = Some(m);
                }
            }
            Feedback::CollisionLevels { levels } => self.collision_levels = Some(levels),
            _ => {}
        }
    }
}

/// Index 0..=5 of joint 1..=6.
fn joint_index(joint: u8) -> Option<usize> {
    (1..=6).contains(&joint).then(|| usize::from(joint - 1))
}

/// The state of the feedback stream at some `now`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum LinkState {
    /// Some core frame (0x2A1, 0x2A5-0x2A7) was never received.
    NoFeedbackYet,
    /// All core frames are younger than `feedback_timeout_s`.
    Ok {
        /// Age of the stalest core frame.
        age: Duration,
    },
    /// Some core frame is older than `feedback_timeout_s`: the arm or the bus is gone.
    FeedbackLost {
        /// Age of the stalest core frame.
        age: Duration,
    },
}

/// What the firmware reported at start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FirmwareReadback {
    /// Joint limits (0x473) of joints 1-6.
    pub joint_limits: [JointLimit; 6],
    /// Collision-protection levels (0x47B) of joints 1-6.
    pub collision_levels: [u8; 6],
}

/// What [`PiperDriver::start`] found and did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartReport {
    /// The firmware's parameters.
    pub readback: FirmwareReadback,
    /// Differences accepted under `on_mismatch = "warn"` (each also logged).
    pub mismatches: Vec<Mismatch>,
    /// 0x471 enable frames sent.
    pub enable_attempts: u32,
    /// Time from the first enable frame until all motors reported enabled, s.
    pub enable_s: f64,
}

/// The driver of one PiPER arm on `T`.
#[derive(Debug)]
pub struct PiperDriver<T: CanTransport> {
    transport: T,
    config: DriverConfig,
    feedback: FeedbackState,
    enabled: bool,
    mode_frame: Option<CanFrame>,
    readback: Option<FirmwareReadback>,
}

impl<T: CanTransport> PiperDriver<T> {
    /// A driver on `transport`; sends nothing until [`Self::start`].
    pub fn new(transport: T, config: DriverConfig) -> Result<Self, DriverError> {
        config.validate()?;
        Ok(Self {
            transport,
            config,
            feedback: FeedbackState::default(),
            enabled: false,
            mode_frame: None,
            readback: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.config
    }

    /// The feedback received so far.
    pub fn feedback(&self) -> &FeedbackState {
        &self.feedback
    }

    /// What the firmware reported at start, once read.
    pub fn readback(&self) -> Option<&FirmwareReadback> {
        self.readback.as_ref()
    }

    /// Whether the enable sequence and mode selection succeeded (joint targets accepted).
    pub fn is_ready(&self) -> bool {
        self.enabled && self.mode_frame.is_some()
    }

    /// The transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }

    /// Brings the arm up (blocking, a few 100 ms on a healthy arm): waits for feedback, reads
    /// the firmware's joint limits and collision levels and compares them with the
    /// configuration (a mismatch refuses before anything is enabled, or warns), runs the
    /// enable sequence, selects CAN command control / MOVE J and holds the current angles.
    pub fn start(&mut self) -> Result<StartReport, DriverError> {
        self.wait_for_feedback()?;
        let readback = self.read_firmware_params()?;
        let mismatches = self.compare_firmware(&readback);
        if !mismatches.is_empty() {
            match self.config.on_mismatch {
                MismatchPolicy::Refuse => return Err(DriverError::FirmwareMismatch { mismatches }),
                MismatchPolicy::Warn => {
                    for m in &mismatches {
                        tracing::warn!(bus = self.transport.name(), "firmware parameter: {m}");
                    }
                }
            }
        }
        let (enable_attempts, enable_s) = self.enable()?;
        self.select_joint_mode()?;
        tracing::info!(
            bus = self.transport.name(),
            enable_attempts,
            enable_s,
            "PiPER enabled, CAN command control / MOVE J"
        );
        Ok(StartReport {
            readback,
            mismatches,
            enable_attempts,
            enable_s,
        })
    }

    /// Receives (blocking) until `done` holds or `timeout` passes; returns whether it held.
    fn pump_until(
        &mut self,
        timeout: Duration,
        mut done: impl FnMut(&FeedbackState) -> bool,
    ) -> Result<bool, DriverError> {
        let deadline = Instant::now() + timeout;
        loop {
            if done(&self.feedback) {
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            if let Some(frame) = self.transport.recv(left.min(PUMP_SLICE))? {
                self.feedback.ingest(&frame, Instant::now());
            }
        }
    }

    /// Waits until 0x2A1 and 0x2A5-0x2A7 have all been received.
    pub fn wait_for_feedback(&mut self) -> Result<(), DriverError> {
        let timeout = secs(self.config.startup_feedback_timeout_s);
        let ok = self.pump_until(timeout, |fb| {
            CORE_FEEDBACK_IDS
                .iter()
                .all(|id| fb.last_seen(*id).is_some())
        })?;
        if ok {
            return Ok(());
        }
        let missing = CORE_FEEDBACK_IDS
            .iter()
            .filter(|id| self.feedback.last_seen(**id).is_none())
            .map(|id| format!("0x{id:03X}"))
            .collect::<Vec<_>>()
            .join(", ");
        Err(DriverError::NoFeedback {
            bus: self.transport.name().to_owned(),
            waited_s: timeout.as_secs_f64(),
            missing,
        })
    }

    /// Sends `query` until `done` holds, up to `query_attempts` times.
    fn query(
        &mut self,
        what: String,
        query: CanFrame,
        mut done: impl FnMut(&FeedbackState) -> bool,
    ) -> Result<(), DriverError> {
        let timeout = secs(self.config.query_timeout_s);
        for _ in 0..self.config.query_attempts {
            self.transport.send(&query)?;
            if self.pump_until(timeout, &mut done)? {
                return Ok(());
            }
        }
        Err(DriverError::QueryTimeout {
            bus: self.transport.name().to_owned(),
            what,
            attempts: self.config.query_attempts,
            timeout_s: self.config.query_timeout_s,
        })
    }

    /// Reads the joint limits (0x472 -> 0x473, motors 1-6) and the collision-protection
    /// levels (0x477 -> 0x47B), with retries (blocking).
    pub fn read_firmware_params(&mut self) -> Result<FirmwareReadback, DriverError> {
        let mut joint_limits = self.config.expected_joint_limits;
        for motor in 1..=6u8 {
            let i = usize::from(motor - 1);
            self.feedback.motor_limits[i] = None;
            let frame = command::query_motor_limits(motor, MotorLimitQuery::AngleAndMaxSpeed)?;
            self.query(
                format!("0x472 limits of motor {motor} (reply 0x473)"),
                frame,
                |fb| fb.motor_limits[i].is_some(),
            )?;
            if let Some(m) = self.feedback.motor_limits[i] {
                joint_limits[i] = JointLimit {
                    min_rad: m.min_angle_rad,
                    max_rad: m.max_angle_rad,
                    max_speed_rad_s: m.max_speed_rad_s,
                };
            }
        }
        self.feedback.collision_levels = None;
        let frame = command::param_config(&ParamCommand {
            query: Some(ParamQuery::CollisionLevels),
            ..ParamCommand::default()
        });
        self.query(
            "0x477 collision-level query (reply 0x47B)".to_owned(),
            frame,
            |fb| fb.collision_levels.is_some(),
        )?;
        let readback = FirmwareReadback {
            joint_limits,
            collision_levels: self.feedback.collision_levels.unwrap_or_default(),
        };
        self.readback = Some(readback.clone());
        Ok(readback)
    }

    /// Every difference between `readback` and the configuration.
    pub fn compare_firmware(&self, readback: &FirmwareReadback) -> Vec<Mismatch> {
        let mut out = Vec::new();
        let cfg = &self.config;
        for (i, (want, got)) in cfg
            .expected_joint_limits
            .iter()
            .zip(&readback.joint_limits)
            .enumerate()
        {
            let joint = u8::try_from(i + 1).unwrap_or(u8::MAX);
            for (quantity, expected, actual, tol, unit) in [
                (
                    "min angle",
                    want.min_rad,
                    got.min_rad,
                    cfg.limit_tolerance_rad,
                    "rad",
                ),
                (
                    "max angle",
                    want.max_rad,
                    got.max_rad,
                    cfg.limit_tolerance_rad,
                    "rad",
                ),
                (
                    "max speed",
                    want.max_speed_rad_s,
                    got.max_speed_rad_s,
                    cfg.speed_tolerance_rad_s,
                    "rad/s",
                ),
            ] {
                // Written so that a NaN from the firmware counts as a mismatch.
                let within = (expected - actual).abs() <= tol;
                if !within {
                    out.push(Mismatch::JointLimit {
                        joint,
                        quantity,
                        expected,
                        actual,
                        unit,
                    });
                }
            }
        }
        if let Some(expected) = cfg.expected_collision_levels
            && expected != readback.collision_levels
        {
            out.push(Mismatch::CollisionLevels {
                expected,
                actual: readback.collision_levels,
            });
        }
        out
    }

    /// The enable sequence (piper.md section 5.1 step 3, blocking): 0x471 `07 02` every
    /// `enable_retry_interval_s` until all six 0x261-0x266 received after the first one
    /// report enabled, then the gripper (0x159 enable at its current opening) if configured.
    /// Returns the frames sent and the seconds it took.
    pub fn enable(&mut self) -> Result<(u32, f64), DriverError> {
        let frame = command::enable(7, true)?;
        let since = Instant::now();
        let timeout = secs(self.config.enable_timeout_s);
        let interval = secs(self.config.enable_retry_interval_s);
        let all_enabled_since = |fb: &FeedbackState| {
            (0..6u16).all(|j| {
                fb.seen_after(ids::DRIVER_LOW_SPEED_BASE + 1 + j, since)
                    && fb.motors_enabled()[usize::from(j)]
            })
        };
        let mut attempts = 0u32;
        loop {
            let elapsed = since.elapsed();
            if elapsed >= timeout {
                let enabled = self.feedback.motors_enabled();
                let not_enabled = (1..=6u8)
                    .filter(|j| {
                        let i = usize::from(j - 1);
                        !(enabled[i]
                            && self
                                .feedback
                                .seen_after(ids::DRIVER_LOW_SPEED_BASE + u16::from(*j), since))
                    })
                    .collect();
                return Err(DriverError::EnableTimeout {
                    bus: self.transport.name().to_owned(),
                    waited_s: elapsed.as_secs_f64(),
                    attempts,
                    not_enabled,
                });
            }
            self.transport.send(&frame)?;
            attempts += 1;
            if self.pump_until(interval.min(timeout - elapsed), all_enabled_since)? {
                break;
            }
        }
        let enable_s = since.elapsed().as_secs_f64();
        self.enabled = true;
        if self.config.enable_gripper {
            let opening = self
                .feedback
                .gripper_opening_m()
                .unwrap_or(0.0)
                .clamp(0.0, GRIPPER_MAX_OPENING_M);
            self.transport.send(&command::gripper(
                opening,
                self.config.gripper_effort_nm,
                GripperCode::Enable,
                false,
            )?)?;
        }
        Ok((attempts, enable_s))
    }

    fn mode_frame(&self) -> Result<CanFrame, EncodeError> {
        let mit = if self.config.high_follow {
            MitMode::Mit
        } else {
            MitMode::PositionVelocity
        };
        command::motion_ctrl2(
            ControlMode::Can,
            MoveMode::J,
            self.config.speed_percent,
            mit,
            InstallPose::Unchanged,
        )
    }

    /// Selects CAN command control / MOVE J (0x151, section 5.1 step 4) and holds the
    /// measured angles as the target (so no stale target is chased), until 0x2A1 confirms the
    /// mode (blocking). Needs the motors enabled.
    pub fn select_joint_mode(&mut self) -> Result<(), DriverError> {
        if !self.enabled {
            return Err(DriverError::NotReady {
                action: "select the joint mode",
                why: "the motors are not enabled (run the enable sequence first)",
            });
        }
        let mode = self.mode_frame()?;
        let since = Instant::now();
        let timeout = secs(self.config.mode_timeout_s);
        let confirmed = |fb: &FeedbackState| {
            fb.seen_after(ids::ARM_STATUS, since)
                && fb.arm_status.is_some_and(|s| {
                    s.control_mode == ControlMode::Can && s.move_mode == MoveMode::J
                })
        };
        loop {
            let elapsed = since.elapsed();
            if elapsed >= timeout {
                let reported = self.feedback.arm_status.map_or_else(
                    || "nothing".to_owned(),
                    |s| format!("{:?} / MOVE {:?}", s.control_mode, s.move_mode),
                );
                return Err(DriverError::ModeNotConfirmed {
                    bus: self.transport.name().to_owned(),
                    waited_s: elapsed.as_secs_f64(),
                    reported,
                });
            }
            self.transport.send(&mode)?;
            let limits = &self.config.expected_joint_limits;
            let hold = std::array::from_fn(|i| limits[i].clamp(self.feedback.joint_pos_rad[i]));
            for frame in command::joint_targets(hold)? {
                self.transport.send(&frame)?;
            }
            let wait = Duration::from_millis(50).min(timeout - elapsed);
            if self.pump_until(wait, confirmed)? {
                break;
            }
        }
        self.mode_frame = Some(mode);
        Ok(())
    }

    /// Sends joint targets, rad (0x151 first if `resend_mode`, then 0x155-0x157); never
    /// blocks. Refuses before start and for targets outside `expected_joint_limits` by more
    /// than `limit_tolerance_rad` (targets within the tolerance are clamped into the limits).
    pub fn send_joint_targets(&mut self, q_rad: &[f64; 6]) -> Result<(), DriverError> {
        let Some(mode) = self.mode_frame.filter(|_| self.enabled) else {
            return Err(DriverError::NotReady {
                action: "send joint targets",
                why: "the arm is not enabled in CAN command / MOVE J mode (call start first)",
            });
        };
        let tol = self.config.limit_tolerance_rad;
        let mut q = *q_rad;
        for (i, (q, l)) in q
            .iter_mut()
            .zip(&self.config.expected_joint_limits)
            .enumerate()
        {
            // Within the tolerance (a measured rest angle a hair outside) is clamped; beyond
            // it, or NaN, is refused.
            if !(*q >= l.min_rad - tol && *q <= l.max_rad + tol) {
                return Err(DriverError::TargetOutOfLimits {
                    joint: u8::try_from(i + 1).unwrap_or(u8::MAX),
                    value_rad: *q,
                    min_rad: l.min_rad,
                    max_rad: l.max_rad,
                });
            }
            *q = l.clamp(*q);
        }
        let frames = command::joint_targets(q)?;
        if self.config.resend_mode {
            self.transport.send(&mode)?;
        }
        for frame in &frames {
            self.transport.send(frame)?;
        }
        Ok(())
    }

    /// Sends a gripper target: total jaw opening in m (0-0.07), with the configured effort;
    /// never blocks.
    pub fn send_gripper(&mut self, opening_m: f64) -> Result<(), DriverError> {
        if !self.enabled {
            return Err(DriverError::NotReady {
                action: "send a gripper target",
                why: "the arm is not enabled (call start first)",
            });
        }
        if !(0.0..=GRIPPER_MAX_OPENING_M).contains(&opening_m) {
            return Err(DriverError::GripperOutOfRange {
                value_m: opening_m,
                max_m: GRIPPER_MAX_OPENING_M,
            });
        }
        let frame = command::gripper(
            opening_m,
            self.config.gripper_effort_nm,
            GripperCode::Enable,
            false,
        )?;
        self.transport.send(&frame)?;
        Ok(())
    }

    /// Drains the frames received so far into the feedback state, stamped `now`; never
    /// blocks. Returns how many frames it took.
    pub fn poll(&mut self, now: Instant) -> Result<usize, DriverError> {
        let mut n = 0;
        while n < MAX_FRAMES_PER_POLL {
            let Some(frame) = self.transport.try_recv()? else {
                break;
            };
            self.feedback.ingest(&frame, now);
            n += 1;
        }
        Ok(n)
    }

    /// Age at `now` of the stalest core feedback frame (0x2A1, 0x2A5-0x2A7); `None` if one
    /// was never received.
    pub fn feedback_age(&self, now: Instant) -> Option<Duration> {
        self.feedback.age_of(&CORE_FEEDBACK_IDS, now)
    }

    /// The feedback stream's state at `now` (lost beyond `feedback_timeout_s`).
    pub fn link_state(&self, now: Instant) -> LinkState {
        match self.feedback_age(now) {
            None => LinkState::NoFeedbackYet,
            Some(age) if age.as_secs_f64() > self.config.feedback_timeout_s => {
                LinkState::FeedbackLost { age }
            }
            Some(age) => LinkState::Ok { age },
        }
    }

    /// **Operator only.** Disables every motor and the gripper (0x471 `FF 01`): motor power
    /// is cut at once and **the arm falls under gravity** (piper.md section 3.8). Never call
    /// this from an automatic safety reaction; hold position instead. Afterwards the driver
    /// needs [`Self::start`] again.
    pub fn disable_motors(&mut self) -> Result<(), DriverError> {
        self.enabled = false;
        self.mode_frame = None;
        self.transport.send(&command::enable(0xFF, false)?)?;
        Ok(())
    }
}

fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::ZERO)
}

// The driver is tested against the simulated firmware. (clippy's allow-unwrap-in-tests only
// recognises a plain `#[cfg(test)]`.)
#[cfg(all(test, feature = "sim"))]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::protocol::codes::QuickStop;
    use crate::sim::{SimBus, SimConfig, SimFaults, SimHandle, SimTransport};
    use std::sync::{Arc, Mutex};

    /// A real transport that also keeps every frame it sent, to check what went on the bus.
    struct Recording {
        inner: SimTransport,
        sent: Arc<Mutex<Vec<CanFrame>>>,
    }

    impl CanTransport for Recording {
        fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
            self.sent.lock().unwrap().push(*frame);
            self.inner.send(frame)
        }
        fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
            self.inner.recv(timeout)
        }
        fn name(&self) -> &str {
            self.inner.name()
        }
    }

    fn quick() -> DriverConfig {
        DriverConfig {
            enable_timeout_s: 1.0,
            ..DriverConfig::default()
        }
    }

    fn sim_driver(
        sim: SimConfig,
        cfg: DriverConfig,
    ) -> (
        SimBus,
        SimHandle,
        PiperDriver<Recording>,
        Arc<Mutex<Vec<CanFrame>>>,
    ) {
        sim_driver_with(sim, cfg, SimFaults::default())
    }

    /// A driver on a sim whose `faults` are set before the driver sees any frame.
    fn sim_driver_with(
        sim: SimConfig,
        cfg: DriverConfig,
        faults: SimFaults,
    ) -> (
        SimBus,
        SimHandle,
        PiperDriver<Recording>,
        Arc<Mutex<Vec<CanFrame>>>,
    ) {
        let (bus, mut transport) = SimBus::start("t", sim).unwrap();
        bus.handle().set_faults(faults);
        // Frames the sim sent before the faults took effect are dropped.
        std::thread::sleep(Duration::from_millis(5));
        while transport.try_recv().unwrap().is_some() {}
        let sent = Arc::new(Mutex::new(Vec::new()));
        let rec = Recording {
            inner: transport,
            sent: Arc::clone(&sent),
        };
        let handle = bus.handle();
        (bus, handle, PiperDriver::new(rec, cfg).unwrap(), sent)
    }

    /// Streams `q` at 200 Hz for `dur` while polling.
    fn stream(driver: &mut PiperDriver<Recording>, q: [f64; 6], dur: Duration) {
        let start = Instant::now();
        while start.elapsed() < dur {
            driver.send_joint_targets(&q).unwrap();
            driver.poll(Instant::now()).unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn no_power_cut(sent: &[CanFrame]) -> bool {
        !sent.iter().any(|f| {
            (f.id == ids::MOTOR_ENABLE && f.data[1] == 0x01)
                || (f.id == ids::MOTION_CTRL_1 && f.data[0] == QuickStop::Resume.code())
        })
    }

    #[test]
    fn start_reads_back_enables_and_follows_joint_targets() {
        let (_bus, sim, mut driver, sent) = sim_driver(SimConfig::default(), quick());
        assert!(matches!(
            driver.send_joint_targets(&[0.0; 6]),
            Err(DriverError::NotReady { .. })
        ));
        let report = driver.start().unwrap();
        assert!(report.mismatches.is_empty());
        assert_eq!(report.readback.collision_levels, [1; 6]);
        assert!(driver.is_ready());
        let truth = sim.state();
        assert_eq!(truth.motors_enabled, [true; 6]);
        assert_eq!(
            (truth.control_mode, truth.move_mode),
            (ControlMode::Can, MoveMode::J)
        );
        assert!(truth.gripper_enabled);

        let goal = [0.3, 0.4, -0.5, 0.2, -0.3, 0.6];
        stream(&mut driver, goal, Duration::from_millis(900));
        driver.send_gripper(0.03).unwrap();
        std::thread::sleep(Duration::from_millis(400));
        driver.poll(Instant::now()).unwrap();
        let fb = driver.feedback();
        let truth = sim.state();
        for ((q, g), t) in fb.joint_pos_rad.iter().zip(goal).zip(truth.q_rad) {
            assert!((q - g).abs() < 2e-3, "{q} vs goal {g}: {fb:?}");
            assert!((q - t).abs() < 1e-3, "{q} vs true {t}");
        }
        assert!((fb.gripper_opening_m().unwrap() - 0.03).abs() < 1e-3);
        assert_eq!(fb.motors_enabled(), [true; 6]);
        assert!(!fb.collision());
        assert!(matches!(
            driver.link_state(Instant::now()),
            LinkState::Ok { .. }
        ));
        assert!(
            no_power_cut(&sent.lock().unwrap()),
            "driver cut motor power"
        );
    }

    #[test]
    fn targets_outside_the_limits_are_refused_naming_the_joint() {
        let (_bus, _sim, mut driver, _) = sim_driver(SimConfig::default(), quick());
        driver.start().unwrap();
        // A hair beyond J3's max 0 (a rest angle as measured) is clamped, not refused.
        driver
            .send_joint_targets(&[0.0, -0.001, 0.001, 0.0, 0.0, 0.0])
            .unwrap();
        let err = driver
            .send_joint_targets(&[0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
            .unwrap_err();
        assert!(
            matches!(err, DriverError::TargetOutOfLimits { joint: 3, .. }),
            "{err}"
        );
        let err = driver
            .send_joint_targets(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
            .unwrap_err();
        assert!(matches!(
            err,
            DriverError::TargetOutOfLimits { joint: 1, .. }
        ));
        assert!(matches!(
            driver.send_gripper(0.08),
            Err(DriverError::GripperOutOfRange { .. })
        ));
    }

    #[test]
    fn firmware_limit_mismatch_refuses_before_enabling_or_warns() {
        let mut limits = crate::limits::DEFAULT_JOINT_LIMITS;
        limits[0].max_rad = 2.0;
        let sim_cfg = SimConfig {
            joint_limits: limits,
            ..SimConfig::default()
        };
        let (_bus, sim, mut driver, sent) = sim_driver(sim_cfg.clone(), quick());
        let err = driver.start().unwrap_err();
        let text = err.to_string();
        assert!(text.contains("joint 1 max angle"), "{text}");
        assert!(
            matches!(&err, DriverError::FirmwareMismatch { mismatches } if mismatches.len() == 1)
        );
        assert_eq!(sim.state().motors_enabled, [false; 6]);
        assert!(
            !sent
                .lock()
                .unwrap()
                .iter()
                .any(|f| f.id == ids::MOTOR_ENABLE)
        );

        let warn = DriverConfig {
            on_mismatch: MismatchPolicy::Warn,
            ..quick()
        };
        let (_bus, sim, mut driver, _) = sim_driver(sim_cfg, warn);
        let report = driver.start().unwrap();
        assert_eq!(report.mismatches.len(), 1);
        assert_eq!(sim.state().motors_enabled, [true; 6]);
    }

    #[test]
    fn collision_level_mismatch_is_reported() {
        let cfg = DriverConfig {
            expected_collision_levels: Some([3; 6]),
            ..quick()
        };
        let (_bus, _sim, mut driver, _) = sim_driver(SimConfig::default(), cfg);
        let err = driver.start().unwrap_err();
        assert!(
            err.to_string().contains("collision-protection levels"),
            "{err}"
        );
    }

    #[test]
    fn enable_gives_up_naming_the_motors_and_never_disables() {
        let (_bus, _sim, mut driver, sent) = sim_driver_with(
            SimConfig::default(),
            DriverConfig {
                enable_timeout_s: 0.3,
                enable_retry_interval_s: 0.05,
                ..DriverConfig::default()
            },
            SimFaults {
                refuse_enable: true,
                ..SimFaults::default()
            },
        );
        let err = driver.start().unwrap_err();
        match &err {
            DriverError::EnableTimeout {
                not_enabled,
                attempts,
                ..
            } => {
                assert_eq!(not_enabled, &vec![1, 2, 3, 4, 5, 6]);
                assert!(*attempts >= 3, "{attempts}");
            }
            other => panic!("{other}"),
        }
        assert!(!driver.is_ready());
        assert!(no_power_cut(&sent.lock().unwrap()));
    }

    #[test]
    fn silent_arm_at_start_is_no_feedback() {
        let (_bus, _sim, mut driver, _) = sim_driver_with(
            SimConfig::default(),
            DriverConfig {
                startup_feedback_timeout_s: 0.2,
                ..DriverConfig::default()
            },
            SimFaults {
                silent: true,
                ..SimFaults::default()
            },
        );
        let err = driver.start().unwrap_err();
        assert!(matches!(err, DriverError::NoFeedback { .. }), "{err}");
        assert!(err.to_string().contains("0x2A1"), "{err}");
    }

    #[test]
    fn loss_of_feedback_is_detected_within_100_ms() {
        let (_bus, sim, mut driver, sent) = sim_driver(SimConfig::default(), quick());
        driver.start().unwrap();
        driver.poll(Instant::now()).unwrap();
        // Deterministic: the age is the caller's clock minus the last poll's stamp.
        let t = Instant::now();
        driver.poll(t).unwrap();
        assert!(matches!(driver.link_state(t), LinkState::Ok { .. }));
        assert!(matches!(
            driver.link_state(t + Duration::from_millis(60)),
            LinkState::FeedbackLost { .. }
        ));
        // On the real clock, polling every 5 ms.
        sim.update_faults(|f| f.silent = true);
        let cut = Instant::now();
        let detected = loop {
            let now = Instant::now();
            driver.poll(now).unwrap();
            if matches!(driver.link_state(now), LinkState::FeedbackLost { .. }) {
                break now - cut;
            }
            assert!(now - cut < Duration::from_secs(1), "loss not detected");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert!(detected < Duration::from_millis(100), "{detected:?}");
        // Feedback returns: Ok again; the driver sent no disable meanwhile.
        sim.update_faults(|f| f.silent = false);
        std::thread::sleep(Duration::from_millis(30));
        let now = Instant::now();
        driver.poll(now).unwrap();
        assert!(matches!(driver.link_state(now), LinkState::Ok { .. }));
        assert!(no_power_cut(&sent.lock().unwrap()));
    }

    #[test]
    fn collision_and_status_faults_reach_the_feedback_state() {
        let (_bus, sim, mut driver, _) = sim_driver(SimConfig::default(), quick());
        driver.start().unwrap();
        sim.update_faults(|f| f.collision = true);
        std::thread::sleep(Duration::from_millis(60));
        driver.poll(Instant::now()).unwrap();
        assert!(driver.feedback().collision());
        assert_eq!(
            driver.feedback().status_code(),
            Some(ArmStatusCode::Collision)
        );
        sim.set_faults(SimFaults {
            status: Some(ArmStatusCode::JointCommFault),
            ..SimFaults::default()
        });
        std::thread::sleep(Duration::from_millis(60));
        driver.poll(Instant::now()).unwrap();
        assert!(!driver.feedback().collision());
        assert_eq!(
            driver.feedback().status_code(),
            Some(ArmStatusCode::JointCommFault)
        );
        // Effort is estimated from the current (section 4.4).
        let fb = driver.feedback();
        for ((e, c), k) in fb
            .joint_effort_nm
            .iter()
            .zip(fb.joint_current_a)
            .zip(TORQUE_PER_AMP)
        {
            assert!((e - c * k).abs() < 1e-12);
        }
    }

    #[test]
    fn operator_disable_cuts_the_motors() {
        let (_bus, sim, mut driver, sent) = sim_driver(SimConfig::default(), quick());
        driver.start().unwrap();
        driver.disable_motors().unwrap();
        assert!(!driver.is_ready());
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(sim.state().motors_enabled, [false; 6]);
        assert!(!no_power_cut(&sent.lock().unwrap()));
        assert!(matches!(
            driver.send_joint_targets(&[0.0; 6]),
            Err(DriverError::NotReady { .. })
        ));
    }

    #[test]
    fn config_defaults_fill_in_and_bad_values_are_named() {
        let cfg: DriverConfig =
            serde_json::from_str(r#"{"speed_percent": 50, "on_mismatch": "warn"}"#).unwrap();
        assert_eq!(cfg.speed_percent, 50);
        assert_eq!(cfg.on_mismatch, MismatchPolicy::Warn);
        assert_eq!(cfg.feedback_timeout_s, 0.05);
        assert!(serde_json::from_str::<DriverConfig>(r#"{"speed": 50}"#).is_err());
        let bad = DriverConfig {
            feedback_timeout_s: -1.0,
            ..DriverConfig::default()
        };
        let err = bad.validate().unwrap_err();
        assert!(err.to_string().contains("feedback_timeout_s"), "{err}");
    }
}
