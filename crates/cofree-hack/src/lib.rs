//! No code: the dependency table of `Cargo.toml` is the crate (see there).
