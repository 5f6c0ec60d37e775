#!/usr/bin/env bash
# Builds the Debian package, target/debian/cofree_<version>-1_amd64.deb (binaries stripped;
# their debug information in cofree-dbgsym_<version>-1_amd64.ddeb beside it), with cargo-deb (the
# [package.metadata.deb] table of crates/cofree-daemon/Cargo.toml): cofreed, cofree-simpiper,
# the systemd units, the sysusers and tmpfiles entries, the CAN bring-up files, the configs in
# /etc/cofree, the shipped estimator and the ONNX Runtime library from the onnxruntime wheel.
#
# Usage: scripts/build-deb.sh [--profile release|dev]   (default release)
#   --profile dev packages the test profile's binaries (optimized, with debug assertions):
#   what scripts/test.sh does, so that CI does not compile the tree a fourth time.
# Needs scripts/setup.sh first (the venv's onnxruntime) or ORT_DYLIB_PATH; installs cargo-deb
# (pinned) if it is missing. Prints the path of the package.
set -euo pipefail
cd "$(dirname "$0")/.."
profile=release
while [ $# -gt 0 ]; do
    case "$1" in
        --profile) profile=$2; shift 2 ;;
        *) echo "build-deb: unknown option $1 (known: --profile release|dev)" >&2; exit 2 ;;
    esac
done
CARGO_DEB_VERSION=3.8.0
if ! cargo deb --version 2>/dev/null | grep -q "$CARGO_DEB_VERSION"; then
    echo "build-deb: installing cargo-deb $CARGO_DEB_VERSION" >&2
    cargo install -q --locked "cargo-deb@$CARGO_DEB_VERSION"
fi
ort=${ORT_DYLIB_PATH:-}
if [ -z "$ort" ]; then
    ort=$(.venv/bin/python -c 'import glob, os, onnxruntime as o; print(sorted(glob.glob(os.path.join(os.path.dirname(o.__file__), "capi", "libonnxruntime.so*")))[-1])') ||
        { echo "build-deb: no ONNX Runtime library: run scripts/setup.sh or set ORT_DYLIB_PATH" >&2; exit 1; }
fi
mkdir -p target/deb-stage
cp -L "$ort" target/deb-stage/libonnxruntime.so
build=()
if [ "$profile" = dev ]; then
    # the binaries the test build made (`cargo test --workspace`): a `cargo build -p` here would
    # compile the tree again with this package's features alone
    for b in cofreed cofree-simpiper; do
        [ -x "target/debug/$b" ] || { echo "build-deb: target/debug/$b missing (cargo test --workspace first)" >&2; exit 1; }
    done
    build=(--no-build)
fi
# --dbgsym: the profiles keep line tables (backtraces), which cargo-deb would otherwise ship in
# the binaries (release cofreed 58 MB instead of 11 MB); they go in the -dbgsym package
out=$(cargo deb -q -p cofree-daemon --profile "$profile" --deb-revision 1 --dbgsym "${build[@]}")
echo "$out" | grep '\.deb$'
