//! Checks of a chunk handed to the step (shape, finiteness, the sequence rule).

use super::{Chunk, Pipeline};

/// Most steps per beam the step accepts.
pub const MAX_CHUNK_HORIZON: usize = 32;
/// Most beams per chunk the step accepts.
pub const MAX_CHUNK_BEAMS: usize = 16;

/// Why the step rejected a chunk (the decision record carries its text in
/// `rejected_chunk`, the reason `chunk_rejected`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ChunkError {
    /// `seq` not after the last accepted one while that one is recent.
    #[error("sequence {seq} not after {last} (replayed or reordered)")]
    Replayed {
        /// The chunk's sequence number.
        seq: u64,
        /// The last accepted one.
        last: u64,
    },
    /// `horizon` outside 1..=[`MAX_CHUNK_HORIZON`].
    #[error("horizon {0} outside 1..=32")]
    Horizon(usize),
    /// `beams` outside 1..=[`MAX_CHUNK_BEAMS`].
    #[error("beams {0} outside 1..=16")]
    Beams(usize),
    /// The action count is not `beams x horizon x width`.
    #[error(
        "actions hold {len} values, expected beams x horizon x width = {beams} x {horizon} x {width}"
    )]
    Actions {
        /// Values found.
        len: usize,
        /// The chunk's beams.
        beams: usize,
        /// The chunk's horizon.
        horizon: usize,
        /// The robot's chunk width in the chunk's mode.
        width: usize,
    },
    /// `dt` not finite or outside (0, 1] s.
    #[error("dt {0} outside (0, 1] s")]
    Dt(f64),
    /// A non-finite stamp.
    #[error("non-finite stamp")]
    Stamp,
    /// A non-finite action value (flattened index).
    #[error("non-finite action value at index {0}")]
    Action(usize),
    /// A non-finite `z` value.
    #[error("non-finite z value at index {0}")]
    Z(usize),
}

/// The sequence rule, the one definition the step and the daemon's chunk validation
/// (`cofree-wire`) share: a chunk's `seq` must be after the last accepted one (`last`),
/// unless the stream went stale (its last chunk older than `stale_after`): a restarted or
/// new publisher then re-baselines the sequence, so one bad number cannot hold the arms for
/// longer. Returns the last accepted `seq` when `seq` is refused.
pub fn sequence_refused(last: Option<u64>, seq: u64, stream_stale: bool) -> Option<u64> {
    last.filter(|&l| seq <= l && !stream_stale)
}

impl Pipeline {
    /// Checks a chunk: the sequence rule ([`sequence_refused`], staleness measured from
    /// when the last accepted chunk started), then its shape and values.
    pub(super) fn validate_chunk(&self, c: &Chunk, t: f64) -> Result<(), ChunkError> {
        let width = self.checker.robot().chunk_width(c.mode);
        let stale = self
            .last_start
            .is_some_and(|s| t - s > self.cfg.stale_after);
        if let Some(last) = sequence_refused(self.last_seq, c.seq, stale) {
            return Err(ChunkError::Replayed { seq: c.seq, last });
        }
        if !(1..=MAX_CHUNK_HORIZON).contains(&c.horizon) {
            return Err(ChunkError::Horizon(c.horizon));
        }
        if !(1..=MAX_CHUNK_BEAMS).contains(&c.beams) {
            return Err(ChunkError::Beams(c.beams));
        }
        if c.actions.len() != c.beams * c.horizon * width {
            return Err(ChunkError::Actions {
                len: c.actions.len(),
                beams: c.beams,
                horizon: c.horizon,
                width,
            });
        }
        if !(c.dt.is_finite() && c.dt > 0.0 && c.dt <= 1.0) {
            return Err(ChunkError::Dt(c.dt));
        }
        if !c.stamp.is_finite() {
            return Err(ChunkError::Stamp);
        }
        if let Some(i) = c.actions.iter().position(|v| !v.is_finite()) {
            return Err(ChunkError::Action(i));
        }
        if let Some(i) = c.z.iter().position(|v| !v.is_finite()) {
            return Err(ChunkError::Z(i));
        }
        Ok(())
    }
}
