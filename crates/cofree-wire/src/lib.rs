//! The wire format between a VLA process and `cofreed`: the `#[repr(C)]` chunk and status
//! payloads that travel over iceoryx2 shared memory, their validation, and the code tables
//! (gate states, decision reasons, chunk rejections) that the status, the MCAP log and the
//! Python package (`cofree.vla`, built from [`layout`] through the native module) share.
//! Every table is written here once.
//!
//! iceoryx2 matches a publish-subscribe service on the payload's type name, size and
//! alignment: the Rust types carry `#[type_name(..)]`, the Python structures (`cofree.vla`)
//! a `type_name()` classmethod returning the same string. Both payloads are `#[repr(C)]`
//! without implicit padding; little-endian (the only byte order both ends run on).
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
//! # `StatusPayload` layout (`CofreeStatus`, 440 bytes, alignment 8)
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 4 | `magic` | u32 | [`STATUS_MAGIC`] (`b"CFST"` little-endian, `0x54534643`) |
//! | 4 | 4 | `version` | u32 | [`STATUS_VERSION`] (4) |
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
//! | 392 | 16 | `step_time_ms` | f32 `[4]` | step compute time since start (ms): p50, p99, p99.9, max ([`LATENCY_STATS`]); NaN before the first |
//! | 408 | 16 | `publish_to_can_ms` | f32 `[4]` | chunk publish stamp to the last CAN frame of its first command (ms), same statistics |
//! | 424 | 16 | `period_error_ms` | f32 `[4]` | start lateness of timer-driven cycles (ms), same statistics |
//!
//! Every chunk taken is counted once: `chunks_received = chunks_accepted + chunks_skipped +
//! chunks_rejected`.
//!
//! The latency percentiles cover the run so far (HdrHistogram, 3 significant digits) and are
//! refreshed about once a second, off the control thread.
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
//! # `ObjectsPayload` layout (`CofreeHeldObjects`, 112 bytes, alignment 8)
//!
//! What each gripper holds, declared by the VLA (or its perception) on the objects service
//! ([`objects`](ObjectsPayload::validate) for the checks); the newest valid declaration
//! stays in force until the next.
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 4 | `magic` | u32 | [`OBJECTS_MAGIC`] (`b"CFOB"` little-endian, `0x424F4643`) |
//! | 4 | 4 | `version` | u32 | [`OBJECTS_VERSION`] (1) |
//! | 8 | 8 | `seq` | u64 | sequence number, increasing within a session |
//! | 16 | 8 | `stamp` | f64 | s, `CLOCK_MONOTONIC`: the time the declaration describes |
//! | 24 | 4 | `session` | u32 | publisher session id |
//! | 28 | 4 | `flags` | u32 | bit 0 [`OBJECTS_FLAG_JOINED`] |
//! | 32 | 8 | `kind` | u32 `[2]` | per arm (left, right): [`OBJECT_NONE`], [`OBJECT_BOX`], [`OBJECT_SPHERE`], [`OBJECT_CYLINDER`], [`OBJECT_CAPSULE`] |
//! | 40 | 24 | `size` | f32 `[2][3]` | box: full extents; sphere: radius; cylinder, capsule: radius, length (m) |
//! | 64 | 48 | `pose` | f32 `[2][6]` | the object in the tool frame: `x y z` (m), rotation vector (rad) |
//!
//! Gate state codes: 0 normal, 1 scaled, 2 recovering, 3 hold, 4 fault. Reason codes, in
//! the order of [`Reason`](cofree_core::gate::Reason): 0 low_risk, 1 risk_scaled, 2 risk_above_block, 3 geometry_floor,
//! 4 infeasible, 5 recovering, 6 resumed, 7 risk_saturated, 8 recovery_failed, 9 no_chunk,
//! 10 stale_chunk, 11 chunk_exhausted, 12 chunk_rejected, 13 feedback_lost, 14
//! estimator_error, 15 shadow_mode, 16 operator_hold, 17 awaiting_resume, 18 ungated, 19
//! invalid_input, 20 arm_emergency_stop, 21 arm_collision, 22 joint_comm_fault, 23
//! driver_fault, 24 joint_limit_fault, 25 arm_fault, 26 arm_not_commandable (the firmware
//! faults, 20-26, come with [`FLAG_FAULT`]). Rejection numbers: see [`Rejection::number`].

