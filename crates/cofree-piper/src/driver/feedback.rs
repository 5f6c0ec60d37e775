//! What the arm reports, as last received, and the state of the feedback stream.

use super::*;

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
    pub(super) fn seen_after(&self, id: u16, since: Instant) -> bool {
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
    pub(super) fn ingest(&mut self, frame: &CanFrame, now: Instant) {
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
