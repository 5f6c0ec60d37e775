//! iceoryx2 IPC between the VLA policy process and `cofreed`.
//!
//! Four services (names from [`IpcConfig`]):
//!
//! | service | pattern | payload | direction |
//! |---|---|---|---|
//! | `chunk_service` (`cofree/chunks`) | publish-subscribe | [`ChunkPayload`] (`CofreeActionChunk`) | VLA -> daemon |
//! | `chunk_event` (`cofree/chunks/notify`) | event | - | VLA notifies after each chunk |
//! | `status_service` (`cofree/status`) | publish-subscribe | [`StatusPayload`] (`CofreeStatus`) | daemon -> VLA, every cycle |
//! | `status_event` (`cofree/status/notify`) | event | - | daemon notifies after each status |
//!
//! iceoryx2 matches a publish-subscribe service on the payload's type name, size and
//! alignment: the Rust types carry `#[type_name(..)]`, the Python mirror
//! (`cofree/vla.py`, `ctypes.Structure`s) a `type_name()` classmethod returning the same
//! string. Both payloads are `#[repr(C)]` with explicit `reserved` fields, so there is no
//! implicit padding; little-endian (the only byte order both ends run on).
//!
//! # `ChunkPayload` layout (`CofreeActionChunk`, 23608 bytes, alignment 8)
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 4 | `magic` | u32 | [`CHUNK_MAGIC`] (`b"CFCH"` little-endian, `0x48434643`) |
//! | 4 | 4 | `version` | u32 | [`PROTOCOL_VERSION`] (1) |
//! | 8 | 8 | `seq` | u64 | sequence number, strictly increasing within a session (see *Sequence rules*) |
//! | 16 | 8 | `stamp` | f64 | s, `CLOCK_MONOTONIC` of the host (Python `time.monotonic()`): when step 0 applies |
//! | 24 | 4 | `task_id` | u32 | task id (task-conditioned thresholds) |
//! | 28 | 4 | `mode` | u32 | 0 = Cartesian end-effector increments, 1 = absolute joints |
//! | 32 | 4 | `horizon` | u32 | steps per beam, 1..=[`MAX_HORIZON`] (32) |
//! | 36 | 4 | `beams` | u32 | 1..=[`MAX_BEAMS`] (4); beam 0 is the nominal chunk |
//! | 40 | 4 | `dt` | f32 | s between steps, (0, 1] |
//! | 44 | 4 | `width` | u32 | values per step, must be [`ACTION_WIDTH`] (14) |
//! | 48 | 7168 | `actions` | f32 `[4][32][14]` | `[beam][step][value]`; only `beams x horizon` rows are read |
//! | 7216 | 4 | `z_dim` | u32 | length of `z`, 0..=[`MAX_Z_DIM`] (4096); must match the model's |
//! | 7220 | 4 | `session` | u32 | publisher session id: a random non-zero number per publisher (0: none, a single publisher) |
//! | 7224 | 16384 | `z` | f32 `[4096]` | the VLA's visual embedding; only `z_dim` values are read |
//!
//! A stamp ahead of the daemon's clock (by at most `future_tolerance_s`, itself at most
//! [`MAX_FUTURE_TOLERANCE_S`]) is taken as the time of arrival, so such a chunk goes stale
//! `stale_after` after it arrived, like any other.
//!
//! # Sequence rules
//!
//! The daemon follows one *stream*: the session id and the `seq` of the last accepted chunk.
//! A valid chunk (every other check passed) is
//! 1. accepted and starts the stream when there is none yet (the first chunk);
//! 2. accepted and re-baselines the stream (its session and seq, whatever they are) when the
//!    last accepted chunk is older than `stale_after` (its stamp, as taken): a restarted
//!    publisher, a new publisher after the old one went quiet, or the end of a lock-out by a
//!    corrupted seq, all within `stale_after` of the stream going quiet;
//! 3. otherwise rejected as `foreign_session` when its session is not the stream's (two
//!    publishers at once: the first one keeps the arms; the other takes over once the first
//!    has been quiet for `stale_after`);
//! 4. rejected as `replayed_seq` when its `seq` is not after the stream's;
//! 5. rejected as `seq_jump` (and not adopted) when its `seq` is more than
//!    `ipc.max_seq_jump` after the stream's (a huge or bit-flipped sequence number);
//! 6. accepted otherwise.
//!
//! So no chunk can hold the arms for longer than `stale_after` once good chunks flow again.
//! Session 0 is a session like any other: publishers that leave the field 0 behave as
//! before (one publisher, seq strictly increasing; a restart from 0 is taken after
//! `stale_after`). Gaps in the stream's `seq` (a publisher counting by one) are counted as
//! `chunks_lost`: chunks that never reached validation (e.g. overwritten in the subscriber
//! buffer, which holds `ipc.subscriber_buffer` chunks and is drained at every wake).
//!
//! A step row is, in Cartesian mode, per arm (left first) `dx dy dz` (m), `rx ry rz`
//! (rotation vector, rad), `gripper` (m); in joint mode the 14-joint vector (left j1..j6,
//! right j1..j6, left gripper, right gripper).
//!
//! # `StatusPayload` layout (`CofreeStatus`, 392 bytes, alignment 8)
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 4 | `magic` | u32 | [`STATUS_MAGIC`] (`b"CFST"` little-endian, `0x54534643`) |
//! | 4 | 4 | `version` | u32 | [`STATUS_VERSION`] (3) |
//! | 8 | 8 | `cycle` | u64 | control cycle |
//! | 16 | 8 | `stamp` | f64 | s, `CLOCK_MONOTONIC`: when the cycle started (the step's `t`) |
//! | 24 | 4 | `state` | u32 | gate state code, [`gate_state_code`] |
//! | 28 | 4 | `reason` | u32 | decision reason code, [`reason_code`] |
//! | 32 | 4 | `risk` | f32 | risk of the chosen candidate |
//! | 36 | 4 | `clearance_m` | f32 | signed clearance of the measured configuration (m; NaN unknown) |
//! | 40 | 4 | `alpha` | f32 | velocity scale |
//! | 44 | 4 | `flags` | u32 | bit 0 [`FLAG_HOLD`], bit 1 [`FLAG_FAULT`], bit 2 [`FLAG_SHADOW`], bit 3 [`FLAG_FEEDBACK_LOST`], bit 4 [`FLAG_LOG_DEGRADED`] |
//! | 48 | 8 | `last_seq` | u64 | sequence number of the last accepted chunk ([`NO_SEQ`] = `u64::MAX`: none yet) |
//! | 56 | 8 | `chunks_rejected` | u64 | chunks rejected since start (the sum of `rejected_by_reason`) |
//! | 64 | 8 | `overruns` | u64 | control cycles that overran their period |
//! | 72 | 8 | `chunks_skipped` | u64 | valid chunks superseded by a newer one before use |
//! | 80 | 4 | `last_rejection` | u32 | [`Rejection::number`] of the newest rejection, 0 = none |
//! | 84 | 4 | `session` | u32 | session id of the stream (the last accepted chunk's; 0 also before the first) |
//! | 88 | 112 | `q` | f64 `[14]` | measured joint vector the cycle's step consumed, in the robot's order: left j1..j6, right j1..j6 (rad), left gripper joint, right gripper joint (m, half the jaw opening) |
//! | 200 | 16 | `feedback_stamp` | f64 `[2]` | s, `CLOCK_MONOTONIC`, per arm (left, right): when that arm's joint feedback in `q` was received (`stamp - feedback_age_s`) |
//! | 216 | 16 | `feedback_age_s` | f64 `[2]` | s, per arm: age of that feedback when the cycle sampled it |
//! | 232 | 8 | `chunks_received` | u64 | chunks taken from the subscriber since start (accepted + superseded + rejected) |
//! | 240 | 8 | `chunks_accepted` | u64 | chunks handed to the control step since start |
//! | 248 | 8 | `chunks_lost` | u64 | gaps in the stream's `seq` since start: chunks that never reached validation |
//! | 256 | 128 | `rejected_by_reason` | u64 `[16]` | rejections since start per [`Rejection::number`] - 1 (14 used) |
//! | 384 | 8 | `chunks_dropped` | u64 | chunks notified but never taken since start: overwritten in the subscriber buffer (every publisher notifies once per chunk; iceoryx2 counts the notifications) |
//!
//! Every chunk taken is counted once: `chunks_received = chunks_accepted + chunks_skipped +
//! chunks_rejected`.
//!
//! Proprioception (`q`, `feedback_stamp`, `feedback_age_s`): the daemon fills them every
//! cycle from the same feedback sample its step used. An arm that has sent no joint
//! feedback yet has NaN in its seven `q` entries and its `feedback_stamp`, and
//! `feedback_age_s` = +inf. An arm whose feedback is lost (older than
//! `driver.feedback_timeout_s`, or a failed poll) keeps its last received values, with their
//! true (growing) age, and sets [`FLAG_FEEDBACK_LOST`]; the step then holds with
//! `feedback_lost`. Before the first cycle ([`StatusPayload::default`]) every entry is NaN
//! (ages +inf).
//!
//! Gate state codes: 0 normal, 1 scaled, 2 recovering, 3 hold, 4 fault. Reason codes, in
//! the order of [`Reason`]: 0 low_risk, 1 risk_scaled, 2 risk_above_block, 3 geometry_floor,
//! 4 infeasible, 5 recovering, 6 resumed, 7 risk_saturated, 8 recovery_failed, 9 no_chunk,
//! 10 stale_chunk, 11 chunk_exhausted, 12 chunk_rejected, 13 feedback_lost, 14
//! estimator_error, 15 shadow_mode, 16 operator_hold, 17 awaiting_resume, 18 ungated, 19
//! invalid_input, 20 arm_emergency_stop, 21 arm_collision, 22 joint_comm_fault, 23
//! driver_fault, 24 joint_limit_fault, 25 arm_fault, 26 arm_not_commandable (the firmware
//! faults, 20-26, come with [`FLAG_FAULT`]). Rejection numbers: see [`Rejection::number`].
//!
//! # Use in the control loop
//!
//! ```no_run
//! use std::time::Duration;
//! use cofree_daemon::ipc::{ChunkPolicy, ChunkSubscriber, IpcConfig, StatusPayload, StatusPublisher};
//! # fn main() -> Result<(), cofree_daemon::ipc::IpcError> {
//! let cfg = IpcConfig::default();
//! let mut chunks = ChunkSubscriber::new(&cfg, ChunkPolicy { z_dim: Some(512), stale_after: 0.5, ..ChunkPolicy::default() })?;
//! let status = StatusPublisher::new(&cfg)?;
//! loop {
//!     // blocks until a chunk arrives or the timeout passes (use `poll()` to never block)
//!     let got = chunks.wait(Duration::from_millis(5))?;
//!     for o in got.rejected() { eprintln!("rejected chunk {}: {:?}", o.seq, o.status); }
//!     if let Some(chunk) = got.chunk { /* StepInput { chunk: Some(chunk), .. } */ let _ = chunk; }
//!     status.publish(&StatusPayload::default())?;
//! #   break;
//! }
//! # Ok(())
//! # }
//! ```
//!
//! The ports use `ipc_threadsafe` services (what the Python binding uses too), so they are
//! `Send`: build them anywhere and move them into the control-loop thread. Nodes are
//! created with signal handling disabled: the daemon handles SIGINT/SIGTERM itself.

use std::fmt;
use std::time::{Duration, Instant};

use cofree_core::gate::{GateState, Reason};
use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{Chunk, Decision};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::FileDescriptorBased;
use iceoryx2::prelude::{
    NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ZeroCopySend, ipc_threadsafe,
};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};
use serde::{Deserialize, Serialize};

/// The iceoryx2 service flavour used by every port (thread-safe inter-process; the Python
/// binding's `ServiceType.Ipc` is the same).
pub type Svc = ipc_threadsafe::Service;

