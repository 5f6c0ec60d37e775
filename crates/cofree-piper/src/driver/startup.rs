//! Start-up: feedback check, firmware readback and comparison, enable sequence, mode
//! selection.

use super::*;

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

impl<T: CanTransport> PiperDriver<T> {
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
}
