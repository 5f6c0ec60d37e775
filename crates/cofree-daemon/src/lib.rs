//! `cofreed` building blocks: the PiPER CAN stack (codec, transports, simulated firmware,
//! driver), iceoryx2 IPC with the VLA process, MCAP logging, the daemon configuration and the
//! 30 Hz control loop.
//!
//! Without the `daemon` feature only the pure codec ([`piper::protocol`]) is built.

pub mod piper;

#[cfg(feature = "daemon")]
pub mod arm;
#[cfg(feature = "daemon")]
pub mod config;
#[cfg(feature = "daemon")]
pub mod control;
#[cfg(feature = "daemon")]
pub mod ipc;
#[cfg(feature = "daemon")]
pub mod layout;
#[cfg(feature = "daemon")]
pub mod logging;
#[cfg(feature = "daemon")]
pub mod records;
#[cfg(feature = "daemon")]
pub mod rt;
#[cfg(feature = "daemon")]
pub mod service;
