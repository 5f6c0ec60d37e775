#!/usr/bin/env bash
# Builds the distributable wheel and the sdist of cofree-py: manylinux_2_28 (runs on glibc 2.28 and
# later), abi3 (one wheel for CPython >= 3.11), stripped; zig links it against the old glibc
# symbol versions, so it builds on any newer distribution without a manylinux container.
# Output: dist/ (or the directory given). Needs scripts/setup.sh first (the venv, cargo).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-dist}
.venv/bin/python -m pip install -q "maturin>=1.16,<2" "ziglang>=0.12,<0.14"
# maturin finds zig through `python -m ziglang` of the interpreter on PATH
PATH="$PWD/.venv/bin:$PATH" .venv/bin/maturin build --release --zig -m crates/cofree-py/Cargo.toml -o "$out"
# the source distribution (the workspace crates and the robot model they embed)
.venv/bin/maturin sdist -m crates/cofree-py/Cargo.toml -o "$out"
ls -l "$out"/cofree_py-*
