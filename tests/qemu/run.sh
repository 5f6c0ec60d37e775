#!/usr/bin/env bash
# End-to-end test of the SocketCAN backend on a real kernel CAN stack, in a QEMU guest
# (the build machine's kernel has no AF_CAN). See tests/qemu/README.md.
#
# Boots a Debian kernel with an initramfs of busybox, the CAN modules (can, can-raw, can-dev,
# vcan), the release binaries cofree-simpiper and can_selftest and their glibc libraries;
# the guest creates vcan0 by netlink, runs the simulated PiPER and the self-test against it,
# prints the self-test's JSON and powers off. Exits non-zero when a check fails.
#
# Idempotent: downloads and unpacked packages are cached under target/qemu/.
# Environment: COFREE_QEMU_KERNEL (default 6.1.0-58-amd64), COFREE_QEMU_TIMEOUT (s, 300),
# COFREE_QEMU_NO_BUILD=1 to use the binaries already built, from $COFREE_BIN_DIR (default
# target/release; scripts/test.sh: the test build's target/debug), COFREE_QEMU_SIM_ARGS
# for extra cofree-simpiper arguments (e.g. "--fault refuse-enable": the test must fail).
set -euo pipefail

T0=$(date +%s.%N)
QEMU_TEST_NAME=qemu-test
# shellcheck source=tests/qemu/common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"
TIMEOUT=${COFREE_QEMU_TIMEOUT:-300}

# 3. The binaries.
if [ "${COFREE_QEMU_NO_BUILD:-0}" != 1 ]; then
    log "building release binaries"
    (cd "$ROOT" && cargo build --release -p cofree-daemon --bin cofree-simpiper --example can_selftest)
fi
BIN="$ROOT/target/release"
[ "${COFREE_QEMU_NO_BUILD:-0}" = 1 ] && BIN="${COFREE_BIN_DIR:-$BIN}"
SIM="$BIN/cofree-simpiper"
CLIENT="$BIN/examples/can_selftest"
[ -x "$SIM" ] && [ -x "$CLIENT" ] || { log "missing $SIM or $CLIENT"; exit 2; }

# 4. The initramfs.
T_BUILD=$(date +%s.%N)
IR="$WORK/initramfs"
rm -rf "$IR"
mkdir -p "$IR"/{bin,proc,sys,dev,tmp,lib/modules}
cp "$BUSYBOX" "$IR/bin/busybox"
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
    name=$(basename "$m")
    if [ -f "$MODDIR/$m" ]; then
        cp "$MODDIR/$m" "$IR/lib/modules/$name"
    elif [ -f "$MODDIR/$m.xz" ]; then
        xz -dc "$MODDIR/$m.xz" >"$IR/lib/modules/$name"
    elif [ -f "$MODDIR/$m.zst" ]; then
        zstd -qdc "$MODDIR/$m.zst" >"$IR/lib/modules/$name"
    else
        log "kernel module $m not found under $MODDIR"; exit 2
    fi
done
for bin in "$SIM" "$CLIENT"; do
    cp "$bin" "$IR/bin/"
    strip "$IR/bin/$(basename "$bin")" 2>/dev/null || true
    # Every library path ldd prints (including the loader), copied to the same path.
    for lib in $(ldd "$bin" | grep -o '/[^ ]*'); do
        mkdir -p "$IR$(dirname "$lib")"
        cp -L "$lib" "$IR$lib"
    done
done
cat >"$IR/init" <<'EOF'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mount -t tmpfs tmp /tmp
for m in can can-raw can-dev vcan; do
    insmod /lib/modules/$m.ko || echo "COFREE: insmod $m failed"
done
mkfifo /tmp/simctl
# The simulator creates vcan0 by netlink (busybox ip cannot make a vcan).
cofree-simpiper --iface vcan0 --create-vcan --control /tmp/simctl --duration 60 $(cat /sim_args) 2>/tmp/sim.err &
SIM=$!
i=0
while [ ! -e /sys/class/net/vcan0 ] && [ $i -lt 100 ]; do sleep 0.05; i=$((i+1)); done
ip link show vcan0 || echo "COFREE: vcan0 missing"
t0=$(cat /proc/uptime)
can_selftest --iface vcan0 --sim-control /tmp/simctl >/tmp/result.json 2>/tmp/client.err
rc=$?
t1=$(cat /proc/uptime)
kill $SIM 2>/dev/null
sleep 0.2
echo "COFREE_CLIENT_STDERR_BEGIN"; cat /tmp/client.err
echo "COFREE_SIM_STDERR_BEGIN"; cat /tmp/sim.err
echo "COFREE_UPTIME_BEFORE_AFTER $t0 / $t1"
echo "COFREE_RESULT $(cat /tmp/result.json)"
echo "COFREE_RC=$rc"
poweroff -f
EOF
chmod +x "$IR/init"
# Extra simulator arguments, e.g. COFREE_QEMU_SIM_ARGS="--fault refuse-enable" to see a failure.
echo "${COFREE_QEMU_SIM_ARGS:-}" >"$IR/sim_args"
(cd "$IR" && find . | "$BUSYBOX" cpio -o -H newc 2>/dev/null | gzip -1 >"$WORK/initrd.gz")
T_BOOT=$(date +%s.%N)

# 5. Boot.
log "booting $KVER (TCG)"
set +e
timeout "$TIMEOUT" qemu-system-x86_64 -accel tcg -cpu max -m 512 -nographic -no-reboot \
    -kernel "$VMLINUZ" -initrd "$WORK/initrd.gz" \
    -append "console=ttyS0 panic=-1 loglevel=3" -nic none </dev/null | tee "$WORK/console.log"
qrc=${PIPESTATUS[0]}
set -e
T_END=$(date +%s.%N)

rc=$(grep -a -o 'COFREE_RC=[0-9]*' "$WORK/console.log" | tail -n1 | cut -d= -f2)
awk -v a="$T0" -v b="$T_BUILD" -v c="$T_BOOT" -v d="$T_END" 'BEGIN {
    printf "qemu-test: wall %.1f s (prepare %.1f s, initramfs %.1f s, boot+test %.1f s)\n", d-a, b-a, c-b, d-c }' >&2
if [ -z "$rc" ]; then
    log "FAIL: no result from the guest (qemu exit $qrc, console in $WORK/console.log)"
    exit 1
fi
if [ "$rc" != 0 ]; then
    log "FAIL: can_selftest exited $rc (console in $WORK/console.log)"
    exit 1
fi
log "PASS"
