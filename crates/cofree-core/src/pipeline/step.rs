//! `Pipeline::step`: one control cycle.

use std::sync::Arc;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::config::PipelineConfig;
use crate::clearance::{AttachedObject, CollisionChecker, LabelConfig, LabelScratch};
use crate::error::{CoreError, Result};
use crate::gate::{Action, Gate, GateConfig, GateState, Reason};
use crate::kinematics::{ChunkMode, Trajectory};
use crate::recovery::{arm_dofs, solve_barrier_qp};
use crate::risk::{CandidateGeometry, RiskBatch, RiskEstimate, RiskEstimator};
use crate::robot::{Arm, Robot};

/// An action chunk from the policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    /// Sequence number (strictly increasing per publisher).
    pub seq: u64,
    /// Time (s, the step inputs' clock) at which step 0 applies.
    pub stamp: f64,
    /// Task id (selects task-conditioned thresholds).
    pub task_id: u32,
    /// Cartesian increments or absolute joints.
    pub mode: ChunkMode,
    /// Time between steps (s).
    pub dt: f64,
    /// Steps per beam.
    pub horizon: usize,
    /// Number of beams (alternative chunks; beam 0 is the nominal one).
    pub beams: usize,
    /// `beams x horizon x width` actions (width: [`Robot::chunk_width`]).
    pub actions: Vec<f64>,
    /// The VLA's visual embedding.
    pub z: Vec<f32>,
}

/// Everything one control cycle depends on.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepInput {
    /// Cycle time (s, monotonic).
    pub t: f64,
    /// Measured joint positions (joint-vector order).
    pub q: Vec<f64>,
    /// A chunk that arrived since the last cycle (the pipeline keeps the current one).
    pub chunk: Option<Chunk>,
    /// Objects held by the left and right gripper.
    pub objects: [Option<AttachedObject>; 2],
    /// An external reason to hold (lost feedback, shadow mode, rejected chunk, ...).
    pub hold: Option<Reason>,
}

/// Where a candidate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "index", rename_all = "snake_case")]
pub enum CandidateSource {
    /// The chunk's nominal beam.
    Nominal,
    /// Beam `i` of the chunk.
    Beam(u32),
    /// Jitter variant `i` of the nominal beam.
    Jitter(u32),
    /// The refined version of the chosen candidate.
    Refined,
}

/// One evaluated candidate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateRecord {
    /// Origin.
    pub source: CandidateSource,
    /// Estimated risk.
    pub risk: f64,
    /// Predicted minimum distance (mm).
    pub d_min_mm: f64,
    /// Predicted time to contact (s).
    pub ttc_s: f64,
    /// Geometric minimum distance over the horizon's waypoints (mm).
    pub geo_d_min_mm: f64,
    /// Limit-feasible.
    pub feasible: bool,
    /// Geometric contact.
    pub contact: bool,
}

/// What the recovery did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecoveryRecord {
    /// Risk of the risk-gradient proposal (None when that step is off).
    pub proposal_risk: Option<f64>,
    /// Barrier constraints in the QP.
    pub barriers: usize,
    /// Solver iterations.
    pub iterations: u32,
    /// Smallest barrier slack (m/s).
    pub min_barrier_slack: f64,
    /// Norm of the commanded arm joint velocity (rad/s).
    pub qdot_norm: f64,
    /// The solver's error, when it failed (the arms then hold).
    pub error: Option<String>,
}

/// The decision record of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Cycle counter (1-based).
    pub cycle: u64,
    /// Cycle time (s).
    pub t: f64,
    /// Sequence number of the chunk in use.
    pub chunk_seq: Option<u64>,
    /// Index of the chunk step executed this cycle.
    pub chunk_step: usize,
    /// Task id of the chunk in use.
    pub task_id: u32,
    /// Gate state after this cycle.
    pub state: GateState,
    /// Why.
    pub reason: Reason,
    /// Previous state when it changed.
    pub from: Option<GateState>,
    /// Velocity scale applied.
    pub alpha: f64,
    /// Index of the chosen candidate.
    pub chosen: Option<usize>,
    /// Risk of the chosen candidate (1 when vetoed).
    pub risk: f64,
    /// Signed clearance of the measured configuration (m).
    pub clearance_m: f64,
    /// Every candidate's estimate and geometry.
    pub candidates: Vec<CandidateRecord>,
    /// Recovery details, when recovering.
    pub recovery: Option<RecoveryRecord>,
    /// The output limits changed the command.
    pub limited: bool,
    /// A new chunk was rejected this cycle (its reason is `reason`).
    pub rejected_chunk: Option<String>,
}

/// The command and the decision of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepOutput {
    /// Joint position targets to send (joint-vector order); None: send nothing (no valid
    /// joint state has been seen yet), the firmware keeps its last target.
    pub command: Option<Vec<f64>>,
    /// The decision record.
    pub decision: Decision,
}

/// splitmix64: a tiny deterministic generator for candidate jitter.
struct Mix(u64);
impl Mix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        2.0 * ((z >> 11) as f64 / (1u64 << 53) as f64) - 1.0
    }
}

