//! The payload layouts as data, for the other end of the wire: the Python package builds its
//! `ctypes` structures from these tables (through the native module), so a field is declared
//! once, here beside the `#[repr(C)]` struct, and checked against it by the tests below.

use std::mem::{align_of, offset_of, size_of};

use crate::{
    ACTION_WIDTH, ChunkPayload, MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, ObjectsPayload, StatusPayload,
};
use crate::{REJECTION_SLOTS, STATUS_DOF};

/// Element type of a payload field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    /// Unsigned 32-bit integer.
    U32,
    /// Unsigned 64-bit integer.
    U64,
    /// IEEE 754 single precision.
    F32,
    /// IEEE 754 double precision.
    F64,
}

impl Scalar {
    /// `"u32"`, `"u64"`, `"f32"` or `"f64"`.
    pub fn name(self) -> &'static str {
        match self {
            Scalar::U32 => "u32",
            Scalar::U64 => "u64",
            Scalar::F32 => "f32",
            Scalar::F64 => "f64",
        }
    }

    /// Bytes of one element.
    pub fn size(self) -> usize {
        match self {
            Scalar::U32 | Scalar::F32 => 4,
            Scalar::U64 | Scalar::F64 => 8,
        }
    }
}

/// One field of a payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// Field name (the Rust and the Python one).
    pub name: &'static str,
    /// Element type.
    pub scalar: Scalar,
    /// Array dimensions, outermost first (empty: a scalar).
    pub dims: &'static [usize],
    /// Byte offset in the payload.
    pub offset: usize,
}

impl Field {
    /// Bytes of the field.
    pub fn size(&self) -> usize {
        self.dims.iter().product::<usize>() * self.scalar.size()
    }
}

/// A payload's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// The iceoryx2 type name (`#[type_name]` of the struct).
    pub type_name: &'static str,
    /// `size_of` the payload.
    pub size: usize,
    /// `align_of` the payload.
    pub align: usize,
    /// Every field, in memory order.
    pub fields: &'static [Field],
}

macro_rules! field {
    ($t:ty, $name:ident, $scalar:ident $(, $dim:expr)*) => {
        Field {
            name: stringify!($name),
            scalar: Scalar::$scalar,
            dims: &[$($dim),*],
            offset: offset_of!($t, $name),
        }
    };
}

/// [`ChunkPayload`] (`CofreeActionChunk`).
pub const CHUNK: Layout = Layout {
    type_name: "CofreeActionChunk",
    size: size_of::<ChunkPayload>(),
    align: align_of::<ChunkPayload>(),
    fields: &[
        field!(ChunkPayload, magic, U32),
        field!(ChunkPayload, version, U32),
        field!(ChunkPayload, seq, U64),
        field!(ChunkPayload, stamp, F64),
        field!(ChunkPayload, task_id, U32),
        field!(ChunkPayload, mode, U32),
        field!(ChunkPayload, horizon, U32),
        field!(ChunkPayload, beams, U32),
        field!(ChunkPayload, dt, F32),
        field!(ChunkPayload, width, U32),
        field!(
            ChunkPayload,
            actions,
            F32,
            MAX_BEAMS,
            MAX_HORIZON,
            ACTION_WIDTH
        ),
        field!(ChunkPayload, z_dim, U32),
        field!(ChunkPayload, session, U32),
        field!(ChunkPayload, z, F32, MAX_Z_DIM),
    ],
};

/// [`StatusPayload`] (`CofreeStatus`).
pub const STATUS: Layout = Layout {
    type_name: "CofreeStatus",
    size: size_of::<StatusPayload>(),
    align: align_of::<StatusPayload>(),
    fields: &[
        field!(StatusPayload, magic, U32),
        field!(StatusPayload, version, U32),
        field!(StatusPayload, cycle, U64),
        field!(StatusPayload, stamp, F64),
        field!(StatusPayload, state, U32),
        field!(StatusPayload, reason, U32),
        field!(StatusPayload, risk, F32),
        field!(StatusPayload, clearance_m, F32),
        field!(StatusPayload, alpha, F32),
        field!(StatusPayload, flags, U32),
        field!(StatusPayload, last_seq, U64),
        field!(StatusPayload, chunks_rejected, U64),
        field!(StatusPayload, overruns, U64),
        field!(StatusPayload, chunks_skipped, U64),
        field!(StatusPayload, last_rejection, U32),
        field!(StatusPayload, session, U32),
        field!(StatusPayload, q, F64, STATUS_DOF),
        field!(StatusPayload, feedback_stamp, F64, 2),
        field!(StatusPayload, feedback_age_s, F64, 2),
        field!(StatusPayload, chunks_received, U64),
        field!(StatusPayload, chunks_accepted, U64),
        field!(StatusPayload, chunks_lost, U64),
        field!(StatusPayload, rejected_by_reason, U64, REJECTION_SLOTS),
        field!(StatusPayload, chunks_dropped, U64),
        field!(StatusPayload, step_time_ms, F32, 4),
        field!(StatusPayload, publish_to_can_ms, F32, 4),
        field!(StatusPayload, period_error_ms, F32, 4),
    ],
};

