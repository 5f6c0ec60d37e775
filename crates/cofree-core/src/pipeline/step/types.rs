//! The step's inputs, outputs and records.

use serde::{Deserialize, Serialize};

use crate::clearance::{AllowedContact, AttachedObject};
use crate::gate::{GateState, Reason};
use crate::kinematics::ChunkMode;
#[cfg(doc)]
use crate::robot::Robot;

/// An action chunk from the policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
    /// The intended contacts of this cycle, when the caller knows them (a VLA or operator
    /// that says which object a gripper closes on); None: derived from the current chunk's
    /// jaw commands and the measured jaws ([`AllowedContact`]).
    #[serde(default)]
    pub contact: Option<AllowedContact>,
    /// The two held objects are the two grasps of one object (declared by the holder, e.g.
    /// a VLA's held-object declaration): their pair is not checked
    /// ([`AllowedContact::objects_joined`]). Applies when `contact` is None. Absent from
    /// the serialized form when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub joined: bool,
}

/// Where a candidate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct CandidateRecord {
    /// Origin.
    pub source: CandidateSource,
    /// Estimated risk.
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub risk: f64,
    /// Predicted minimum distance (mm).
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub d_min_mm: f64,
    /// Predicted time to contact (s).
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub ttc_s: f64,
    /// Geometric minimum distance over the horizon's waypoints (mm).
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub geo_d_min_mm: f64,
    /// Limit-feasible.
    pub feasible: bool,
    /// Geometric contact.
    pub contact: bool,
}

/// What the recovery did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct RecoveryRecord {
    /// Risk of the risk-gradient proposal (None when that step is off).
    pub proposal_risk: Option<f64>,
    /// Barrier constraints in the QP.
    pub barriers: usize,
    /// Solver iterations.
    pub iterations: u32,
    /// Smallest barrier slack (m/s); None when the QP had no barrier or failed (a number,
    /// never NaN or infinity, so the logged record reads back as it was).
    pub min_barrier_slack: Option<f64>,
    /// Largest barrier violation the soft QP accepted (m/s; 0 when every barrier holds);
    /// None when the QP had no barrier or failed.
    pub barrier_violation: Option<f64>,
    /// Norm of the commanded arm joint velocity (rad/s).
    pub qdot_norm: f64,
    /// The solver's error, when it failed (the arms then hold).
    pub error: Option<String>,
}

/// The sliding join of two objects declared joined, at the cycle's reference state (the
/// last command while the arms track it, else the measurement; `PipelineConfig::join`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct JoinRecord {
    /// How far the two tips are across the join's axis from where it was made (mm).
    pub lateral_mm: f64,
    /// How far the two axes are tilted from where it was made (degrees).
    pub tilt_deg: f64,
}

/// The decision record of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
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
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub alpha: f64,
    /// Index of the chosen candidate.
    pub chosen: Option<usize>,
    /// Risk of the chosen candidate (1 when vetoed).
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub risk: f64,
    /// Signed clearance of the measured configuration (m; NaN when not measured, logged as
    /// `null`).
    #[serde(deserialize_with = "crate::json::f64_or_nan")]
    pub clearance_m: f64,
    /// Every candidate's estimate and geometry.
    pub candidates: Vec<CandidateRecord>,
    /// Recovery details, when recovering.
    pub recovery: Option<RecoveryRecord>,
    /// The output limits changed the command.
    pub limited: bool,
    /// A new chunk was rejected this cycle (its reason is `reason`).
    pub rejected_chunk: Option<String>,
    /// While stalled (`reason` = `stalled`): what kept the gate blocked.
    #[serde(default)]
    pub stall_cause: Option<Reason>,
    /// The intended contacts the cycle's checks allowed.
    #[serde(default)]
    pub contact: AllowedContact,
    /// The error of a candidate evaluation that failed (the reason is `estimator_error` or
    /// `geometry_error`, and the arms hold).
    #[serde(default)]
    pub step_error: Option<String>,
    /// The sliding join the cycle enforced, when two objects are declared joined (absent
    /// from the serialized form without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub join: Option<JoinRecord>,
}

impl Decision {
    /// The decision of a cycle that has not run: cycle 0, no chunk, risk 1, state
    /// `normal`, reason `no_chunk`, no candidate (the starting value of a reused output).
    pub fn empty() -> Decision {
        Decision {
            cycle: 0,
            t: 0.0,
            chunk_seq: None,
            chunk_step: 0,
            task_id: 0,
            state: GateState::Normal,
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
            stall_cause: None,
            contact: AllowedContact::NONE,
            step_error: None,
            join: None,
        }
    }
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

impl StepOutput {
    /// The output of a cycle that has not run: no command, [`Decision::empty`] (the starting
    /// value of an output that [`Pipeline::step_into`](super::Pipeline::step_into) reuses).
    pub fn empty() -> StepOutput {
        StepOutput {
            command: None,
            decision: Decision::empty(),
        }
    }
}
