//! Fuzzing on the stable toolchain: the chunk validation, the PiPER feedback decoder and the
//! configuration parser, each fed structure-aware mutations of valid inputs under a budget
//! (`COFREE_FUZZ_EXECS`, `COFREE_FUZZ_SECS`, `COFREE_FUZZ_SEED`, `COFREE_FUZZ_REPLAY`: see
//! `fuzz/engine.rs`). Run one target with `cargo test -p cofree-daemon --test fuzz -- chunk`.

mod fuzz;

use std::path::Path;

use fuzz::chunk::ChunkTarget;
use fuzz::config::ConfigTarget;
use fuzz::engine::{Budget, run};
use fuzz::feedback::FeedbackTarget;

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
