//! The firmware model: frames in, simulated time on, feedback frames out.

use super::*;

impl SimPiper {
    /// A powered-up arm at `config.initial_q_rad`, motors disabled, standby mode, time 0.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        Ok(Self {
            t_s: 0.0,
            q: config.initial_q_rad,
            qd: [0.0; 6],
            qdd: [0.0; 6],
            target: config.initial_q_rad,
            target_out_of_limits: [false; 6],
            enabled: [false; 6],
            enable_at: [None; 6],
            gripper_m: config.initial_gripper_m,
            gripper_target_m: config.initial_gripper_m,
            gripper_enabled: false,
            control_mode: ControlMode::Standby,
            move_mode: MoveMode::P,
            speed_pct: 0,
            mit: MitMode::PositionVelocity,
            estop: false,
            faults: SimFaults::default(),
            next_high_s: 0.0,
            next_low_s: 0.0,
            outbox: VecDeque::new(),
            frames_received: 0,
            bad_frames: 0,
            cfg: config,
        })
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// The injected faults.
    pub fn faults(&self) -> SimFaults {
        self.faults
    }

    /// Replaces the injected faults (takes effect at once; a collision or an emergency stop
    /// makes the arm hold).
    pub fn set_faults(&mut self, faults: SimFaults) {
        if (faults.collision && !self.faults.collision)
            || (faults.emergency_stop && !self.faults.emergency_stop)
        {
            self.hold();
        }
        self.faults = faults;
    }

    /// The true state.
    pub fn state(&self) -> SimState {
        SimState {
            t_s: self.t_s,
            q_rad: self.q,
            qd_rad_s: self.qd,
            target_rad: self.clamped_target(),
            gripper_m: self.gripper_m,
            gripper_target_m: self.gripper_target_m,
            motors_enabled: self.enabled,
            gripper_enabled: self.gripper_enabled,
            control_mode: self.control_mode,
            move_mode: self.move_mode,
            speed_pct: self.speed_pct,
            emergency_stop: self.estop,
            faults: self.faults,
            frames_received: self.frames_received,
            bad_frames: self.bad_frames,
        }
    }

    /// The next queued frame for the host, oldest first.
    pub fn pop_frame(&mut self) -> Option<CanFrame> {
        self.outbox.pop_front()
    }

    /// Every queued frame for the host, oldest first.
    pub fn drain_frames(&mut self) -> Vec<CanFrame> {
        self.outbox.drain(..).collect()
    }

    fn push(&mut self, frame: CanFrame) {
        if self.faults.silent {
            return;
        }
        if self.outbox.len() >= OUTBOX_CAPACITY {
            self.outbox.pop_front();
        }
        self.outbox.push_back(frame);
    }

    fn all_enabled(&self) -> bool {
        self.enabled.iter().all(|e| *e)
    }

    /// Whether 0x155-0x157 targets are obeyed now.
    fn accepts_joint_targets(&self) -> bool {
        self.all_enabled()
            && self.control_mode == ControlMode::Can
            && self.move_mode == MoveMode::J
            && !self.estop
            && !self.faults.collision
            && !self.faults.emergency_stop
    }

    fn clamped_target(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.cfg.joint_limits[i].clamp(self.target[i]))
    }

    /// Targets := current angles (the arm stops where it is).
    fn hold(&mut self) {
        self.target = self.q;
        self.target_out_of_limits = [false; 6];
    }

    fn set_enable(&mut self, motor: u8, enable: bool) {
        let joints = match motor {
            1..=6 => usize::from(motor - 1)..usize::from(motor),
            7 | 0xFF => 0..6,
            _ => 0..0,
        };
        for i in joints {
            if enable {
                if self.faults.refuse_enable {
                    continue;
                }
                if !self.enabled[i] && self.enable_at[i].is_none() {
                    self.enable_at[i] = Some(self.t_s + self.cfg.enable_delay_s);
                }
            } else {
                self.enabled[i] = false;
                self.enable_at[i] = None;
                self.qd[i] = 0.0;
            }
        }
        if motor == 0xFF && !(enable && self.faults.refuse_enable) {
            self.gripper_enabled = enable;
        }
    }

    /// Takes one host -> arm frame (as the firmware reads the bus). Replies to queries are
    /// queued at once; frames it does not model are ignored, undecodable ones counted.
    pub fn receive(&mut self, frame: &CanFrame) {
        self.frames_received += 1;
        let Ok(cmd) = decode_command(frame) else {
            self.bad_frames += 1;
            return;
        };
        match cmd {
            HostCommand::MotorEnable { motor, enable } => self.set_enable(motor, enable),
            HostCommand::MotionCtrl2 {
                ctrl_mode,
                move_mode,
                speed_pct,
                mit,
                ..
            } => {
                if ctrl_mode.is_commandable() && speed_pct <= 100 {
                    if (ctrl_mode, move_mode) != (self.control_mode, self.move_mode) {
                        // A mode change starts from where the arm is, not from a stale target.
                        self.hold();
                    }
                    self.control_mode = ctrl_mode;
                    self.move_mode = move_mode;
                    self.speed_pct = speed_pct;
                    self.mit = mit;
                } else {
                    self.bad_frames += 1;
                }
            }
            HostCommand::JointTargets {
                first_joint,
                angles_rad,
            } if self.accepts_joint_targets() => {
                let i = usize::from(first_joint - 1);
                for (k, q) in angles_rad.iter().enumerate() {
                    self.target[i + k] = *q;
                    self.target_out_of_limits[i + k] = !self.cfg.joint_limits[i + k].contains(*q);
                }
            }
            HostCommand::Gripper {
                opening_m, code, ..
            } => {
                self.gripper_enabled =
                    matches!(code, GripperCode::Enable | GripperCode::EnableClearError);
                if self.gripper_enabled {
                    self.gripper_target_m = opening_m.clamp(0.0, GRIPPER_MAX_OPENING_M);
                }
            }
            HostCommand::MotionCtrl1(cmd) => match cmd.quick_stop {
                QuickStop::Stop => {
                    self.estop = true;
                    self.hold();
                }
                QuickStop::Resume => {
                    // piper.md section 3.1: clears every error and flag and drops motor power.
                    self.estop = false;
                    self.set_enable(0xFF, false);
                    self.control_mode = ControlMode::Standby;
                    self.hold();
                }
                QuickStop::Inactive => {}
            },
            HostCommand::MotorLimitQuery { motor, query } if (1..=6).contains(&motor) => {
                let i = usize::from(motor - 1);
                let reply = match query {
                    MotorLimitQuery::AngleAndMaxSpeed => {
                        let l = self.cfg.joint_limits[i];
                        enc::motor_limits_reply(&MotorLimits {
                            motor,
                            max_angle_rad: l.max_rad,
                            min_angle_rad: l.min_rad,
                            max_speed_rad_s: l.max_speed_rad_s,
                        })
                    }
                    MotorLimitQuery::MaxAcceleration => {
                        enc::motor_accel_reply(motor, self.cfg.max_accel_rad_s2[i])
                    }
                };
                // The config is validated, so the encoders cannot fail on it.
                if let Ok(reply) = reply {
                    self.push(reply);
                }
            }
            HostCommand::SetMotorLimits {
                motor,
                max_angle_rad,
                min_angle_rad,
                max_speed_rad_s,
            } if (1..=6).contains(&motor) => {
                let l = &mut self.cfg.joint_limits[usize::from(motor - 1)];
                let new = JointLimit {
                    min_rad: min_angle_rad.unwrap_or(l.min_rad),
                    max_rad: max_angle_rad.unwrap_or(l.max_rad),
                    max_speed_rad_s: max_speed_rad_s.unwrap_or(l.max_speed_rad_s),
                };
                if new.min_rad < new.max_rad && new.max_speed_rad_s > 0.0 {
                    *l = new;
                    self.push(enc::setting_ack(
                        crate::protocol::ids::MOTOR_LIMIT_SET,
                        false,
                    ));
                }
            }
            HostCommand::ParamConfig(cmd) => {
                if cmd.reset == Some(ParamReset::JointLimits) {
                    self.cfg.joint_limits = DEFAULT_JOINT_LIMITS;
                    self.cfg.max_accel_rad_s2 = [DEFAULT_MAX_ACCEL_RAD_S2; 6];
                }
                if cmd.query == Some(ParamQuery::CollisionLevels) {
                    self.push(enc::collision_levels_reply(self.cfg.collision_levels));
                }
            }
            HostCommand::SetCollisionLevels { levels } if levels.iter().all(|l| *l <= 8) => {
                self.cfg.collision_levels = levels;
                self.push(enc::setting_ack(crate::protocol::ids::COLLISION_SET, false));
            }
            HostCommand::FirmwareVersionRequest => {
                self.push(enc::firmware_version_reply(&self.cfg.firmware_version));
            }
            _ => {}
        }
    }

    /// Advances simulated time by `dt_s` seconds (no-op for `dt_s <= 0` or NaN).
    pub fn advance(&mut self, dt_s: f64) {
        if dt_s > 0.0 {
            self.advance_to(self.t_s + dt_s);
        }
    }

    /// Advances simulated time to `t_s` seconds, in steps of at most 1 ms, queueing every
    /// feedback frame that falls due on the way (no-op if `t_s` is not later than now).
    pub fn advance_to(&mut self, t_s: f64) {
        if !t_s.is_finite() || t_s <= self.t_s {
            return;
        }
        // Steps are shorter than both periods, so the schedule never falls behind: a long
        // advance publishes every period on the way, as the firmware would have.
        while self.t_s < t_s {
            let dt = (t_s - self.t_s).min(MAX_STEP_S);
            self.step(dt);
            // The last step lands exactly on `t_s` (no drift from summing steps).
            self.t_s = if t_s - self.t_s <= MAX_STEP_S {
                t_s
            } else {
                self.t_s + dt
            };
            for i in 0..6 {
                if let Some(at) = self.enable_at[i]
                    && self.t_s >= at
                {
                    self.enabled[i] = true;
                    self.enable_at[i] = None;
                    self.target[i] = self.q[i];
                }
            }
            if self.t_s >= self.next_high_s {
                self.publish_high_rate();
                self.next_high_s += HIGH_RATE_PERIOD_S;
            }
            if self.t_s >= self.next_low_s {
                self.publish_low_rate();
                self.next_low_s += LOW_RATE_PERIOD_S;
            }
        }
    }

    /// One integration step of `dt` s.
    #[allow(clippy::needless_range_loop)] // six parallel per-joint arrays
    fn step(&mut self, dt: f64) {
        let moving = !self.estop && !self.faults.collision && !self.faults.emergency_stop;
        let target = self.clamped_target();
        let speed_scale = if self.mit == MitMode::Mit {
            1.0
        } else {
            (f64::from(self.speed_pct) / 100.0).clamp(0.01, 1.0)
        };
        let alpha = 1.0 - (-dt / self.cfg.tau_s).exp();
        for i in 0..6 {
            let limit = self.cfg.joint_limits[i];
            let v = if moving && self.enabled[i] {
                let vmax = limit.max_speed_rad_s * speed_scale;
                let mut v = ((target[i] - self.q[i]) * alpha / dt).clamp(-vmax, vmax);
                if self.cfg.limit_acceleration {
                    let dv = self.cfg.max_accel_rad_s2[i] * dt;
                    v = v.clamp(self.qd[i] - dv, self.qd[i] + dv);
                }
                v
            } else {
                0.0
            };
            self.qdd[i] = (v - self.qd[i]) / dt;
            self.qd[i] = v;
            self.q[i] = limit.clamp(self.q[i] + v * dt);
        }
        if moving && self.gripper_enabled {
            let a = 1.0 - (-dt / self.cfg.gripper_tau_s).exp();
            let dmax = GRIPPER_MAX_SPEED_M_S * dt;
            let d = ((self.gripper_target_m - self.gripper_m) * a).clamp(-dmax, dmax);
            self.gripper_m = (self.gripper_m + d).clamp(0.0, GRIPPER_MAX_OPENING_M);
        }
    }

    fn status_code(&self) -> ArmStatusCode {
        if let Some(code) = self.faults.status {
            code
        } else if self.faults.emergency_stop {
            ArmStatusCode::EmergencyStop
        } else if self.faults.collision {
            ArmStatusCode::Collision
        } else if self.estop {
            ArmStatusCode::EmergencyStop
        } else if !self.faults.comm_fault.is_empty() {
            ArmStatusCode::JointCommFault
        } else if !self.faults.limit_exceeded.is_empty()
            || self.target_out_of_limits.iter().any(|b| *b)
        {
            ArmStatusCode::TargetExceedsLimit
        } else {
            ArmStatusCode::Normal
        }
    }

    /// 0x2A1-0x2A8 and 0x251-0x256 (200 Hz), in ID order.
    fn publish_high_rate(&mut self) {
        let target = self.clamped_target();
        let reached = (0..6).all(|i| (target[i] - self.q[i]).abs() <= REACHED_TOL_RAD);
        let limit_bits: [bool; 6] = std::array::from_fn(|i| {
            self.target_out_of_limits[i] || self.faults.limit_exceeded.contains_index(i)
        });
        self.push(enc::arm_status(&ArmStatus {
            control_mode: self.faults.control_mode.unwrap_or(self.control_mode),
            status: self.status_code(),
            move_mode: self.move_mode,
            teach: DragTeach::Off,
            motion: if reached {
                MotionStatus::Reached
            } else {
                MotionStatus::NotReached
            },
            trajectory_point: 0,
            joint_limit_exceeded: limit_bits,
            joint_comm_fault: self.faults.comm_fault.flags(),
        }));
        let (xyz, rpy) = flange_pose(self.q);
        // Angles are clamped to the limits and the FK is bounded, so these cannot fail.
        if let Ok(frames) = enc::end_pose(xyz, rpy) {
            frames.into_iter().for_each(|f| self.push(f));
        }
        if let Ok(frames) = enc::joint_angles(self.q) {
            frames.into_iter().for_each(|f| self.push(f));
        }
        let gripper = GripperFeedback {
            opening_m: self.gripper_m,
            effort_nm: 0.0,
            status: GripperStatusBits {
                enabled: self.gripper_enabled,
                homed: true,
                driver_error: self.faults.gripper_error,
                ..GripperStatusBits::default()
            },
        };
        if let Ok(f) = enc::gripper_feedback(&gripper) {
            self.push(f);
        }
        for i in 0..6 {
            let torque = INERTIA_KG_M2[i] * self.qdd[i] + VISCOUS_NM_S[i] * self.qd[i];
            let current = (torque / TORQUE_PER_AMP[i]).clamp(-32.0, 32.0);
            let info = DriverHighSpeed {
                joint: joint_number(i),
                speed_rad_s: self.qd[i].clamp(-32.0, 32.0),
                current_a: current,
                // The unit of this field is unverified (piper.md section 4.4); the sim sends
                // the angle in 0.001 rad.
                position_raw: (self.q[i] * 1000.0).round() as i32,
            };
            if let Ok(f) = enc::driver_high_speed(&info) {
                self.push(f);
            }
        }
    }

    /// 0x261-0x266 (40 Hz).
    fn publish_low_rate(&mut self) {
        for i in 0..6 {
            let info = DriverLowSpeed {
                joint: joint_number(i),
                bus_voltage_v: self.cfg.bus_voltage_v,
                driver_temp_c: i16::from(self.cfg.temperature_c),
                motor_temp_c: self.cfg.temperature_c,
                status: DriverStatusBits {
                    enabled: self.enabled[i],
                    collision: self.faults.collision,
                    motor_over_temp: self.faults.over_temperature.contains_index(i),
                    driver_over_temp: self.faults.over_temperature.contains_index(i),
                    driver_over_current: self.faults.over_current.contains_index(i),
                    driver_error: self.faults.driver_error.contains_index(i),
                    stall: self.faults.stall.contains_index(i),
                    ..DriverStatusBits::default()
                },
                bus_current_a: 0.0,
            };
            if let Ok(f) = enc::driver_low_speed(&info) {
                self.push(f);
            }
        }
    }
}

