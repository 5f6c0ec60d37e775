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

use crate::limits::{DEFAULT_JOINT_LIMITS, GRIPPER_MAX_OPENING_M, JointLimit};
use crate::protocol::codes::{
    ArmStatusCode, ControlMode, GripperCode, InstallPose, MitMode, MotorLimitQuery, MoveMode,
    ParamQuery,
};
use crate::protocol::command::{self, ParamCommand};
use crate::protocol::{
    ArmStatus, CanFrame, DriverLowSpeed, EncodeError, Feedback, GripperFeedback, MotorLimits,
    decode, ids,
};
use crate::transport::{CanTransport, TransportError};

mod config;
mod feedback;
mod startup;

pub use config::{DriverConfig, DriverError, Mismatch, MismatchPolicy};
pub use feedback::{FeedbackState, LinkState};
pub use startup::{FirmwareReadback, StartReport};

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
