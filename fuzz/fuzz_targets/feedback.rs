//! cargo-fuzz target: PiPER feedback decoder, driver dispatch and firmware-side encoders
//! (input format: `tests/fuzzing/feedback.rs`).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzzing/mod.rs"]
mod fuzzing;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = fuzzing::feedback::check_bytes(data) {
        panic!("{why}");
    }
});
