//! What `cofreed` logs: one serde type per MCAP topic, JSON-encoded, with a JSON schema each
//! (Foxglove and the Python `mcap` reader decode them without extra code).
//!
//! The step inputs are logged in full, so `cofreed replay` can re-run the pure control step
//! and compare its decisions with the logged ones bit for bit (`serde_json` writes f64 in
//! shortest round-trip form and parses it back exactly).

use cofree_core::pipeline::{Decision, StepInput};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// MCAP topic names.
pub mod topics {
    /// [`super::StepInputRecord`]: everything one control step consumed.
    pub const STEP_INPUT: &str = "/cofree/step_input";
    /// [`super::DecisionRecord`]: the step's decision (every candidate, gate, recovery).
    pub const DECISION: &str = "/cofree/decision";
    /// [`super::CommandRecord`]: what was sent to the arms.
    pub const COMMAND: &str = "/cofree/command";
    /// [`super::FeedbackRecord`]: joint feedback and arm status per arm.
    pub const FEEDBACK: &str = "/cofree/feedback";
    /// [`super::ChunkRecord`]: every chunk received, accepted or rejected.
    pub const CHUNK: &str = "/cofree/chunk";
    /// [`super::StatusRecord`]: the status published to the VLA process.
    pub const STATUS: &str = "/cofree/status";
    /// [`super::EventRecord`]: start, enable, faults, shutdown, overruns.
    pub const EVENT: &str = "/cofree/event";
    /// Every JSON topic, in the order the channels are registered.
    pub const ALL: [&str; 7] = [
        STEP_INPUT, DECISION, COMMAND, FEEDBACK, CHUNK, STATUS, EVENT,
    ];
    /// `foxglove.SceneUpdate`: both arms' collision geometry coloured by clearance, the
    /// witness segment of the closest pair, the chosen plan's tool paths (Foxglove's 3D
    /// panel; [`crate::logging::LogConfig::scene_hz`]).
    pub const SCENE: &str = "/cofree/scene";
    /// `foxglove.FrameTransforms`: every link frame at the measured joints, parent to child
    /// as in the URDF, with the same rate as [`SCENE`].
    pub const TRANSFORMS: &str = "/cofree/transforms";
    /// `foxglove.Log`: every [`EVENT`] as a Foxglove log message (its level, `kind: message`).
    pub const LOG: &str = "/cofree/log";
    /// The topics of the well-known Foxglove schemas (protobuf), registered after [`ALL`].
    pub const FOXGLOVE: [&str; 3] = [SCENE, TRANSFORMS, LOG];
}

/// The inputs of one control cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepInputRecord {
    /// Control cycle index (from 0 at daemon start).
    pub cycle: u64,
    /// The exact input given to `Pipeline::step`.
    pub input: StepInput,
}

/// The decision of one control cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DecisionRecord {
    /// Control cycle index.
    pub cycle: u64,
    /// The step's decision.
    pub decision: Decision,
    /// The joint command the step produced (`None`: hold).
    pub command: Option<Vec<f64>>,
    /// Wall time of `Pipeline::step` (us).
    pub step_us: f64,
}

/// Joint command written to the CAN buses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CommandRecord {
    /// Control cycle index.
    pub cycle: u64,
    /// Joint positions sent (rad; joint-vector order: left j1..6, right j1..6, then the two
    /// gripper joints in m).
    pub q: Vec<f64>,
    /// True when the command holds the last measured position.
    pub hold: bool,
    /// Time from the cycle's start to the last frame written (us).
    pub latency_us: f64,
}

/// Feedback of one arm as the driver last saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FeedbackRecord {
    /// Control cycle index at which it was sampled.
    pub cycle: u64,
    /// `"left"` or `"right"`.
    #[schemars(extend("enum" = ["left", "right"]))]
    pub arm: String,
    /// Joint positions (rad), j1..j6.
    pub q: Vec<f64>,
    /// Gripper opening (m).
    pub gripper_m: f64,
    /// Joint efforts (N m), when reported.
    pub effort_nm: Vec<f64>,
    /// Age of the newest joint feedback (s).
    pub age_s: f64,
    /// The firmware's status word, decoded (`None` before the first 0x2A1).
    pub status: Option<serde_json::Value>,
    /// Collision-protection flag raised by the firmware.
    pub collision: bool,
}

/// A chunk as received over IPC.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ChunkRecord {
    /// Control cycle index at which it was taken.
    pub cycle: u64,
    /// The publisher's sequence number.
    pub seq: u64,
    /// The publisher's timestamp (s).
    pub stamp: f64,
    /// Accepted, or the reason it was rejected.
    pub accepted: bool,
    /// Why it was rejected.
    pub reason: Option<String>,
    /// Rejections so far.
    pub rejected_total: u64,
}

/// The status published to the VLA process each cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StatusRecord {
    /// Control cycle index.
    pub cycle: u64,
    /// Gate state (snake_case name).
    pub state: String,
    /// Decision reason (snake_case name).
    pub reason: String,
    /// Risk of the chosen candidate.
    #[serde(deserialize_with = "cofree_core::json::f64_or_nan")]
    pub risk: f64,
    /// Geometric clearance (m; NaN when not measured, logged as `null`).
    #[serde(deserialize_with = "cofree_core::json::f64_or_nan")]
    pub clearance_m: f64,
    /// Velocity scale.
    #[serde(deserialize_with = "cofree_core::json::f64_or_nan")]
    pub alpha: f64,
    /// Sequence number of the last accepted chunk.
    pub last_seq: Option<u64>,
    /// Chunks rejected so far.
    pub rejected_total: u64,
    /// Cycles that overran their period so far.
    pub overruns: u64,
    /// Every chunk that reached the daemon so far, counted (absent in older logs).
    #[serde(default)]
    pub chunks: ChunkCounts,
}

/// Running chunk counters of the daemon (every chunk taken from the subscriber is counted
/// once: `received = accepted + superseded + rejected`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(default)]
pub struct ChunkCounts {
    /// Chunks taken from the subscriber.
    pub received: u64,
    /// Chunks handed to the control step.
    pub accepted: u64,
    /// Valid chunks superseded by a newer one before use.
    pub superseded: u64,
    /// Chunks rejected.
    pub rejected: u64,
    /// Gaps in the stream's sequence numbers (chunks that never reached validation, e.g.
    /// overwritten in the subscriber buffer).
    pub lost: u64,
    /// Chunks announced (notified) but never taken: overwritten in the subscriber buffer.
    pub dropped: u64,
    /// Rejections per code (codes with a count only).
    pub rejected_by_reason: std::collections::BTreeMap<String, u64>,
    /// Chunks counted here without a `ChunkRecord` of their own (per-cycle cap).
    pub records_suppressed: u64,
    /// Session id of the stream.
    pub session: u32,
}

/// A daemon event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EventRecord {
    /// Control cycle index (0 before the loop starts).
    pub cycle: u64,
    /// `info`, `warn` or `error`.
    #[schemars(extend("enum" = ["info", "warn", "error"]))]
    pub level: String,
    /// Machine-readable kind (`start`, `enabled`, `feedback_lost`, `shutdown`, ...).
    pub kind: String,
    /// Human-readable text.
    pub message: String,
}
