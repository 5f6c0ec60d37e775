//! The two `#[repr(C)]` payloads and their debug form.

use std::fmt;

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

// The `ZeroCopySend` derive expands to an `unsafe impl` (the trait promises the type holds no
// pointers and is valid in shared memory; true for these plain-old-data structs). The lint is
// allowed in this module only, which holds nothing but the two payload definitions.
#[allow(unsafe_code)]
mod payloads {
    use super::ZeroCopySend;
    use crate::{ACTION_WIDTH, MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, REJECTION_SLOTS, STATUS_DOF};

    /// One action chunk as it travels over shared memory (layout: see the module docs).
    #[repr(C)]
    #[derive(Clone, Copy, PartialEq, ZeroCopySend)]
    #[type_name("CofreeActionChunk")]
    pub struct ChunkPayload {
        /// [`crate::CHUNK_MAGIC`].
        pub magic: u32,
        /// [`crate::PROTOCOL_VERSION`].
        pub version: u32,
        /// Sequence number (strictly increasing within a session).
        pub seq: u64,
        /// Time (s, `CLOCK_MONOTONIC`) at which step 0 applies.
        pub stamp: f64,
        /// Task id.
        pub task_id: u32,
        /// [`crate::MODE_CARTESIAN`] or [`crate::MODE_JOINT`].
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
        /// [`crate::STATUS_MAGIC`].
        pub magic: u32,
        /// [`crate::STATUS_VERSION`].
        pub version: u32,
        /// Control cycle.
        pub cycle: u64,
        /// Time (s, `CLOCK_MONOTONIC`).
        pub stamp: f64,
        /// Gate state code ([`crate::gate_state_code`]).
        pub state: u32,
        /// Reason code ([`crate::reason_code`]).
        pub reason: u32,
        /// Risk of the chosen candidate.
        pub risk: f32,
        /// Signed clearance (m).
        pub clearance_m: f32,
        /// Velocity scale.
        pub alpha: f32,
        /// [`crate::FLAG_HOLD`] | [`crate::FLAG_FAULT`] | [`crate::FLAG_SHADOW`] |
        /// [`crate::FLAG_FEEDBACK_LOST`] | [`crate::FLAG_LOG_DEGRADED`].
        pub flags: u32,
        /// Sequence number of the last accepted chunk ([`crate::NO_SEQ`]: none yet).
        pub last_seq: u64,
        /// Chunks rejected so far.
        pub chunks_rejected: u64,
        /// Overrun cycles so far.
        pub overruns: u64,
        /// Valid chunks superseded before use so far.
        pub chunks_skipped: u64,
        /// [`crate::Rejection::number`] of the newest rejection (0: none).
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
        /// Rejections so far, per [`crate::Rejection::number`] - 1.
        pub rejected_by_reason: [u64; REJECTION_SLOTS],
        /// Chunks notified but never taken so far (dropped at the subscriber buffer).
        pub chunks_dropped: u64,
        /// Step compute time (ms) since start: p50, p99, p99.9, max ([`crate::LATENCY_STATS`]);
        /// NaN before the first measurement. Refreshed about once a second.
        pub step_time_ms: [f32; 4],
        /// Chunk publish stamp to the last CAN frame of its first command (ms), same order.
        pub publish_to_can_ms: [f32; 4],
        /// Start lateness of timer-driven cycles (ms), same order.
        pub period_error_ms: [f32; 4],
    }

    /// What each gripper holds, as the VLA (or its perception) declares it: the objects the
    /// daemon's collision model attaches to the tool frames (layout: see the module docs).
    #[repr(C)]
    #[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
    #[type_name("CofreeHeldObjects")]
    pub struct ObjectsPayload {
        /// [`crate::OBJECTS_MAGIC`].
        pub magic: u32,
        /// [`crate::OBJECTS_VERSION`].
        pub version: u32,
        /// Sequence number (strictly increasing within a session).
        pub seq: u64,
        /// Time (s, `CLOCK_MONOTONIC`) the declaration describes.
        pub stamp: f64,
        /// Publisher session id (0: none).
        pub session: u32,
        /// [`crate::OBJECTS_FLAG_JOINED`].
        pub flags: u32,
        /// Per arm (left, right): [`crate::OBJECT_NONE`], [`crate::OBJECT_BOX`],
        /// [`crate::OBJECT_SPHERE`], [`crate::OBJECT_CYLINDER`] or [`crate::OBJECT_CAPSULE`].
        pub kind: [u32; 2],
        /// Per arm: box (x, y, z) full extents; sphere (r, 0, 0); cylinder and capsule
        /// (r, length, 0) (m).
        pub size: [[f32; 3]; 2],
        /// Per arm: the object's pose in the tool frame, `x y z` (m) and a rotation vector
        /// `rx ry rz` (rad).
        pub pose: [[f32; 6]; 2],
    }
}

pub use payloads::{ChunkPayload, ObjectsPayload, StatusPayload};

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
