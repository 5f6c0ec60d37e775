//! `Pipeline::step`: one control cycle, in stages: the chunk's checks ([`chunk`]), the
//! candidates and their evaluation (`candidates`), the choice (`choice`), test-time
//! refinement (`refine`), the gate, recovery (`recover`) and the output limits (`limits`).
//! This file holds the state and orchestrates the stages.

use std::sync::Arc;

use super::config::{OutputLimits, PipelineConfig};
use crate::clearance::{AllowedContact, AttachedObject, CollisionChecker, LabelScratch};
use crate::error::{CoreError, Result};
use crate::gate::{Action, Gate, GateConfig, GateState, Reason};
use crate::kinematics::ChunkMode;
use crate::recovery::arm_dofs;
use crate::risk::RiskEstimator;
use crate::robot::{Arm, Robot};

mod candidates;
pub use candidates::CandidateSet;
mod choice;
mod chunk;
mod join;
mod limits;
mod recover;
mod refine;
mod types;

use candidates::{Batch, WarmStart};
pub use chunk::{ChunkError, MAX_CHUNK_BEAMS, MAX_CHUNK_HORIZON, sequence_refused};
use join::Join;
use limits::OutputLimiter;
pub use types::{
    CandidateRecord, CandidateSource, Chunk, Decision, JoinRecord, RecoveryRecord, StepInput,
    StepOutput,
};

/// The control step with its state (gate memory, current chunk, last command).
pub struct Pipeline {
    cfg: PipelineConfig,
    gate_cfg: GateConfig,
    checker: CollisionChecker,
    estimator: Box<dyn RiskEstimator>,
    gate: Gate,
    /// The robot model (shared with the checker; cheap to hand to helpers).
    robot: Arc<Robot>,
    chunk: Option<Arc<Chunk>>,
    last_seq: Option<u64>,
    /// When the last accepted chunk started: its stamp, or the cycle time that took it when
    /// it was stamped ahead (so a future stamp cannot postpone its staleness).
    last_start: Option<f64>,
    /// The last command and the output limits.
    limiter: OutputLimiter,
    cycle: u64,
    scratch: LabelScratch,
    batch: Batch,
    probes: Batch,
    /// The last evaluation's IK solutions, the next one's seeds.
    warm: WarmStart,
    arm_dofs: Vec<usize>,
    /// The cycle's reference state and target (scratch).
    base: Vec<f64>,
    target: Vec<f64>,
    /// The sliding join of two objects declared joined, from the cycle that joined them.
    join: Option<Join>,
    /// The join ended while the two were still declared joined (it is not made again until
    /// they are declared joined afresh).
    join_ended: bool,
}

impl Pipeline {
    /// A pipeline over `robot` with `estimator`.
    pub fn new(
        robot: Robot,
        cfg: PipelineConfig,
        estimator: Box<dyn RiskEstimator>,
    ) -> Result<Pipeline> {
        cfg.validate()
            .map_err(|message| CoreError::InvalidArgument {
                what: "config",
                message,
            })?;
        let checker = CollisionChecker::new(robot, cfg.margin)?;
        let mut gate_cfg = cfg.gate.clone();
        gate_cfg.hysteresis = cfg.switches.hysteresis;
        let arm_dofs = arm_dofs(checker.robot());
        Ok(Pipeline {
            robot: Arc::new(checker.robot().clone()),
            scratch: checker.label_scratch(),
            limiter: OutputLimiter::new(checker.robot().dof(), cfg.limits, cfg.dt),
            checker,
            estimator,
            gate: Gate::default(),
            chunk: None,
            last_seq: None,
            last_start: None,
            cycle: 0,
            batch: Batch::default(),
            probes: Batch::default(),
            warm: WarmStart::default(),
            arm_dofs,
            base: Vec::new(),
            target: Vec::new(),
            join: None,
            join_ended: false,
            gate_cfg,
            cfg,
        })
    }

