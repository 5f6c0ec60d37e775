#!/usr/bin/env bash
# Runs every check and test: rustfmt, clippy, ruff (lint and format) and mypy, the Rust workspace
# (unit, property, cross-check and end-to-end tests, the learned estimator on the shipped
# model), the Python package's pytest suite, the estimator-training suite when the `train`
# extra is installed (`scripts/setup.sh --train`), the SocketCAN end-to-end test in a
# QEMU guest, and the Debian package installed and started in a systemd QEMU guest. Run scripts/setup.sh first.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ] || [ ! -x .venv/bin/ruff ]; then scripts/setup.sh; fi
# the ONNX Runtime library that the onnxruntime wheel ships (ort loads it at run time)
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
    ORT_DYLIB_PATH=$(.venv/bin/python -c 'import glob, os, onnxruntime as o; print(sorted(glob.glob(os.path.join(os.path.dirname(o.__file__), "capi", "libonnxruntime.so*")))[-1])')
    export ORT_DYLIB_PATH
fi
# Rust format (the lints run inside the test build below)
cargo fmt --all --check
# Python lint and format of the whole repository (ruff.toml)
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# the Python package type-checks against its own stubs (crates/cofree-py/pyproject.toml, [tool.mypy])
(cd crates/cofree-py && ../../.venv/bin/python -m mypy)

# Rust lints (clippy.toml, the workspace's [lints]; warnings are errors) in the test build
# itself: clippy-driver is rustc with clippy's lints, here the compiler of the workspace's own
# crates (cargo passes dependencies to plain rustc), so the dependency tree compiles once for
# lints and tests, where `cargo clippy` would check all of it a second time. CLIPPY_ARGS is
# how `cargo clippy -- -D warnings` hands its arguments to the driver. The same lints as
# `cargo clippy --workspace --all-targets -- -D warnings`.
driver=$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver || :)
[ -n "$driver" ] || { echo "test: clippy-driver not found (rustup component add clippy)" >&2; exit 1; }
export RUSTC_WORKSPACE_WRAPPER="$driver" CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
# CLIPPY_ARGS is clippy's own internal format: a clippy that took its arguments another way
# would let every lint pass silently. So a scratch crate with one lint warning must fail to
# build under the same settings, and name the lint.
guard=$(mktemp -d)
mkdir -p "$guard/src"
printf '[package]\nname = "lint-guard"\nversion = "0.0.0"\nedition = "2024"\n[workspace]\n' >"$guard/Cargo.toml"
printf 'fn main() {\n    let v: Vec<u8> = Vec::new();\n    if v.len() == 0 {}\n}\n' >"$guard/src/main.rs"
if out=$(cargo build -q --manifest-path "$guard/Cargo.toml" --target-dir "$guard/target" 2>&1) \
    || ! grep -q "len.zero" <<<"$out"; then
    echo "test: clippy-driver did not fail a build on a lint warning (CLIPPY_ARGS is not how this clippy takes -D warnings):" >&2
    echo "$out" >&2
    exit 1
fi
rm -rf "$guard"
# pyo3's build configuration as maturin wrote it for the Python extension (scripts/setup.sh):
# the same for this build, so that the extension's dependency builds are this build's too
# (crates/cofree-hack gives both builds one feature set); without it pyo3 finds the
# interpreter itself and only pyo3 and what uses it build again
for f in target/maturin/pyo3-config-*.txt; do
    if [ -f "$f" ]; then export PYO3_CONFIG_FILE="$PWD/$f"; fi
done
# One cargo invocation, one feature resolution: the libraries and their unit tests, the
# binaries, the integration tests, the examples (built: the end-to-end tests run them), the
# criterion benches (`test = true`: each benchmark once) and the doctests. cofree-py is
# built, and linted, with the rest; its tests are the pytest suite. The fuzz targets (chunk
# validation, PiPER feedback decoder, config parser) run in it for 8 s each (README,
# "Fuzzing").
COFREE_FUZZ_SECS=8 cargo test -q --workspace
unset RUSTC_WORKSPACE_WRAPPER CLIPPY_ARGS PYO3_CONFIG_FILE
# the end-to-end tests run the binaries and examples that build just made (test profile:
# optimized, with debug assertions), whatever an older release build left in target/release
export COFREE_BIN_DIR="$PWD/target/debug"
.venv/bin/python -m pytest -q crates/cofree-py/tests tests/e2e
if .venv/bin/python -c 'import torch' 2>/dev/null; then
    .venv/bin/python -m pytest -q crates/cofree-py/tests_train
else
    echo "test: torch not installed (scripts/setup.sh --train): estimator-training tests not run"
fi
# the real SocketCAN backend against the simulated firmware, in a QEMU guest whose kernel
# has CAN (this kernel may not); then the Debian package (cargo-deb, from the test build's
# binaries) installed in a systemd guest and its service started up to READY=1.
# COFREE_SKIP_QEMU=1 skips both
if [ -z "${COFREE_SKIP_QEMU:-}" ]; then
    COFREE_QEMU_NO_BUILD=1 tests/qemu/run.sh
    tests/qemu/deb.sh
else
    echo "test: COFREE_SKIP_QEMU set: SocketCAN and Debian package tests in QEMU not run"
fi