/// `ChunkPayload::magic`: `b"CFCH"` read as a little-endian u32.
pub const CHUNK_MAGIC: u32 = u32::from_le_bytes(*b"CFCH");
/// `StatusPayload::magic`: `b"CFST"` read as a little-endian u32.
pub const STATUS_MAGIC: u32 = u32::from_le_bytes(*b"CFST");
/// Protocol version of the chunk payload (`ChunkPayload::version`).
pub const PROTOCOL_VERSION: u32 = 1;
/// Version of the status payload (`StatusPayload::version`): 2 added the measured joint
/// state (`q`, `feedback_stamp`, `feedback_age_s`); 3 the chunk counters (`session`,
/// `chunks_received`, `chunks_accepted`, `chunks_lost`, `rejected_by_reason`) and
/// `last_seq` as the last accepted chunk.
pub const STATUS_VERSION: u32 = 3;
/// Entries of `StatusPayload::rejected_by_reason` (room for new rejection codes).
pub const REJECTION_SLOTS: usize = 16;
/// Upper bound of `ipc.future_tolerance_s` (s).
pub const MAX_FUTURE_TOLERANCE_S: f64 = 0.5;
/// Most beams (nominal + alternatives) a chunk carries.
pub const MAX_BEAMS: usize = 4;
/// Most steps per beam.
pub const MAX_HORIZON: usize = 32;
/// Values per step (both modes): 2 arms x (6 + gripper).
pub const ACTION_WIDTH: usize = 14;
/// Largest visual embedding.
pub const MAX_Z_DIM: usize = 4096;
/// `StatusPayload::last_seq` when no chunk is in use.
pub const NO_SEQ: u64 = u64::MAX;
/// `ChunkPayload::mode` of [`ChunkMode::Cartesian`].
pub const MODE_CARTESIAN: u32 = 0;
/// `ChunkPayload::mode` of [`ChunkMode::Joint`].
pub const MODE_JOINT: u32 = 1;
/// `StatusPayload::flags` bit: the arms hold position.
pub const FLAG_HOLD: u32 = 1 << 0;
/// `StatusPayload::flags` bit: a fault (lost feedback, estimator failure).
pub const FLAG_FAULT: u32 = 1 << 1;
/// `StatusPayload::flags` bit: shadow mode (decisions logged, arms hold).
pub const FLAG_SHADOW: u32 = 1 << 2;
/// `StatusPayload::flags` bit: at least one arm's joint feedback is lost or missing this
/// cycle (its `q` entries are the last received values, or NaN before the first).
pub const FLAG_FEEDBACK_LOST: u32 = 1 << 3;
/// `StatusPayload::flags` bit: the MCAP log cannot be written (full or failing disk): log
/// messages are being lost; control goes on.
pub const FLAG_LOG_DEGRADED: u32 = 1 << 4;
/// Entries of `StatusPayload::q`: both arms' joints and gripper joints.
pub const STATUS_DOF: usize = 14;

// The `ZeroCopySend` derive expands to an `unsafe impl` (the trait promises the type holds no
// pointers and is valid in shared memory; true for these plain-old-data structs). The lint is
// allowed in this module only, which holds nothing but the two payload definitions.
#[allow(unsafe_code)]
mod payloads {
    use super::{
        ACTION_WIDTH, MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, REJECTION_SLOTS, STATUS_DOF, ZeroCopySend,
    };

    /// One action chunk as it travels over shared memory (layout: see the module docs).
    #[repr(C)]
    #[derive(Clone, Copy, PartialEq, ZeroCopySend)]
    #[type_name("CofreeActionChunk")]
    pub struct ChunkPayload {
        /// [`super::CHUNK_MAGIC`].
        pub magic: u32,
        /// [`super::PROTOCOL_VERSION`].
        pub version: u32,
        /// Sequence number (strictly increasing within a session).
        pub seq: u64,
        /// Time (s, `CLOCK_MONOTONIC`) at which step 0 applies.
        pub stamp: f64,
        /// Task id.
        pub task_id: u32,
        /// [`super::MODE_CARTESIAN`] or [`super::MODE_JOINT`].
        pub mode: u32,
        /// Steps per beam (1..=32).
        pub horizon: u32,
        /// Beams (1..=4), beam 0 nominal.
        pub beams: u32,
        /// Time between steps (s).
        pub dt: f32,
        /// Values per step (must be 14).
        pub width: u32,
        /// `[beam][step][value]`.
        pub actions: [[[f32; ACTION_WIDTH]; MAX_HORIZON]; MAX_BEAMS],
        /// Valid length of `z`.
        pub z_dim: u32,
        /// Publisher session id (0: none); see the sequence rules in the module docs.
        pub session: u32,
        /// Visual embedding (first `z_dim` values).
        pub z: [f32; MAX_Z_DIM],
    }

    /// The daemon's status, published every control cycle (layout: see the module docs).
    #[repr(C)]
    #[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
    #[type_name("CofreeStatus")]
    pub struct StatusPayload {
        /// [`super::STATUS_MAGIC`].
        pub magic: u32,
        /// [`super::STATUS_VERSION`].
        pub version: u32,
        /// Control cycle.
        pub cycle: u64,
        /// Time (s, `CLOCK_MONOTONIC`).
        pub stamp: f64,
        /// Gate state code ([`super::gate_state_code`]).
        pub state: u32,
        /// Reason code ([`super::reason_code`]).
        pub reason: u32,
        /// Risk of the chosen candidate.
        pub risk: f32,
        /// Signed clearance (m).
        pub clearance_m: f32,
        /// Velocity scale.
        pub alpha: f32,
        /// [`super::FLAG_HOLD`] | [`super::FLAG_FAULT`] | [`super::FLAG_SHADOW`] |
        /// [`super::FLAG_FEEDBACK_LOST`] | [`super::FLAG_LOG_DEGRADED`].
        pub flags: u32,
        /// Sequence number of the last accepted chunk ([`super::NO_SEQ`]: none yet).
        pub last_seq: u64,
        /// Chunks rejected so far.
        pub chunks_rejected: u64,
        /// Overrun cycles so far.
        pub overruns: u64,
        /// Valid chunks superseded before use so far.
        pub chunks_skipped: u64,
        /// [`super::Rejection::number`] of the newest rejection (0: none).
        pub last_rejection: u32,
        /// Session id of the stream (the last accepted chunk's).
        pub session: u32,
        /// Measured joint vector the cycle's step consumed: left j1..j6, right j1..j6 (rad),
        /// left and right gripper joint (m); NaN for an arm without feedback yet.
        pub q: [f64; STATUS_DOF],
        /// Per arm (left, right): `CLOCK_MONOTONIC` time (s) at which its feedback in `q`
        /// was received; NaN without feedback yet.
        pub feedback_stamp: [f64; 2],
        /// Per arm: age (s) of that feedback when the cycle sampled it; +inf without
        /// feedback yet.
        pub feedback_age_s: [f64; 2],
        /// Chunks taken from the subscriber so far.
        pub chunks_received: u64,
        /// Chunks handed to the control step so far.
        pub chunks_accepted: u64,
        /// Gaps in the stream's sequence numbers so far (chunks lost before validation).
        pub chunks_lost: u64,
        /// Rejections so far, per [`super::Rejection::number`] - 1.
        pub rejected_by_reason: [u64; REJECTION_SLOTS],
        /// Chunks notified but never taken so far (dropped at the subscriber buffer).
        pub chunks_dropped: u64,
    }
}

pub use payloads::{ChunkPayload, StatusPayload};

impl fmt::Debug for ChunkPayload {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ChunkPayload")
            .field("magic", &format_args!("{:#010x}", self.magic))
            .field("version", &self.version)
            .field("seq", &self.seq)
            .field("stamp", &self.stamp)
            .field("task_id", &self.task_id)
            .field("mode", &self.mode)
            .field("horizon", &self.horizon)
            .field("beams", &self.beams)
            .field("dt", &self.dt)
            .field("width", &self.width)
            .field("z_dim", &self.z_dim)
            .field("session", &self.session)
            .finish_non_exhaustive()
    }
}

/// Why a chunk was rejected. [`Rejection::code`] is stable (logs, metrics, the Python side).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// `magic` is not [`CHUNK_MAGIC`].
    #[error("magic {found:#010x} is not {CHUNK_MAGIC:#010x} (not a CoFree chunk)")]
    BadMagic {
        /// The value found.
        found: u32,
    },
    /// `version` is not [`PROTOCOL_VERSION`].
    #[error("version {found} unsupported (expected {PROTOCOL_VERSION})")]
    UnsupportedVersion {
        /// The value found.
        found: u32,
    },
    /// `mode` is neither 0 nor 1.
    #[error("mode {found} unknown (0 = cartesian, 1 = joint)")]
    BadMode {
        /// The value found.
        found: u32,
    },
    /// `width` is not [`ACTION_WIDTH`].
    #[error("width {found} is not {ACTION_WIDTH}")]
    BadWidth {
        /// The value found.
        found: u32,
    },
    /// `horizon` outside 1..=[`MAX_HORIZON`].
    #[error("horizon {found} outside 1..={MAX_HORIZON}")]
    BadHorizon {
        /// The value found.
        found: u32,
    },
    /// `beams` outside 1..=[`MAX_BEAMS`].
    #[error("beams {found} outside 1..={MAX_BEAMS}")]
    BadBeams {
        /// The value found.
        found: u32,
    },
    /// `dt` not finite or outside (0, 1] s.
    #[error("dt {found} s outside (0, 1]")]
    BadDt {
        /// The value found.
        found: f32,
    },
    /// `z_dim` above [`MAX_Z_DIM`] or not the model's.
    #[error("z_dim {found} {}", match expected { Some(e) => format!("is not the model's {e}"), None => format!("above {MAX_Z_DIM}") })]
    BadZDim {
        /// The value found.
        found: u32,
        /// The model's (None: the bound was exceeded).
        expected: Option<u32>,
    },
    /// A non-finite value in a field that is used.
    #[error("{field}[{index}] is {value} (not finite)")]
    NonFinite {
        /// `stamp`, `actions` (flattened `beam x step x value` index) or `z`.
        field: &'static str,
        /// Index within the field.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// `seq` not after the last accepted one (replayed, duplicated or reordered).
    #[error("seq {seq} not after the last accepted {last} (replayed or reordered)")]
    Replayed {
        /// The chunk's sequence number.
        seq: u64,
        /// The last accepted one.
        last: u64,
    },
    /// `stamp` older than `stale_after`.
    #[error("stamp {stamp:.6} s is {age:.3} s old (limit {limit} s)")]
    Stale {
        /// The chunk's stamp.
        stamp: f64,
        /// `now - stamp`.
        age: f64,
        /// `stale_after`.
        limit: f64,
    },
    /// `stamp` further in the future than the tolerance (clock mix-up?).
    #[error(
        "stamp {stamp:.6} s is {ahead:.3} s in the future (tolerance {tolerance} s; same CLOCK_MONOTONIC?)"
    )]
    FromFuture {
        /// The chunk's stamp.
        stamp: f64,
        /// `stamp - now`.
        ahead: f64,
        /// The tolerance.
        tolerance: f64,
    },
    /// Another session holds the stream and is not quiet (two publishers at once).
    #[error(
        "session {session:#010x} while session {active:#010x} is active (it takes over once that one is quiet for stale_after)"
    )]
    ForeignSession {
        /// The chunk's session.
        session: u32,
        /// The stream's.
        active: u32,
    },
    /// `seq` jumps further ahead of the stream than `max_seq_jump` (corrupted): not adopted.
    #[error("seq {seq} is more than {max} after the last accepted {last} (corrupted?)")]
    SeqJump {
        /// The chunk's sequence number.
        seq: u64,
        /// The last accepted one.
        last: u64,
        /// `max_seq_jump`.
        max: u64,
    },
}

