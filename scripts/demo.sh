#!/usr/bin/env bash
# The quick start: sets everything up (scripts/setup.sh), then runs the product on the
# simulated robot. `cofreed` starts with the shipped ONNX estimator and two simulated PiPER
# firmwares (configs/sim.toml); a stand-in VLA process (`python -m cofree.vla_demo`) publishes
# action chunks over iceoryx2 that drive the tools into each other; the daemon gates them,
# logs every decision to MCAP, and at the end `cofreed inspect` summarizes the log.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
DURATION=${COFREE_DEMO_SECONDS:-20}
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
    ORT_DYLIB_PATH=$(.venv/bin/python -c 'import glob, os, onnxruntime as o; print(sorted(glob.glob(os.path.join(os.path.dirname(o.__file__), "capi", "libonnxruntime.so*")))[-1])')
    export ORT_DYLIB_PATH
fi
LOGS=target/cofree-logs
rm -rf "$LOGS"
target/release/cofreed check-config configs/sim.toml
target/release/cofreed run --config configs/sim.toml 2> target/cofreed-demo.log &
DAEMON=$!
trap 'kill -TERM $DAEMON 2>/dev/null || true' EXIT
sleep 1.5
.venv/bin/python -m cofree.vla_demo --duration "$DURATION"
kill -TERM $DAEMON
wait $DAEMON
trap - EXIT
echo
echo "== cofreed inspect $LOGS (daemon output: target/cofreed-demo.log)"
target/release/cofreed inspect "$LOGS"
