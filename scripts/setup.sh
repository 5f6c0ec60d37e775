#!/usr/bin/env bash
# Installs what CoFree needs on a Debian machine and builds it: system packages, a Python
# virtual environment in .venv with the `cofree` package (built from crates/cofree-py) and
# ruff (the Python linter and formatter), and the release binaries. `--train` also installs
# the estimator-training extra (PyTorch, ~3 GB), `--ray` the Ray extra (`cofree-datagen
# --ray`). `--no-release` skips the release build
# (scripts/test.sh builds and tests the test profile's binaries; scripts/demo.sh, the service
# and the benchmarks use the release ones): what CI does, so that it compiles each tree once.
# Safe to run again.
set -euo pipefail
extras=test
release=1
for a in "$@"; do
    case "$a" in
        --train) extras="$extras,train" ;;
        --ray) extras="$extras,ray" ;;
        --no-release) release=0 ;;
        *) echo "setup: unknown option $a (known: --train, --ray, --no-release)" >&2; exit 2 ;;
    esac
done
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    need=()
    for p in build-essential pkg-config python3-venv; do
        dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
    done
    if [ ${#need[@]} -gt 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
    fi
fi
command -v cargo >/dev/null || { echo "setup: cargo (Rust >= 1.92) is required: https://rustup.rs" >&2; exit 1; }
# rustfmt and clippy for scripts/test.sh (part of rustup's default profile; added if missing)
if command -v rustup >/dev/null; then rustup component add rustfmt clippy >/dev/null 2>&1 || true; fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "./crates/cofree-py[$extras]"
# the version scripts/test.sh expects (settings: ruff.toml)
.venv/bin/python -m pip install -q "ruff==0.17.7"
if [ "$release" = 1 ]; then
    cargo build --release -q --workspace --exclude cofree-py
    echo "setup: done (.venv, target/release)"
else
    echo "setup: done (.venv; no release build)"
fi
