//! AgileX PiPER CAN stack, in layers: [`protocol`] (pure frame encode/decode, no IO, tested
//! against byte vectors shared with the Python side).

pub mod protocol;

pub use protocol::{CanFrame, DecodeError, EncodeError, Feedback, FrameError, decode};
