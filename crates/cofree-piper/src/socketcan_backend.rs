//! The real CAN backend: a Linux SocketCAN raw socket (socketcan 4.0) on one interface,
//! e.g. `can_left` / `can_right` for the two arms (piper.md section 1: one interface per arm,
//! 1 Mbit/s, classic CAN 2.0, standard IDs, DLC 8).
//!
//! The bitrate is set outside the daemon (`ip link set can0 type can bitrate 1000000`); this
//! module only opens, sends and receives. [`probe_af_can`] tells plainly when the kernel has
//! no SocketCAN at all (some cloud and container kernels).

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use socketcan::{
    CanAddr, CanFrame as SocketFrame, CanInterface, CanSocket, EmbeddedFrame, Id, Socket,
    StandardId,
};

use super::CanFrame;
use super::transport::{CanTransport, TransportError};

/// errno of `socket(AF_CAN, ...)` on a kernel built without CAN: EAFNOSUPPORT (97).
const EAFNOSUPPORT: i32 = libc::EAFNOSUPPORT;
/// How long a send may block on a full socket buffer before it is reported (s).
const WRITE_TIMEOUT: Duration = Duration::from_millis(10);
/// errno of a full CAN transmit queue.
const ENOBUFS: i32 = libc::ENOBUFS;

/// Checks that the kernel supports SocketCAN raw sockets by opening one bound to all
/// interfaces; the error says what is missing and how to fix it.
pub fn probe_af_can() -> Result<(), String> {
    match CanSocket::open_addr(&CanAddr::new(0)) {
        Ok(_) => Ok(()),
        Err(e) if e.raw_os_error() == Some(EAFNOSUPPORT) => Err(format!(
            "this kernel has no SocketCAN: socket(AF_CAN, SOCK_RAW, CAN_RAW) failed with errno \
             {EAFNOSUPPORT} (EAFNOSUPPORT, address family not supported). Load the modules \
             (`modprobe can can_raw`, and `vcan` for a virtual bus) or run on a kernel built \
             with CONFIG_CAN and CONFIG_CAN_RAW; the `sim` backend needs no CAN ({e})"
        )),
        Err(e) if e.raw_os_error() == Some(libc::EPROTONOSUPPORT) => Err(format!(
            "the kernel knows AF_CAN but not CAN_RAW (errno {}): load `can_raw` ({e})",
            libc::EPROTONOSUPPORT
        )),
        Err(e) => Err(format!("cannot open a SocketCAN raw socket: {e}")),
    }
}

/// Creates a virtual CAN interface `name` by netlink and brings it up (needs root and the
/// `vcan` module); used by the QEMU end-to-end test, where busybox `ip` cannot make one.
pub fn create_vcan(name: &str) -> Result<(), String> {
    let iface = match CanInterface::open(name) {
        Ok(iface) => iface,
        Err(_) => CanInterface::create_vcan(name, None)
            .map_err(|e| format!("cannot create vcan interface {name:?} by netlink: {e}"))?,
    };
    iface
        .bring_up()
        .map_err(|e| format!("cannot bring interface {name:?} up by netlink: {e}"))
}

/// A socketcan frame for a codec frame (data frame, standard ID, `len` bytes).
pub fn to_socketcan(frame: &CanFrame) -> Result<SocketFrame, TransportError> {
    let id = StandardId::new(frame.id).ok_or(TransportError::BadFrame {
        id: u32::from(frame.id),
        reason: "ID needs more than 11 bits",
    })?;
    SocketFrame::new(id, frame.payload()).ok_or(TransportError::BadFrame {
        id: u32::from(frame.id),
        reason: "payload longer than 8 bytes",
    })
}

/// The codec frame of a received socketcan frame; `None` for what the PiPER never sends
/// (error frames, remote frames, extended IDs).
pub fn from_socketcan(frame: &SocketFrame) -> Option<CanFrame> {
    match frame {
        SocketFrame::Data(data) => match data.id() {
            Id::Standard(id) => CanFrame::new(u32::from(id.as_raw()), data.data()).ok(),
            Id::Extended(_) => None,
        },
        SocketFrame::Remote(_) | SocketFrame::Error(_) => None,
    }
}

/// A SocketCAN raw socket on one interface, as a [`CanTransport`].
#[derive(Debug)]
pub struct SocketCanTransport {
    socket: CanSocket,
    iface: String,
}

