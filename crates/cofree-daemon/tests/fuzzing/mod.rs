//! Fuzz targets shared by the stable harness (`tests/fuzz.rs`) and the cargo-fuzz targets
//! (`fuzz/fuzz_targets/`): each target module has a `check_bytes` entry point over raw bytes
//! and a structure-aware generator for the stable engine.

pub mod chunk;
pub mod config;
pub mod engine;
pub mod feedback;
