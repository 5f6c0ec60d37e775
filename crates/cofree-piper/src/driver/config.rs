//! The driver's configuration, the firmware-parameter mismatches and the driver's errors.

use super::*;

/// What a firmware parameter that differs from the configuration does at start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
