//! The C header of the wire format (`include/cofree_wire.h`), generated from the same tables
//! as the Rust payloads and the Python structures ([`crate::layout`], the constants and the
//! code tables of this crate), so a client in C or C++ (iceoryx2's C/C++ bindings) declares
//! nothing by hand. The committed header is checked against [`c_header`] by this module's
//! tests, and compiled with offset and size assertions.

use std::fmt::Write as _;

use crate::layout::{CHUNK, Layout, OBJECTS, STATUS, Scalar};
use crate::{
    ACTION_WIDTH, CHUNK_MAGIC, DEFAULT_FUTURE_TOLERANCE_S, DEFAULT_MAX_SEQ_JUMP, FLAG_FAULT,
    FLAG_FEEDBACK_LOST, FLAG_HOLD, FLAG_LOG_DEGRADED, FLAG_SHADOW, GATE_STATES, MAX_BEAMS,
    MAX_FUTURE_TOLERANCE_S, MAX_HORIZON, MAX_OBJECT_EXTENT_M, MAX_Z_DIM, MODE_CARTESIAN,
    MODE_JOINT, NO_SEQ, OBJECT_BOX, OBJECT_CAPSULE, OBJECT_CYLINDER, OBJECT_NONE, OBJECT_SPHERE,
    OBJECTS_FLAG_JOINED, OBJECTS_MAGIC, OBJECTS_VERSION, PROTOCOL_VERSION, REASONS,
    REJECTION_SLOTS, Rejection, STATUS_DOF, STATUS_MAGIC, STATUS_VERSION, gate_state_code,
    gate_state_name, reason_code, reason_name,
};

/// Where the header lives in the repository (relative to the workspace root).
pub const C_HEADER_PATH: &str = "include/cofree_wire.h";

fn c_type(s: Scalar) -> &'static str {
    match s {
        Scalar::U32 => "uint32_t",
        Scalar::U64 => "uint64_t",
        Scalar::F32 => "float",
        Scalar::F64 => "double",
    }
}

/// The struct of a layout, with any byte the fields do not cover declared as `reserved_*`
/// (zero when sent), and static assertions of every offset, the size and the alignment.
fn c_struct(out: &mut String, l: &Layout) {
    let mut cursor = 0;
    let mut reserved = 0;
    let _ = writeln!(
        out,
        "/** `{}`: {} bytes, alignment {}. */",
        l.type_name, l.size, l.align
    );
    let _ = writeln!(out, "typedef struct {} {{", l.type_name);
    let pad = |out: &mut String, from: usize, to: usize, k: &mut usize| {
        if to > from {
            let _ = writeln!(
                out,
                "    uint8_t reserved_{k}[{}]; /* offset {from} */",
                to - from
            );
            *k += 1;
        }
    };
    for f in l.fields {
        pad(out, cursor, f.offset, &mut reserved);
        let dims: String = f.dims.iter().map(|d| format!("[{d}]")).collect();
        let _ = writeln!(
            out,
            "    {} {}{dims}; /* offset {} */",
            c_type(f.scalar),
            f.name,
            f.offset
        );
        cursor = f.offset + f.size();
    }
    pad(out, cursor, l.size, &mut reserved);
    let _ = writeln!(out, "}} {};", l.type_name);
    for f in l.fields {
        let _ = writeln!(
            out,
            "COFREE_STATIC_ASSERT(offsetof({}, {}) == {}, \"{}.{} offset\");",
            l.type_name, f.name, f.offset, l.type_name, f.name
        );
    }
    let _ = writeln!(
        out,
        "COFREE_STATIC_ASSERT(sizeof({t}) == {}, \"{t} size\");\nCOFREE_STATIC_ASSERT(COFREE_ALIGNOF({t}) == {}, \"{t} alignment\");\n",
        l.size,
        l.align,
        t = l.type_name
    );
}

fn define(out: &mut String, name: &str, value: impl std::fmt::Display, doc: &str) {
    let _ = writeln!(out, "/** {doc} */\n#define {name} {value}");
}

