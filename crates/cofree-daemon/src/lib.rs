//! `cofreed` building blocks: iceoryx2 IPC with the VLA process, MCAP logging, the daemon
//! configuration and the 30 Hz control loop, over the PiPER CAN stack of `cofree-piper`
//! (re-exported as [`piper`]: codec, transports, simulated firmware, driver).

pub use cofree_piper as piper;

pub mod arm;
pub mod clock;
pub mod config;
pub mod control;
pub mod ipc;
pub mod layout;
pub mod logging;
pub mod records;
pub mod rt;
pub mod service;