impl Rejection {
    /// Stable snake_case code.
    pub fn code(&self) -> &'static str {
        match self {
            Rejection::BadMagic { .. } => "bad_magic",
            Rejection::UnsupportedVersion { .. } => "unsupported_version",
            Rejection::BadMode { .. } => "bad_mode",
            Rejection::BadWidth { .. } => "bad_width",
            Rejection::BadHorizon { .. } => "bad_horizon",
            Rejection::BadBeams { .. } => "bad_beams",
            Rejection::BadDt { .. } => "bad_dt",
            Rejection::BadZDim { .. } => "bad_z_dim",
            Rejection::NonFinite { .. } => "non_finite",
            Rejection::Replayed { .. } => "replayed_seq",
            Rejection::Stale { .. } => "stale",
            Rejection::FromFuture { .. } => "from_future",
            Rejection::ForeignSession { .. } => "foreign_session",
            Rejection::SeqJump { .. } => "seq_jump",
        }
    }

    /// Stable number (`StatusPayload::last_rejection`; 0 means none): 1 bad_magic,
    /// 2 unsupported_version, 3 bad_mode, 4 bad_width, 5 bad_horizon, 6 bad_beams, 7 bad_dt,
    /// 8 bad_z_dim, 9 non_finite, 10 replayed_seq, 11 stale, 12 from_future,
    /// 13 foreign_session, 14 seq_jump.
    pub fn number(&self) -> u32 {
        match self {
            Rejection::BadMagic { .. } => 1,
            Rejection::UnsupportedVersion { .. } => 2,
            Rejection::BadMode { .. } => 3,
            Rejection::BadWidth { .. } => 4,
            Rejection::BadHorizon { .. } => 5,
            Rejection::BadBeams { .. } => 6,
            Rejection::BadDt { .. } => 7,
            Rejection::BadZDim { .. } => 8,
            Rejection::NonFinite { .. } => 9,
            Rejection::Replayed { .. } => 10,
            Rejection::Stale { .. } => 11,
            Rejection::FromFuture { .. } => 12,
            Rejection::ForeignSession { .. } => 13,
            Rejection::SeqJump { .. } => 14,
        }
    }

    /// Every code, indexed by `number() - 1`.
    pub const CODES: [&'static str; 14] = [
        "bad_magic",
        "unsupported_version",
        "bad_mode",
        "bad_width",
        "bad_horizon",
        "bad_beams",
        "bad_dt",
        "bad_z_dim",
        "non_finite",
        "replayed_seq",
        "stale",
        "from_future",
        "foreign_session",
        "seq_jump",
    ];
}

/// What a chunk is validated against (the sequence fields describe the stream: see the
/// module docs' sequence rules).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidationContext {
    /// Current time (s, `CLOCK_MONOTONIC`).
    pub now: f64,
    /// Sequence number of the last accepted chunk (None: no stream yet).
    pub last_seq: Option<u64>,
    /// Session of the last accepted chunk.
    pub session: u32,
    /// Stamp (as taken) of the last accepted chunk (s; NaN: unknown, never stale).
    pub last_stamp: f64,
    /// Largest accepted forward step of `seq` (0: unbounded).
    pub max_seq_jump: u64,
    /// The risk model's embedding size (None: any up to [`MAX_Z_DIM`]).
    pub z_dim: Option<u32>,
    /// Oldest accepted stamp: `now - stamp > stale_after` is rejected (s).
    pub stale_after: f64,
    /// Newest accepted stamp: `stamp - now > future_tolerance` is rejected (s).
    pub future_tolerance: f64,
}

impl Default for ValidationContext {
    /// No stream yet, any `z_dim`, the default tolerances at `now` = 0.
    fn default() -> Self {
        ValidationContext {
            now: 0.0,
            last_seq: None,
            session: 0,
            last_stamp: f64::NAN,
            max_seq_jump: IpcConfig::default().max_seq_jump,
            z_dim: None,
            stale_after: 0.5,
            future_tolerance: IpcConfig::default().future_tolerance_s,
        }
    }
}

fn mode_from_code(mode: u32) -> Option<ChunkMode> {
    match mode {
        MODE_CARTESIAN => Some(ChunkMode::Cartesian),
        MODE_JOINT => Some(ChunkMode::Joint),
        _ => None,
    }
}

/// The `mode` code of a [`ChunkMode`].
pub fn mode_code(mode: ChunkMode) -> u32 {
    match mode {
        ChunkMode::Cartesian => MODE_CARTESIAN,
        ChunkMode::Joint => MODE_JOINT,
    }
}

impl ChunkPayload {
    /// All zero (not valid: magic and version unset).
    pub const ZEROED: ChunkPayload = ChunkPayload {
        magic: 0,
        version: 0,
        seq: 0,
        stamp: 0.0,
        task_id: 0,
        mode: 0,
        horizon: 0,
        beams: 0,
        dt: 0.0,
        width: 0,
        actions: [[[0.0; ACTION_WIDTH]; MAX_HORIZON]; MAX_BEAMS],
        z_dim: 0,
        session: 0,
        z: [0.0; MAX_Z_DIM],
    };

    /// Checks the chunk (every field that is used is read once) and converts it.
    ///
    /// Order of the checks (the first failing one is reported): magic, version, mode,
    /// width, horizon, beams, dt, z_dim, stamp finite, stamp not in the future, stamp not
    /// stale, the sequence rules (session, replay, jump; module docs), actions finite, z
    /// finite. The returned chunk's stamp is at most `ctx.now` (a stamp ahead within the
    /// tolerance is taken as now).
    pub fn validate(&self, ctx: &ValidationContext) -> Result<Chunk, Rejection> {
        if self.magic != CHUNK_MAGIC {
            return Err(Rejection::BadMagic { found: self.magic });
        }
        if self.version != PROTOCOL_VERSION {
            return Err(Rejection::UnsupportedVersion {
                found: self.version,
            });
        }
        let mode = mode_from_code(self.mode).ok_or(Rejection::BadMode { found: self.mode })?;
        if self.width as usize != ACTION_WIDTH {
            return Err(Rejection::BadWidth { found: self.width });
        }
        let horizon = self.horizon as usize;
        if !(1..=MAX_HORIZON).contains(&horizon) {
            return Err(Rejection::BadHorizon {
                found: self.horizon,
            });
        }
        let beams = self.beams as usize;
        if !(1..=MAX_BEAMS).contains(&beams) {
            return Err(Rejection::BadBeams { found: self.beams });
        }
        let dt = self.dt;
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(Rejection::BadDt { found: dt });
        }
        let z_dim = self.z_dim;
        match ctx.z_dim {
            Some(e) if e != z_dim => {
                return Err(Rejection::BadZDim {
                    found: z_dim,
                    expected: Some(e),
                });
            }
            _ if z_dim as usize > MAX_Z_DIM => {
                return Err(Rejection::BadZDim {
                    found: z_dim,
                    expected: None,
                });
            }
            _ => {}
        }
        let seq = self.seq;
        let stamp = self.stamp;
        if !stamp.is_finite() {
            return Err(Rejection::NonFinite {
                field: "stamp",
                index: 0,
                value: stamp,
            });
        }
        let ahead = stamp - ctx.now;
        if ahead > ctx.future_tolerance {
            return Err(Rejection::FromFuture {
                stamp,
                ahead,
                tolerance: ctx.future_tolerance,
            });
        }
        if -ahead > ctx.stale_after {
            return Err(Rejection::Stale {
                stamp,
                age: -ahead,
                limit: ctx.stale_after,
            });
        }
        let stream_stale = ctx.now - ctx.last_stamp > ctx.stale_after;
        if let Some(last) = ctx.last_seq
            && !stream_stale
        {
            if self.session != ctx.session {
                return Err(Rejection::ForeignSession {
                    session: self.session,
                    active: ctx.session,
                });
            }
            if seq <= last {
                return Err(Rejection::Replayed { seq, last });
            }
            if ctx.max_seq_jump > 0 && seq - last > ctx.max_seq_jump {
                return Err(Rejection::SeqJump {
                    seq,
                    last,
                    max: ctx.max_seq_jump,
                });
            }
        }
        let mut actions = Vec::with_capacity(beams * horizon * ACTION_WIDTH);
        for beam in &self.actions[..beams] {
            for row in &beam[..horizon] {
                for &v in row {
                    if !v.is_finite() {
                        return Err(Rejection::NonFinite {
                            field: "actions",
                            index: actions.len(),
                            value: f64::from(v),
                        });
                    }
                    actions.push(f64::from(v));
                }
            }
        }
        let z = self.z[..z_dim as usize].to_vec();
        if let Some(i) = z.iter().position(|v| !v.is_finite()) {
            return Err(Rejection::NonFinite {
                field: "z",
                index: i,
                value: f64::from(z[i]),
            });
        }
        Ok(Chunk {
            seq,
            stamp: stamp.min(ctx.now),
            task_id: self.task_id,
            mode,
            dt: f64::from(dt),
            horizon,
            beams,
            actions,
            z,
        })
    }

    /// The payload of `chunk` (the reverse of [`ChunkPayload::validate`], for tests and
    /// publishers; actions and dt are rounded to f32). Fails where the chunk does not fit
    /// (too many beams or steps, wrong action count, `z` too long).
    pub fn from_chunk(chunk: &Chunk) -> Result<Box<ChunkPayload>, Rejection> {
        if !(1..=MAX_HORIZON).contains(&chunk.horizon) {
            return Err(Rejection::BadHorizon {
                found: u32::try_from(chunk.horizon).unwrap_or(u32::MAX),
            });
        }
        if !(1..=MAX_BEAMS).contains(&chunk.beams) {
            return Err(Rejection::BadBeams {
                found: u32::try_from(chunk.beams).unwrap_or(u32::MAX),
            });
        }
        let n = chunk.beams * chunk.horizon;
        if chunk.actions.len() != n * ACTION_WIDTH {
            // the action count does not make whole 14-wide rows of beams x horizon
            let width = chunk.actions.len() / n.max(1);
            return Err(Rejection::BadWidth {
                found: u32::try_from(width).unwrap_or(u32::MAX),
            });
        }
        if chunk.z.len() > MAX_Z_DIM {
            return Err(Rejection::BadZDim {
                found: u32::try_from(chunk.z.len()).unwrap_or(u32::MAX),
                expected: None,
            });
        }
        let mut p = Box::new(ChunkPayload::ZEROED);
        p.magic = CHUNK_MAGIC;
        p.version = PROTOCOL_VERSION;
        p.seq = chunk.seq;
        p.stamp = chunk.stamp;
        p.task_id = chunk.task_id;
        p.mode = mode_code(chunk.mode);
        p.horizon = chunk.horizon as u32;
        p.beams = chunk.beams as u32;
        p.dt = chunk.dt as f32;
        p.width = ACTION_WIDTH as u32;
        for (i, row) in chunk.actions.chunks_exact(ACTION_WIDTH).enumerate() {
            let (b, s) = (i / chunk.horizon, i % chunk.horizon);
            for (dst, &v) in p.actions[b][s].iter_mut().zip(row) {
                *dst = v as f32;
            }
        }
        p.z_dim = chunk.z.len() as u32;
        p.z[..chunk.z.len()].copy_from_slice(&chunk.z);
        Ok(p)
    }
}

/// Gate state code of the status (0 normal, 1 scaled, 2 recovering, 3 hold, 4 fault).
pub fn gate_state_code(state: GateState) -> u32 {
    match state {
        GateState::Normal => 0,
        GateState::Scaled => 1,
        GateState::Recovering => 2,
        GateState::Hold => 3,
        GateState::Fault => 4,
    }
}

/// The gate state of a status code.
pub fn gate_state_from_code(code: u32) -> Option<GateState> {
    Some(match code {
        0 => GateState::Normal,
        1 => GateState::Scaled,
        2 => GateState::Recovering,
        3 => GateState::Hold,
        4 => GateState::Fault,
        _ => return None,
    })
}

