//! cargo-fuzz target: PiPER feedback decoder, driver dispatch and firmware-side encoders
//! (input format: `tests/fuzz/feedback.rs`).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzz/mod.rs"]
mod fuzz;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = fuzz::feedback::check_bytes(data) {
        panic!("{why}");
    }
});
