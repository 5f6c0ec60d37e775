//! The execution gate: hysteresis between blocking and resuming, velocity scaling in
//! between, a saturation watchdog, and a reason code on every decision.
//!
//! With risk `r` of the chosen candidate and thresholds `tau_down < tau_up`:
//! - `r > tau_up`: block and recover;
//! - `r <= tau_down`: execute;
//! - in between: execute with the commanded velocity scaled by `alpha = clip(1 - r/tau_up, 0, 1)`.
//!
//! A block's first response keeps the plan: the gate brakes along the chosen candidate's own
//! path (its velocity ramps to zero over `brake_cycles`), and deflects (recovery, the barrier
//! QP) only when the risk is still above `tau_down` once stopped, or at once when the
//! geometry vetoes the path itself (clearance below `d_hard`, contact, no feasible candidate).
//!
//! Once blocked (or after a fault), execution resumes only after `r <= tau_down` for `k_resume`
//! consecutive cycles, `r` being the risk of the best candidate of the cycle. Without
//! hysteresis (an ablation), it resumes as soon as `r <= tau_up`. If `r` stays saturated
//! (>= `saturation`) for `watchdog_cycles`, the watchdog stops recovery and holds position.
//! If nothing resumes within `stall_cycles` blocked cycles, the gate reports `stalled` with
//! the cause that kept it blocked and holds position (it still resumes when the risk allows).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The gate's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum GateState {
    /// Executing the chosen candidate at full speed.
    Normal,
    /// Executing with velocity scaled by alpha.
    Scaled,
    /// Blocked: recovery motion towards the safe set.
    Recovering,
    /// Holding position (watchdog, stale input, shadow mode, ...).
    Hold,
    /// Holding position because of a fault (lost feedback, estimator failure).
    Fault,
    /// Blocked: slowing to a stop along the chosen candidate's own path before deflecting.
    Braking,
}

/// Why the gate decided what it did (every decision carries one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// Risk at or below tau_down.
    LowRisk,
    /// Risk between the thresholds: velocity scaled.
    RiskScaled,
    /// Risk above tau_up.
    RiskAboveBlock,
    /// The geometric clearance is below d_hard, whatever the learned risk.
    GeometryFloor,
    /// No limit-feasible candidate.
    Infeasible,
    /// Recovering: risk not yet low for k_resume cycles.
    Recovering,
    /// Resumed after k_resume low-risk cycles.
    Resumed,
    /// Watchdog: risk saturated for too long.
    RiskSaturated,
    /// The recovery solver failed: holding.
    RecoveryFailed,
    /// No action chunk received yet.
    NoChunk,
    /// The newest chunk is older than stale_after.
    StaleChunk,
    /// The chunk is exhausted (all its steps executed).
    ChunkExhausted,
    /// The last chunk was rejected by validation.
    ChunkRejected,
    /// Joint feedback lost or invalid.
    FeedbackLost,
    /// The risk estimator failed.
    EstimatorError,
    /// Shadow mode: decisions are logged, the arms hold.
    ShadowMode,
    /// An operator asked to hold.
    OperatorHold,
    /// Holding after an external hold until risk is low for k_resume cycles.
    AwaitingResume,
    /// Gating is switched off (vanilla): the nominal chunk is executed.
    Ungated,
    /// An input (joint state, grasp state) was invalid.
    InvalidInput,
    /// An arm's firmware reports an emergency stop (0x2A1 status 0x01).
    ArmEmergencyStop,
    /// An arm's collision protection tripped (0x2A1 status 0x07, 0x261-0x266 byte 5 bit 4).
    ArmCollision,
    /// A joint of an arm lost communication (0x2A1 status 0x05 or byte 7 bits).
    JointCommFault,
    /// A joint driver reports a fault: over-temperature, over-current, driver error, stall,
    /// under-voltage or a motor no longer enabled (0x261-0x266 byte 5, 0x2A8 byte 6).
    DriverFault,
    /// A joint exceeds its angle limit in the firmware (0x2A1 status 0x04 or byte 6 bits).
    JointLimitFault,
    /// The arm controller reports a fault of its own: brake not released, joint status
    /// abnormal, other fault, NTC over-temperature (0x2A1 status 0x06, 0x09, 0x0A, 0x0E, 0x0F).
    ArmFault,
    /// An arm is not under CAN joint control: another control mode (teach, remote, ...),
    /// another move mode, or a drag-teach state (0x2A1 bytes 0, 2, 3; status 0x08, 0x0B-0x0D).
    ArmNotCommandable,
    /// Risk above tau_up: braking along the chosen candidate's path (the first response).
    Braking,
    /// Blocked for `stall_cycles` without being able to resume: holding; the decision's
    /// `stall_cause` names what kept the gate blocked.
    Stalled,
    /// The geometry failed on a candidate (IK or clearance query error; the decision's
    /// `step_error` has the message): holding, as a fault.
    GeometryError,
}

