//! `cofreed` building blocks: the PiPER CAN protocol and, on top of it, transport, driver,
//! IPC and logging.

pub mod piper;
