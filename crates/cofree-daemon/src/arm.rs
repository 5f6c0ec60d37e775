//! One arm as the control loop sees it: sample the newest feedback, send a joint command.
//! [`PiperArm`] implements it over the PiPER driver on either CAN backend.

/// The newest feedback of one arm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArmSample {
    /// Joint positions j1..j6 (rad).
    pub q: [f64; 6],
    /// Gripper opening, both fingers (m).
    pub gripper_m: f64,
    /// Joint efforts (N m).
    pub effort_nm: [f64; 6],
    /// Age of the newest joint feedback (s).
    pub age_s: f64,
    /// Joint feedback is missing or too old: the loop holds and faults.
    pub lost: bool,
    /// The firmware raised its collision-protection flag.
    pub collision: bool,
    /// The firmware's status word, decoded, for the log (serialized by the journal).
    pub status: Option<ArmStatus>,
    /// Every fault the firmware reports now, most severe class first ([`firmware_faults`]).
    pub faults: Vec<FirmwareFault>,
}

/// One fault the firmware reports, in the class of its hold reason.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct FirmwareFault {
    /// The hold reason of its class (one of the [`Reason::is_firmware_fault`] reasons).
    pub reason: Reason,
    /// The joints it names, ascending (1..=6; 7 is the gripper); empty for an arm-wide fault.
    pub joints: Vec<u8>,
    /// What the firmware sent: frame, code, bits.
    pub detail: String,
}

/// The fault classes, most severe first: the order in which they become the hold reason.
pub const FAULT_CLASSES: [Reason; 7] = [
    Reason::ArmEmergencyStop,
    Reason::ArmCollision,
    Reason::JointCommFault,
    Reason::DriverFault,
    Reason::ArmFault,
    Reason::JointLimitFault,
    Reason::ArmNotCommandable,
];

/// The fault class (a [`FAULT_CLASSES`] reason) of a 0x2A1 arm status code, `None` for the
/// codes that are not faults: normal, and no IK solution / singularity (the arm's own
/// Cartesian planner; the daemon commands joints, MOVE J).
pub fn status_code_fault(code: ArmStatusCode) -> Option<Reason> {
    use ArmStatusCode as C;
    match code {
        C::Normal | C::NoIkSolution | C::Singularity => None,
        C::EmergencyStop => Some(Reason::ArmEmergencyStop),
        C::Collision => Some(Reason::ArmCollision),
        C::JointCommFault => Some(Reason::JointCommFault),
        C::TargetExceedsLimit => Some(Reason::JointLimitFault),
        C::BrakeNotReleased
        | C::JointStatusAbnormal
        | C::OtherFault
        | C::MainBoardOverTemp
        | C::DischargeResistorOverTemp => Some(Reason::ArmFault),
        C::DragTeachOverSpeed | C::TeachRecording | C::TeachReplay | C::TeachPaused => {
            Some(Reason::ArmNotCommandable)
        }
    }
}

