//! cargo-fuzz target: chunk payload validation (input format: `tests/fuzzing/chunk.rs`).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzzing/mod.rs"]
mod fuzzing;

use std::sync::OnceLock;

use cofree_daemon::ipc::ChunkPayload;
use libfuzzer_sys::fuzz_target;

static BASE: OnceLock<Box<ChunkPayload>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let base = BASE.get_or_init(|| {
        ChunkPayload::from_chunk(&fuzzing::chunk::base_chunk())
            .unwrap_or_else(|r| panic!("base chunk: {r}"))
    });
    if let Err(why) = fuzzing::chunk::check_bytes(base, data) {
        panic!("{why}");
    }
});