    /// A pipeline with the geometric risk estimator of the config.
    pub fn geometric(robot: Robot, cfg: PipelineConfig) -> Result<Pipeline> {
        let est = Box::new(cfg.geometric_risk);
        Self::new(robot, cfg, est)
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// The collision checker (robot model + held objects).
    pub fn checker(&self) -> &CollisionChecker {
        &self.checker
    }

    /// The gate's counters.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Sets the held objects (as a step's grasp state would).
    pub fn set_objects(&mut self, objects: [Option<AttachedObject>; 2]) -> Result<()> {
        self.sync_objects(&objects)
    }

    /// The joint trajectory of candidate `i` of the last evaluation: with the last cycle's
    /// [`Decision::chosen`], the plan the arms were commanded along (what a viewer draws).
    /// Only meaningful for an index of the last cycle's [`Decision::candidates`] (a cycle
    /// that holds evaluates nothing and leaves the previous evaluation here).
    pub fn candidate_trajectory(&self, i: usize) -> Option<&crate::kinematics::Trajectory> {
        if i < self.batch.set.sources.len() {
            self.batch.trajs.get(i)
        } else {
            None
        }
    }

    /// The estimator's name.
    pub fn estimator_name(&self) -> &str {
        self.estimator.name()
    }

    /// Runs one control cycle.
    pub fn step(&mut self, input: &StepInput) -> StepOutput {
        let mut out = StepOutput::empty();
        self.step_into(input, &mut out);
        out
    }

    /// [`step`](Self::step) into `out`, whose buffers (the candidate records and the
    /// command) it reuses: what a caller that runs the step every cycle uses. Once the
    /// buffers have grown, a cycle on an unchanged chunk allocates nothing in the pipeline's
    /// own code (the estimator and the recovery's solver have their own buffers).
    pub fn step_into(&mut self, input: &StepInput, out: &mut StepOutput) {
        let mut candidates = std::mem::take(&mut out.decision.candidates);
        candidates.clear();
        let mut command = out.command.take().unwrap_or_default();
        self.cycle += 1;
        let robot_dof = self.checker.robot().dof();
        let mut decision = Decision {
            cycle: self.cycle,
            t: input.t,
            state: self.gate.state(),
            candidates,
            ..Decision::empty()
        };
        // 1. joint state
        let q_ok = input.q.len() == robot_dof
            && input.q.iter().all(|v| v.is_finite())
            && input.t.is_finite();
        if !q_ok {
            let g = self
                .gate
                .update(1.0, None, Some(Reason::FeedbackLost), 0, &self.gate_cfg);
            decision.state = g.state;
            decision.reason = g.reason;
            decision.from = g.from;
            out.command = self.limiter.last_command().map(|c| {
                command.clone_from(c);
                command
            });
            out.decision = decision;
            return;
        }
        let q = &input.q;
        let mut hold = input.hold;
        // the real time this command covers: since the last command, at most one period
        let elapsed = self.limiter.elapsed(input.t);
        // 2. grasp state
        if let Err(e) = self.sync_objects(&input.objects) {
            hold = hold.or(Some(Reason::InvalidInput));
            decision.rejected_chunk = Some(format!("grasp state: {e}"));
        }
        // 3. new chunk
        if let Some(c) = &input.chunk {
            match self.validate_chunk(c, input.t) {
                Ok(()) => {
                    self.last_seq = Some(c.seq);
                    self.last_start = Some(c.stamp.min(input.t));
                    self.chunk = Some(Arc::new(c.clone()));
                }
                Err(why) => {
                    self.chunk = None;
                    decision.rejected_chunk = Some(why.to_string());
                    hold = hold.or(Some(Reason::ChunkRejected));
                }
            }
        }
        // 3b. intended contacts: given, else the current chunk's jaw commands
        let allowed = input.contact.unwrap_or_else(|| AllowedContact {
            objects_joined: input.joined,
            ..self.chunk_intent(q, input.t)
        });
        if let Err(e) = self.sync_allowed(allowed) {
            hold = hold.or(Some(Reason::InvalidInput));
            decision.rejected_chunk = Some(format!("contact state: {e}"));
        }
        decision.contact = self.checker.allowed_contact();
        // 4. reference state: the last command while the arm tracks it, else the measurement
        let mut base = std::mem::take(&mut self.base);
        self.limiter
            .reference_into(self.checker.robot(), q, &mut base);
        if let Ok(d) = self.checker.min_distance(q, &mut self.scratch.ws) {
            decision.clearance_m = d;
        }
        // 4b. the sliding join of two objects declared joined: made on the first cycle they
        // are, kept while they stay joined; at the reference state, from which the
        // candidates are planned (the measurement lags a moving command, and each arm's
        // lag differs: binding the measured tips would bind that lag)
        let mut offset = None; // (lateral m, tilt rad) of the reference state from the join
        if allowed.objects_joined && self.cfg.join.enabled && self.cfg.switches.gate {
            let robot = self.checker.robot();
            if self.join.is_none() && !self.join_ended {
                self.join = Join::make(robot, &base, &input.objects, &self.cfg.join);
            }
            if let Some(j) = self.join {
                let m = j.measure(robot, &base);
                if j.holds(robot, &base, m, &self.cfg.join) {
                    offset = Some(m);
                } else {
                    // a gripper let go, or the two are past the projection's reach: no
                    // join until they are declared joined afresh
                    self.join = None;
                    self.join_ended = true;
                }
            }
        } else {
            self.join = None;
            self.join_ended = false;
        }
        decision.join = offset.map(|(lateral, tilt)| JoinRecord {
            lateral_mm: lateral * 1e3,
            tilt_deg: tilt.to_degrees(),
        });
        // 5. chunk timing
        let mut step_index = 0;
        let mut progress = 1.0;
        if hold.is_none() {
            hold = match &self.chunk {
                None => Some(Reason::NoChunk),
                Some(c) => {
                    let age = input.t - c.stamp;
                    let k = (age / c.dt + 1e-9).floor().max(0.0) as usize;
                    step_index = k;
                    progress = chunk_progress(c, input.t, elapsed);
                    if input.t - self.last_start.unwrap_or(c.stamp) > self.cfg.stale_after {
                        Some(Reason::StaleChunk)
                    } else if k >= c.horizon {
                        Some(Reason::ChunkExhausted)
                    } else {
                        None
                    }
                }
            };
        }
        if let Some(c) = &self.chunk {
            decision.chunk_seq = Some(c.seq);
            decision.task_id = c.task_id;
        }
        decision.chunk_step = step_index;

        // 6. candidates, risk, choice
        let mut chosen: Option<usize> = None;
        let mut floor: Option<Reason> = None;
        let mut risk = 1.0;
        let mut failed: Option<Reason> = None;
        if hold.is_none() {
            match self.evaluate_chunk(&base, step_index) {
                Ok((c, f, r)) => {
                    chosen = c;
                    floor = f;
                    risk = r;
                }
                Err(e) => {
                    // typed: the estimator's own failures and the geometry's (IK, clearance)
                    // get their reason codes, and the message is kept in the decision
                    failed = Some(match e {
                        CoreError::Estimator { .. } => Reason::EstimatorError,
                        _ => Reason::GeometryError,
                    });
                    decision.step_error = Some(e.to_string());
                }
            }
            self.records_into(&mut decision.candidates);
        }
        if let Some(r) = failed {
            hold = Some(r);
        }
        let task = self.chunk.as_ref().map_or(0, |c| c.task_id);

        // 7. gate
        let (action, alpha) = if !self.cfg.switches.gate && hold.is_none() {
            decision.state = GateState::Normal;
            decision.reason = Reason::Ungated;
            (Action::Execute, 1.0)
        } else {
            let g = self.gate.update(risk, floor, hold, task, &self.gate_cfg);
            decision.state = g.state;
            decision.reason = g.reason;
            decision.from = g.from;
            decision.stall_cause = g.stall_cause;
            (g.action, g.alpha)
        };
        decision.chosen = chosen;
        decision.risk = risk;
        decision.alpha = alpha;

        // 8. command
        let mut target = std::mem::take(&mut self.target);
        target.clone_from(&base);
        match action {
            // braking executes the chosen candidate's own path, slower each cycle
            Action::Execute | Action::Brake => {
                if let Some(n) = chosen {
                    let first = self.batch.trajs[n].step(0);
                    // a Cartesian step is an increment: only the part of it that falls into
                    // the time this command covers is applied (extra cycles do not re-apply it)
                    let mode = self.chunk.as_ref().map_or(ChunkMode::Joint, |c| c.mode);
                    let scale = if mode == ChunkMode::Cartesian {
                        alpha * progress
                    } else {
                        alpha
                    };
                    // a gripper target is absolute: it moves by the same fraction alpha as the
                    // arm, so that a slowed arm does not close its jaw ahead of the plan
                    for (d, t) in target.iter_mut().enumerate() {
                        let j = &self.checker.robot().joints()[d];
                        *t = if !j.gripper {
                            base[d] + scale * (first[d] - base[d])
                        } else if alpha >= 1.0 {
                            first[d]
                        } else {
                            base[d] + alpha * (first[d] - base[d])
                        };
                    }
                }
            }
            Action::Recover if self.cfg.switches.recovery => {
                let rec = self.recover(&base, &mut target, elapsed);
                if rec.error.is_some() {
                    decision.reason = Reason::RecoveryFailed;
                    target.clone_from(&base);
                } else if let Some(j) = self.join {
                    // the recovery's motion keeps the join too (within the joint limits)
                    j.project_config(
                        self.checker.robot(),
                        &mut target,
                        &mut self.batch.poses,
                        &self.cfg.join,
                    );
                }
                decision.recovery = Some(rec);
            }
            Action::Recover | Action::Hold => {}
        }
        decision.limited = self.limiter.limit_into(
            self.checker.robot(),
            q,
            &base,
            &target,
            input.t,
            elapsed,
            &mut command,
        );
        self.base = base;
        self.target = target;
        out.command = Some(command);
        out.decision = decision;
    }

    /// The intended contacts of the current chunk at time `t`: a gripper whose jaw target
    /// in the nominal beam's remaining steps lies below its measured opening `q` closes on
    /// the other arm's object ([`AllowedContact`]).
    fn chunk_intent(&self, q: &[f64], t: f64) -> AllowedContact {
        let Some(c) = &self.chunk else {
            return AllowedContact::NONE;
        };
        let robot = self.checker.robot();
        let width = robot.chunk_width(c.mode);
        let k = (((t - c.stamp) / c.dt + 1e-9).floor().max(0.0) as usize).min(c.horizon);
        let rows = c.actions[k * width..c.horizon * width].chunks_exact(width);
        AllowedContact::of_chunk(robot, q, rows, c.mode)
    }

    fn sync_allowed(&mut self, allowed: AllowedContact) -> Result<()> {
        if self.checker.allowed_contact() != allowed {
            self.checker.set_allowed_contact(allowed)?;
            self.scratch = self.checker.label_scratch();
        }
        Ok(())
    }

    fn sync_objects(&mut self, objects: &[Option<AttachedObject>; 2]) -> Result<()> {
        for arm in Arm::BOTH {
            let want = &objects[arm.index()];
            if self.checker.object(arm) != want.as_ref() {
                match want {
                    Some(o) => self.checker.attach(arm, o.shape.clone(), o.pose)?,
                    None => self.checker.detach(arm)?,
                }
                self.scratch = self.checker.label_scratch();
            }
        }
        Ok(())
    }

    /// Builds, evaluates and chooses among the candidates of the current chunk from its step
    /// `k` on. Returns the chosen candidate, a geometric veto and the chosen risk.
    fn evaluate_chunk(
        &mut self,
        base: &[f64],
        k: usize,
    ) -> Result<(Option<usize>, Option<Reason>, f64)> {
        let Some(chunk) = self.chunk.clone() else {
            return Ok((None, Some(Reason::NoChunk), 1.0));
        };
        self.build_candidates(&chunk, base, k)?;
        self.choose(&chunk, base)
    }

    fn records_into(&self, out: &mut Vec<CandidateRecord>) {
        let b = &self.batch;
        out.clear();
        out.extend((0..b.set.sources.len()).map(|i| CandidateRecord {
            source: b.set.sources[i],
            risk: b.estimates[i].risk,
            d_min_mm: b.estimates[i].d_min_mm,
            ttc_s: b.estimates[i].ttc_s,
            geo_d_min_mm: b.geometry[i].d_min * 1000.0,
            feasible: b.geometry[i].feasible,
            contact: b.geometry[i].contact,
        }));
    }
}

/// The fraction of a Cartesian chunk step that falls into the time `elapsed` (s) before `t`:
/// step `s` of the chunk is spread over `(stamp + (s - 1) dt, stamp + s dt]` (so a fresh
/// chunk at the period moves one full step, as before), and a cycle applies the part of the
/// chunk's progress since its previous command, at most one step. Many cycles within one
/// step together apply that step once.
fn chunk_progress(c: &Chunk, t: f64, elapsed: f64) -> f64 {
    let horizon = c.horizon as f64;
    let at = |tau: f64| ((tau - c.stamp) / c.dt + 1.0).clamp(0.0, horizon);
    let p = at(t) - at(t - elapsed);
    if p.is_finite() {
        p.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Variant, scenario};

    /// The full pipeline without candidate jitter (a jittered candidate may move up to
    /// `jitter.position` per step more than the chunk asks; these tests measure the chunk's
    /// own timing).
    fn pipeline() -> Pipeline {
        let mut cfg = PipelineConfig::variant(Variant::Full);
        cfg.jitter.position = 0.0;
        cfg.jitter.rotation = 0.0;
        cfg.jitter.joint = 0.0;
        Pipeline::geometric(Robot::piper_dual().unwrap(), cfg).unwrap()
    }

    /// Runs cycles at `rate_hz` for `duration` s with perfect tracking; `chunk(k, t)` gives
    /// the chunk of cycle `k`. Returns the cycle times and the commands.
    fn run(
        p: &mut Pipeline,
        rate_hz: f64,
        duration: f64,
        chunk: impl Fn(u64, f64, &[f64]) -> Option<Chunk>,
    ) -> (Vec<f64>, Vec<Vec<f64>>) {
        let mut q = scenario::reach_pose();
        let (mut ts, mut cmds) = (Vec::new(), Vec::new());
        let n = (duration * rate_hz) as u64;
        for k in 0..n {
            let t = 100.0 + k as f64 / rate_hz;
            let out = p.step(&StepInput {
                t,
                q: q.clone(),
                chunk: chunk(k, t, &q),
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            });
            let c = out.command.unwrap();
            q.clone_from(&c);
            ts.push(t);
            cmds.push(c);
        }
        (ts, cmds)
    }

    /// Largest joint speed between consecutive commands, relative to each joint's limit.
    fn worst_speed_ratio(robot: &Robot, ts: &[f64], cmds: &[Vec<f64>]) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 1..cmds.len() {
            let h = ts[i] - ts[i - 1];
            for (d, j) in robot.joints().iter().enumerate() {
                worst = worst.max((cmds[i][d] - cmds[i - 1][d]).abs() / h / j.velocity);
            }
        }
        worst
    }

