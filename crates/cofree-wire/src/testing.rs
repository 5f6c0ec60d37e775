//! Test helpers for crates that exercise the wire (feature `testing`).

use cofree_core::gate::{GateState, Reason};
use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{Chunk, Decision};

use crate::ACTION_WIDTH;

/// A joint-mode chunk with a recognisable pattern: task 3, dt 1/30 s, action `i` (flattened
/// `beam x step x value`) = `0.25 i - 3`, `z[i]` = `0.5 i`.
pub fn pattern_chunk(seq: u64, stamp: f64, beams: usize, horizon: usize, z_dim: usize) -> Chunk {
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

/// A decision of cycle 5 holding in `fault` for `feedback_lost`, chunk 42 in use, clearance
/// 0.1 m, no candidates.
pub fn fault_decision() -> Decision {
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
        stall_cause: None,
        contact: Default::default(),
        step_error: None,
        join: None,
    }
}