/// Every [`Reason`], indexed by its status code.
pub const REASONS: [Reason; 27] = [
    Reason::LowRisk,
    Reason::RiskScaled,
    Reason::RiskAboveBlock,
    Reason::GeometryFloor,
    Reason::Infeasible,
    Reason::Recovering,
    Reason::Resumed,
    Reason::RiskSaturated,
    Reason::RecoveryFailed,
    Reason::NoChunk,
    Reason::StaleChunk,
    Reason::ChunkExhausted,
    Reason::ChunkRejected,
    Reason::FeedbackLost,
    Reason::EstimatorError,
    Reason::ShadowMode,
    Reason::OperatorHold,
    Reason::AwaitingResume,
    Reason::Ungated,
    Reason::InvalidInput,
    Reason::ArmEmergencyStop,
    Reason::ArmCollision,
    Reason::JointCommFault,
    Reason::DriverFault,
    Reason::JointLimitFault,
    Reason::ArmFault,
    Reason::ArmNotCommandable,
];

/// Reason code of the status (the index in [`REASONS`]; the match is exhaustive, so a new
/// reason breaks the build here and must be appended, never inserted).
pub fn reason_code(reason: Reason) -> u32 {
    match reason {
        Reason::LowRisk => 0,
        Reason::RiskScaled => 1,
        Reason::RiskAboveBlock => 2,
        Reason::GeometryFloor => 3,
        Reason::Infeasible => 4,
        Reason::Recovering => 5,
        Reason::Resumed => 6,
        Reason::RiskSaturated => 7,
        Reason::RecoveryFailed => 8,
        Reason::NoChunk => 9,
        Reason::StaleChunk => 10,
        Reason::ChunkExhausted => 11,
        Reason::ChunkRejected => 12,
        Reason::FeedbackLost => 13,
        Reason::EstimatorError => 14,
        Reason::ShadowMode => 15,
        Reason::OperatorHold => 16,
        Reason::AwaitingResume => 17,
        Reason::Ungated => 18,
        Reason::InvalidInput => 19,
        Reason::ArmEmergencyStop => 20,
        Reason::ArmCollision => 21,
        Reason::JointCommFault => 22,
        Reason::DriverFault => 23,
        Reason::JointLimitFault => 24,
        Reason::ArmFault => 25,
        Reason::ArmNotCommandable => 26,
    }
}

/// The reason of a status code.
pub fn reason_from_code(code: u32) -> Option<Reason> {
    REASONS.get(code as usize).copied()
}

/// Counters the status carries besides the decision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StatusCounters {
    /// Chunks rejected so far.
    pub chunks_rejected: u64,
    /// Valid chunks superseded before use so far.
    pub chunks_skipped: u64,
    /// Overrun cycles so far.
    pub overruns: u64,
    /// The newest rejection's number (0: none).
    pub last_rejection: u32,
    /// Chunks taken from the subscriber so far.
    pub chunks_received: u64,
    /// Chunks handed to the step so far.
    pub chunks_accepted: u64,
    /// Gaps in the stream's sequence so far.
    pub chunks_lost: u64,
    /// Chunks notified but never taken so far ([`SubscriberStats::dropped`]).
    pub chunks_dropped: u64,
    /// Rejections per [`Rejection::number`] - 1.
    pub rejected_by_reason: [u64; REJECTION_SLOTS],
    /// Sequence number of the last accepted chunk (None: the decision's chunk, if any).
    pub last_seq: Option<u64>,
    /// Session of the stream.
    pub session: u32,
}

impl Default for StatusPayload {
    fn default() -> Self {
        StatusPayload {
            magic: STATUS_MAGIC,
            version: STATUS_VERSION,
            cycle: 0,
            stamp: 0.0,
            state: gate_state_code(GateState::Hold),
            reason: reason_code(Reason::NoChunk),
            risk: 1.0,
            clearance_m: f32::NAN,
            alpha: 0.0,
            flags: FLAG_HOLD,
            last_seq: NO_SEQ,
            chunks_rejected: 0,
            overruns: 0,
            chunks_skipped: 0,
            last_rejection: 0,
            session: 0,
            q: [f64::NAN; STATUS_DOF],
            feedback_stamp: [f64::NAN; 2],
            feedback_age_s: [f64::INFINITY; 2],
            chunks_received: 0,
            chunks_accepted: 0,
            chunks_lost: 0,
            rejected_by_reason: [0; REJECTION_SLOTS],
            chunks_dropped: 0,
        }
    }
}

impl StatusPayload {
    /// The status of one cycle's decision. `flags`: [`FLAG_HOLD`] and friends (the caller
    /// knows whether the arms hold, e.g. in shadow mode); [`FLAG_FAULT`] is added when the
    /// gate is in [`GateState::Fault`], [`FLAG_HOLD`] when it is in `Hold` or `Fault`.
    pub fn from_decision(
        decision: &Decision,
        stamp: f64,
        counters: &StatusCounters,
        flags: u32,
    ) -> StatusPayload {
        let mut flags = flags;
        if matches!(decision.state, GateState::Hold | GateState::Fault) {
            flags |= FLAG_HOLD;
        }
        if decision.state == GateState::Fault {
            flags |= FLAG_FAULT;
        }
        StatusPayload {
            magic: STATUS_MAGIC,
            version: STATUS_VERSION,
            cycle: decision.cycle,
            stamp,
            state: gate_state_code(decision.state),
            reason: reason_code(decision.reason),
            risk: decision.risk as f32,
            clearance_m: decision.clearance_m as f32,
            alpha: decision.alpha as f32,
            flags,
            last_seq: counters.last_seq.or(decision.chunk_seq).unwrap_or(NO_SEQ),
            chunks_rejected: counters.chunks_rejected,
            overruns: counters.overruns,
            chunks_skipped: counters.chunks_skipped,
            last_rejection: counters.last_rejection,
            session: counters.session,
            chunks_received: counters.chunks_received,
            chunks_accepted: counters.chunks_accepted,
            chunks_lost: counters.chunks_lost,
            rejected_by_reason: counters.rejected_by_reason,
            chunks_dropped: counters.chunks_dropped,
            ..StatusPayload::default()
        }
    }

    /// Fills the measured state: `q` the joint vector the step consumed (the daemon's
    /// order, [`STATUS_DOF`] values; any other length leaves every entry NaN), and per arm
    /// (left, right) the feedback age at sampling (s; not finite: no feedback yet) and
    /// whether it is lost. An arm without feedback gets NaN in its seven `q` entries (joints
    /// `6k..6k+6` and gripper `12 + k`) and its stamp; a lost arm sets
    /// [`FLAG_FEEDBACK_LOST`]. The stamps are `self.stamp - age`, so set `stamp` first.
    pub fn set_feedback(&mut self, q: &[f64], age_s: [f64; 2], lost: [bool; 2]) {
        self.q = [f64::NAN; STATUS_DOF];
        if q.len() == STATUS_DOF {
            self.q.copy_from_slice(q);
        }
        for (k, (&age, &lost)) in age_s.iter().zip(&lost).enumerate() {
            let known = age.is_finite();
            if !known {
                self.q[6 * k..6 * k + 6].fill(f64::NAN);
                self.q[12 + k] = f64::NAN;
            }
            self.feedback_age_s[k] = if known { age } else { f64::INFINITY };
            self.feedback_stamp[k] = if known { self.stamp - age } else { f64::NAN };
            if lost || !known {
                self.flags |= FLAG_FEEDBACK_LOST;
            }
        }
    }

    /// The gate state (None: unknown code).
    pub fn gate_state(&self) -> Option<GateState> {
        gate_state_from_code(self.state)
    }

    /// The reason (None: unknown code).
    pub fn gate_reason(&self) -> Option<Reason> {
        reason_from_code(self.reason)
    }

    /// The sequence number of the last accepted chunk.
    pub fn last_seq(&self) -> Option<u64> {
        (self.last_seq != NO_SEQ).then_some(self.last_seq)
    }
}

/// Names and quality of service of the IPC services (`[ipc]` of the daemon config).
///
/// Whoever creates a service first fixes its settings; the other side opens it and iceoryx2
/// checks the settings it asks for against the existing ones (a larger buffer or more ports
/// than the service has fails to open). The Python side (`cofree.vla`) uses the same
/// defaults; change both or neither.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// iceoryx2 node name of the daemon's ports.
    pub node_name: String,
    /// Publish-subscribe service of the chunks (VLA -> daemon).
    pub chunk_service: String,
    /// Event service the VLA notifies after each chunk (the daemon waits on it).
    pub chunk_event: String,
    /// Publish-subscribe service of the status (daemon -> VLA).
    pub status_service: String,
    /// Event service the daemon notifies after each status.
    pub status_event: String,
    /// Chunks a subscriber buffers between two drains (the daemon drains at every wake; the
    /// newest valid one wins, older ones are counted as skipped; overflowing ones are
    /// dropped oldest first and counted as `chunks_dropped`).
    pub subscriber_buffer: usize,
    /// Chunks a newly connected subscriber gets from before it connected (0: none; a late
    /// chunk would be stale anyway).
    pub chunk_history: usize,
    /// Statuses a newly connected status subscriber gets (1: the newest).
    pub status_history: usize,
    /// Statuses a status subscriber buffers.
    pub status_buffer: usize,
    /// Chunk publishers allowed at once (the VLA, a replay or test tool).
    pub max_publishers: usize,
    /// Subscribers allowed per service (the daemon, recorders, the VLA's status reader).
    pub max_subscribers: usize,
    /// Notifiers and listeners allowed per event service.
    pub max_event_ports: usize,
    /// Nodes allowed per service.
    pub max_nodes: usize,
    /// Chunks stamped up to this far in the future are accepted (s, at most 0.5,
    /// `MAX_FUTURE_TOLERANCE_S`); such a stamp is taken as the time of arrival, so the
    /// chunk goes stale `stale_after` after it arrived.
    pub future_tolerance_s: f64,
    /// Largest forward step of `seq` within a stream (a larger one is rejected as
    /// `seq_jump` and not adopted; 0: unbounded).
    pub max_seq_jump: u64,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            node_name: "cofreed".into(),
            chunk_service: "cofree/chunks".into(),
            chunk_event: "cofree/chunks/notify".into(),
            status_service: "cofree/status".into(),
            status_event: "cofree/status/notify".into(),
            subscriber_buffer: 32,
            chunk_history: 0,
            status_history: 1,
            status_buffer: 4,
            max_publishers: 4,
            max_subscribers: 8,
            max_event_ports: 16,
            max_nodes: 32,
            future_tolerance_s: 0.05,
            max_seq_jump: 65536,
        }
    }
}

impl IpcConfig {
    /// The default names under `prefix` (`{prefix}/chunks`, `{prefix}/chunks/notify`,
    /// `{prefix}/status`, `{prefix}/status/notify`): separate instances, tests.
    pub fn with_prefix(prefix: &str) -> IpcConfig {
        IpcConfig {
            chunk_service: format!("{prefix}/chunks"),
            chunk_event: format!("{prefix}/chunks/notify"),
            status_service: format!("{prefix}/status"),
            status_event: format!("{prefix}/status/notify"),
            ..IpcConfig::default()
        }
    }

    /// Checks the values (names non-empty, sizes at least 1, history within the buffer).
    pub fn validate(&self) -> Result<(), IpcError> {
        let bad = |what: &'static str, message: String| Err(IpcError::Config { what, message });
        for (what, name) in [
            ("node_name", &self.node_name),
            ("chunk_service", &self.chunk_service),
            ("chunk_event", &self.chunk_event),
            ("status_service", &self.status_service),
            ("status_event", &self.status_event),
        ] {
            if name.is_empty() {
                return bad(what, "empty".into());
            }
        }
        for (what, v) in [
            ("subscriber_buffer", self.subscriber_buffer),
            ("status_buffer", self.status_buffer),
            ("max_publishers", self.max_publishers),
            ("max_subscribers", self.max_subscribers),
            ("max_event_ports", self.max_event_ports),
            ("max_nodes", self.max_nodes),
        ] {
            if v == 0 {
                return bad(what, "must be at least 1".into());
            }
        }
        if self.chunk_history > self.subscriber_buffer {
            return bad(
                "chunk_history",
                format!(
                    "{} exceeds subscriber_buffer {}",
                    self.chunk_history, self.subscriber_buffer
                ),
            );
        }
        if self.status_history > self.status_buffer {
            return bad(
                "status_history",
                format!(
                    "{} exceeds status_buffer {}",
                    self.status_history, self.status_buffer
                ),
            );
        }
        if !(self.future_tolerance_s.is_finite()
            && (0.0..=MAX_FUTURE_TOLERANCE_S).contains(&self.future_tolerance_s))
        {
            return bad(
                "future_tolerance_s",
                format!(
                    "{} must be in [0, {MAX_FUTURE_TOLERANCE_S}] s",
                    self.future_tolerance_s
                ),
            );
        }
        Ok(())
    }
}