    /// Per command, the largest tool speed of either arm (m/s), and the left tool's path
    /// length (m).
    fn tool_motion(robot: &Robot, ts: &[f64], cmds: &[Vec<f64>]) -> (f64, f64) {
        let (mut worst, mut path): (f64, f64) = (0.0, 0.0);
        for i in 1..cmds.len() {
            let (a, b) = (robot.ee_poses(&cmds[i - 1]), robot.ee_poses(&cmds[i]));
            for arm in 0..2 {
                let d = (b[arm].translation.vector - a[arm].translation.vector).norm();
                worst = worst.max(d / (ts[i] - ts[i - 1]));
                if arm == 0 {
                    path += d;
                }
            }
        }
        (worst, path)
    }

    #[test]
    fn cartesian_flood_at_450_hz_keeps_the_chunk_speed() {
        let speed = 0.05; // m/s, each tool, apart (no risk)
        let fresh =
            |k: u64, t: f64, _: &[f64]| Some(scenario::converging_chunk(k + 1, t, -speed, vec![]));
        // the reference: a fresh chunk every cycle at the control rate (IK error included)
        let mut p = pipeline();
        let robot = p.checker().robot().clone();
        let (ts, cmds) = run(&mut p, 30.0, 0.6, fresh);
        let (ref_speed, ref_path) = tool_motion(&robot, &ts, &cmds);
        assert!(
            ref_speed < 1.5 * speed && ref_path > 0.8 * speed * 0.6,
            "{ref_speed} {ref_path}"
        );
        // a flood: a fresh chunk every cycle at 450 Hz
        let mut p = pipeline();
        let (ts, cmds) = run(&mut p, 450.0, 0.6, fresh);
        assert!(worst_speed_ratio(&robot, &ts, &cmds) <= 1.0 + 1e-9);
        let (flood_speed, flood_path) = tool_motion(&robot, &ts, &cmds);
        // per command, up to the IK tolerance (1 mm / 0.01 rad per step) around the chunk's
        // speed; before, each cycle re-applied a whole step (15 x at 450 Hz)
        assert!(
            flood_speed <= ref_speed * 1.5,
            "tool speed {flood_speed:.3} m/s under the flood, {ref_speed:.3} m/s at 30 Hz"
        );
        // the same path per unit of time: it does move, at the chunk's pace
        assert!(
            flood_path <= ref_path * 1.1 && flood_path >= ref_path * 0.8,
            "path {flood_path:.4} m under the flood, {ref_path:.4} m at 30 Hz"
        );
    }

