//! AgileX PiPER CAN stack, in layers (piper-sdk-rs style):
//!
//! - [`protocol`]: pure frame encode/decode, no IO, tested against byte vectors shared with
//!   the Python side (always built; the rest needs the `daemon` feature);
//! - [`limits`]: joint and gripper limits of the firmware;
//! - [`transport`]: the [`CanTransport`](transport::CanTransport) trait, one bus per arm;
//! - [`socketcan_backend`]: the real bus (Linux SocketCAN);
//! - [`sim`]: a simulated PiPER firmware, pure and time-stepped, plus an in-process bus on
//!   its own thread;
//! - [`driver`]: [`PiperDriver`](driver::PiperDriver), enable sequence, mode selection,
//!   command stream, feedback state and loss detection.

pub mod limits;
pub mod protocol;

#[cfg(feature = "daemon")]
pub mod driver;
#[cfg(feature = "daemon")]
pub mod sim;
#[cfg(feature = "daemon")]
pub mod socketcan_backend;
#[cfg(feature = "daemon")]
pub mod transport;

#[cfg(feature = "daemon")]
pub use driver::{
    DriverConfig, DriverError, FeedbackState, FirmwareReadback, LinkState, Mismatch,
    MismatchPolicy, PiperDriver, StartReport,
};
pub use protocol::{CanFrame, DecodeError, EncodeError, Feedback, FrameError, decode};
#[cfg(feature = "daemon")]
pub use sim::{
    JointSet, SimBus, SimConfig, SimFaults, SimHandle, SimPiper, SimState, SimTransport,
};
#[cfg(feature = "daemon")]
pub use socketcan_backend::{SocketCanTransport, probe_af_can};
#[cfg(feature = "daemon")]
pub use transport::{CanTransport, TransportError};
