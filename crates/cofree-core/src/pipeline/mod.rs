//! The control step (the paper's Algorithm 1) as one deterministic function:
//! candidates -> IK -> geometry + risk -> choice -> refinement -> gate -> recovery -> output
//! limits, with a decision record of everything that happened.
//!
//! [`Pipeline::step`] reads no clock, spawns no thread and does no IO: the same sequence of
//! [`StepInput`]s gives bit-identical [`StepOutput`]s, which is what makes replay from a log
//! possible.

mod config;
pub mod scenario;
mod step;

pub use config::{
    JitterConfig, JoinConfig, OutputLimits, PipelineConfig, RefinementConfig, Switches, Variant,
    pipeline_trajectory,
};
pub use step::{
    CandidateRecord, CandidateSet, CandidateSource, Chunk, ChunkError, Decision, JoinRecord,
    MAX_CHUNK_BEAMS, MAX_CHUNK_HORIZON, Pipeline, RecoveryRecord, StepInput, StepOutput,
    sequence_refused,
};