    #[test]
    fn joint_limits_hold_per_unit_of_time_at_450_hz() {
        let mut p = pipeline();
        let robot = p.checker().robot().clone();
        let cfg = p.config().clone();
        // a fresh absolute-joint chunk every cycle, each asking for 2.4 rad/s from where the
        // arm is now (every step feasible): only the limiter bounds the speed
        let joint_chunk = |k: u64, t: f64, q: &[f64]| {
            let mut actions = Vec::new();
            for s in 0..4 {
                let mut row = q.to_vec();
                // both arms turn outwards (away from each other)
                row[0] += 0.08 * (s + 1) as f64;
                row[6] -= 0.08 * (s + 1) as f64;
                actions.extend(row);
            }
            Chunk {
                seq: k + 1,
                stamp: t,
                task_id: 0,
                mode: ChunkMode::Joint,
                dt: 1.0 / 30.0,
                horizon: 4,
                beams: 1,
                actions,
                z: vec![],
            }
        };
        let (ts, cmds) = run(&mut p, 450.0, 0.5, |k, t, q| Some(joint_chunk(k, t, q)));
        let ratio = worst_speed_ratio(&robot, &ts, &cmds);
        assert!(
            ratio <= cfg.limits.velocity_scale + 1e-9,
            "joint speed {ratio:.2} x its limit"
        );
        // the acceleration limit, per unit of time
        for i in 2..cmds.len() {
            let (h0, h1) = (ts[i - 1] - ts[i - 2], ts[i] - ts[i - 1]);
            for d in [0, 6] {
                let v0 = (cmds[i - 1][d] - cmds[i - 2][d]) / h0;
                let v1 = (cmds[i][d] - cmds[i - 1][d]) / h1;
                if v1.abs() > v0.abs() {
                    let a = (v1.abs() - v0.abs()) / h1;
                    assert!(
                        a <= cfg.limits.max_acceleration * (1.0 + 1e-6),
                        "acceleration {a:.2} rad/s^2 at cycle {i}"
                    );
                }
            }
        }
        // it still gets there at the limit speed
        assert!((cmds[cmds.len() - 1][0] - scenario::reach_pose()[0]).abs() > 0.5);
    }

