//! cargo-fuzz target: chunk payload validation (input format: `tests/fuzz/chunk.rs`).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzz/mod.rs"]
mod fuzz;

use std::sync::OnceLock;

use cofree_daemon::ipc::ChunkPayload;
use libfuzzer_sys::fuzz_target;

static BASE: OnceLock<Box<ChunkPayload>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let base = BASE.get_or_init(|| {
        ChunkPayload::from_chunk(&fuzz::chunk::base_chunk()).unwrap_or_else(|r| panic!("base chunk: {r}"))
    });
    if let Err(why) = fuzz::chunk::check_bytes(base, data) {
        panic!("{why}");
    }
});
