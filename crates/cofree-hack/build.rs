//! Empty: cargo builds a package's build-dependencies only when it has a build script, and
//! this package's build-dependencies unify the host crates' features.

fn main() {}