/// Every fault in the arm's feedback (piper.md section 4), one entry per class, most severe
/// first; empty when there is none:
///
/// - 0x2A1 byte 1 (status code): see [`status_code_fault`];
/// - 0x2A1 byte 0 control mode other than CAN control, byte 2 move mode other than MOVE J,
///   byte 3 a drag-teach state: [`Reason::ArmNotCommandable`] (the arm does not obey CAN
///   joint targets);
/// - 0x2A1 byte 6 bits (joint angle limit): [`Reason::JointLimitFault`]; byte 7 bits (joint
///   communication): [`Reason::JointCommFault`];
/// - 0x261-0x266 byte 5: bit 4 (collision protection) [`Reason::ArmCollision`]; bits 0
///   (under-voltage), 1 / 3 (motor / driver over-temperature), 2 (over-current), 5 (driver
///   error), 7 (stall protection) and bit 6 clear (motor not enabled) [`Reason::DriverFault`];
/// - 0x2A8 byte 6 bits 0-5 (gripper under-voltage, over-temperature, over-current, sensor,
///   driver error): [`Reason::DriverFault`] on joint 7.
pub fn firmware_faults(fb: &FeedbackState) -> Vec<FirmwareFault> {
    let mut acc: [(Vec<u8>, Vec<String>); 7] = Default::default();
    let mut add = |reason: Reason, joint: Option<u8>, detail: String| {
        if let Some(k) = FAULT_CLASSES.iter().position(|r| *r == reason) {
            let (joints, details) = &mut acc[k];
            if let Some(j) = joint
                && !joints.contains(&j)
            {
                joints.push(j);
            }
            if !details.contains(&detail) {
                details.push(detail);
            }
        }
    };
    if let Some(s) = &fb.arm_status {
        if let Some(r) = status_code_fault(s.status) {
            add(
                r,
                None,
                format!(
                    "0x2A1 status 0x{:02X} {}",
                    s.status.code(),
                    serde_name(&s.status)
                ),
            );
        }
        if s.control_mode != ControlMode::Can {
            add(
                Reason::ArmNotCommandable,
                None,
                format!("0x2A1 control mode {}", serde_name(&s.control_mode)),
            );
        }
        if s.move_mode != MoveMode::J {
            add(
                Reason::ArmNotCommandable,
                None,
                format!("0x2A1 move mode {}", serde_name(&s.move_mode)),
            );
        }
        if s.teach != DragTeach::Off {
            add(
                Reason::ArmNotCommandable,
                None,
                format!("0x2A1 teach state {}", serde_name(&s.teach)),
            );
        }
        for (i, (limit, comm)) in s
            .joint_limit_exceeded
            .iter()
            .zip(&s.joint_comm_fault)
            .enumerate()
        {
            let j = joint_number(i);
            if *limit {
                add(
                    Reason::JointLimitFault,
                    Some(j),
                    "0x2A1 byte 6 angle limit bit".into(),
                );
            }
            if *comm {
                add(
                    Reason::JointCommFault,
                    Some(j),
                    "0x2A1 byte 7 communication fault bit".into(),
                );
            }
        }
    }
    for (i, l) in fb.low_speed.iter().enumerate() {
        let Some(l) = l else { continue };
        let j = joint_number(i);
        let b = &l.status;
        if b.collision {
            add(
                Reason::ArmCollision,
                Some(j),
                "0x26x byte 5 bit 4 collision protection".into(),
            );
        }
        for (set, what) in [
            (b.under_voltage, "bit 0 under-voltage"),
            (b.motor_over_temp, "bit 1 motor over-temperature"),
            (b.driver_over_current, "bit 2 over-current"),
            (b.driver_over_temp, "bit 3 driver over-temperature"),
            (b.driver_error, "bit 5 driver error"),
            (!b.enabled, "bit 6 clear: motor not enabled"),
            (b.stall, "bit 7 stall protection"),
        ] {
            if set {
                add(Reason::DriverFault, Some(j), format!("0x26x byte 5 {what}"));
            }
        }
    }
    if let Some(g) = &fb.gripper {
        let b = &g.status;
        for (set, what) in [
            (b.under_voltage, "bit 0 under-voltage"),
            (b.motor_over_temp, "bit 1 motor over-temperature"),
            (b.driver_over_current, "bit 2 over-current"),
            (b.driver_over_temp, "bit 3 driver over-temperature"),
            (b.sensor_fault, "bit 4 sensor fault"),
            (b.driver_error, "bit 5 driver error"),
        ] {
            if set {
                add(Reason::DriverFault, Some(7), format!("0x2A8 byte 6 {what}"));
            }
        }
    }
    FAULT_CLASSES
        .iter()
        .zip(acc)
        .filter(|(_, (j, d))| !j.is_empty() || !d.is_empty())
        .map(|(r, (mut joints, details))| {
            joints.sort_unstable();
            FirmwareFault {
                reason: *r,
                joints,
                detail: details.join("; "),
            }
        })
        .collect()
}

/// Joint number 1..=6 of index 0..=5.
fn joint_number(i: usize) -> u8 {
    u8::try_from(i + 1).unwrap_or(u8::MAX)
}