/// The text of `include/cofree_wire.h`.
pub fn c_header() -> String {
    let mut o = String::new();
    o.push_str(
        "/* cofree_wire.h: the chunk, status and held-object payloads between a VLA process and\n \
         * cofreed, as they travel over iceoryx2 shared memory (publish-subscribe services\n \
         * \"cofree/chunks\", \"cofree/status\" and \"cofree/objects\" by default, and the event service\n \
         * \"cofree/chunks/notify\" a publisher notifies after each chunk). Generated from the\n \
         * cofree-wire crate (cheader.rs) by `COFREE_BLESS=1 cargo test -p cofree-wire\n \
         * c_header`; do not edit. Little-endian, no implicit padding. iceoryx2 matches a\n \
         * service on the payload's type name (the struct's name below), size and alignment:\n \
         * declare the payload type with that name. Field meanings and the sequence rules:\n \
         * README.md, section cofreed, \"From C, C++ or another language\". */\n\
         #ifndef COFREE_WIRE_H\n#define COFREE_WIRE_H\n\n#include <stddef.h>\n#include <stdint.h>\n\n\
         #if defined(__cplusplus)\n#define COFREE_STATIC_ASSERT(c, m) static_assert(c, m)\n\
         #define COFREE_ALIGNOF(t) alignof(t)\n#else\n#define COFREE_STATIC_ASSERT(c, m) _Static_assert(c, m)\n\
         #define COFREE_ALIGNOF(t) _Alignof(t)\n#endif\n\n",
    );
    define(
        &mut o,
        "COFREE_CHUNK_MAGIC",
        format!("0x{CHUNK_MAGIC:08X}u"),
        "`magic` of a chunk: \"CFCH\" little-endian.",
    );
    define(
        &mut o,
        "COFREE_PROTOCOL_VERSION",
        format!("{PROTOCOL_VERSION}u"),
        "`version` of a chunk.",
    );
    define(
        &mut o,
        "COFREE_STATUS_MAGIC",
        format!("0x{STATUS_MAGIC:08X}u"),
        "`magic` of a status: \"CFST\" little-endian.",
    );
    define(
        &mut o,
        "COFREE_STATUS_VERSION",
        format!("{STATUS_VERSION}u"),
        "`version` of a status.",
    );
    define(
        &mut o,
        "COFREE_MAX_BEAMS",
        MAX_BEAMS,
        "Beams per chunk at most (beam 0 is the nominal plan).",
    );
    define(
        &mut o,
        "COFREE_MAX_HORIZON",
        MAX_HORIZON,
        "Steps per beam at most.",
    );
    define(
        &mut o,
        "COFREE_ACTION_WIDTH",
        ACTION_WIDTH,
        "Values per step: `width` must be this.",
    );
    define(
        &mut o,
        "COFREE_MAX_Z_DIM",
        MAX_Z_DIM,
        "Length of `z` at most.",
    );
    define(
        &mut o,
        "COFREE_STATUS_DOF",
        STATUS_DOF,
        "Entries of the status's `q`.",
    );
    define(
        &mut o,
        "COFREE_REJECTION_SLOTS",
        REJECTION_SLOTS,
        "Entries of `rejected_by_reason`.",
    );
    define(
        &mut o,
        "COFREE_NO_SEQ",
        format!("0x{NO_SEQ:016X}ull"),
        "`last_seq` before any chunk was accepted.",
    );
    define(
        &mut o,
        "COFREE_MODE_CARTESIAN",
        format!("{MODE_CARTESIAN}u"),
        "`mode`: per arm dx dy dz (m), rx ry rz (rad), gripper (m).",
    );
    define(
        &mut o,
        "COFREE_MODE_JOINT",
        format!("{MODE_JOINT}u"),
        "`mode`: absolute joints, left j1..j6, right j1..j6, left gripper, right gripper.",
    );
    define(
        &mut o,
        "COFREE_FLAG_HOLD",
        format!("{FLAG_HOLD}u"),
        "Status flag: the arms hold.",
    );
    define(
        &mut o,
        "COFREE_FLAG_FAULT",
        format!("{FLAG_FAULT}u"),
        "Status flag: a firmware fault.",
    );
    define(
        &mut o,
        "COFREE_FLAG_SHADOW",
        format!("{FLAG_SHADOW}u"),
        "Status flag: shadow mode (decisions logged, commands not gated).",
    );
    define(
        &mut o,
        "COFREE_FLAG_FEEDBACK_LOST",
        format!("{FLAG_FEEDBACK_LOST}u"),
        "Status flag: an arm's joint feedback is lost.",
    );
    define(
        &mut o,
        "COFREE_FLAG_LOG_DEGRADED",
        format!("{FLAG_LOG_DEGRADED}u"),
        "Status flag: the decision log cannot write.",
    );
    define(
        &mut o,
        "COFREE_DEFAULT_FUTURE_TOLERANCE_S",
        format!("{DEFAULT_FUTURE_TOLERANCE_S:?}"),
        "Default tolerance of a stamp ahead of the daemon's clock (s).",
    );
    define(
        &mut o,
        "COFREE_MAX_FUTURE_TOLERANCE_S",
        format!("{MAX_FUTURE_TOLERANCE_S:?}"),
        "Largest configurable future tolerance (s).",
    );
    define(
        &mut o,
        "COFREE_DEFAULT_MAX_SEQ_JUMP",
        format!("{DEFAULT_MAX_SEQ_JUMP}ull"),
        "Default largest accepted jump of `seq`.",
    );
    define(
        &mut o,
        "COFREE_OBJECTS_MAGIC",
        format!("0x{OBJECTS_MAGIC:08X}u"),
        "`magic` of a held-object declaration: \"CFOB\" little-endian.",
    );
    define(
        &mut o,
        "COFREE_OBJECTS_VERSION",
        format!("{OBJECTS_VERSION}u"),
        "`version` of a held-object declaration.",
    );
    for (name, code, doc) in [
        ("NONE", OBJECT_NONE, "the gripper holds nothing"),
        (
            "BOX",
            OBJECT_BOX,
            "a box, `size` = full extents x, y, z (m)",
        ),
        ("SPHERE", OBJECT_SPHERE, "a sphere, `size[0]` = radius (m)"),
        (
            "CYLINDER",
            OBJECT_CYLINDER,
            "a cylinder along its z axis, `size` = radius, length (m)",
        ),
        (
            "CAPSULE",
            OBJECT_CAPSULE,
            "a capsule along its z axis, `size` = radius, segment length (m)",
        ),
    ] {
        define(
            &mut o,
            &format!("COFREE_OBJECT_{name}"),
            format!("{code}u"),
            &format!("Held-object `kind`: {doc}."),
        );
    }
    define(
        &mut o,
        "COFREE_OBJECTS_FLAG_JOINED",
        format!("{OBJECTS_FLAG_JOINED}u"),
        "Held-object flag: the two objects are the two grasps of one object (or a cap on its pen).",
    );
    define(
        &mut o,
        "COFREE_MAX_OBJECT_EXTENT_M",
        format!("{MAX_OBJECT_EXTENT_M:?}f"),
        "Largest held-object dimension and tool-frame offset (m).",
    );
    o.push_str("\n/** Gate state codes (`state` of the status). */\n");
    for s in GATE_STATES {
        let _ = writeln!(
            o,
            "#define COFREE_STATE_{} {}u",
            gate_state_name(s).to_uppercase(),
            gate_state_code(s)
        );
    }
    o.push_str("\n/** Decision reason codes (`reason` of the status). */\n");
    for r in REASONS {
        let _ = writeln!(
            o,
            "#define COFREE_REASON_{} {}u",
            reason_name(r).to_uppercase(),
            reason_code(r)
        );
    }
    o.push_str(
        "\n/** Chunk rejection numbers (`last_rejection`; `rejected_by_reason[n - 1]`). */\n",
    );
    for (i, code) in Rejection::CODES.iter().enumerate() {
        let _ = writeln!(
            o,
            "#define COFREE_REJECTION_{} {}u",
            code.to_uppercase(),
            i + 1
        );
    }
    o.push('\n');
    c_struct(&mut o, &CHUNK);
    c_struct(&mut o, &STATUS);
    c_struct(&mut o, &OBJECTS);
    o.push_str("#endif /* COFREE_WIRE_H */\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn header_path() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(C_HEADER_PATH)
    }

    #[test]
    fn c_header_is_the_committed_one() {
        let want = c_header();
        let path = header_path();
        if std::env::var_os("COFREE_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
        }
        let got = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            got == want,
            "{} is not what cheader.rs generates: run `COFREE_BLESS=1 cargo test -p cofree-wire c_header`",
            path.display()
        );
    }

    /// Compiles a C program against the header (its static assertions check every offset,
    /// the sizes and alignments) that fills a chunk and prints its bytes, and compares them
    /// with the Rust payload's bytes: the same layout at both ends.
    #[test]
    fn c_header_compiles_and_matches_the_rust_bytes() {
        let dir = std::env::temp_dir().join(format!("cofree-cheader-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let src = dir.join("t.c");
        std::fs::write(
            &src,
            r#"#include <stdio.h>
#include <string.h>
#include "cofree_wire.h"
int main(void) {
    static CofreeActionChunk c;
    memset(&c, 0, sizeof c);
    c.magic = COFREE_CHUNK_MAGIC; c.version = COFREE_PROTOCOL_VERSION; c.seq = 7;
    c.stamp = 1.5; c.task_id = 2; c.mode = COFREE_MODE_JOINT; c.horizon = 16; c.beams = 1;
    c.dt = 1.0f / 30.0f; c.width = COFREE_ACTION_WIDTH; c.actions[0][3][5] = 0.25f;
    c.z_dim = 3; c.session = 9; c.z[2] = -1.0f;
    const unsigned char *p = (const unsigned char *)&c;
    for (size_t i = 0; i < sizeof c; i++) printf("%02x", p[i]);
    return 0;
}
"#,
        )
        .unwrap();
        let include = header_path().parent().unwrap().to_path_buf();
        let exe = dir.join("t");
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let status = std::process::Command::new(&cc)
            .args(["-std=c11", "-Wall", "-Werror", "-I"])
            .arg(&include)
            .arg(&src)
            .arg("-o")
            .arg(&exe)
            .status()
            .unwrap_or_else(|e| panic!("{cc}: {e} (a C compiler is needed; set CC)"));
        assert!(status.success(), "the header does not compile");
        let out = std::process::Command::new(&exe).output().unwrap();
        let hex = String::from_utf8(out.stdout).unwrap();
        let mut c = crate::ChunkPayload::ZEROED;
        c.magic = CHUNK_MAGIC;
        c.version = PROTOCOL_VERSION;
        c.seq = 7;
        c.stamp = 1.5;
        c.task_id = 2;
        c.mode = MODE_JOINT;
        c.horizon = 16;
        c.beams = 1;
        c.dt = 1.0 / 30.0;
        c.width = ACTION_WIDTH as u32;
        c.actions[0][3][5] = 0.25;
        c.z_dim = 3;
        c.session = 9;
        c.z[2] = -1.0;
        // SAFETY: the payload is `#[repr(C)]` plain old data without implicit padding (the
        // layout tests check that its fields cover every byte), so all its bytes are
        // initialized; the slice lives no longer than `c`.
        #[allow(unsafe_code)]
        let bytes = unsafe {
            std::slice::from_raw_parts(
                (&raw const c).cast::<u8>(),
                std::mem::size_of::<crate::ChunkPayload>(),
            )
        };
        let want: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex.len(), want.len());
        assert!(hex == want, "the C and the Rust chunk bytes differ");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
