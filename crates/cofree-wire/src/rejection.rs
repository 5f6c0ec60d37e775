//! Why a chunk was rejected, with stable codes and numbers.

use crate::{ACTION_WIDTH, CHUNK_MAGIC, MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, PROTOCOL_VERSION};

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