/// [`ObjectsPayload`] (`CofreeHeldObjects`).
pub const OBJECTS: Layout = Layout {
    type_name: "CofreeHeldObjects",
    size: size_of::<ObjectsPayload>(),
    align: align_of::<ObjectsPayload>(),
    fields: &[
        field!(ObjectsPayload, magic, U32),
        field!(ObjectsPayload, version, U32),
        field!(ObjectsPayload, seq, U64),
        field!(ObjectsPayload, stamp, F64),
        field!(ObjectsPayload, session, U32),
        field!(ObjectsPayload, flags, U32),
        field!(ObjectsPayload, kind, U32, 2),
        field!(ObjectsPayload, size, F32, 2, 3),
        field!(ObjectsPayload, pose, F32, 2, 6),
    ],
};

#[cfg(test)]
mod tests {
    use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

    use super::*;
    use crate::{CHUNK_MAGIC, STATUS_MAGIC};

    /// The table covers the struct exactly: fields back to back from offset 0 to the end
    /// (a field added to the struct but not here, or typed differently, breaks this).
    fn covers(l: &Layout) {
        let mut end = 0;
        for f in l.fields {
            assert_eq!(
                f.offset, end,
                "{}: {} is not where the table says",
                l.type_name, f.name
            );
            end += f.size();
        }
        assert_eq!(
            end, l.size,
            "{}: the table does not reach the end",
            l.type_name
        );
        assert_eq!(l.align, 8);
    }

    #[test]
    fn chunk_payload_layout() {
        covers(&CHUNK);
        assert_eq!(CHUNK.size, 23608);
        let at = |n: &str| CHUNK.fields.iter().find(|f| f.name == n).map(|f| f.offset);
        assert_eq!(
            (at("actions"), at("session"), at("z")),
            (Some(48), Some(7220), Some(7224))
        );
        assert_eq!(CHUNK_MAGIC, 0x4843_4643);
        // the derive's type name is the table's (and Python's `type_name()`)
        // SAFETY: `type_name` only returns a static string.
        #[allow(unsafe_code)]
        let name = unsafe { <ChunkPayload as ZeroCopySend>::type_name() };
        assert_eq!(name, CHUNK.type_name);
    }

    #[test]
    fn objects_payload_layout() {
        covers(&OBJECTS);
        assert_eq!(OBJECTS.size, 112);
        let at = |n: &str| {
            OBJECTS
                .fields
                .iter()
                .find(|f| f.name == n)
                .map(|f| f.offset)
        };
        assert_eq!(
            (at("kind"), at("size"), at("pose")),
            (Some(32), Some(40), Some(64))
        );
        assert_eq!(crate::OBJECTS_MAGIC, 0x424F_4643);
        // SAFETY: `type_name` only returns a static string.
        #[allow(unsafe_code)]
        let name = unsafe { <ObjectsPayload as ZeroCopySend>::type_name() };
        assert_eq!(name, OBJECTS.type_name);
    }

    #[test]
    fn status_payload_layout() {
        covers(&STATUS);
        assert_eq!(STATUS.size, 440);
        let at = |n: &str| STATUS.fields.iter().find(|f| f.name == n).map(|f| f.offset);
        assert_eq!(
            (
                at("q"),
                at("rejected_by_reason"),
                at("chunks_dropped"),
                at("period_error_ms")
            ),
            (Some(88), Some(256), Some(384), Some(424))
        );
        assert_eq!(STATUS_MAGIC, 0x5453_4643);
        // SAFETY: `type_name` only returns a static string.
        #[allow(unsafe_code)]
        let name = unsafe { <StatusPayload as ZeroCopySend>::type_name() };
        assert_eq!(name, STATUS.type_name);
    }
}