/// An IPC failure.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A configuration value is invalid.
    #[error("ipc config `{what}`: {message}")]
    Config {
        /// The field.
        what: &'static str,
        /// What is wrong.
        message: String,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {action} `{name}`: {message}")]
    Iceoryx {
        /// What was attempted (`create node`, `open service`, `receive`, ...).
        action: &'static str,
        /// The node or service name.
        name: String,
        /// iceoryx2's error.
        message: String,
    },
}

fn iox<'a, E: fmt::Debug>(action: &'static str, name: &'a str) -> impl FnOnce(E) -> IpcError + 'a {
    move |e| IpcError::Iceoryx {
        action,
        name: name.to_owned(),
        message: format!("{e:?}"),
    }
}

/// `CLOCK_MONOTONIC` in seconds: the clock of the chunk stamps (Python `time.monotonic()`).
pub fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn node(cfg: &IpcConfig) -> Result<Node<Svc>, IpcError> {
    let name = NodeName::new(&cfg.node_name).map_err(iox("node name", &cfg.node_name))?;
    NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(iox("create node", &cfg.node_name))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(iox("service name", name))
}

fn pubsub<T: fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    cfg: &IpcConfig,
    name: &str,
    history: usize,
    buffer: usize,
) -> Result<ps_factory::PortFactory<Svc, T, ()>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .max_publishers(cfg.max_publishers)
        .max_subscribers(cfg.max_subscribers)
        .max_nodes(cfg.max_nodes)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(iox("open or create publish-subscribe service", name))
}

fn event(
    node: &Node<Svc>,
    cfg: &IpcConfig,
    name: &str,
) -> Result<event_factory::PortFactory<Svc>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(cfg.max_event_ports)
        .max_listeners(cfg.max_event_ports)
        .max_nodes(cfg.max_nodes)
        .open_or_create()
        .map_err(iox("open or create event service", name))
}

/// Validation settings of a [`ChunkSubscriber`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChunkPolicy {
    /// The risk model's embedding size (None: any).
    pub z_dim: Option<u32>,
    /// Chunks older than this are rejected (s; the pipeline's `stale_after`).
    pub stale_after: f64,
    /// Chunks stamped further in the future are rejected (s). [`ChunkSubscriber::new`]
    /// replaces a NaN with [`IpcConfig::future_tolerance_s`].
    pub future_tolerance: f64,
}

impl Default for ChunkPolicy {
    fn default() -> Self {
        ChunkPolicy {
            z_dim: None,
            stale_after: 0.5,
            future_tolerance: f64::NAN,
        }
    }
}

/// What happened to one received chunk.
#[derive(Clone, Debug, PartialEq)]
pub enum ChunkStatus {
    /// Valid and the newest of its drain: returned in [`Received::chunk`].
    Accepted,
    /// Valid but superseded by a newer valid chunk in the same drain (counted as skipped).
    Superseded,
    /// Invalid.
    Rejected(Rejection),
}

/// One received chunk (accepted or not), for the chunk log.
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkOutcome {
    /// The chunk's sequence number (as sent, even when rejected).
    pub seq: u64,
    /// The chunk's stamp (as sent).
    pub stamp: f64,
    /// Accepted, superseded or rejected.
    pub status: ChunkStatus,
}

/// The result of one drain of the chunk subscriber.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Received {
    /// The newest valid chunk (None: nothing valid arrived).
    pub chunk: Option<Chunk>,
    /// Every chunk taken, in arrival order.
    pub outcomes: Vec<ChunkOutcome>,
    /// Notifications consumed from the event service.
    pub notifications: u64,
}

impl Received {
    /// The rejected chunks of this drain.
    pub fn rejected(&self) -> impl Iterator<Item = &ChunkOutcome> {
        self.outcomes
            .iter()
            .filter(|o| matches!(o.status, ChunkStatus::Rejected(_)))
    }

    /// The newest rejection of this drain.
    pub fn last_rejection(&self) -> Option<&Rejection> {
        self.outcomes.iter().rev().find_map(|o| match &o.status {
            ChunkStatus::Rejected(r) => Some(r),
            _ => None,
        })
    }
}

/// Running totals of a [`ChunkSubscriber`]: every sample taken is counted once, as
/// accepted, skipped (superseded) or rejected (`received = accepted + skipped + rejected`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubscriberStats {
    /// Samples taken.
    pub received: u64,
    /// Chunks returned.
    pub accepted: u64,
    /// Valid chunks superseded in their drain.
    pub skipped: u64,
    /// Chunks rejected.
    pub rejected: u64,
    /// Rejections per [`Rejection::number`] - 1.
    pub rejected_by_reason: [u64; REJECTION_SLOTS],
    /// Gaps in the stream's sequence numbers (chunks that never reached validation).
    pub lost: u64,
    /// Notifications consumed (publishers notify once per chunk they send).
    pub notified: u64,
    /// Sequence number of the last accepted chunk.
    pub last_seq: Option<u64>,
    /// Session of the last accepted chunk.
    pub session: u32,
    /// The newest rejection.
    pub last_rejection: Option<Rejection>,
}

impl SubscriberStats {
    /// Chunks announced (notified) but never taken: overwritten in the subscriber buffer
    /// before a drain (`notified - received`, at least 0; exact once the publishers stopped,
    /// as each publisher sends its chunk before notifying).
    pub fn dropped(&self) -> u64 {
        self.notified.saturating_sub(self.received)
    }

    /// The status counters of these totals (`overruns` left 0).
    pub fn counters(&self) -> StatusCounters {
        StatusCounters {
            chunks_rejected: self.rejected,
            chunks_skipped: self.skipped,
            overruns: 0,
            last_rejection: self.last_rejection.as_ref().map_or(0, Rejection::number),
            chunks_received: self.received,
            chunks_accepted: self.accepted,
            chunks_lost: self.lost,
            chunks_dropped: self.dropped(),
            rejected_by_reason: self.rejected_by_reason,
            last_seq: self.last_seq,
            session: self.session,
        }
    }
}

/// The stream a [`ChunkSubscriber`] follows (module docs: sequence rules).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stream {
    session: u32,
    /// The last accepted chunk's seq and stamp (as taken).
    last_seq: u64,
    last_stamp: f64,
    /// The highest seq seen from this session (for the gap count).
    seen_seq: u64,
}

/// The daemon's chunk input: a subscriber on `chunk_service` and a listener on
/// `chunk_event`. Validates every chunk, keeps the sequence state, returns the newest valid
/// chunk of each drain.
pub struct ChunkSubscriber {
    subscriber: Subscriber<Svc, ChunkPayload, ()>,
    listener: Listener<Svc>,
    _chunks: ps_factory::PortFactory<Svc, ChunkPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
    policy: ChunkPolicy,
    max_seq_jump: u64,
    stream: Option<Stream>,
    clock: fn() -> f64,
    stats: SubscriberStats,
}

impl ChunkSubscriber {
    /// Opens (or creates) the chunk and event services and connects.
    pub fn new(cfg: &IpcConfig, policy: ChunkPolicy) -> Result<ChunkSubscriber, IpcError> {
        cfg.validate()?;
        let mut policy = policy;
        if policy.future_tolerance.is_nan() {
            policy.future_tolerance = cfg.future_tolerance_s;
        }
        let node = node(cfg)?;
        let chunks = pubsub::<ChunkPayload>(
            &node,
            cfg,
            &cfg.chunk_service,
            cfg.chunk_history,
            cfg.subscriber_buffer,
        )?;
        let subscriber = chunks
            .subscriber_builder()
            .buffer_size(cfg.subscriber_buffer)
            .create()
            .map_err(iox("create subscriber", &cfg.chunk_service))?;
        let events = event(&node, cfg, &cfg.chunk_event)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(iox("create listener", &cfg.chunk_event))?;
        Ok(ChunkSubscriber {
            subscriber,
            listener,
            _chunks: chunks,
            _events: events,
            _node: node,
            name: cfg.chunk_service.clone(),
            policy,
            max_seq_jump: cfg.max_seq_jump,
            stream: None,
            clock: monotonic_s,
            stats: SubscriberStats::default(),
        })
    }

    /// Uses `clock` (s) instead of [`monotonic_s`] for the staleness checks (simulation).
    pub fn with_clock(mut self, clock: fn() -> f64) -> ChunkSubscriber {
        self.clock = clock;
        self
    }

    /// The validation settings.
    pub fn policy(&self) -> &ChunkPolicy {
        &self.policy
    }

    /// Changes the validation settings (e.g. after a model swap).
    pub fn set_policy(&mut self, policy: ChunkPolicy) {
        let tol = self.policy.future_tolerance;
        self.policy = policy;
        if self.policy.future_tolerance.is_nan() {
            self.policy.future_tolerance = tol;
        }
    }

    /// Running totals.
    pub fn stats(&self) -> &SubscriberStats {
        &self.stats
    }

    /// Forgets the last accepted sequence number (an operator restarting the policy with a
    /// sequence that starts over).
    pub fn reset_sequence(&mut self) {
        self.stream = None;
    }

    /// Takes every buffered chunk without blocking.
    pub fn poll(&mut self) -> Result<Received, IpcError> {
        let mut got = Received::default();
        self.take_events(&mut got)?;
        self.drain(&mut got)?;
        Ok(got)
    }

