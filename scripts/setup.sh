#!/usr/bin/env bash
# Installs what CoFree needs on a Debian machine and builds it: system packages, a Python
# virtual environment in .venv with the `cofree` package (built from crates/cofree-py) and
# ruff (the Python linter and formatter), and the release binaries. `--train` also installs
# the estimator-training extra (PyTorch, ~3 GB), `--ray` the Ray extra (`cofree-datagen
# --ray`), `--lerobot` LeRobot for `cofree.lerobot` (docs/lerobot.md; beside the training
# extra's torch with --train). `--no-release` skips the release build and builds the Python
# extension with the test profile
# (scripts/test.sh builds and tests the test profile's binaries; scripts/demo.sh, the service
# and the benchmarks use the release ones): what CI does, so that it compiles each tree once.
# Safe to run again.
set -euo pipefail
extras=test
release=1
lerobot=0
for a in "$@"; do
    case "$a" in
        --train) extras="$extras,train" ;;
        --ray) extras="$extras,ray" ;;
        --lerobot) lerobot=1 ;;
        --no-release) release=0 ;;
        *) echo "setup: unknown option $a (known: --train, --ray, --lerobot, --no-release)" >&2; exit 2 ;;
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
# --no-release (CI): the native module with the test profile too (optimized, no LTO), which
# shares most dependency builds with the test build instead of a thin-LTO release build
if [ "$release" = 0 ]; then export MATURIN_PEP517_ARGS="--profile dev"; fi
.venv/bin/python -m pip install -q "./crates/cofree-py[$extras]"
if [ "$lerobot" = 1 ]; then
    # lerobot 0.4.4 pins torch < 2.11 (and torchvision < 0.26): resolving it would replace
    # the train extra's newer torch, which the training tests need. So lerobot goes in with
    # --no-deps, after what importing lerobot.policies (ACT, the processors, the factory)
    # needs, and any torch already here is held where it is (a constraint); without one,
    # torchvision brings a current torch. Its other dependencies (wandb, rerun-sdk, opencv, pynput,
    # torchcodec, ...) serve training, recording and robots, not running a policy.
    keep=$(mktemp)
    .venv/bin/python -c "import torch; print('torch==' + torch.__version__.split('+')[0])" >"$keep" 2>/dev/null || :
    .venv/bin/python -m pip install -q -c "$keep" torchvision "draccus==0.10.0" "einops>=0.8,<0.9" \
        "huggingface-hub>=0.34.2,<0.36" "safetensors>=0.4" "datasets>=4,<5" "accelerate>=1.10,<2" \
        "imageio>=2.34,<3" "diffusers>=0.27.2,<0.36" "pyserial>=3.5,<4" "deepdiff>=7.0.1,<9" "av>=15,<16" \
        "gymnasium>=1.1.1,<2"
    .venv/bin/python -m pip install -q --no-deps "lerobot==0.4.4"
    rm -f "$keep"
fi
# the version scripts/test.sh expects (settings: ruff.toml)
.venv/bin/python -m pip install -q "ruff==0.17.7"
if [ "$release" = 1 ]; then
    cargo build --release -q --workspace --exclude cofree-py --exclude cofree-hack
    echo "setup: done (.venv, target/release)"
else
    echo "setup: done (.venv; no release build)"
fi
