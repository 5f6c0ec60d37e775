//! The PiPER CAN frame codec: pure encode/decode of the piper-sdk 0.6.2 frame layouts, no IO.
//!
//! - [`CanFrame`]: one classic CAN 2.0 frame (11-bit ID, 1 Mbit/s bus, DLC 8 for every SDK
//!   frame);
//! - [`command`]: host -> arm encoders, typed and validated arguments in, byte-exact frames out;
//! - [`feedback`]: arm -> host decoder, [`decode`] turns a frame into a typed [`Feedback`];
//! - [`feedback_encode`] and [`command_decode`]: the firmware's side of both directions, for
//!   the simulated arm (each tested to round-trip through its counterpart above);
//! - [`codes`]: the enumerated byte values shared by both directions;
//! - [`units`]: every physical quantity on the wire with its unit and scale;
//! - [`ids`]: the CAN identifiers.
//!
//! Every multi-byte field is big-endian and unused bytes are 0. The IDs are the factory
//! defaults: an arm whose blocks were moved with 0x470 (`+0x10`/`+0x20`) is not decoded.

pub mod codes;
pub mod command;
pub mod command_decode;
pub mod feedback;
pub mod feedback_encode;
pub mod ids;
pub mod units;

#[cfg(test)]
mod vectors;

// Big-endian fields of a frame's 8 data bytes (the PiPER's byte order), for the decoders.
fn i32_at(d: &[u8; 8], at: usize) -> i32 {
    i32::from_be_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

fn i16_at(d: &[u8; 8], at: usize) -> i16 {
    i16::from_be_bytes([d[at], d[at + 1]])
}

fn u16_at(d: &[u8; 8], at: usize) -> u16 {
    u16::from_be_bytes([d[at], d[at + 1]])
}

/// Every PiPER frame has 8 data bytes: a shorter or longer one is refused.
fn full_length(frame: &CanFrame) -> Result<(), DecodeError> {
    if frame.len != 8 {
        return Err(DecodeError::WrongLength {
            id: frame.id,
            len: frame.len,
            expected: 8,
        });
    }
    Ok(())
}

/// An enumerated byte, or the error naming the frame and field.
fn field<T>(
    id: u16,
    name: &'static str,
    value: u8,
    from_code: fn(u8) -> Option<T>,
) -> Result<T, DecodeError> {
    from_code(value).ok_or(DecodeError::InvalidValue {
        id,
        field: name,
        value,
    })
}

pub use codes::{
    ArmStatusCode, ControlMode, DragTeach, Feedback48x, GripperCode, GripperStroke, IdOffset,
    InstallPose, LinkageRole, MasterHome, MitMode, MotionStatus, MotorLimitQuery, MoveCPoint,
    MoveMode, ParamQuery, ParamReset, Payload, QuickStop, TrajectoryCmd,
};
pub use command::{
    EncodeError, EndLimits, MitCommand, MotionCtrl1, ParamCommand, collision_levels,
    emergency_stop, enable, end_limits, end_pose_target, firmware_version_request, gripper,
    gripper_teach_params, joint_config, joint_mit, joint_target_counts, joint_targets,
    linkage_config, master_home, motion_ctrl1, motion_ctrl2, move_c_point, param_config,
    query_motor_limits, set_motor_limits,
};
pub use command_decode::{HostCommand, decode_command};
pub use feedback::{
    ArmStatus, DecodeError, DriverHighSpeed, DriverLowSpeed, DriverStatusBits, Feedback,
    GripperFeedback, GripperStatusBits, MotorLimits, decode,
};

use serde::Serialize;

/// One classic CAN 2.0 data frame with a standard (11-bit) identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct CanFrame {
    /// Standard identifier, `0..=0x7FF`.
    pub id: u16,
    /// Payload; bytes from `len` on are 0 in every frame this codec builds.
    pub data: [u8; 8],
    /// Data length code, `0..=8` (8 for every SDK frame).
    pub len: u8,
}

/// A frame that cannot exist on a classic CAN bus with standard IDs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The identifier needs more than 11 bits.
    #[error("CAN ID 0x{id:X} is not a standard 11-bit ID (max 0x7FF)")]
    IdNotStandard {
        /// The identifier given.
        id: u32,
    },
    /// A classic CAN frame carries at most 8 bytes.
    #[error("CAN frame 0x{id:03X} has {len} payload bytes (classic CAN carries at most 8)")]
    PayloadTooLong {
        /// The identifier given.
        id: u16,
        /// The number of bytes given.
        len: usize,
    },
}

impl CanFrame {
    /// The largest standard identifier.
    pub const MAX_ID: u16 = 0x7FF;

    /// A frame from a received identifier and payload (what a CAN socket returns).
    pub fn new(id: u32, payload: &[u8]) -> Result<Self, FrameError> {
        let id = u16::try_from(id)
            .ok()
            .filter(|id| *id <= Self::MAX_ID)
            .ok_or(FrameError::IdNotStandard { id })?;
        let len = u8::try_from(payload.len())
            .ok()
            .filter(|len| *len <= 8)
            .ok_or(FrameError::PayloadTooLong {
                id,
                len: payload.len(),
            })?;
        let mut data = [0u8; 8];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self { id, data, len })
    }

    /// An 8-byte frame, the only kind the SDK sends (the IDs passed are the codec's constants).
    pub(crate) const fn dlc8(id: u16, data: [u8; 8]) -> Self {
        Self { id, data, len: 8 }
    }

    /// The `len` payload bytes (at most 8, even if `len` was set larger by hand).
    pub fn payload(&self) -> &[u8] {
        let len = usize::from(self.len).min(self.data.len());
        &self.data[..len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_accepts_standard_frames_and_pads_with_zeros() {
        let frame = CanFrame::new(0x2A1, &[1, 2, 3]).unwrap();
        assert_eq!(frame.id, 0x2A1);
        assert_eq!(frame.len, 3);
        assert_eq!(frame.data, [1, 2, 3, 0, 0, 0, 0, 0]);
        assert_eq!(frame.payload(), &[1, 2, 3]);
    }

    #[test]
    fn new_rejects_extended_ids_and_long_payloads() {
        assert_eq!(
            CanFrame::new(0x800, &[]),
            Err(FrameError::IdNotStandard { id: 0x800 })
        );
        assert_eq!(
            CanFrame::new(0x100, &[0; 9]),
            Err(FrameError::PayloadTooLong { id: 0x100, len: 9 })
        );
    }

    #[test]
    fn payload_never_reads_past_the_array() {
        let frame = CanFrame {
            id: 1,
            data: [7; 8],
            len: 200,
        };
        assert_eq!(frame.payload().len(), 8);
    }
}