impl Reason {
    /// True for reasons that put the gate in [`GateState::Fault`]: after one, resuming needs
    /// `k_resume` consecutive low-risk cycles without it.
    pub fn is_fault(self) -> bool {
        matches!(
            self,
            Reason::FeedbackLost | Reason::EstimatorError | Reason::GeometryError
        ) || self.is_firmware_fault()
    }

    /// The reasons that name a fault the arm firmware reports.
    pub const FIRMWARE_FAULTS: [Reason; 7] = [
        Reason::ArmEmergencyStop,
        Reason::ArmCollision,
        Reason::JointCommFault,
        Reason::DriverFault,
        Reason::JointLimitFault,
        Reason::ArmFault,
        Reason::ArmNotCommandable,
    ];

    /// True for the reasons that name a fault the arm firmware reports
    /// ([`Reason::FIRMWARE_FAULTS`]).
    pub fn is_firmware_fault(self) -> bool {
        Reason::FIRMWARE_FAULTS.contains(&self)
    }
}

/// Blocking and resuming thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Thresholds {
    /// Block above this risk.
    pub tau_up: f64,
    /// Resume at or below this risk.
    pub tau_down: f64,
    /// Consecutive low-risk cycles needed to resume.
    pub k_resume: u32,
    /// The geometric floor (m) of this task, when it has its own (None: the pipeline's
    /// `d_hard`). A task whose motion passes within a few millimetres of the other arm by
    /// design (a hand-over) may need a lower floor than one that never comes close.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d_hard: Option<f64>,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            tau_up: 0.85,
            tau_down: 0.30,
            k_resume: 5,
            d_hard: None,
        }
    }
}

/// Gate settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct GateConfig {
    /// Thresholds for tasks without their own.
    pub default: Thresholds,
    /// Task-conditioned thresholds by task id.
    pub per_task: BTreeMap<u32, Thresholds>,
    /// Hysteresis on (off: resume as soon as risk <= tau_up; an ablation).
    pub hysteresis: bool,
    /// Risk at or above which the estimate counts as saturated.
    pub saturation: f64,
    /// Saturated cycles after which the watchdog holds.
    pub watchdog_cycles: u32,
    /// Cycles over which a block brakes along the path before deflecting (0: deflect at
    /// once, the behaviour before braking existed).
    pub brake_cycles: u32,
    /// Blocked cycles without a resume after which the gate reports `stalled` and holds
    /// (0: never).
    pub stall_cycles: u32,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            default: Thresholds::default(),
            per_task: BTreeMap::new(),
            hysteresis: true,
            saturation: 0.995,
            watchdog_cycles: 90,
            brake_cycles: 6,
            stall_cycles: 150,
        }
    }
}

impl GateConfig {
    /// The thresholds that apply to `task`.
    pub fn thresholds(&self, task: u32) -> Thresholds {
        self.per_task.get(&task).copied().unwrap_or(self.default)
    }

    /// Checks 0 <= tau_down < tau_up <= 1 and k_resume >= 1 everywhere.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let check = |name: String, t: &Thresholds| {
            if !(0.0 <= t.tau_down && t.tau_down < t.tau_up && t.tau_up <= 1.0) {
                return Err(format!(
                    "{name}: need 0 <= tau_down < tau_up <= 1, got tau_down={} tau_up={}",
                    t.tau_down, t.tau_up
                ));
            }
            if t.k_resume == 0 {
                return Err(format!("{name}: k_resume must be >= 1"));
            }
            if let Some(d) = t.d_hard
                && !(d.is_finite() && d >= 0.0)
            {
                return Err(format!("{name}: d_hard must be >= 0, got {d}"));
            }
            Ok(())
        };
        check("gate.default".into(), &self.default)?;
        for (task, t) in &self.per_task {
            check(format!("gate.per_task.{task}"), t)?;
        }
        if !(0.0..=1.0).contains(&self.saturation) {
            return Err(format!(
                "gate.saturation must be in [0, 1], got {}",
                self.saturation
            ));
        }
        Ok(())
    }
}

