//! cargo-fuzz target: daemon configuration parse + validate (input: TOML text).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzzing/mod.rs"]
mod fuzzing;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = fuzzing::config::check_bytes(data) {
        panic!("{why}");
    }
});