impl SocketCanTransport {
    /// Opens interface `iface` (e.g. "can0", "vcan0"). The error says whether SocketCAN is
    /// missing from the kernel or the interface does not exist.
    pub fn open(iface: &str) -> Result<Self, TransportError> {
        let socket = CanSocket::open(iface).map_err(|source| {
            // `open` resolves the name before it makes the socket, so a kernel without
            // AF_CAN first reports "No such device": probe to tell the two apart.
            if let Err(detail) = probe_af_can() {
                return TransportError::AfCanUnavailable { detail };
            }
            let hint = if source.kind() == ErrorKind::NotFound
                || source.raw_os_error() == Some(libc::ENODEV)
            {
                format!(
                    " (no such interface: check `ip link show {iface}`; a USB adapter needs \
                     `ip link set {iface} up type can bitrate 1000000`)"
                )
            } else {
                String::new()
            };
            TransportError::Open {
                iface: iface.to_owned(),
                hint,
                source,
            }
        })?;
        socket
            .set_write_timeout(WRITE_TIMEOUT)
            .map_err(|source| TransportError::Io {
                iface: iface.to_owned(),
                op: "set write timeout",
                source,
            })?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    fn io_error(&self, op: &'static str, source: std::io::Error) -> TransportError {
        TransportError::Io {
            iface: self.iface.clone(),
            op,
            source,
        }
    }
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let out = to_socketcan(frame)?;
        loop {
            match self.socket.write_frame(&out) {
                Ok(()) => return Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e)
                    if e.raw_os_error() == Some(ENOBUFS)
                        || e.kind() == ErrorKind::WouldBlock
                        || e.kind() == ErrorKind::TimedOut =>
                {
                    return Err(TransportError::TxQueueFull {
                        iface: self.iface.clone(),
                    });
                }
                Err(e) => return Err(self.io_error("send", e)),
            }
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.socket.read_frame_timeout(left) {
                // A frame the PiPER never sends is skipped; the loop ends when the socket
                // has nothing more before the deadline.
                Ok(frame) => {
                    if let Some(frame) = from_socketcan(&frame) {
                        return Ok(Some(frame));
                    }
                }
                Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                    return Ok(None);
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io_error("receive", e)),
            }
        }
    }

    fn name(&self) -> &str {
        &self.iface
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanRemoteFrame, ExtendedId, Frame};

    #[test]
    fn codec_frames_convert_both_ways_unchanged() {
        let frame = CanFrame::new(0x2A5, &[0, 0, 0x16, 0x62, 0xFF, 0xFF, 0xD3, 0x3D]).unwrap();
        let out = to_socketcan(&frame).unwrap();
        assert_eq!(out.raw_id(), 0x2A5);
        assert_eq!(out.data(), frame.payload());
        assert_eq!(from_socketcan(&out), Some(frame));
        let short = CanFrame::new(0x181, &[0x77, 0x65, 0x65, 0x65, 0, 0, 0]).unwrap();
        assert_eq!(from_socketcan(&to_socketcan(&short).unwrap()), Some(short));
    }

    #[test]
    fn non_piper_frames_are_skipped_and_bad_ids_refused() {
        let ext = SocketFrame::new(ExtendedId::new(0x2A5).unwrap(), &[1]).unwrap();
        assert_eq!(from_socketcan(&ext), None);
        let remote = SocketFrame::Remote(
            CanRemoteFrame::new_remote(StandardId::new(0x2A5).unwrap(), 8).unwrap(),
        );
        assert_eq!(from_socketcan(&remote), None);
        let bad = CanFrame {
            id: 0x800,
            data: [0; 8],
            len: 8,
        };
        assert!(matches!(
            to_socketcan(&bad),
            Err(TransportError::BadFrame { id: 0x800, .. })
        ));
    }

    /// On a kernel with SocketCAN (the QEMU guest) the probe passes; on one without (this
    /// build machine) it must explain errno 97. Either way it must not pass silently while
    /// sockets fail.
    #[test]
    fn probe_agrees_with_socket_creation_and_explains_errno_97() {
        let socket = CanSocket::open_addr(&CanAddr::new(0));
        match (probe_af_can(), socket) {
            (Ok(()), Ok(_)) => {}
            (Err(msg), Err(e)) => {
                if e.raw_os_error() == Some(EAFNOSUPPORT) {
                    assert!(msg.contains("errno 97"), "{msg}");
                    assert!(msg.contains("no SocketCAN"), "{msg}");
                    assert!(msg.contains("modprobe"), "{msg}");
                }
            }
            (probe, socket) => panic!("probe {probe:?} disagrees with socket {socket:?}"),
        }
    }

    #[test]
    fn opening_a_missing_interface_says_why() {
        let err = SocketCanTransport::open("cofree-nope0").unwrap_err();
        let text = err.to_string();
        match err {
            TransportError::AfCanUnavailable { .. } => assert!(text.contains("errno 97"), "{text}"),
            TransportError::Open { .. } => assert!(text.contains("no such interface"), "{text}"),
            other => panic!("unexpected {other:?}"),
        }
    }
}