pub mod cheader;
mod chunk;
mod codes;
pub mod layout;
mod objects;
mod payload;
mod rejection;
mod status;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use chunk::{ValidationContext, mode_code};
pub use codes::{
    GATE_STATES, REASONS, gate_state_code, gate_state_from_code, gate_state_name, reason_code,
    reason_from_code, reason_name, serde_name,
};
pub use objects::{Declaration, ObjectsRejection};
pub use payload::{ChunkPayload, ObjectsPayload, StatusPayload};
pub use rejection::Rejection;
pub use status::StatusCounters;

/// `ChunkPayload::magic`: `b"CFCH"` read as a little-endian u32.
pub const CHUNK_MAGIC: u32 = u32::from_le_bytes(*b"CFCH");
/// `StatusPayload::magic`: `b"CFST"` read as a little-endian u32.
pub const STATUS_MAGIC: u32 = u32::from_le_bytes(*b"CFST");
/// `magic` of a held-object declaration: `b"CFOB"` little-endian.
pub const OBJECTS_MAGIC: u32 = u32::from_le_bytes(*b"CFOB");
/// Version of the held-object declaration (`ObjectsPayload::version`).
pub const OBJECTS_VERSION: u32 = 1;
/// `ObjectsPayload::kind`: the gripper holds nothing.
pub const OBJECT_NONE: u32 = 0;
/// `ObjectsPayload::kind`: a box, `size` = full extents (x, y, z).
pub const OBJECT_BOX: u32 = 1;
/// `ObjectsPayload::kind`: a sphere, `size[0]` = radius.
pub const OBJECT_SPHERE: u32 = 2;
/// `ObjectsPayload::kind`: a cylinder along its z axis, `size` = (radius, length).
pub const OBJECT_CYLINDER: u32 = 3;
/// `ObjectsPayload::kind`: a capsule along its z axis, `size` = (radius, length of its
/// segment).
pub const OBJECT_CAPSULE: u32 = 4;
/// `ObjectsPayload::flags`: the two held objects are the two grasps of one object (a tool
/// in mid hand-over, or a cap still on the pen the other gripper holds), so their contact
/// is intended (`docs/contact.md`).
pub const OBJECTS_FLAG_JOINED: u32 = 1 << 0;
/// Largest accepted object dimension and tool-frame offset (m).
pub const MAX_OBJECT_EXTENT_M: f32 = 1.0;
/// Protocol version of the chunk payload (`ChunkPayload::version`).
pub const PROTOCOL_VERSION: u32 = 1;
/// Version of the status payload (`StatusPayload::version`): 2 added the measured joint
/// state (`q`, `feedback_stamp`, `feedback_age_s`); 3 the chunk counters (`session`,
/// `chunks_received`, `chunks_accepted`, `chunks_lost`, `rejected_by_reason`) and
/// `last_seq` as the last accepted chunk; 4 the loop's latency percentiles
/// (`step_time_ms`, `publish_to_can_ms`, `period_error_ms`).
pub const STATUS_VERSION: u32 = 4;
/// The statistics of each latency array of the status, in order.
pub const LATENCY_STATS: [&str; 4] = ["p50", "p99", "p99.9", "max"];
/// Entries of `StatusPayload::rejected_by_reason` (room for new rejection codes).
pub const REJECTION_SLOTS: usize = 16;
/// Upper bound of `ipc.future_tolerance_s` (s).
pub const MAX_FUTURE_TOLERANCE_S: f64 = 0.5;
/// Default of `ipc.future_tolerance_s` (s): how far ahead of the daemon's clock a stamp may be.
pub const DEFAULT_FUTURE_TOLERANCE_S: f64 = 0.05;
/// Default of `ipc.max_seq_jump`: the largest accepted forward step of `seq`.
pub const DEFAULT_MAX_SEQ_JUMP: u64 = 65536;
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
/// `ChunkPayload::mode` of [`ChunkMode::Cartesian`](cofree_core::kinematics::ChunkMode::Cartesian).
pub const MODE_CARTESIAN: u32 = 0;
/// `ChunkPayload::mode` of [`ChunkMode::Joint`](cofree_core::kinematics::ChunkMode::Joint).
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
