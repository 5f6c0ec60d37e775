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
    /// The firmware's status word, decoded, for the log.
    pub status: Option<serde_json::Value>,
}

/// What the control loop needs of an arm.
pub trait ArmIo: Send {
    /// Drains received frames and returns the newest feedback at time `now` (s, monotonic).
    fn sample(&mut self, now: f64) -> ArmSample;
    /// Sends joint targets (rad) and the gripper opening (m).
    fn command(&mut self, q: &[f64; 6], gripper_m: f64, now: f64) -> Result<(), String>;
}

use std::time::Instant;

use crate::piper::{CanTransport, LinkState, PiperDriver, SimBus, SimHandle};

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
        PiperArm { driver, sim, last_gripper_m }
    }

    /// Fault injection and the true state, for a simulated arm.
    pub fn sim_handle(&self) -> Option<SimHandle> {
        self.sim.as_ref().map(SimBus::handle)
    }
}

impl<T: CanTransport> ArmIo for PiperArm<T> {
    fn sample(&mut self, _now: f64) -> ArmSample {
        let now = Instant::now();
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
            status: fb.arm_status.as_ref().and_then(|s| serde_json::to_value(s).ok()),
        }
    }

    fn command(&mut self, q: &[f64; 6], gripper_m: f64, _now: f64) -> Result<(), String> {
        self.driver.send_joint_targets(q).map_err(|e| e.to_string())?;
        self.driver.send_gripper(gripper_m).map_err(|e| e.to_string())
    }
}