/// Buffers of one batch evaluation.
#[derive(Default)]
struct Batch {
    /// `n x h x width` actions in the chunk's mode.
    actions: Vec<f64>,
    /// `n x horizon x 14` Cartesian action stream for the estimator.
    cartesian: Vec<f64>,
    /// Per candidate: Cartesian/joint offset parameters (for the refinement gradient).
    params: Vec<Vec<f64>>,
    sources: Vec<CandidateSource>,
    trajs: Vec<Trajectory>,
    geometry: Vec<CandidateGeometry>,
    estimates: Vec<RiskEstimate>,
}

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
    last_cmd: Option<Vec<f64>>,
    /// Cycle time of `last_cmd`.
    last_cmd_t: Option<f64>,
    /// Per joint, the velocity of the last command (rad/s or m/s).
    last_vel: Vec<f64>,
    cycle: u64,
    scratch: LabelScratch,
    batch: Batch,
    probes: Batch,
    arm_dofs: Vec<usize>,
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
            last_vel: vec![0.0; checker.robot().dof()],
            checker,
            estimator,
            gate: Gate::default(),
            chunk: None,
            last_seq: None,
            last_start: None,
            last_cmd: None,
            last_cmd_t: None,
            cycle: 0,
            batch: Batch::default(),
            probes: Batch::default(),
            arm_dofs,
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

    /// The estimator's name.
    pub fn estimator_name(&self) -> &str {
        self.estimator.name()
    }

    /// Runs one control cycle.
    pub fn step(&mut self, input: &StepInput) -> StepOutput {
        self.cycle += 1;
        let robot_dof = self.checker.robot().dof();
        let mut decision = Decision {
            cycle: self.cycle,
            t: input.t,
            chunk_seq: None,
            chunk_step: 0,
            task_id: 0,
            state: self.gate.state(),
            reason: Reason::NoChunk,
            from: None,
            alpha: 0.0,
            chosen: None,
            risk: 1.0,
            clearance_m: f64::NAN,
            candidates: Vec::new(),
            recovery: None,
            limited: false,
            rejected_chunk: None,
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
            return StepOutput {
                command: self.last_cmd.clone(),
                decision,
            };
        }
        let q = &input.q;
        let mut hold = input.hold;
        // the real time this command covers: since the last command, at most one period
        let elapsed = self.elapsed(input.t);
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
                    decision.rejected_chunk = Some(why);
                    hold = hold.or(Some(Reason::ChunkRejected));
                }
            }
        }
        // 4. reference state: the last command while the arm tracks it, else the measurement
        let base = self.reference(q);
        if let Ok(d) = self.checker.min_distance(q, &mut self.scratch.ws) {
            decision.clearance_m = d;
        }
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
        let mut estimator_failed = false;
        if hold.is_none() {
            match self.evaluate_chunk(&base, step_index) {
                Ok((c, f, r)) => {
                    chosen = c;
                    floor = f;
                    risk = r;
                }
                Err(_) => estimator_failed = true,
            }
            decision.candidates = self.records();
        }
        if estimator_failed {
            hold = Some(Reason::EstimatorError);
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
            (g.action, g.alpha)
        };
        decision.chosen = chosen;
        decision.risk = risk;
        decision.alpha = alpha;

        // 8. command
        let mut target = base.clone();
        match action {
            Action::Execute => {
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
                    for (d, t) in target.iter_mut().enumerate() {
                        let j = &self.checker.robot().joints()[d];
                        *t = if j.gripper {
                            first[d]
                        } else {
                            base[d] + scale * (first[d] - base[d])
                        };
                    }
                }
            }
            Action::Recover if self.cfg.switches.recovery => {
                let rec = self.recover(&base, &mut target, elapsed);
                if rec.error.is_some() {
                    decision.reason = Reason::RecoveryFailed;
                    target.clone_from(&base);
                }
                decision.recovery = Some(rec);
            }
            Action::Recover | Action::Hold => {}
        }
        let (command, limited) = self.limit(q, &base, &target, input.t, elapsed);
        decision.limited = limited;
        StepOutput {
            command: Some(command),
            decision,
        }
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

    /// The time the command of a cycle at `t` covers: since the last command, capped at the
    /// period (`dt`); one period for the first command; 0 when the clock did not advance.
    fn elapsed(&self, t: f64) -> f64 {
        let dt = self.cfg.dt;
        match self.last_cmd_t {
            Some(last) => (t - last).clamp(0.0, dt),
            None => dt,
        }
    }

    /// The sequence rule: a chunk's `seq` must be after the last accepted one, unless that
    /// one is older than `stale_after` at `t` (a restarted or new publisher then
    /// re-baselines the sequence, so one bad number cannot hold the arms for longer).
    fn validate_chunk(&self, c: &Chunk, t: f64) -> std::result::Result<(), String> {
        let width = self.checker.robot().chunk_width(c.mode);
        let stale = self
            .last_start
            .is_some_and(|s| t - s > self.cfg.stale_after);
        if let Some(last) = self.last_seq
            && c.seq <= last
            && !stale
        {
            return Err(format!(
                "sequence {} not after {last} (replayed or reordered)",
                c.seq
            ));
        }
        if c.horizon == 0 || c.horizon > 32 {
            return Err(format!("horizon {} outside 1..=32", c.horizon));
        }
        if c.beams == 0 || c.beams > 16 {
            return Err(format!("beams {} outside 1..=16", c.beams));
        }
        if c.actions.len() != c.beams * c.horizon * width {
            return Err(format!(
                "actions hold {} values, expected beams x horizon x width = {} x {} x {width}",
                c.actions.len(),
                c.beams,
                c.horizon
            ));
        }
        if !(c.dt.is_finite() && c.dt > 0.0 && c.dt <= 1.0) {
            return Err(format!("dt {} outside (0, 1] s", c.dt));
        }
        if !c.stamp.is_finite() {
            return Err("non-finite stamp".into());
        }
        if let Some(i) = c.actions.iter().position(|v| !v.is_finite()) {
            return Err(format!("non-finite action value at index {i}"));
        }
        if let Some(i) = c.z.iter().position(|v| !v.is_finite()) {
            return Err(format!("non-finite z value at index {i}"));
        }
        Ok(())
    }

    fn reference(&self, q: &[f64]) -> Vec<f64> {
        let robot = self.checker.robot();
        let mut base = match &self.last_cmd {
            Some(c)
                if c.iter()
                    .zip(q)
                    .all(|(a, b)| (a - b).abs() <= self.cfg.limits.tracking_window) =>
            {
                c.clone()
            }
            _ => q.to_vec(),
        };
        robot.clamp(&mut base);
        base
    }

    /// Builds and evaluates the candidates of the current chunk from step `k` on. Returns the
    /// chosen candidate, a geometric veto and the chosen risk.
    fn evaluate_chunk(
        &mut self,
        base: &[f64],
        k: usize,
    ) -> Result<(Option<usize>, Option<Reason>, f64)> {
        let Some(chunk) = self.chunk.clone() else {
            return Ok((None, Some(Reason::NoChunk), 1.0));
        };
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(chunk.mode);
        let h = self.cfg.horizon;
        let n_total = if self.cfg.switches.gate {
            self.cfg.candidates
        } else {
            1
        };
        // candidate actions: remaining steps of each beam, padded with holds
        let mut b = std::mem::take(&mut self.batch);
        b.actions.clear();
        b.sources.clear();
        b.params.clear();
        let beam_rows = |beam: usize, out: &mut Vec<f64>| {
            let rows =
                &chunk.actions[beam * chunk.horizon * width..(beam + 1) * chunk.horizon * width];
            let last = &rows[(chunk.horizon - 1) * width..];
            for s in 0..h {
                let src = k + s;
                if src < chunk.horizon {
                    out.extend_from_slice(&rows[src * width..(src + 1) * width]);
                } else {
                    match chunk.mode {
                        ChunkMode::Joint => out.extend_from_slice(last),
                        ChunkMode::Cartesian => {
                            let start = out.len();
                            out.extend_from_slice(last);
                            // hold: zero increments, keep the gripper targets
                            let mut col = 0;
                            for arm in Arm::BOTH {
                                out[start + col..start + col + 6]
                                    .iter_mut()
                                    .for_each(|v| *v = 0.0);
                                col += 6 + robot.arm(arm).gripper_dofs.len();
                            }
                        }
                    }
                }
            }
        };
        for beam in 0..chunk.beams.min(n_total) {
            beam_rows(beam, &mut b.actions);
            b.sources.push(if beam == 0 {
                CandidateSource::Nominal
            } else {
                CandidateSource::Beam(beam as u32)
            });
            b.params.push(Vec::new());
        }
        let mut nominal = Vec::with_capacity(h * width);
        beam_rows(0, &mut nominal);
        let jit = self.cfg.jitter;
        let mut j = 0u32;
        while b.sources.len() < n_total {
            let mut rng = Mix(jit.seed
                ^ chunk.seq.wrapping_mul(0x100_0000_01B3)
                ^ u64::from(j).wrapping_mul(0xA24B_AED4_963E_E407));
            let start = b.actions.len();
            b.actions.extend_from_slice(&nominal);
            let mut params = Vec::new();
            match chunk.mode {
                ChunkMode::Cartesian => {
                    let mut col = 0;
                    for arm in Arm::BOTH {
                        let off: Vec<f64> = (0..6)
                            .map(|i| rng.next() * if i < 3 { jit.position } else { jit.rotation })
                            .collect();
                        for s in 0..h {
                            let row = start + s * width + col;
                            for (a, o) in b.actions[row..row + 6].iter_mut().zip(&off) {
                                *a += o;
                            }
                        }
                        params.extend_from_slice(&off);
                        col += 6 + robot.arm(arm).gripper_dofs.len();
                    }
                }
                ChunkMode::Joint => {
                    for &d in &self.arm_dofs {
                        let off = rng.next() * jit.joint;
                        for s in 0..h {
                            b.actions[start + s * width + d] += off * (s + 1) as f64 / h as f64;
                        }
                        params.push(off);
                    }
                }
            }
            b.sources.push(CandidateSource::Jitter(j));
            b.params.push(params);
            j += 1;
        }
        for (p, s) in b.params.iter_mut().zip(&b.sources) {
            if matches!(s, CandidateSource::Nominal) {
                *p = vec![
                    0.0;
                    if chunk.mode == ChunkMode::Cartesian {
                        12
                    } else {
                        self.arm_dofs.len()
                    }
                ];
            }
        }
        let n = b.sources.len();
        let res = self.evaluate(&mut b, base, n, h, chunk.mode, chunk.dt, &chunk.z, None);
        self.batch = b;
        res?;
        if !self.cfg.switches.gate {
            let g = self.batch.geometry[0];
            let veto = if !g.feasible {
                Some(Reason::Infeasible)
            } else {
                None
            };
            return Ok((Some(0), veto, self.batch.estimates[0].risk));
        }
        // choose: lowest risk among feasible candidates whose full (swept) check passes
        let mut order: Vec<usize> = (0..n).collect();
        // lowest risk first; a variant must beat the nominal beam by `nominal_preference`
        let pref = self.cfg.nominal_preference;
        let key = |i: usize| self.batch.estimates[i].risk + if i == 0 { 0.0 } else { pref };
        order.sort_by(|&a, &c| {
            let ga = &self.batch.geometry[a];
            let gc = &self.batch.geometry[c];
            (!ga.feasible)
                .cmp(&!gc.feasible)
                .then(key(a).total_cmp(&key(c)))
                .then(a.cmp(&c))
        });
        // A candidate above tau_up would be blocked anyway: no need to check it (or the
        // riskier ones) on the swept motion. At most MAX_FULL_CHECKS full checks per cycle.
        const MAX_FULL_CHECKS: usize = 3;
        let tau_up = self.gate_cfg.thresholds(chunk.task_id).tau_up;
        let mut chosen = None;
        for &c in order.iter().take(MAX_FULL_CHECKS) {
            if !self.batch.geometry[c].feasible {
                break;
            }
            if self.batch.estimates[c].risk > tau_up {
                return Ok((Some(c), None, self.batch.estimates[c].risk));
            }
            if self.full_check(base, c, chunk.dt)? {
                chosen = Some(c);
                break;
            }
        }
        let Some(mut c) = chosen else {
            let veto = if order
                .first()
                .is_some_and(|&c| self.batch.geometry[c].feasible)
            {
                Reason::GeometryFloor
            } else {
                Reason::Infeasible
            };
            return Ok((order.first().copied(), Some(veto), 1.0));
        };
        // test-time refinement
        let t = self.gate_cfg.thresholds(chunk.task_id);
        if self.cfg.switches.refinement
            && self.batch.estimates[c].risk > t.tau_down
            && let Some(r) = self.refine(base, c, &chunk)?
        {
            c = r;
        }
        let g = self.batch.geometry[c];
        let veto = if g.d_min < self.cfg.d_hard || g.contact {
            Some(Reason::GeometryFloor)
        } else {
            None
        };
        Ok((Some(c), veto, self.batch.estimates[c].risk))
    }

    /// Trajectories, waypoint geometry and estimates for `n` candidates of `h` steps in
    /// `b.actions`. In Cartesian mode a jitter candidate (and any candidate when `linear_ref`
    /// is given) is not solved by IK: its joint trajectory is the reference trajectory
    /// (`linear_ref`, else candidate 0) plus the damped pseudo-inverse of each waypoint's
    /// Jacobian applied to its accumulated tool offset (`b.params`: per arm 3 translation +
    /// 3 rotation offsets per step) -- first-order exact for the small, bounded offsets that
    /// jitter, refinement and recovery probes use, and ~50x cheaper than IK.
    #[allow(clippy::too_many_arguments)]
    fn evaluate(
        &mut self,
        b: &mut Batch,
        base: &[f64],
        n: usize,
        h: usize,
        mode: ChunkMode,
        dt: f64,
        z: &[f32],
        linear_ref: Option<&[f64]>,
    ) -> Result<()> {
        let robot = self.checker.robot();
        let width = robot.chunk_width(mode);
        let ranking = LabelConfig {
            sweep: false,
            stride: if self.estimator.needs_geometry() {
                4
            } else {
                h.max(1)
            },
            ..self.cfg.label
        };
        b.trajs.resize_with(n, Trajectory::default);
        b.geometry.resize(n, CandidateGeometry::default());
        b.estimates.resize(n, RiskEstimate::default());
        let dof = robot.dof();
        let s = &mut self.scratch;
        let mut maps: Option<Vec<[nalgebra::Matrix6<f64>; 2]>> = None;
        for i in 0..n {
            let linear = mode == ChunkMode::Cartesian
                && (linear_ref.is_some()
                    || matches!(b.sources.get(i), Some(CandidateSource::Jitter(_))))
                && b.params.get(i).is_some_and(|p| p.len() == 12);
            if linear {
                let mut tr = std::mem::take(&mut b.trajs[i]);
                let reference: &[f64] = match linear_ref {
                    Some(r) => r,
                    None => &b.trajs[0].q,
                };
                let maps = maps.get_or_insert_with(|| jacobian_maps(robot, reference, h));
                linearized(
                    robot,
                    base,
                    reference,
                    maps,
                    &b.params[i],
                    &b.actions[i * h * width..(i + 1) * h * width],
                    dt,
                    self.cfg.trajectory.enforce_velocity,
                    &mut tr,
                );
                b.trajs[i] = tr;
            } else {
                let actions = &b.actions[i * h * width..(i + 1) * h * width];
                robot.chunk_to_trajectory(
                    base,
                    actions,
                    mode,
                    dt,
                    &self.cfg.trajectory,
                    &mut b.trajs[i],
                    &mut s.ik,
                )?;
            }
            let tr = &b.trajs[i];
            debug_assert_eq!(tr.q.len(), h * dof);
            s.step_min.resize(h, 0.0);
            let l = self.checker.label_trajectory(
                base,
                &tr.q,
                dt,
                tr.feasible(),
                &ranking,
                &mut s.ws,
                &mut s.step_min,
            )?;
            b.geometry[i] = CandidateGeometry {
                feasible: l.feasible,
                contact: l.contact,
                d_min: l.d_min,
                ttc: l.ttc,
            };
        }
        // the estimator's Cartesian action stream (H tokens of 14)
        let horizon = self.cfg.horizon;
        b.cartesian.clear();
        b.cartesian.resize(n * horizon * 14, 0.0);
        let ee = robot.ee_poses(base);
        for i in 0..n {
            let out = &mut b.cartesian[i * horizon * 14..(i + 1) * horizon * 14];
            match mode {
                ChunkMode::Cartesian if width == 14 => {
                    let src = &b.actions[i * h * width..(i + 1) * h * width];
                    out[..h.min(horizon) * 14].copy_from_slice(&src[..h.min(horizon) * 14]);
                }
                _ => cartesian_stream(robot, base, &b.trajs[i], out),
            }
            // hold the gripper targets after a short recovery horizon
            for s in h..horizon {
                for a in 0..2 {
                    out[s * 14 + a * 7 + 6] = out[(h.max(1) - 1) * 14 + a * 7 + 6];
                }
            }
        }
        let grippers: Vec<f64> = Arm::BOTH
            .iter()
            .map(|&a| robot.arm(a).gripper_dofs.first().map_or(0.0, |&d| base[d]))
            .collect();
        let batch = RiskBatch {
            q: base,
            ee: &ee,
            grippers: &grippers,
            z,
            horizon,
            actions: &b.cartesian,
            geometry: &b.geometry,
            dt,
        };
        self.estimator.estimate(&batch, &mut b.estimates)?;
        Ok(())
    }

    /// Full swept-motion check of candidate `c`: updates its geometry; true when clear.
    fn full_check(&mut self, base: &[f64], c: usize, dt: f64) -> Result<bool> {
        let s = &mut self.scratch;
        let tr = &self.batch.trajs[c];
        s.step_min.resize(tr.steps, 0.0);
        let l = self.checker.label_trajectory(
            base,
            &tr.q,
            dt,
            tr.feasible(),
            &self.cfg.label,
            &mut s.ws,
            &mut s.step_min,
        )?;
        let g = &mut self.batch.geometry[c];
        g.contact = l.contact;
        g.d_min = l.d_min;
        g.ttc = l.ttc;
        if l.contact {
            // a contact found only on the swept motion: never choose it
            self.batch.estimates[c].risk = 1.0;
        }
        Ok(!l.contact && l.d_min >= self.cfg.d_hard)
    }

    /// One projected-gradient step on `alpha |A' - A|^2 + beta E(s, A')`: the gradient of E
    /// w.r.t. the candidates' offset parameters is estimated by least squares over the jitter
    /// candidates already evaluated (a zeroth-order estimate at no extra cost), then the
    /// refined chunk is evaluated once and kept if it lowers the objective and passes the
    /// full check.
    fn refine(&mut self, base: &[f64], c: usize, chunk: &Chunk) -> Result<Option<usize>> {
        let rc = self.cfg.refinement;
        let b = &self.batch;
        let dims = b.params[c].len();
        let samples: Vec<usize> = (0..b.sources.len())
            .filter(|&i| b.geometry[i].feasible && b.params[i].len() == dims)
            .collect();
        if dims == 0 || samples.len() < dims + 2 {
            return Ok(None);
        }
        let objective = |i: usize| -> f64 {
            let e = &b.estimates[i];
            let aux = if self.cfg.switches.aux_heads {
                -0.2 * (e.d_min_mm.min(50.0) / 50.0)
            } else {
                0.0
            };
            e.risk + aux
        };
        // least squares E ~ e0 + g . p
        let m = samples.len();
        let mut a = nalgebra::DMatrix::<f64>::zeros(m, dims + 1);
        let mut y = nalgebra::DVector::<f64>::zeros(m);
        for (r, &i) in samples.iter().enumerate() {
            a[(r, 0)] = 1.0;
            for k in 0..dims {
                a[(r, k + 1)] = b.params[i][k];
            }
            y[r] = objective(i);
        }
        let Some(sol) = (a.transpose() * &a
            + nalgebra::DMatrix::identity(dims + 1, dims + 1) * 1e-12)
            .cholesky()
            .map(|ch| ch.solve(&(a.transpose() * y)))
        else {
            return Ok(None);
        };
        let h = self.cfg.horizon;
        let grad: Vec<f64> = (0..dims).map(|k| sol[k + 1]).collect();
        let p0 = b.params[c].clone();
        let delta: Vec<f64> = (0..dims)
            .map(|k| {
                let g = 2.0 * rc.alpha * p0[k] * h as f64 + rc.beta * grad[k];
                (-rc.step * g).clamp(-rc.max_offset, rc.max_offset)
            })
            .collect();
        if delta.iter().all(|d| d.abs() < 1e-9) {
            return Ok(None);
        }
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(chunk.mode);
        let mut refined = b.actions[c * h * width..(c + 1) * h * width].to_vec();
        match chunk.mode {
            ChunkMode::Cartesian => {
                let mut col = 0;
                for (ai, arm) in Arm::BOTH.iter().enumerate() {
                    for s in 0..h {
                        for i in 0..6 {
                            refined[s * width + col + i] += delta[ai * 6 + i];
                        }
                    }
                    col += 6 + robot.arm(*arm).gripper_dofs.len();
                }
            }
            ChunkMode::Joint => {
                for (k, &d) in self.arm_dofs.iter().enumerate() {
                    for s in 0..h {
                        refined[s * width + d] += delta[k] * (s + 1) as f64 / h as f64;
                    }
                }
            }
        }
        let before =
            rc.alpha * p0.iter().map(|v| v * v).sum::<f64>() * h as f64 + rc.beta * objective(c);
        // evaluate the refined candidate on its own (probe buffers), then append it
        let mut pb = std::mem::take(&mut self.probes);
        pb.actions.clear();
        pb.actions.extend_from_slice(&refined);
        pb.sources.clear();
        pb.sources.push(CandidateSource::Refined);
        pb.params.clear();
        pb.params.push(delta.clone());
        let lin = (chunk.mode == ChunkMode::Cartesian).then(|| self.batch.trajs[c].q.clone());
        let r = self.evaluate(
            &mut pb,
            base,
            1,
            h,
            chunk.mode,
            chunk.dt,
            &chunk.z,
            lin.as_deref(),
        );
        self.probes = pb;
        r?;
        let pr = self.probes.estimates[0];
        let newp: Vec<f64> = p0.iter().zip(&delta).map(|(a, d)| a + d).collect();
        let after = rc.alpha * newp.iter().map(|v| v * v).sum::<f64>() * h as f64
            + rc.beta
                * (pr.risk
                    + if self.cfg.switches.aux_heads {
                        -0.2 * (pr.d_min_mm.min(50.0) / 50.0)
                    } else {
                        0.0
                    });
        if !(self.probes.geometry[0].feasible && after < before) {
            return Ok(None);
        }
        // append to the batch so that the decision record shows it
        let b = &mut self.batch;
        b.actions.extend_from_slice(&refined);
        b.sources.push(CandidateSource::Refined);
        b.params.push(newp);
        b.trajs.push(self.probes.trajs[0].clone());
        b.geometry.push(self.probes.geometry[0]);
        b.estimates.push(pr);
        let idx = b.sources.len() - 1;
        if self.full_check(base, idx, chunk.dt)? {
            Ok(Some(idx))
        } else {
            Ok(None)
        }
    }

    /// Recovery: optional risk-gradient proposal, filtered by the barrier QP. Writes the
    /// recovery target into `target`.
    fn recover(&mut self, base: &[f64], target: &mut [f64], elapsed: f64) -> RecoveryRecord {
        let rc = self.cfg.recovery;
        let dt = self.cfg.dt;
        let robot = Arc::clone(&self.robot);
        let mut nominal = vec![0.0; self.arm_dofs.len()];
        let mut proposal_risk = None;
        if rc.risk_gradient
            && let Ok(Some((qd, r))) = self.risk_gradient_proposal(base)
        {
            nominal = qd;
            proposal_risk = Some(r);
        }
        // urgency from the TTC head: a short predicted time to contact raises the gain
        let mut gamma = rc.gamma;
        if self.cfg.switches.aux_heads
            && let Some(e) = self
                .batch
                .estimates
                .iter()
                .map(|e| e.ttc_s)
                .reduce(f64::min)
        {
            let horizon = self.cfg.horizon as f64 * dt;
            gamma *= (horizon / e.max(dt)).clamp(1.0, 3.0);
        }
        let pairs = match self.checker.closest_pairs(
            base,
            rc.activation,
            rc.max_pairs,
            &mut self.scratch.ws,
        ) {
            Ok(p) => p,
            Err(e) => return failed(proposal_risk, e.to_string()),
        };
        let poses = robot.fk_links(base);
        let prev: Vec<f64> = self.arm_dofs.iter().map(|&d| self.last_vel[d]).collect();
        match solve_barrier_qp(
            &robot, base, &poses, &pairs, &nominal, &prev, dt, gamma, &rc,
        ) {
            Ok(sol) => {
                // the recovery velocity over the time this command covers
                for (k, &d) in self.arm_dofs.iter().enumerate() {
                    target[d] = base[d] + sol.qdot[k] * elapsed;
                }
                RecoveryRecord {
                    proposal_risk,
                    barriers: sol.barriers,
                    iterations: sol.iterations,
                    min_barrier_slack: sol.min_barrier_slack,
                    qdot_norm: sol.qdot.iter().map(|v| v * v).sum::<f64>().sqrt(),
                    error: None,
                }
            }
            Err(e) => failed(proposal_risk, e.to_string()),
        }
    }

    /// The paper's risk-shaped recovery objective `min_A E(s, A) + lambda |A|^2` over
    /// constant tool-translation velocities of both arms (6 parameters) for a short horizon:
    /// one central-difference gradient from 12 probes evaluated as one batch, a projected
    /// step, and an evaluation of the result. Returns its first-step joint velocity and risk.
    fn risk_gradient_proposal(&mut self, base: &[f64]) -> Result<Option<(Vec<f64>, f64)>> {
        let rc = self.cfg.recovery;
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(ChunkMode::Cartesian);
        let h = rc.horizon.clamp(1, self.cfg.horizon);
        let dt = self.cfg.dt;
        let chunk = self.chunk.clone();
        let z: &[f32] = chunk.as_ref().map_or(&[], |c| &c.z);
        let gcol: Vec<usize> = {
            let mut v = Vec::new();
            let mut col = 0;
            for arm in Arm::BOTH {
                v.push(col);
                col += 6 + robot.arm(arm).gripper_dofs.len();
            }
            v
        };
        let make = |theta: &[f64; 6], out: &mut Vec<f64>| {
            for _ in 0..h {
                let start = out.len();
                out.resize(start + width, 0.0);
                for (a, &col) in gcol.iter().enumerate() {
                    for i in 0..3 {
                        out[start + col + i] = theta[a * 3 + i] * dt;
                    }
                    for (g, &d) in robot.arm(Arm::BOTH[a]).gripper_dofs.iter().enumerate() {
                        out[start + col + 6 + g] = base[d];
                    }
                }
            }
        };
        let mut pb = std::mem::take(&mut self.probes);
        pb.actions.clear();
        pb.sources.clear();
        let p = rc.probe_speed;
        let mut probes = Vec::new();
        for k in 0..6 {
            for sgn in [1.0, -1.0] {
                let mut th = [0.0; 6];
                th[k] = sgn * p;
                make(&th, &mut pb.actions);
                probes.push(th);
            }
        }
        pb.params.clear();
        for th in &probes {
            pb.params.push(probe_params(th));
        }
        let rest: Vec<f64> = (0..h).flat_map(|_| base.iter().copied()).collect();
        let r = self.evaluate(
            &mut pb,
            base,
            probes.len(),
            h,
            ChunkMode::Cartesian,
            dt,
            z,
            Some(&rest),
        );
        if let Err(e) = r {
            self.probes = pb;
            return Err(e);
        }
        let cost = |e: &RiskEstimate, g: &CandidateGeometry, th: &[f64; 6]| {
            let r = if g.feasible { e.risk } else { 1.0 };
            r + rc.lambda * th.iter().map(|v| (v / rc.max_speed).powi(2)).sum::<f64>()
        };
        let mut grad = [0.0; 6];
        for k in 0..6 {
            let plus = cost(&pb.estimates[2 * k], &pb.geometry[2 * k], &probes[2 * k]);
            let minus = cost(
                &pb.estimates[2 * k + 1],
                &pb.geometry[2 * k + 1],
                &probes[2 * k + 1],
            );
            grad[k] = (plus - minus) / (2.0 * p);
        }
        let norm = grad.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-9 {
            self.probes = pb;
            return Ok(None);
        }
        // projected step of the largest allowed speed against the gradient
        let mut theta = [0.0; 6];
        for k in 0..6 {
            theta[k] = (-grad[k] / norm * rc.max_speed).clamp(-rc.max_speed, rc.max_speed);
        }
        pb.actions.clear();
        make(&theta, &mut pb.actions);
        pb.params.clear();
        pb.params.push(probe_params(&theta));
        let r = self.evaluate(
            &mut pb,
            base,
            1,
            h,
            ChunkMode::Cartesian,
            dt,
            z,
            Some(&rest),
        );
        let out = match r {
            Ok(()) if pb.geometry[0].feasible => {
                let first = pb.trajs[0].step(0);
                let qd: Vec<f64> = self
                    .arm_dofs
                    .iter()
                    .map(|&d| (first[d] - base[d]) / dt)
                    .collect();
                Ok(Some((qd, pb.estimates[0].risk)))
            }
            Ok(()) => Ok(None),
            Err(e) => Err(e),
        };
        self.probes = pb;
        out
    }

    /// Applies the output limits to `target` relative to the previous command, per unit of
    /// real time: `elapsed` (s, [`Self::elapsed`]) is the time since the previous command,
    /// so the velocity limit (`velocity x velocity_scale`, and `max_step` per period), and
    /// the acceleration limit when speeding up or reversing (braking is never limited) hold
    /// whatever the cycle rate. Then the tracking window around the measurement, and the
    /// position limits, last.
    fn limit(
        &mut self,
        q: &[f64],
        base: &[f64],
        target: &[f64],
        t: f64,
        elapsed: f64,
    ) -> (Vec<f64>, bool) {
        let robot = self.checker.robot();
        let lim = self.cfg.limits;
        let dt = self.cfg.dt;
        let h = elapsed.clamp(0.0, dt);
        let prev = self.last_cmd.clone().unwrap_or_else(|| base.to_vec());
        let mut out = target.to_vec();
        let mut limited = false;
        for (d, j) in robot.joints().iter().enumerate() {
            let mut delta = out[d] - prev[d];
            let max_step = (j.velocity * lim.velocity_scale * h).min(if j.gripper {
                f64::INFINITY
            } else {
                lim.max_step * h / dt
            });
            if !j.gripper {
                // braking is never limited; speeding up and reversing are
                let lv = self.last_vel[d];
                let cap_v = if delta * lv >= 0.0 {
                    lv.abs() + lim.max_acceleration * h
                } else {
                    lim.max_acceleration * h
                };
                let cap = cap_v * h;
                if delta.abs() > cap {
                    delta = delta.signum() * cap;
                }
            }
            delta = delta.clamp(-max_step, max_step);
            let mut v = prev[d] + delta;
            if !j.gripper {
                v = v.clamp(q[d] - lim.tracking_window, q[d] + lim.tracking_window);
            }
            v = v.clamp(j.lower, j.upper);
            if (v - target[d]).abs() > 1e-12 {
                limited = true;
            }
            if h > 0.0 {
                self.last_vel[d] = (v - prev[d]) / h;
            }
            out[d] = v;
        }
        self.last_cmd = Some(out.clone());
        self.last_cmd_t = Some(t);
        (out, limited)
    }

    fn records(&self) -> Vec<CandidateRecord> {
        let b = &self.batch;
        (0..b.sources.len())
            .map(|i| CandidateRecord {
                source: b.sources[i],
                risk: b.estimates[i].risk,
                d_min_mm: b.estimates[i].d_min_mm,
                ttc_s: b.estimates[i].ttc_s,
                geo_d_min_mm: b.geometry[i].d_min * 1000.0,
                feasible: b.geometry[i].feasible,
                contact: b.geometry[i].contact,
            })
            .collect()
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

fn failed(proposal_risk: Option<f64>, error: String) -> RecoveryRecord {
    RecoveryRecord {
        proposal_risk,
        barriers: 0,
        iterations: 0,
        min_barrier_slack: f64::NAN,
        qdot_norm: 0.0,
        error: Some(error),
    }
}

/// The Cartesian action stream of a joint trajectory: per step and arm the tool translation
/// and rotation-vector increments (world frame) and the gripper targets.
fn cartesian_stream(robot: &Robot, q0: &[f64], traj: &Trajectory, out: &mut [f64]) {
    let mut prev: [Isometry3<f64>; 2] = robot.ee_poses(q0);
    let steps = traj.steps.min(out.len() / 14);
    for s in 0..steps {
        let q = traj.step(s);
        let cur = robot.ee_poses(q);
        for (a, arm) in Arm::BOTH.iter().enumerate() {
            let dp: Vector3<f64> = cur[a].translation.vector - prev[a].translation.vector;
            let dr: UnitQuaternion<f64> = cur[a].rotation * prev[a].rotation.inverse();
            let w = dr.scaled_axis();
            let o = &mut out[s * 14 + a * 7..s * 14 + a * 7 + 7];
            o[..3].copy_from_slice(dp.as_slice());
            o[3..6].copy_from_slice(w.as_slice());
            o[6] = robot.arm(*arm).gripper_dofs.first().map_or(0.0, |&d| q[d]);
        }
        prev = cur;
    }
}

/// Per waypoint and arm, the damped pseudo-inverse `J^T (J J^T + l^2 I)^-1` (6x6 for a
/// 6-joint arm; zero-padded rows beyond) of the tool Jacobian along `reference`.
fn jacobian_maps(robot: &Robot, reference: &[f64], h: usize) -> Vec<[nalgebra::Matrix6<f64>; 2]> {
    let dof = robot.dof();
    let mut poses = vec![Isometry3::identity(); robot.num_links()];
    let mut cols = vec![[0.0; 6]; crate::robot::MAX_ARM_JOINTS];
    (0..h)
        .map(|s| {
            let q = &reference[s * dof..(s + 1) * dof];
            robot.fk_links_into(q, &mut poses);
            let mut out = [nalgebra::Matrix6::zeros(); 2];
            for (a, arm) in Arm::BOTH.iter().enumerate() {
                let n = robot.arm(*arm).joint_dofs.len().min(6);
                robot.tip_jacobian_into(
                    *arm,
                    &poses,
                    &mut cols[..robot.arm(*arm).joint_dofs.len()],
                );
                let mut j = nalgebra::Matrix6::<f64>::zeros();
                for c in 0..n {
                    for r in 0..6 {
                        j[(r, c)] = cols[c][r];
                    }
                }
                let jjt = j * j.transpose() + nalgebra::Matrix6::identity() * 1e-4;
                if let Some(inv) = jjt.try_inverse() {
                    out[a] = j.transpose() * inv;
                }
            }
            out
        })
        .collect()
}

/// A candidate's joint trajectory to first order around `reference`: waypoint `s` gets
/// `J_s^+ ((s + 1) offset)` per arm; gripper targets come from the actions. Limits are
/// checked as in IK: a violation makes the candidate infeasible.
#[allow(clippy::too_many_arguments)]
fn linearized(
    robot: &Robot,
    base: &[f64],
    reference: &[f64],
    maps: &[[nalgebra::Matrix6<f64>; 2]],
    params: &[f64],
    actions: &[f64],
    dt: f64,
    enforce_velocity: bool,
    out: &mut Trajectory,
) {
    use crate::kinematics::Infeasibility;
    let dof = robot.dof();
    let h = maps.len();
    let width = actions.len() / h.max(1);
    out.q.clear();
    out.q.extend_from_slice(&reference[..h * dof]);
    out.steps = h;
    out.infeasible = None;
    out.max_position_error = 0.0;
    out.max_rotation_error = 0.0;
    for s in 0..h {
        let mut col = 0;
        for (a, arm) in Arm::BOTH.iter().enumerate() {
            let chain = robot.arm(*arm);
            let off =
                nalgebra::Vector6::from_column_slice(&params[a * 6..a * 6 + 6]) * (s + 1) as f64;
            let dq = maps[s][a] * off;
            for (k, &d) in chain.joint_dofs.iter().enumerate().take(6) {
                out.q[s * dof + d] += dq[k];
            }
            for (g, &d) in chain.gripper_dofs.iter().enumerate() {
                let j = &robot.joints()[d];
                let prev = if s == 0 {
                    base[d]
                } else {
                    out.q[(s - 1) * dof + d]
                };
                let step = j.velocity * dt;
                out.q[s * dof + d] = actions[s * width + col + 6 + g]
                    .clamp(j.lower, j.upper)
                    .clamp(prev - step, prev + step);
            }
            col += 6 + chain.gripper_dofs.len();
        }
        for (d, j) in robot.joints().iter().enumerate() {
            if j.gripper || out.infeasible.is_some() {
                continue;
            }
            let v = out.q[s * dof + d];
            let prev = if s == 0 {
                base[d]
            } else {
                out.q[(s - 1) * dof + d]
            };
            if v < j.lower || v > j.upper {
                out.infeasible = Some(Infeasibility::PositionLimit {
                    step: s,
                    dof: d,
                    value: v,
                });
            } else if enforce_velocity && (v - prev).abs() > j.velocity * dt * (1.0 + 1e-9) {
                out.infeasible = Some(Infeasibility::VelocityLimit {
                    step: s,
                    dof: d,
                    speed: (v - prev).abs() / dt,
                });
            }
        }
        for (d, j) in robot.joints().iter().enumerate() {
            out.q[s * dof + d] = out.q[s * dof + d].clamp(j.lower, j.upper);
        }
    }
}

/// Tool-offset parameters (per arm 3 translation + 3 rotation per step) of a recovery probe
/// with tool velocity `theta` (m/s, 3 per arm).
fn probe_params(theta: &[f64; 6]) -> Vec<f64> {
    let dt = 1.0;
    let mut p = vec![0.0; 12];
    for a in 0..2 {
        for i in 0..3 {
            p[a * 6 + i] = theta[a * 3 + i] * dt;
        }
    }
    p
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