/// Why a command did not reach an arm.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// The joint targets (mode and joint frames) were not sent.
    #[error("joint targets not sent: {0}")]
    JointTargets(#[source] DriverError),
    /// The gripper target was not sent.
    #[error("gripper target not sent: {0}")]
    Gripper(#[source] DriverError),
}

/// What the control loop needs of an arm. Both calls take the cycle's time `now` (s,
/// [`crate::clock::monotonic_s`]): feedback age and link loss are judged at it.
pub trait ArmIo: Send {
    /// Drains received frames and returns the newest feedback as of `now`.
    fn sample(&mut self, now: f64) -> ArmSample;
    /// Sends joint targets (rad) and the gripper opening (m) at `now`.
    fn command(&mut self, q: &[f64; 6], gripper_m: f64, now: f64) -> Result<(), ArmError>;
}

use cofree_core::gate::Reason;

use crate::clock::instant_at;
use crate::ipc::serde_name;
use crate::piper::protocol::ArmStatus;
use crate::piper::protocol::codes::{ArmStatusCode, ControlMode, DragTeach, MoveMode};
use crate::piper::{
    CanTransport, DriverError, FeedbackState, LinkState, PiperDriver, SimBus, SimHandle,
};

/// One PiPER on a CAN transport (SocketCAN or the in-process simulated firmware).
pub struct PiperArm<T: CanTransport> {
    driver: PiperDriver<T>,
    /// The simulated firmware behind a `sim` transport (kept alive with the arm).
    sim: Option<SimBus>,
    last_gripper_m: f64,
}

impl<T: CanTransport> PiperArm<T> {
    /// An arm over a started driver (`PiperDriver::start` done), with its sim if any.
    pub fn new(driver: PiperDriver<T>, sim: Option<SimBus>) -> Self {
        let last_gripper_m = driver.feedback().gripper_opening_m().unwrap_or(0.0);
        PiperArm {
            driver,
            sim,
            last_gripper_m,
        }
    }

    /// Fault injection and the true state, for a simulated arm.
    pub fn sim_handle(&self) -> Option<SimHandle> {
        self.sim.as_ref().map(SimBus::handle)
    }
}

impl<T: CanTransport> ArmIo for PiperArm<T> {
    fn sample(&mut self, now: f64) -> ArmSample {
        let now = instant_at(now);
        let poll_ok = self.driver.poll(now).is_ok();
        let fb = self.driver.feedback();
        let (age_s, lost) = match self.driver.link_state(now) {
            LinkState::Ok { age } => (age.as_secs_f64(), !poll_ok),
            LinkState::FeedbackLost { age } => (age.as_secs_f64(), true),
            LinkState::NoFeedbackYet => (f64::INFINITY, true),
        };
        if let Some(g) = fb.gripper_opening_m() {
            self.last_gripper_m = g;
        }
        ArmSample {
            q: fb.joint_pos_rad,
            gripper_m: self.last_gripper_m,
            effort_nm: fb.joint_effort_nm,
            age_s,
            lost,
            collision: fb.collision(),
            status: fb.arm_status,
            faults: firmware_faults(fb),
        }
    }

    fn command(&mut self, q: &[f64; 6], gripper_m: f64, _now: f64) -> Result<(), ArmError> {
        // the driver stamps nothing on a send: the time matters only to the feedback side
        self.driver
            .send_joint_targets(q)
            .map_err(ArmError::JointTargets)?;
        self.driver
            .send_gripper(gripper_m)
            .map_err(ArmError::Gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::piper::protocol::codes::MotionStatus;
    use crate::piper::protocol::{
        ArmStatus, DriverLowSpeed, DriverStatusBits, GripperFeedback, GripperStatusBits,
    };

    fn healthy() -> FeedbackState {
        let mut fb = FeedbackState {
            arm_status: Some(ArmStatus {
                control_mode: ControlMode::Can,
                status: ArmStatusCode::Normal,
                move_mode: MoveMode::J,
                teach: DragTeach::Off,
                motion: MotionStatus::Reached,
                trajectory_point: 0,
                joint_limit_exceeded: [false; 6],
                joint_comm_fault: [false; 6],
            }),
            gripper: Some(GripperFeedback {
                opening_m: 0.02,
                effort_nm: 0.0,
                status: GripperStatusBits {
                    enabled: true,
                    homed: true,
                    ..GripperStatusBits::default()
                },
            }),
            ..FeedbackState::default()
        };
        for (i, l) in fb.low_speed.iter_mut().enumerate() {
            *l = Some(DriverLowSpeed {
                joint: joint_number(i),
                bus_voltage_v: 24.0,
                driver_temp_c: 30,
                motor_temp_c: 30,
                status: DriverStatusBits {
                    enabled: true,
                    ..DriverStatusBits::default()
                },
                bus_current_a: 0.0,
            });
        }
        fb
    }

    fn with_status(code: ArmStatusCode) -> FeedbackState {
        let mut fb = healthy();
        if let Some(s) = fb.arm_status.as_mut() {
            s.status = code;
        }
        fb
    }

    fn reasons(fb: &FeedbackState) -> Vec<Reason> {
        firmware_faults(fb).iter().map(|f| f.reason).collect()
    }

    #[test]
    fn a_healthy_arm_has_no_fault() {
        assert!(firmware_faults(&healthy()).is_empty());
        assert!(firmware_faults(&FeedbackState::default()).is_empty());
    }

    #[test]
    fn every_status_code_has_its_class() {
        use ArmStatusCode as C;
        let table = [
            (C::Normal, None),
            (C::EmergencyStop, Some(Reason::ArmEmergencyStop)),
            (C::NoIkSolution, None),
            (C::Singularity, None),
            (C::TargetExceedsLimit, Some(Reason::JointLimitFault)),
            (C::JointCommFault, Some(Reason::JointCommFault)),
            (C::BrakeNotReleased, Some(Reason::ArmFault)),
            (C::Collision, Some(Reason::ArmCollision)),
            (C::DragTeachOverSpeed, Some(Reason::ArmNotCommandable)),
            (C::JointStatusAbnormal, Some(Reason::ArmFault)),
            (C::OtherFault, Some(Reason::ArmFault)),
            (C::TeachRecording, Some(Reason::ArmNotCommandable)),
            (C::TeachReplay, Some(Reason::ArmNotCommandable)),
            (C::TeachPaused, Some(Reason::ArmNotCommandable)),
            (C::MainBoardOverTemp, Some(Reason::ArmFault)),
            (C::DischargeResistorOverTemp, Some(Reason::ArmFault)),
        ];
        for code in 0..=0x0Fu8 {
            let c = ArmStatusCode::from_code(code).unwrap();
            let want = table
                .iter()
                .find(|(k, _)| *k == c)
                .map(|(_, r)| *r)
                .unwrap();
            assert_eq!(status_code_fault(c), want, "{c:?}");
            assert_eq!(
                reasons(&with_status(c)),
                want.into_iter().collect::<Vec<_>>(),
                "{c:?}"
            );
        }
        let f = &firmware_faults(&with_status(C::EmergencyStop))[0];
        assert!(f.joints.is_empty() && f.detail.contains("0x01"), "{f:?}");
    }

    #[test]
    fn per_joint_bits_name_their_joints() {
        let mut fb = healthy();
        if let Some(s) = fb.arm_status.as_mut() {
            s.joint_comm_fault[4] = true;
            s.joint_comm_fault[1] = true;
            s.joint_limit_exceeded[5] = true;
        }
        let f = firmware_faults(&fb);
        assert_eq!(f[0].reason, Reason::JointCommFault);
        assert_eq!(f[0].joints, vec![2, 5]);
        assert!(f[0].detail.contains("byte 7"), "{f:?}");
        assert_eq!(
            (f[1].reason, f[1].joints.clone()),
            (Reason::JointLimitFault, vec![6])
        );
    }

    #[test]
    fn driver_flags_are_driver_faults_and_collision_bits_collisions() {
        type Set = fn(&mut DriverStatusBits);
        let flags: [(Set, &str); 7] = [
            (|b| b.under_voltage = true, "under-voltage"),
            (|b| b.motor_over_temp = true, "motor over-temperature"),
            (|b| b.driver_over_current = true, "over-current"),
            (|b| b.driver_over_temp = true, "driver over-temperature"),
            (|b| b.driver_error = true, "driver error"),
            (|b| b.enabled = false, "not enabled"),
            (|b| b.stall = true, "stall"),
        ];
        for (set, what) in flags {
            let mut fb = healthy();
            if let Some(l) = fb.low_speed[2].as_mut() {
                set(&mut l.status);
            }
            let f = firmware_faults(&fb);
            assert_eq!(f.len(), 1, "{what}: {f:?}");
            assert_eq!(
                (f[0].reason, f[0].joints.clone()),
                (Reason::DriverFault, vec![3]),
                "{what}"
            );
            assert!(f[0].detail.contains(what), "{what}: {}", f[0].detail);
        }
        let mut fb = healthy();
        if let Some(l) = fb.low_speed[0].as_mut() {
            l.status.collision = true;
        }
        assert_eq!(reasons(&fb), [Reason::ArmCollision]);
        let mut fb = healthy();
        if let Some(g) = fb.gripper.as_mut() {
            g.status.driver_over_current = true;
        }
        let f = firmware_faults(&fb);
        assert_eq!(
            (f[0].reason, f[0].joints.clone()),
            (Reason::DriverFault, vec![7])
        );
    }

    #[test]
    fn other_modes_mean_the_arm_is_not_under_can_control() {
        for mode in [
            ControlMode::Teach,
            ControlMode::Standby,
            ControlMode::Remote,
            ControlMode::LinkageTeachInput,
        ] {
            let mut fb = healthy();
            if let Some(s) = fb.arm_status.as_mut() {
                s.control_mode = mode;
            }
            assert_eq!(reasons(&fb), [Reason::ArmNotCommandable], "{mode:?}");
        }
        let mut fb = healthy();
        if let Some(s) = fb.arm_status.as_mut() {
            s.teach = DragTeach::StartRecording;
            s.move_mode = MoveMode::P;
        }
        let f = firmware_faults(&fb);
        assert_eq!(f.len(), 1);
        assert!(
            f[0].detail.contains("teach") && f[0].detail.contains("move mode"),
            "{f:?}"
        );
    }

    #[test]
    fn classes_come_most_severe_first() {
        let mut fb = with_status(ArmStatusCode::Collision);
        if let Some(s) = fb.arm_status.as_mut() {
            s.joint_limit_exceeded[0] = true;
            s.joint_comm_fault[0] = true;
        }
        if let Some(l) = fb.low_speed[3].as_mut() {
            l.status.driver_error = true;
        }
        assert_eq!(
            reasons(&fb),
            [
                Reason::ArmCollision,
                Reason::JointCommFault,
                Reason::DriverFault,
                Reason::JointLimitFault
            ]
        );
    }
}