/// What the control step should do this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// Execute the chosen candidate's first step (scaled by alpha).
    Execute,
    /// Execute the chosen candidate's first step, scaled by alpha (braking along its path).
    Brake,
    /// Execute a recovery motion.
    Recover,
    /// Hold position.
    Hold,
}

/// One gate decision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GateDecision {
    /// State after the update.
    pub state: GateState,
    /// Why.
    pub reason: Reason,
    /// Velocity scale in [0, 1] (1 in normal, 0 when not executing).
    pub alpha: f64,
    /// What to command.
    pub action: Action,
    /// The state before, when it changed.
    pub from: Option<GateState>,
    /// While stalled: the cause that kept the gate blocked (`risk_above_block`,
    /// `geometry_floor` or `infeasible`).
    pub stall_cause: Option<Reason>,
}

/// The gate's memory between cycles.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Gate {
    state: Option<GateState>,
    /// Blocked by risk or a fault: resuming needs k_resume low-risk cycles.
    latched: bool,
    low_count: u32,
    saturated_count: u32,
    /// Cycles braked since the block.
    brake_count: u32,
    /// The velocity scale the braking ramps down from.
    brake_from: f64,
    /// Blocked cycles (not holding for an external reason) since the last resume.
    blocked_count: u32,
    /// The last executed velocity scale.
    last_alpha: f64,
    /// Number of block -> resume transitions so far.
    pub resumes: u64,
    /// Number of execute -> block transitions so far.
    pub blocks: u64,
    /// While stalled: what kept the gate blocked.
    stall_cause: Option<Reason>,
}

impl Gate {
    /// True while blocked by risk or a fault (resuming needs k_resume low-risk cycles).
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// The current state (`Hold` before the first update).
    pub fn state(&self) -> GateState {
        self.state.unwrap_or(GateState::Hold)
    }

