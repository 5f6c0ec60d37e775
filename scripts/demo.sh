#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs the main job on the simulated dual PiPER:
# a policy stand-in drives both arms into each other while the control step gates it,
# once per ablation variant, and prints what each one did.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo run --release -q -p cofree-core --example demo