    /// Blocks on the event listener until at least one chunk arrived or `timeout` passed,
    /// then takes every buffered chunk. Returns an empty [`Received`] on timeout.
    pub fn wait(&mut self, timeout: Duration) -> Result<Received, IpcError> {
        let deadline = Instant::now() + timeout;
        let mut got = self.poll()?;
        while got.outcomes.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let mut n = 0;
            self.listener
                .timed_wait(|e| n += e.count, left)
                .map_err(iox("listener timed_wait", &self.name))?;
            got.notifications += n;
            self.stats.notified += n;
            self.drain(&mut got)?;
        }
        Ok(got)
    }

    /// Like [`Self::wait`], but until an absolute CLOCK_MONOTONIC `deadline` (s), with the
    /// precision of `ppoll` on the listener's file descriptor: iceoryx2's own timed wait
    /// overshoots by milliseconds, too much for a control loop's deadline.
    pub fn wait_until(&mut self, deadline: f64) -> Result<Received, IpcError> {
        let mut got = Received::default();
        self.wait_until_into(deadline, &mut got)?;
        Ok(got)
    }

    /// Like [`Self::wait_until`], adding to `got` (a chunk accepted earlier in `got` is
    /// superseded by a newer one, as within one drain): returns once at least one more
    /// chunk was taken, or at `deadline`.
    pub fn wait_until_into(&mut self, deadline: f64, got: &mut Received) -> Result<(), IpcError> {
        let before = got.outcomes.len();
        self.take_events(got)?;
        self.drain(got)?;
        while got.outcomes.len() == before {
            let left = deadline - monotonic_s();
            if left <= 0.0 {
                break;
            }
            // SAFETY: the descriptor is only polled for readability while the listener (its
            // owner) is alive; it is never closed or read from here.
            #[allow(unsafe_code)]
            let fd = unsafe { self.listener.file_descriptor().native_handle() };
            crate::rt::wait_readable(fd, left);
            self.take_events(got)?;
            self.drain(got)?;
        }
        Ok(())
    }

    /// Consumes the pending notifications (each counts how often it was raised: every
    /// publisher notifies once per chunk).
    fn take_events(&mut self, got: &mut Received) -> Result<(), IpcError> {
        let mut n = 0;
        self.listener
            .try_wait(|e| n += e.count)
            .map_err(iox("listener try_wait", &self.name))?;
        got.notifications += n;
        self.stats.notified += n;
        Ok(())
    }

    /// Counts a gap in the stream's sequence before validation (chunks lost on the way).
    fn count_gap(&mut self, payload: &ChunkPayload) {
        if let Some(st) = self.stream.as_mut()
            && payload.magic == CHUNK_MAGIC
            && payload.session == st.session
            && payload.seq > st.seen_seq
            && (self.max_seq_jump == 0 || payload.seq - st.seen_seq <= self.max_seq_jump)
        {
            self.stats.lost += payload.seq - st.seen_seq - 1;
            st.seen_seq = payload.seq;
        }
    }

    fn drain(&mut self, got: &mut Received) -> Result<(), IpcError> {
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            self.stats.received += 1;
            let payload: &ChunkPayload = &sample;
            self.count_gap(payload);
            let ctx = ValidationContext {
                now: (self.clock)(),
                last_seq: self.stream.map(|s| s.last_seq),
                session: self.stream.map_or(0, |s| s.session),
                last_stamp: self.stream.map_or(f64::NAN, |s| s.last_stamp),
                max_seq_jump: self.max_seq_jump,
                z_dim: self.policy.z_dim,
                stale_after: self.policy.stale_after,
                future_tolerance: self.policy.future_tolerance,
            };
            let (seq, stamp) = (payload.seq, payload.stamp);
            let status = match payload.validate(&ctx) {
                Ok(chunk) => {
                    let rebaseline = self
                        .stream
                        .is_none_or(|s| s.session != payload.session || chunk.seq <= s.last_seq);
                    let seen_seq = match self.stream {
                        Some(s) if !rebaseline => s.seen_seq.max(chunk.seq),
                        _ => chunk.seq,
                    };
                    self.stream = Some(Stream {
                        session: payload.session,
                        last_seq: chunk.seq,
                        last_stamp: chunk.stamp,
                        seen_seq,
                    });
                    self.stats.last_seq = Some(chunk.seq);
                    self.stats.session = payload.session;
                    if got.chunk.replace(chunk).is_some()
                        && let Some(prev) = got
                            .outcomes
                            .iter_mut()
                            .rev()
                            .find(|o| o.status == ChunkStatus::Accepted)
                    {
                        prev.status = ChunkStatus::Superseded;
                        self.stats.skipped += 1;
                        self.stats.accepted -= 1;
                    }
                    self.stats.accepted += 1;
                    ChunkStatus::Accepted
                }
                Err(r) => {
                    self.stats.rejected += 1;
                    if let Some(n) = self
                        .stats
                        .rejected_by_reason
                        .get_mut(r.number() as usize - 1)
                    {
                        *n += 1;
                    }
                    self.stats.last_rejection = Some(r.clone());
                    ChunkStatus::Rejected(r)
                }
            };
            got.outcomes.push(ChunkOutcome { seq, stamp, status });
        }
        Ok(())
    }
}

