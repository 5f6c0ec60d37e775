//! Fuzzing on the stable toolchain: the chunk validation, the PiPER feedback decoder and the
//! configuration parser, each fed structure-aware mutations of valid inputs under a budget
//! (`COFREE_FUZZ_EXECS`, `COFREE_FUZZ_SECS`, `COFREE_FUZZ_SEED`, `COFREE_FUZZ_REPLAY`: see
//! `fuzzing/engine.rs`). Run one target with `cargo test -p cofree-daemon --test fuzz -- chunk`.

mod fuzzing;

use std::path::Path;

use fuzzing::chunk::ChunkTarget;
use fuzzing::config::ConfigTarget;
use fuzzing::engine::{Budget, run};
use fuzzing::feedback::FeedbackTarget;

#[test]
fn chunk_validation() {
    let report = run(ChunkTarget::new(), &Budget::from_env());
    assert!(report.execs > 0 || std::env::var_os("COFREE_FUZZ_CORPUS").is_some());
}

#[test]
fn feedback_decoder() {
    let report = run(FeedbackTarget::default(), &Budget::from_env());
    assert!(report.execs > 0 || std::env::var_os("COFREE_FUZZ_CORPUS").is_some());
}

#[test]
fn config_parser() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/risk_estimator.onnx");
    assert!(model.is_file(), "{} missing", model.display());
    let report = run(ConfigTarget::new(model), &Budget::from_env());
    assert!(report.execs > 0 || std::env::var_os("COFREE_FUZZ_CORPUS").is_some());
}
