#!/usr/bin/env bash
# Runs every test: the Rust workspace (unit, property, cross-check and end-to-end tests)
# and the Python package's pytest suite. Run scripts/setup.sh first.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || scripts/setup.sh
cargo test -q --workspace --exclude cofree-py
.venv/bin/python -m pytest -q crates/cofree-py/tests
