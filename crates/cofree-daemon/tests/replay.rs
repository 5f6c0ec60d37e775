//! The committed decision log (`tests/data/replay/demo.mcap`: 350 cycles of the demo on the
//! simulated arms with the shipped estimator: blocks, recovery and resumes) replays with
//! zero differences: every decision and command of the control step, bit for bit. A change
//! that alters behaviour, even in the last bit of a risk, fails here; record the log again
//! (README, "Replaying a log") only for a change meant to alter behaviour.

use std::path::{Path, PathBuf};

use cofree_daemon::service;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
#[allow(unsafe_code)]
fn the_committed_log_replays_bit_for_bit() {
    if std::env::var_os("ORT_DYLIB_PATH").is_none_or(|p| p.is_empty()) {
        let lib = cofree_core::risk::venv_runtime(&root().join(".venv")).unwrap_or_else(|| {
            panic!("no ONNX Runtime library: set ORT_DYLIB_PATH or run scripts/setup.sh")
        });
        // SAFETY: set before any thread of this test binary reads the environment.
        unsafe { std::env::set_var("ORT_DYLIB_PATH", lib) };
    }
    let data = root().join("tests/data/replay");
    let rep = service::replay(&data.join("demo.mcap"), Some(&data.join("sim.toml"))).unwrap();
    assert_eq!(rep.cycles, 350);
    assert_eq!(rep.unmatched, 0);
    assert!(!rep.truncated);
    if let Some(d) = rep.differences.first() {
        panic!(
            "{} of {} cycles differ; first at cycle {}: {}\nlogged:   {}\nreplayed: {}",
            rep.differences.len(),
            rep.cycles,
            d.cycle,
            d.what,
            d.logged,
            d.replayed
        );
    }
}