/// A chunk publisher (tests, replay and demo tools; the VLA uses `cofree.vla` in Python).
pub struct ChunkPublisher {
    publisher: Publisher<Svc, ChunkPayload, ()>,
    notifier: Notifier<Svc>,
    _chunks: ps_factory::PortFactory<Svc, ChunkPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl ChunkPublisher {
    /// Opens (or creates) the chunk and event services. `cfg.node_name` names the node.
    pub fn new(cfg: &IpcConfig) -> Result<ChunkPublisher, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let chunks = pubsub::<ChunkPayload>(
            &node,
            cfg,
            &cfg.chunk_service,
            cfg.chunk_history,
            cfg.subscriber_buffer,
        )?;
        let publisher = chunks
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &cfg.chunk_service))?;
        let events = event(&node, cfg, &cfg.chunk_event)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(iox("create notifier", &cfg.chunk_event))?;
        Ok(ChunkPublisher {
            publisher,
            notifier,
            _chunks: chunks,
            _events: events,
            _node: node,
            name: cfg.chunk_service.clone(),
        })
    }

    /// Sends a copy of `payload` and notifies the event; returns the subscribers reached.
    pub fn publish(&self, payload: &ChunkPayload) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox("loan", &self.name))?;
        let n = sample
            .write_payload(*payload)
            .send()
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// The daemon's status output: a publisher on `status_service` and a notifier on
/// `status_event`.
pub struct StatusPublisher {
    publisher: Publisher<Svc, StatusPayload, ()>,
    notifier: Notifier<Svc>,
    _status: ps_factory::PortFactory<Svc, StatusPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl StatusPublisher {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusPublisher, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let status = pubsub::<StatusPayload>(
            &node,
            cfg,
            &cfg.status_service,
            cfg.status_history,
            cfg.status_buffer,
        )?;
        let publisher = status
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &cfg.status_service))?;
        let events = event(&node, cfg, &cfg.status_event)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(iox("create notifier", &cfg.status_event))?;
        Ok(StatusPublisher {
            publisher,
            notifier,
            _status: status,
            _events: events,
            _node: node,
            name: cfg.status_service.clone(),
        })
    }

    /// Publishes one status and notifies; returns the subscribers reached.
    pub fn publish(&self, status: &StatusPayload) -> Result<usize, IpcError> {
        let n = self
            .publisher
            .send_copy(*status)
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// A status subscriber (tests and tools; the VLA uses `cofree.vla.StatusSubscriber`).
pub struct StatusSubscriber {
    subscriber: Subscriber<Svc, StatusPayload, ()>,
    listener: Listener<Svc>,
    _status: ps_factory::PortFactory<Svc, StatusPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl StatusSubscriber {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusSubscriber, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let status = pubsub::<StatusPayload>(
            &node,
            cfg,
            &cfg.status_service,
            cfg.status_history,
            cfg.status_buffer,
        )?;
        let subscriber = status
            .subscriber_builder()
            .buffer_size(cfg.status_buffer)
            .create()
            .map_err(iox("create subscriber", &cfg.status_service))?;
        let events = event(&node, cfg, &cfg.status_event)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(iox("create listener", &cfg.status_event))?;
        Ok(StatusSubscriber {
            subscriber,
            listener,
            _status: status,
            _events: events,
            _node: node,
            name: cfg.status_service.clone(),
        })
    }

    /// The newest buffered status, without blocking.
    pub fn receive(&self) -> Result<Option<StatusPayload>, IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(iox("listener try_wait", &self.name))?;
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            newest = Some(*sample);
        }
        Ok(newest)
    }

    /// Blocks until a status arrives or `timeout` passes; returns the newest.
    pub fn wait(&self, timeout: Duration) -> Result<Option<StatusPayload>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.receive()? {
                return Ok(Some(s));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.listener
                .timed_wait(|_| {}, left)
                .map_err(iox("listener timed_wait", &self.name))?;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::mem::{align_of, offset_of, size_of};
    use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

    use super::*;

    #[test]
    fn chunk_payload_layout() {
        assert_eq!(size_of::<ChunkPayload>(), 23608);
        assert_eq!(align_of::<ChunkPayload>(), 8);
        let fields = [
            (offset_of!(ChunkPayload, magic), 0),
            (offset_of!(ChunkPayload, version), 4),
            (offset_of!(ChunkPayload, seq), 8),
            (offset_of!(ChunkPayload, stamp), 16),
            (offset_of!(ChunkPayload, task_id), 24),
            (offset_of!(ChunkPayload, mode), 28),
            (offset_of!(ChunkPayload, horizon), 32),
            (offset_of!(ChunkPayload, beams), 36),
            (offset_of!(ChunkPayload, dt), 40),
            (offset_of!(ChunkPayload, width), 44),
            (offset_of!(ChunkPayload, actions), 48),
            (offset_of!(ChunkPayload, z_dim), 7216),
            (offset_of!(ChunkPayload, session), 7220),
            (offset_of!(ChunkPayload, z), 7224),
        ];
        for (i, (got, want)) in fields.iter().enumerate() {
            assert_eq!(got, want, "ChunkPayload field #{i}");
        }
        assert_eq!(
            size_of::<[[[f32; ACTION_WIDTH]; MAX_HORIZON]; MAX_BEAMS]>(),
            7168
        );
        assert_eq!(size_of::<[f32; MAX_Z_DIM]>(), 16384);
        assert_eq!(CHUNK_MAGIC, 0x4843_4643);
        // the derive's type name is what Python's `type_name()` returns
        // SAFETY: `type_name` only returns a static string.
        #[allow(unsafe_code)]
        let name = unsafe { <ChunkPayload as ZeroCopySend>::type_name() };
        assert_eq!(name, "CofreeActionChunk");
    }

    #[test]
    fn status_payload_layout() {
        assert_eq!(size_of::<StatusPayload>(), 392);
        assert_eq!(align_of::<StatusPayload>(), 8);
        let fields = [
            (offset_of!(StatusPayload, magic), 0),
            (offset_of!(StatusPayload, version), 4),
            (offset_of!(StatusPayload, cycle), 8),
            (offset_of!(StatusPayload, stamp), 16),
            (offset_of!(StatusPayload, state), 24),
            (offset_of!(StatusPayload, reason), 28),
            (offset_of!(StatusPayload, risk), 32),
            (offset_of!(StatusPayload, clearance_m), 36),
            (offset_of!(StatusPayload, alpha), 40),
            (offset_of!(StatusPayload, flags), 44),
            (offset_of!(StatusPayload, last_seq), 48),
            (offset_of!(StatusPayload, chunks_rejected), 56),
            (offset_of!(StatusPayload, overruns), 64),
            (offset_of!(StatusPayload, chunks_skipped), 72),
            (offset_of!(StatusPayload, last_rejection), 80),
            (offset_of!(StatusPayload, session), 84),
            (offset_of!(StatusPayload, q), 88),
            (offset_of!(StatusPayload, feedback_stamp), 200),
            (offset_of!(StatusPayload, feedback_age_s), 216),
            (offset_of!(StatusPayload, chunks_received), 232),
            (offset_of!(StatusPayload, chunks_accepted), 240),
            (offset_of!(StatusPayload, chunks_lost), 248),
            (offset_of!(StatusPayload, rejected_by_reason), 256),
            (offset_of!(StatusPayload, chunks_dropped), 384),
        ];
        for (i, (got, want)) in fields.iter().enumerate() {
            assert_eq!(got, want, "StatusPayload field #{i}");
        }
        assert_eq!(STATUS_MAGIC, 0x5453_4643);
        // SAFETY: `type_name` only returns a static string.
        #[allow(unsafe_code)]
        let name = unsafe { <StatusPayload as ZeroCopySend>::type_name() };
        assert_eq!(name, "CofreeStatus");
    }

    #[test]
    fn codes_round_trip() {
        for (i, r) in REASONS.iter().enumerate() {
            assert_eq!(reason_code(*r) as usize, i);
            assert_eq!(reason_from_code(i as u32), Some(*r));
        }
        assert_eq!(reason_from_code(27), None);
        for s in [
            GateState::Normal,
            GateState::Scaled,
            GateState::Recovering,
            GateState::Hold,
            GateState::Fault,
        ] {
            assert_eq!(gate_state_from_code(gate_state_code(s)), Some(s));
        }
        // the status codes follow the serde names in declaration order
        let names: Vec<String> = REASONS
            .iter()
            .map(|r| serde_json::to_string(r).unwrap_or_default())
            .collect();
        assert_eq!(names[0], "\"low_risk\"");
        assert_eq!(names[19], "\"invalid_input\"");
        let firmware: Vec<&str> = names[20..].iter().map(|n| n.trim_matches('"')).collect();
        assert_eq!(
            firmware,
            [
                "arm_emergency_stop",
                "arm_collision",
                "joint_comm_fault",
                "driver_fault",
                "joint_limit_fault",
                "arm_fault",
                "arm_not_commandable"
            ]
        );
        // the table of the MCAP schemas is the same, name for name
        assert_eq!(names.len(), crate::logging::schemas::REASONS.len());
        for (n, s) in names.iter().zip(crate::logging::schemas::REASONS) {
            assert_eq!(n.trim_matches('"'), s);
        }
        // every firmware fault is a fault: the status carries FLAG_FAULT with it
        assert!(
            REASONS[20..]
                .iter()
                .all(|r| r.is_fault() && r.is_firmware_fault())
        );
    }

    fn chunk(seq: u64, stamp: f64, beams: usize, horizon: usize, z_dim: usize) -> Chunk {
        Chunk {
            seq,
            stamp,
            task_id: 3,
            mode: ChunkMode::Joint,
            dt: 1.0 / 30.0,
            horizon,
            beams,
            actions: (0..beams * horizon * ACTION_WIDTH)
                .map(|i| i as f64 * 0.25 - 3.0)
                .collect(),
            z: (0..z_dim).map(|i| i as f32 * 0.5).collect(),
        }
    }

    fn ctx(now: f64) -> ValidationContext {
        ValidationContext {
            now,
            last_seq: None,
            z_dim: Some(8),
            stale_after: 0.5,
            future_tolerance: 0.05,
            ..ValidationContext::default()
        }
    }

    #[test]
    fn validate_round_trip() {
        let c = chunk(7, 10.0, 3, 16, 8);
        let p = ChunkPayload::from_chunk(&c).unwrap();
        let back = p.validate(&ctx(10.1)).unwrap();
        // f64 -> f32 -> f64: exact for these values; dt rounds
        assert_eq!(back.actions, c.actions);
        assert_eq!(back.z, c.z);
        assert_eq!(
            (
                back.seq,
                back.stamp,
                back.task_id,
                back.mode,
                back.horizon,
                back.beams
            ),
            (7, 10.0, 3, ChunkMode::Joint, 16, 3)
        );
        assert!((back.dt - c.dt).abs() < 1e-8);
        // any z_dim when the model does not say
        let any = ValidationContext {
            z_dim: None,
            ..ctx(10.1)
        };
        assert!(p.validate(&any).is_ok());
        // beam b, step s lands at [b][s]
        assert_eq!(
            p.actions[2][15][13],
            c.actions[(2 * 16 + 15) * 14 + 13] as f32
        );
        // unused rows are not read: garbage there is fine
        let mut q = p.clone();
        q.actions[3][0][0] = f32::NAN;
        q.actions[0][20][0] = f32::NAN;
        q.z[100] = f32::NAN;
        assert!(q.validate(&ctx(10.1)).is_ok());
        assert!(format!("{q:?}").contains("seq: 7"));
    }

    #[test]
    fn every_rejection_code() {
        let base = ChunkPayload::from_chunk(&chunk(7, 10.0, 2, 8, 8)).unwrap();
        let now = 10.1;
        let case = |f: &dyn Fn(&mut ChunkPayload), c: ValidationContext| {
            let mut p = base.clone();
            f(&mut p);
            p.validate(&c).unwrap_err()
        };
        let mut seen = Vec::new();
        let mut check = |r: Rejection, code: &str, needle: &str| {
            assert_eq!(r.code(), code, "{r}");
            assert!(r.to_string().contains(needle), "`{r}` lacks `{needle}`");
            assert_eq!(Rejection::CODES[r.number() as usize - 1], code);
            seen.push(r.number());
        };
        check(
            case(&|p| p.magic = 1, ctx(now)),
            "bad_magic",
            "magic 0x00000001",
        );
        check(
            case(&|p| p.version = 9, ctx(now)),
            "unsupported_version",
            "version 9",
        );
        check(case(&|p| p.mode = 2, ctx(now)), "bad_mode", "mode 2");
        check(case(&|p| p.width = 13, ctx(now)), "bad_width", "width 13");
        check(
            case(&|p| p.horizon = 0, ctx(now)),
            "bad_horizon",
            "horizon 0",
        );
        check(
            case(&|p| p.horizon = 33, ctx(now)),
            "bad_horizon",
            "horizon 33",
        );
        check(case(&|p| p.beams = 0, ctx(now)), "bad_beams", "beams 0");
        check(case(&|p| p.beams = 5, ctx(now)), "bad_beams", "beams 5");
        check(case(&|p| p.dt = f32::NAN, ctx(now)), "bad_dt", "dt NaN");
        check(case(&|p| p.dt = 0.0, ctx(now)), "bad_dt", "dt 0");
        check(case(&|p| p.dt = 2.0, ctx(now)), "bad_dt", "dt 2");
        check(
            case(&|p| p.z_dim = 9, ctx(now)),
            "bad_z_dim",
            "z_dim 9 is not the model's 8",
        );
        check(
            case(
                &|p| p.z_dim = 5000,
                ValidationContext {
                    z_dim: None,
                    ..ctx(now)
                },
            ),
            "bad_z_dim",
            "z_dim 5000 above 4096",
        );
        check(
            case(
                &|_| {},
                ValidationContext {
                    last_seq: Some(7),
                    ..ctx(now)
                },
            ),
            "replayed_seq",
            "seq 7 not after the last accepted 7",
        );
        check(
            case(
                &|_| {},
                ValidationContext {
                    last_seq: Some(9),
                    ..ctx(now)
                },
            ),
            "replayed_seq",
            "seq 7",
        );
        check(
            case(&|p| p.stamp = f64::INFINITY, ctx(now)),
            "non_finite",
            "stamp[0] is inf",
        );
        check(
            case(&|p| p.stamp = 10.2, ctx(10.0)),
            "from_future",
            "in the future",
        );
        check(case(&|_| {}, ctx(10.6)), "stale", "0.600 s old");
        check(
            case(&|p| p.actions[1][2][3] = f32::NAN, ctx(now)),
            "non_finite",
            &format!("actions[{}] is NaN", (8 + 2) * 14 + 3),
        );
        check(
            case(&|p| p.actions[0][0][0] = f32::NEG_INFINITY, ctx(now)),
            "non_finite",
            "actions[0] is -inf",
        );
        check(
            case(&|p| p.z[7] = f32::NAN, ctx(now)),
            "non_finite",
            "z[7] is NaN",
        );
        let stream = ValidationContext {
            last_seq: Some(5),
            session: 7,
            last_stamp: 10.0,
            ..ctx(now)
        };
        check(
            case(&|_| {}, stream),
            "foreign_session",
            "session 0x00000000 while session 0x00000007",
        );
        check(
            case(&|p| (p.session, p.seq) = (7, 5 + (1 << 40)), stream),
            "seq_jump",
            "is more than 65536 after the last accepted 5",
        );
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(
            seen,
            (1..=14).collect::<Vec<u32>>(),
            "every rejection code covered"
        );
        assert_eq!(Rejection::CODES.len(), 14);
        assert!(Rejection::CODES.len() <= REJECTION_SLOTS);
        // within the tolerances: accepted
        assert!(base.validate(&ctx(10.5)).is_ok());
        assert!(base.validate(&ctx(9.96)).is_ok());
        assert!(
            base.validate(&ValidationContext {
                last_seq: Some(6),
                ..ctx(now)
            })
            .is_ok()
        );
    }

    #[test]
    fn from_chunk_rejects_what_does_not_fit() {
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 5, 8, 8))
                .unwrap_err()
                .code(),
            "bad_beams"
        );
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 1, 33, 8))
                .unwrap_err()
                .code(),
            "bad_horizon"
        );
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 1, 8, 5000))
                .unwrap_err()
                .code(),
            "bad_z_dim"
        );
        let mut c = chunk(1, 0.0, 1, 8, 8);
        c.actions.pop();
        assert_eq!(
            ChunkPayload::from_chunk(&c).unwrap_err().code(),
            "bad_width"
        );
    }

    #[test]
    fn config_defaults_and_checks() {
        let cfg: IpcConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(cfg, IpcConfig::default());
        assert_eq!(cfg.chunk_service, "cofree/chunks");
        cfg.validate().unwrap();
        let bad = IpcConfig {
            subscriber_buffer: 0,
            ..IpcConfig::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("subscriber_buffer")
        );
        let bad = IpcConfig {
            chunk_history: 99,
            ..IpcConfig::default()
        };
        assert!(bad.validate().is_err());
        // the future tolerance is bounded: a far-future stamp cannot drive the arms
        for tol in [0.51, 100.0, f64::INFINITY, -0.1] {
            let bad = IpcConfig {
                future_tolerance_s: tol,
                ..IpcConfig::default()
            };
            assert!(
                bad.validate()
                    .unwrap_err()
                    .to_string()
                    .contains("future_tolerance_s"),
                "{tol}"
            );
        }
        let ok = IpcConfig {
            future_tolerance_s: MAX_FUTURE_TOLERANCE_S,
            ..IpcConfig::default()
        };
        ok.validate().unwrap();
        assert!(serde_json::from_str::<IpcConfig>(r#"{"nope": 1}"#).is_err());
    }

    fn status_decision() -> Decision {
        Decision {
            cycle: 5,
            t: 1.0,
            chunk_seq: Some(42),
            chunk_step: 1,
            task_id: 0,
            state: GateState::Fault,
            reason: Reason::FeedbackLost,
            from: None,
            alpha: 0.0,
            chosen: None,
            risk: 1.0,
            clearance_m: 0.1,
            candidates: Vec::new(),
            recovery: None,
            limited: false,
            rejected_chunk: None,
        }
    }

    #[test]
    fn status_from_decision() {
        let d = Decision {
            cycle: 5,
            t: 1.0,
            chunk_seq: Some(42),
            chunk_step: 1,
            task_id: 0,
            state: GateState::Fault,
            reason: Reason::FeedbackLost,
            from: None,
            alpha: 0.0,
            chosen: None,
            risk: 1.0,
            clearance_m: 0.1,
            candidates: Vec::new(),
            recovery: None,
            limited: false,
            rejected_chunk: None,
        };
        let counters = StatusCounters {
            chunks_rejected: 3,
            chunks_skipped: 1,
            overruns: 2,
            last_rejection: 10,
            ..StatusCounters::default()
        };
        let s = StatusPayload::from_decision(&d, 1.5, &counters, FLAG_SHADOW);
        assert_eq!(s.flags, FLAG_SHADOW | FLAG_HOLD | FLAG_FAULT);
        assert_eq!(
            (s.cycle, s.last_seq(), s.gate_state(), s.gate_reason()),
            (
                5,
                Some(42),
                Some(GateState::Fault),
                Some(Reason::FeedbackLost)
            )
        );
        assert_eq!(
            (
                s.chunks_rejected,
                s.chunks_skipped,
                s.overruns,
                s.last_rejection
            ),
            (3, 1, 2, 10)
        );
        assert_eq!(StatusPayload::default().last_seq(), None);
        assert_eq!(s.version, STATUS_VERSION);
        // no feedback filled in yet: NaN joints, infinite ages
        assert!(s.q.iter().chain(&s.feedback_stamp).all(|v| v.is_nan()));
        assert!(s.feedback_age_s.iter().all(|a| *a == f64::INFINITY));
    }

    #[test]
    fn status_carries_the_measured_state() {
        let q: Vec<f64> = (0..STATUS_DOF).map(|i| i as f64 * 0.1).collect();
        let mut s = StatusPayload {
            stamp: 10.0,
            flags: 0,
            ..StatusPayload::default()
        };
        s.set_feedback(&q, [0.004, 0.002], [false, false]);
        assert_eq!(s.q.to_vec(), q);
        assert_eq!(s.feedback_age_s, [0.004, 0.002]);
        assert_eq!(s.feedback_stamp, [10.0 - 0.004, 10.0 - 0.002]);
        assert_eq!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // lost right arm: last values kept, flagged
        s.set_feedback(&q, [0.004, 0.3], [false, true]);
        assert_eq!(s.q.to_vec(), q);
        assert_eq!(s.feedback_age_s[1], 0.3);
        assert_ne!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // left arm without any feedback: its joints and gripper are NaN
        let mut s = StatusPayload {
            stamp: 10.0,
            flags: 0,
            ..StatusPayload::default()
        };
        s.set_feedback(&q, [f64::INFINITY, 0.001], [true, false]);
        let nan: Vec<usize> = (0..STATUS_DOF).filter(|&i| s.q[i].is_nan()).collect();
        assert_eq!(nan, vec![0, 1, 2, 3, 4, 5, 12]);
        assert!(s.feedback_stamp[0].is_nan() && s.feedback_age_s[0] == f64::INFINITY);
        assert_eq!(s.feedback_stamp[1], 10.0 - 0.001);
        assert_ne!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // a joint vector of another length is not copied
        s.set_feedback(&q[..12], [0.001, 0.001], [false, false]);
        assert!(s.q.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_s();
        let b = monotonic_s();
        assert!(a.is_finite() && a > 0.0 && b >= a);
    }

    #[test]
    fn ports_are_send() {
        fn send<T: Send>() {}
        send::<ChunkSubscriber>();
        send::<ChunkPublisher>();
        send::<StatusPublisher>();
        send::<StatusSubscriber>();
    }

    /// Unique service names per test (tests run in parallel, also across processes).
    fn unique_cfg(tag: &str) -> IpcConfig {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        IpcConfig {
            node_name: format!("cofree-test-{tag}"),
            ..IpcConfig::with_prefix(&format!("cofree-test/{}/{tag}/{n}", std::process::id()))
        }
    }

    #[test]
    fn rust_round_trip_through_iceoryx2() {
        let cfg = unique_cfg("rt");
        let mut sub = ChunkSubscriber::new(
            &cfg,
            ChunkPolicy {
                z_dim: Some(8),
                stale_after: 1.0,
                ..ChunkPolicy::default()
            },
        )
        .unwrap();
        let publ = ChunkPublisher::new(&cfg).unwrap();
        // nothing yet: times out empty
        let t0 = Instant::now();
        let got = sub.wait(Duration::from_millis(30)).unwrap();
        assert!(got.outcomes.is_empty() && got.chunk.is_none());
        assert!(t0.elapsed() >= Duration::from_millis(25));

        let now = monotonic_s();
        let c = chunk(100, now, 4, 32, 8);
        let p = ChunkPayload::from_chunk(&c).unwrap();
        assert_eq!(publ.publish(&p).unwrap(), 1);
        let got = sub.wait(Duration::from_secs(2)).unwrap();
        assert!(got.notifications >= 1);
        let back = got.chunk.unwrap();
        assert_eq!(back.seq, 100);
        assert_eq!(back.actions, c.actions);
        assert_eq!(back.z, c.z);

        // a replay, a malformed one, two valid ones: the newest wins, one skipped
        publ.publish(&p).unwrap();
        let mut bad = p.clone();
        bad.seq = 101;
        bad.width = 12;
        publ.publish(&bad).unwrap();
        let mut a = p.clone();
        a.seq = 102;
        publ.publish(&a).unwrap();
        let mut b = p.clone();
        b.seq = 103;
        b.task_id = 9;
        // the buffer holds 4: all four arrive in one drain
        publ.publish(&b).unwrap();
        let got = sub.poll().unwrap();
        let codes: Vec<String> = got
            .outcomes
            .iter()
            .map(|o| match &o.status {
                ChunkStatus::Rejected(r) => format!("{}:{}", o.seq, r.code()),
                s => format!("{}:{s:?}", o.seq),
            })
            .collect();
        assert_eq!(
            codes,
            [
                "100:replayed_seq",
                "101:bad_width",
                "102:Superseded",
                "103:Accepted"
            ]
        );
        assert_eq!(
            got.chunk.as_ref().map(|c| (c.seq, c.task_id)),
            Some((103, 9))
        );
        assert_eq!(got.last_rejection().map(Rejection::code), Some("bad_width"));
        let st = sub.stats();
        assert_eq!(
            (
                st.received,
                st.accepted,
                st.skipped,
                st.rejected,
                st.last_seq
            ),
            (5, 2, 1, 2, Some(103))
        );
        assert_eq!(st.counters().last_rejection, 4);

        // overflow: more than the buffer between drains drops the oldest, and the gap in
        // the stream's sequence counts them
        let n = cfg.subscriber_buffer as u64 + 3;
        for s in 0..n {
            let mut x = p.clone();
            x.seq = 104 + s;
            publ.publish(&x).unwrap();
        }
        let got = sub.poll().unwrap();
        assert_eq!(got.outcomes.len(), cfg.subscriber_buffer);
        assert_eq!(got.chunk.map(|c| c.seq), Some(104 + n - 1));
        let st = sub.stats();
        assert_eq!(st.lost, 3);
        assert_eq!(
            st.dropped(),
            3,
            "notified {} received {}",
            st.notified,
            st.received
        );
        assert_eq!(st.counters().chunks_dropped, 3);
        assert_eq!(st.received, st.accepted + st.skipped + st.rejected);
        assert_eq!(st.rejected_by_reason[..4], [0, 0, 0, 1]);
        assert_eq!(st.rejected_by_reason[9], 1);
    }

    /// A settable clock per test (the subscriber takes a `fn`).
    macro_rules! test_clock {
        ($name:ident) => {
            static $name: AtomicU64 = AtomicU64::new(0);
        };
    }

    /// The sequence rules through the real subscriber: a huge and a bit-flipped seq are
    /// rejected without being adopted; a restart from 0, a second publisher and a stream
    /// locked by a bad seq all resume within stale_after; a future stamp goes stale on time.
    #[test]
    fn sequence_rules() {
        test_clock!(NOW);
        fn now() -> f64 {
            f64::from_bits(NOW.load(Ordering::Relaxed))
        }
        let set = |t: f64| NOW.store(t.to_bits(), Ordering::Relaxed);
        let stale_after = 0.5;
        let cfg = unique_cfg("seq");
        let mut sub = ChunkSubscriber::new(
            &cfg,
            ChunkPolicy {
                z_dim: Some(8),
                stale_after,
                ..ChunkPolicy::default()
            },
        )
        .unwrap()
        .with_clock(now);
        let publ = ChunkPublisher::new(&cfg).unwrap();
        let base = ChunkPayload::from_chunk(&chunk(0, 0.0, 1, 8, 8)).unwrap();
        // send one chunk at time t (stamped t + ahead) and report its fate
        let send =
            |sub: &mut ChunkSubscriber, t: f64, session: u32, seq: u64, ahead: f64| -> String {
                set(t);
                let mut p = base.clone();
                (p.session, p.seq, p.stamp) = (session, seq, t + ahead);
                publ.publish(&p).unwrap();
                let got = sub.poll().unwrap();
                match &got.outcomes[..] {
                    [o] => match &o.status {
                        ChunkStatus::Rejected(r) => r.code().to_string(),
                        _ => "ok".to_string(),
                    },
                    other => format!("{} outcomes", other.len()),
                }
            };
        let a = 0xA1;
        let mut t = 100.0;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "ok");
        // a huge seq and a bit-flipped one: rejected, not adopted; the next good one is fine
        t += 0.1;
        assert_eq!(send(&mut sub, t, a, u64::MAX, 0.0), "seq_jump");
        assert_eq!(send(&mut sub, t, a, 2 ^ (1 << 41), 0.0), "seq_jump");
        assert_eq!(send(&mut sub, t, a, 2, 0.0), "ok");
        // a second publisher while the first is active: refused ...
        let b = 0xB2;
        t += 0.1;
        assert_eq!(send(&mut sub, t, b, 1, 0.0), "foreign_session");
        assert_eq!(send(&mut sub, t, a, 3, 0.0), "ok");
        // ... and takes over once the first has been quiet for stale_after
        let quiet = t;
        let mut took = None;
        while took.is_none() {
            t += 0.05;
            if send(&mut sub, t, b, (t * 100.0) as u64, 0.0) == "ok" {
                took = Some(t - quiet);
            }
        }
        let took = took.unwrap();
        assert!(took <= stale_after + 0.051, "takeover after {took} s");
        // a restart of that publisher from seq 0 (same session): within stale_after
        let last_ok = t;
        let mut resumed = None;
        while resumed.is_none() {
            t += 0.05;
            if send(&mut sub, t, b, 0, 0.0) == "ok" {
                resumed = Some(t - last_ok);
            }
        }
        assert!(resumed.unwrap() <= stale_after + 0.051);
        // the stream after a re-baseline follows the new numbers
        t += 0.05;
        assert_eq!(send(&mut sub, t, b, 1, 0.0), "ok");
        assert_eq!(sub.stats().last_seq, Some(1));
        assert_eq!(sub.stats().session, b);
        // a chunk stamped ahead (within the tolerance) is taken as of now: a replayed or
        // foreign chunk is refused until stale_after after it arrived, not after its stamp
        t += 0.05;
        assert_eq!(send(&mut sub, t, b, 2, 0.04), "ok");
        let arrived = t;
        t += stale_after - 0.01;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "foreign_session");
        t = arrived + stale_after + 0.01;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "ok");
        let st = sub.stats();
        assert_eq!(st.received, st.accepted + st.skipped + st.rejected);
        assert!(st.rejected_by_reason[12] >= 2 && st.rejected_by_reason[13] == 2);
        // the counters reach the status
        let s = StatusPayload::from_decision(
            &Decision {
                chunk_seq: None,
                ..status_decision()
            },
            t,
            &st.counters(),
            0,
        );
        assert_eq!(
            (s.last_seq(), s.session, s.chunks_received),
            (Some(1), a, st.received)
        );
        assert_eq!(s.rejected_by_reason[13], 2);
    }

    /// A chunk stamped ahead of the clock is handed on with the clock's time, so the step
    /// times it (and its staleness) from its arrival.
    #[test]
    fn future_stamp_is_taken_as_now() {
        let p = ChunkPayload::from_chunk(&chunk(1, 10.04, 1, 8, 8)).unwrap();
        assert_eq!(p.validate(&ctx(10.0)).unwrap().stamp, 10.0);
        assert_eq!(p.validate(&ctx(10.1)).unwrap().stamp, 10.04);
        assert_eq!(p.validate(&ctx(9.9)).unwrap_err().code(), "from_future");
    }

    #[test]
    fn status_round_trip_through_iceoryx2() {
        let cfg = unique_cfg("status");
        let publ = StatusPublisher::new(&cfg).unwrap();
        let sub = StatusSubscriber::new(&cfg).unwrap();
        assert_eq!(sub.receive().unwrap(), None);
        let handle = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            for cycle in 1..=3 {
                let s = StatusPayload {
                    cycle,
                    last_seq: 40 + cycle,
                    chunks_rejected: 2,
                    ..StatusPayload::default()
                };
                publ.publish(&s).unwrap();
            }
            publ
        });
        let first = sub.wait(Duration::from_secs(2)).unwrap().unwrap();
        let publ = handle.join().unwrap();
        let newest = sub.receive().unwrap().map_or(first, |s| s);
        assert!(newest.cycle >= 1);
        let mut s = StatusPayload {
            cycle: 9,
            last_seq: NO_SEQ,
            stamp: 3.0,
            ..StatusPayload::default()
        };
        let q: Vec<f64> = (0..STATUS_DOF).map(|i| 0.01 * i as f64 - 0.05).collect();
        s.set_feedback(&q, [0.001, 0.002], [false, false]);
        publ.publish(&s).unwrap();
        let got = sub.wait(Duration::from_secs(2)).unwrap().unwrap();
        assert_eq!(got.cycle, 9);
        assert_eq!(got.q.to_vec(), q);
        assert_eq!(got.feedback_age_s, [0.001, 0.002]);
        assert_eq!(got.version, STATUS_VERSION);
        assert_eq!(got.last_seq(), None);
        assert_eq!(got.magic, STATUS_MAGIC);
        assert!(sub.wait(Duration::from_millis(10)).unwrap().is_none());
    }
}