    /// Updates the gate with this cycle's risk. `floor` names a geometric veto (infeasible
    /// candidate or clearance below d_hard), which counts as risk 1. `hold` is an external
    /// reason to hold (stale or missing chunk, lost feedback, shadow mode, ...).
    pub fn update(
        &mut self,
        risk: f64,
        floor: Option<Reason>,
        hold: Option<Reason>,
        task: u32,
        cfg: &GateConfig,
    ) -> GateDecision {
        let before = self.state();
        let t = cfg.thresholds(task);
        let r = if floor.is_some() || !risk.is_finite() {
            1.0
        } else {
            risk.clamp(0.0, 1.0)
        };
        let (state, reason, action) = if let Some(h) = hold {
            self.low_count = 0;
            self.saturated_count = 0;
            let s = if h.is_fault() {
                self.latched = true;
                GateState::Fault
            } else {
                GateState::Hold
            };
            (s, h, Action::Hold)
        } else {
            if r >= cfg.saturation {
                self.saturated_count = self.saturated_count.saturating_add(1);
            } else {
                self.saturated_count = 0;
            }
            let cause = floor.unwrap_or(Reason::RiskAboveBlock);
            if self.latched {
                let ready = if cfg.hysteresis {
                    if r <= t.tau_down {
                        self.low_count += 1;
                    } else {
                        self.low_count = 0;
                    }
                    self.low_count >= t.k_resume
                } else {
                    r <= t.tau_up
                };
                self.blocked_count = self.blocked_count.saturating_add(1);
                if ready {
                    self.low_count = 0;
                    self.latched = false;
                    self.blocked_count = 0;
                    self.resumes += 1;
                    self.execute_state(r, &t, Reason::Resumed)
                } else if self.saturated_count >= cfg.watchdog_cycles {
                    (GateState::Hold, Reason::RiskSaturated, Action::Hold)
                } else if cfg.stall_cycles > 0 && self.blocked_count > cfg.stall_cycles {
                    self.stall_cause = Some(if r > t.tau_down {
                        cause
                    } else {
                        Reason::AwaitingResume
                    });
                    (GateState::Hold, Reason::Stalled, Action::Hold)
                } else if before == GateState::Braking
                    && floor.is_none()
                    && self.brake_count < cfg.brake_cycles
                {
                    self.brake_count += 1;
                    (GateState::Braking, Reason::Braking, Action::Brake)
                } else if before == GateState::Recovering
                    || (before == GateState::Braking && r > t.tau_down)
                {
                    (
                        GateState::Recovering,
                        floor.unwrap_or(Reason::Recovering),
                        Action::Recover,
                    )
                } else if r > t.tau_up {
                    // blocked after an external hold and still risky: recover
                    (GateState::Recovering, cause, Action::Recover)
                } else {
                    (GateState::Hold, Reason::AwaitingResume, Action::Hold)
                }
            } else if r > t.tau_up {
                self.low_count = 0;
                self.latched = true;
                self.blocks += 1;
                self.blocked_count = 1;
                if floor.is_none() && cfg.brake_cycles > 0 {
                    self.brake_count = 1;
                    self.brake_from = self.last_alpha;
                    (GateState::Braking, Reason::Braking, Action::Brake)
                } else {
                    (GateState::Recovering, cause, Action::Recover)
                }
            } else {
                self.execute_state(
                    r,
                    &t,
                    if r <= t.tau_down {
                        Reason::LowRisk
                    } else {
                        Reason::RiskScaled
                    },
                )
            }
        };
        let alpha = match (state, action) {
            (GateState::Normal, Action::Execute) => 1.0,
            (GateState::Scaled, Action::Execute) => (1.0 - r / t.tau_up).clamp(0.0, 1.0),
            // a linear ramp to zero over brake_cycles from the last executed scale
            (GateState::Braking, Action::Brake) => {
                let n = f64::from(cfg.brake_cycles.max(1));
                (self.brake_from * (1.0 - f64::from(self.brake_count) / n)).clamp(0.0, 1.0)
            }
            _ => 0.0,
        };
        if reason != Reason::Stalled {
            self.stall_cause = None;
        }
        if state != GateState::Braking {
            self.brake_count = 0;
        }
        self.last_alpha = alpha;
        self.state = Some(state);
        GateDecision {
            state,
            reason,
            alpha,
            action,
            from: (state != before).then_some(before),
            stall_cause: self.stall_cause,
        }
    }