    /// An estimator that always fails.
    struct Broken;
    impl RiskEstimator for Broken {
        fn name(&self) -> &str {
            "broken"
        }
        fn estimate(
            &mut self,
            _: &crate::risk::RiskBatch<'_>,
            _: &mut [crate::risk::RiskEstimate],
        ) -> Result<()> {
            Err(CoreError::Estimator {
                path: "broken.onnx".into(),
                message: "the model's output is NaN".into(),
            })
        }
    }

    #[test]
    fn an_evaluation_error_holds_with_its_reason_and_message() {
        let cfg = PipelineConfig::variant(Variant::Full);
        let mut p = Pipeline::new(Robot::piper_dual().unwrap(), cfg, Box::new(Broken)).unwrap();
        let q = scenario::reach_pose();
        let out = p.step(&StepInput {
            t: 1.0,
            q: q.clone(),
            chunk: Some(scenario::converging_chunk(1, 1.0, 0.05, vec![])),
            objects: [None, None],
            hold: None,
            contact: None,
            joined: false,
        });
        let d = out.decision;
        assert_eq!(
            (d.state, d.reason),
            (GateState::Fault, Reason::EstimatorError)
        );
        assert!(
            d.step_error
                .as_deref()
                .is_some_and(|m| m.contains("output is NaN")),
            "{:?}",
            d.step_error
        );
        // the arms hold where they are
        assert_eq!(out.command.unwrap(), q);
    }

