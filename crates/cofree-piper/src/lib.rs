//! AgileX PiPER CAN stack, in layers (piper-sdk-rs style):
//!
//! - [`protocol`]: pure frame encode/decode, no IO, tested against byte vectors shared with
//!   the Python side (always built; each layer below is behind the feature of its name);
//! - [`limits`]: joint and gripper limits of the firmware;
//! - [`transport`]: the [`CanTransport`](transport::CanTransport) trait, one bus per arm;
//! - [`socketcan_backend`]: the real bus (Linux SocketCAN);
//! - [`sim`]: a simulated PiPER firmware, pure and time-stepped, plus an in-process bus on
//!   its own thread;
//! - [`driver`]: [`PiperDriver`](driver::PiperDriver), enable sequence, mode selection,
//!   command stream, feedback state and loss detection.

pub mod limits;
pub mod protocol;

#[cfg(feature = "driver")]
pub mod driver;
#[cfg(feature = "sim")]
pub mod sim;
#[cfg(feature = "socketcan")]
pub mod socketcan_backend;
#[cfg(feature = "transport")]
pub mod transport;

#[cfg(feature = "driver")]
pub use driver::{
    DriverConfig, DriverError, FeedbackState, FirmwareReadback, LinkState, Mismatch,
    MismatchPolicy, PiperDriver, StartReport,
};
pub use protocol::{CanFrame, DecodeError, EncodeError, Feedback, FrameError, decode};
#[cfg(feature = "sim")]
pub use sim::{
    JointSet, SimBus, SimConfig, SimFaults, SimHandle, SimPiper, SimState, SimTransport,
};
#[cfg(feature = "socketcan")]
pub use socketcan_backend::{SocketCanTransport, probe_af_can};
#[cfg(feature = "transport")]
pub use transport::{CanTransport, TransportError};