    fn execute_state(&self, r: f64, t: &Thresholds, reason: Reason) -> (GateState, Reason, Action) {
        if r <= t.tau_down {
            (GateState::Normal, reason, Action::Execute)
        } else {
            (
                GateState::Scaled,
                if reason == Reason::Resumed {
                    reason
                } else {
                    Reason::RiskScaled
                },
                Action::Execute,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn run(gate: &mut Gate, cfg: &GateConfig, risks: &[f64]) -> Vec<GateDecision> {
        risks
            .iter()
            .map(|&r| gate.update(r, None, None, 0, cfg))
            .collect()
    }

    #[test]
    fn blocks_scales_and_resumes_after_k() {
        let cfg = GateConfig::default();
        let mut g = Gate::default();
        let d = run(&mut g, &cfg, &[0.1, 0.5, 0.9, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]);
        assert_eq!(d[0].state, GateState::Normal);
        assert_eq!(d[1].state, GateState::Scaled);
        assert!((d[1].alpha - (1.0 - 0.5 / 0.85)).abs() < 1e-12);
        // the first response brakes along the path
        assert_eq!(d[2].state, GateState::Braking);
        assert_eq!(d[2].reason, Reason::Braking);
        assert_eq!(d[2].action, Action::Brake);
        for x in &d[3..7] {
            assert_eq!(x.action, Action::Brake);
        }
        assert_eq!(d[7].state, GateState::Normal);
        assert_eq!(d[7].reason, Reason::Resumed);
    }

    #[test]
    fn without_braking_a_block_deflects_at_once() {
        let cfg = GateConfig {
            brake_cycles: 0,
            ..GateConfig::default()
        };
        let mut g = Gate::default();
        let d = run(&mut g, &cfg, &[0.1, 0.5, 0.9, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]);
        assert_eq!(d[2].state, GateState::Recovering);
        assert_eq!(d[2].reason, Reason::RiskAboveBlock);
        for x in &d[3..7] {
            assert_eq!(x.action, Action::Recover);
        }
        assert_eq!(d[7].reason, Reason::Resumed);
    }

    #[test]
    fn braking_ramps_the_speed_to_zero_then_deflects() {
        let cfg = GateConfig::default();
        let n = cfg.brake_cycles as usize;
        let mut g = Gate::default();
        // executing at full speed, then the risk stays above tau_up
        let mut risks = vec![0.1, 0.1];
        risks.extend(vec![0.9; n + 2]);
        let d = run(&mut g, &cfg, &risks);
        let braking = &d[2..2 + n];
        assert!(braking.iter().all(|x| x.state == GateState::Braking));
        // alpha falls linearly from the executed 1.0 to zero
        for (i, x) in braking.iter().enumerate() {
            let want = 1.0 - (i + 1) as f64 / n as f64;
            assert!((x.alpha - want).abs() < 1e-12, "{i}: {}", x.alpha);
        }
        assert!(braking.windows(2).all(|w| w[1].alpha < w[0].alpha));
        // stopped and still risky: deflect, and say where from
        assert_eq!(
            (d[2 + n].state, d[2 + n].action, d[2 + n].from),
            (
                GateState::Recovering,
                Action::Recover,
                Some(GateState::Braking)
            )
        );
    }

    #[test]
    fn a_geometric_veto_deflects_at_once_even_while_braking() {
        let cfg = GateConfig::default();
        let mut g = Gate::default();
        let d = g.update(0.9, None, None, 0, &cfg);
        assert_eq!(d.state, GateState::Braking);
        let d = g.update(0.0, Some(Reason::GeometryFloor), None, 0, &cfg);
        assert_eq!(
            (d.state, d.reason, d.action),
            (
                GateState::Recovering,
                Reason::GeometryFloor,
                Action::Recover
            )
        );
    }

    #[test]
    fn a_block_that_never_clears_is_reported_stalled_with_its_cause() {
        let cfg = GateConfig {
            stall_cycles: 10,
            ..GateConfig::default()
        };
        let mut g = Gate::default();
        let d = run(&mut g, &cfg, &[0.5; 12].map(|_| 0.9));
        assert!(d[..10].iter().all(|x| x.reason != Reason::Stalled));
        assert_eq!(
            (d[10].state, d[10].reason, d[10].action, d[10].stall_cause),
            (
                GateState::Hold,
                Reason::Stalled,
                Action::Hold,
                Some(Reason::RiskAboveBlock)
            )
        );
        // a stall still resumes when the risk allows, and the cause is cleared
        let d = run(&mut g, &cfg, &[0.1; 5]);
        assert_eq!(d[4].reason, Reason::Resumed);
        assert_eq!(d[4].stall_cause, None);
        assert!(d[..4].iter().all(|x| x.stall_cause.is_some()));
    }

    #[test]
    fn floor_blocks_whatever_the_risk() {
        let cfg = GateConfig::default();
        let mut g = Gate::default();
        let d = g.update(0.0, Some(Reason::GeometryFloor), None, 0, &cfg);
        assert_eq!(
            (d.state, d.reason),
            (GateState::Recovering, Reason::GeometryFloor)
        );
    }

    #[test]
    fn watchdog_holds_on_saturation() {
        let cfg = GateConfig {
            watchdog_cycles: 3,
            ..GateConfig::default()
        };
        let mut g = Gate::default();
        let d = run(&mut g, &cfg, &[1.0, 1.0, 1.0, 1.0]);
        assert_eq!(d[3].reason, Reason::RiskSaturated);
        assert_eq!(d[3].action, Action::Hold);
    }

    #[test]
    fn faults_hold_and_need_k_low_cycles_to_resume() {
        let cfg = GateConfig::default();
        let mut g = Gate::default();
        let d = g.update(0.0, None, Some(Reason::FeedbackLost), 0, &cfg);
        assert_eq!((d.state, d.action), (GateState::Fault, Action::Hold));
        let d = run(&mut g, &cfg, &[0.0; 5]);
        assert!(d[..4].iter().all(|x| x.action == Action::Hold));
        assert_eq!(d[4].reason, Reason::Resumed);
    }

    #[test]
    fn firmware_faults_latch_and_need_exactly_k_resume_clear_cycles() {
        let cfg = GateConfig::default();
        let k = cfg.default.k_resume as usize;
        for reason in Reason::FIRMWARE_FAULTS {
            assert!(
                reason.is_fault() && reason.is_firmware_fault(),
                "{reason:?}"
            );
            let mut g = Gate::default();
            run(&mut g, &cfg, &[0.0; 3]);
            for _ in 0..4 {
                let d = g.update(0.0, None, Some(reason), 0, &cfg);
                assert_eq!(
                    (d.state, d.reason, d.action),
                    (GateState::Fault, reason, Action::Hold)
                );
            }
            assert!(g.latched());
            // cleared: k_resume - 1 cycles awaiting, the k-th executes
            let d = run(&mut g, &cfg, &vec![0.0; k]);
            assert!(
                d[..k - 1]
                    .iter()
                    .all(|x| x.action == Action::Hold && x.reason == Reason::AwaitingResume),
                "{d:?}"
            );
            assert_eq!(
                (d[k - 1].reason, d[k - 1].action),
                (Reason::Resumed, Action::Execute)
            );
            // a fault again in the middle of awaiting restarts the count
            g.update(0.0, None, Some(reason), 0, &cfg);
            run(&mut g, &cfg, &vec![0.0; k - 1]);
            g.update(0.0, None, Some(reason), 0, &cfg);
            let d = run(&mut g, &cfg, &vec![0.0; k]);
            assert!(d[..k - 1].iter().all(|x| x.action == Action::Hold));
            assert_eq!(d[k - 1].reason, Reason::Resumed);
        }
        assert!(
            !Reason::ShadowMode.is_firmware_fault() && !Reason::FeedbackLost.is_firmware_fault()
        );
    }

    #[test]
    fn per_task_thresholds_apply() {
        let mut cfg = GateConfig::default();
        cfg.per_task.insert(
            7,
            Thresholds {
                tau_up: 0.95,
                tau_down: 0.5,
                k_resume: 2,
                d_hard: None,
            },
        );
        let mut g = Gate::default();
        assert_eq!(g.update(0.9, None, None, 7, &cfg).action, Action::Execute);
        assert_eq!(g.update(0.9, None, None, 0, &cfg).action, Action::Brake);
    }

    proptest! {
        #[test]
        fn never_executes_above_tau_up(risks in proptest::collection::vec(0.0f64..1.0, 1..200), hyst in any::<bool>()) {
            let cfg = GateConfig { hysteresis: hyst, ..GateConfig::default() };
            let mut g = Gate::default();
            for &r in &risks {
                let d = g.update(r, None, None, 0, &cfg);
                if d.action == Action::Execute {
                    prop_assert!(r <= cfg.default.tau_up);
                    prop_assert!(d.alpha >= 0.0 && d.alpha <= 1.0);
                }
            }
        }

        #[test]
        fn hysteresis_prevents_chattering(noise in proptest::collection::vec(-0.25f64..0.25, 50..300)) {
            // risk hovering around tau_up: above it now and then, never at or below tau_down
            let mut with = Gate::default();
            let mut without = Gate::default();
            let on = GateConfig::default();
            let off = GateConfig { hysteresis: false, ..GateConfig::default() };
            let mut crossings = 0;
            for (k, n) in noise.iter().enumerate() {
                let r = (0.8 + n * 0.5).clamp(0.31, 1.0);
                if k > 0 && ((0.8 + noise[k - 1] * 0.5) > 0.85) != (r > 0.85) { crossings += 1; }
                with.update(r, None, None, 0, &on);
                without.update(r, None, None, 0, &off);
            }
            // with hysteresis: at most one block and never a resume
            prop_assert!(with.blocks <= 1 && with.resumes == 0);
            // without: it chatters, counted, whenever the risk crosses tau_up repeatedly
            prop_assert!(without.resumes + without.blocks >= (crossings as u64).saturating_sub(1) / 2);
        }
    }
}