/// Joint number 1..=6 of index 0..=5.
fn joint_number(i: usize) -> u8 {
    u8::try_from(i + 1).unwrap_or(u8::MAX)
}

type Mat4 = [[f64; 4]; 4];

fn mat_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..4).map(|k| a[r][k] * b[k][c]).sum()))
}

/// Flange pose of the SDK's FK (modified DH, piper.md section 9.2, firmware >= S-V1.6-3):
/// position in m and fixed-axis X-Y-Z angles in rad (R = Rz(RZ) Ry(RY) Rx(RX), section 3.3),
/// what the firmware reports on 0x2A2-0x2A4.
pub fn flange_pose(q_rad: [f64; 6]) -> ([f64; 3], [f64; 3]) {
    let mut t: Mat4 = std::array::from_fn(|r| std::array::from_fn(|c| f64::from(r == c)));
    for (i, (a, alpha, d, offset)) in DH.iter().enumerate() {
        let (sa, ca) = alpha.sin_cos();
        let (st, ct) = (q_rad[i] + offset).sin_cos();
        // Rot_x(alpha) Trans_x(a) Rot_z(theta) Trans_z(d)
        let link: Mat4 = [
            [ct, -st, 0.0, *a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ];
        t = mat_mul(&t, &link);
    }
    let rx = t[2][1].atan2(t[2][2]);
    let ry = (-t[2][0]).atan2(t[0][0].hypot(t[1][0]));
    let rz = t[1][0].atan2(t[0][0]);
    ([t[0][3], t[1][3], t[2][3]], [rx, ry, rz])
}
