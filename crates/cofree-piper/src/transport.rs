//! The CAN transport the driver talks through: one bus (one arm), classic frames with
//! standard IDs. Implemented by the real SocketCAN backend
//! ([`crate::socketcan_backend::SocketCanTransport`]) and the in-process simulated arm
//! ([`crate::sim::SimTransport`]).

use std::time::Duration;

use super::CanFrame;

/// Why a transport could not send or receive.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// The kernel has no SocketCAN (AF_CAN) support at all.
    #[error("SocketCAN is not available: {detail}")]
    AfCanUnavailable {
        /// What the probe found (errno and the fix).
        detail: String,
    },
    /// The CAN interface could not be opened.
    #[error("cannot open CAN interface {iface:?}: {source}{hint}")]
    Open {
        /// Interface name, e.g. "can_left" or "vcan0".
        iface: String,
        /// What to check (e.g. whether the interface exists and is up), may be empty.
        hint: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A send or receive failed at the OS level.
    #[error("CAN {op} on {iface:?} failed: {source}")]
    Io {
        /// Interface name.
        iface: String,
        /// "send", "receive" or the socket option being set.
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The transmit queue is full (nobody acknowledges frames: arm off, cable, bitrate).
    #[error(
        "CAN transmit queue of {iface:?} is full (no node acknowledges: is the arm powered, \
         the cable connected, the bitrate 1 Mbit/s?)"
    )]
    TxQueueFull {
        /// Interface name.
        iface: String,
    },
    /// A frame cannot be put on a classic CAN bus.
    #[error("frame 0x{id:03X} cannot be sent: {reason}")]
    BadFrame {
        /// The frame's ID.
        id: u32,
        /// Why.
        reason: &'static str,
    },
    /// The other end (simulated arm thread) is gone.
    #[error("CAN transport {what} is closed")]
    Closed {
        /// Which transport.
        what: String,
    },
}

/// One CAN bus, as the driver sees it. Implementations are `Send` so a driver can live on
/// the daemon's control thread.
pub trait CanTransport: Send {
    /// Queues one frame for transmission; does not wait for the bus (a full queue is
    /// [`TransportError::TxQueueFull`]).
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;

    /// The next received frame, waiting at most `timeout`; `Ok(None)` if none came.
    /// Frames that are not classic data frames with standard IDs (error, remote, extended
    /// frames) are skipped, never returned.
    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError>;

    /// The next frame already received, without waiting.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        self.recv(Duration::ZERO)
    }

    /// A short name for logs and errors (interface name or "sim").
    fn name(&self) -> &str;
}

impl<T: CanTransport + ?Sized> CanTransport for Box<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        (**self).send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        (**self).recv(timeout)
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        (**self).try_recv()
    }

    fn name(&self) -> &str {
        (**self).name()
    }
}
