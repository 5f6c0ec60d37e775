//! cargo-fuzz target: daemon configuration parse + validate (input: TOML text).
#![no_main]

#[allow(dead_code)]
#[path = "../../crates/cofree-daemon/tests/fuzz/mod.rs"]
mod fuzz;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = fuzz::config::check_bytes(data) {
        panic!("{why}");
    }
});