    #[test]
    fn the_same_timing_at_30_hz_is_unchanged() {
        // one chunk, 30 Hz cycles: one full step per cycle, as before
        let mut p = pipeline();
        let robot = p.checker().robot().clone();
        let (_, cmds) = run(&mut p, 30.0, 0.3, |k, t, _| {
            (k == 0).then(|| scenario::converging_chunk(1, t, -0.05, vec![]))
        });
        let y = |c: &Vec<f64>| robot.ee_poses(c)[0].translation.y;
        let start = y(&scenario::reach_pose());
        // the left tool moves +y by about speed x dt per cycle (IK error: up to 1 mm / 0.01 rad)
        let step = y(&cmds[0]) - start;
        let nominal = 0.05 / 30.0;
        assert!(
            step > 0.9 * nominal && step < 1.4 * nominal,
            "first step {step}"
        );
        // five steps (the chunk goes stale after stale_after = 0.2 s: six cycles)
        let total = y(&cmds[4]) - start;
        assert!(
            total > 4.5 * nominal && total < 5.0 * 1.4 * nominal,
            "five steps {total}"
        );
    }

    #[test]
    fn a_stale_sequence_is_rebaselined_and_a_future_stamp_goes_stale_on_time() {
        let mut p = pipeline();
        let q = scenario::reach_pose();
        let stale = p.config().stale_after;
        let step = |p: &mut Pipeline, t: f64, chunk: Option<Chunk>| {
            p.step(&StepInput {
                t,
                q: q.clone(),
                chunk,
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            })
            .decision
        };
        let d = step(
            &mut p,
            10.0,
            Some(scenario::converging_chunk(u64::MAX, 10.0, -0.05, vec![])),
        );
        assert_eq!(d.chunk_seq, Some(u64::MAX));
        // a restarted publisher: refused while the last chunk is fresh ...
        let d = step(
            &mut p,
            10.05,
            Some(scenario::converging_chunk(1, 10.05, -0.05, vec![])),
        );
        assert!(d.rejected_chunk.is_some());
        // ... taken once it is older than stale_after
        let t = 10.0 + stale + 0.01;
        let d = step(
            &mut p,
            t,
            Some(scenario::converging_chunk(2, t, -0.05, vec![])),
        );
        assert_eq!((d.chunk_seq, d.rejected_chunk.as_deref()), (Some(2), None));
        // a chunk stamped 0.4 s ahead goes stale stale_after after it was taken
        let t = 20.0;
        let d = step(
            &mut p,
            t,
            Some(scenario::converging_chunk(3, t + 0.4, -0.05, vec![])),
        );
        assert_eq!(d.chunk_seq, Some(3));
        let d = step(&mut p, t + stale + 0.01, None);
        assert_eq!(d.reason, Reason::StaleChunk);
    }
}
