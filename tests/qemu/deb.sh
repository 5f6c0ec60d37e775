#!/usr/bin/env bash
# End-to-end test of the Debian package: installs it in a QEMU guest that boots Debian with
# systemd as PID 1, and starts cofreed-sim.service (the daemon on the simulated arms) up to
# READY=1. See tests/qemu/README.md.
#
# The guest: a Debian minbase root file system with systemd (mmdebstrap, the host's suite),
# booted from RAM (the root file system is the initramfs) under TCG, no network. A oneshot unit
# in it runs the checks below, prints them on the serial console and powers off:
#   1. `dpkg -i` of the package succeeds (maintainer scripts included);
#   2. the system user and group `cofree` exist, /tmp/iceoryx2 is root:cofree 2770 and
#      /var/log/cofree cofree:cofree 0750 (sysusers and tmpfiles entries applied);
#   3. no unit was enabled or started by the install;
#   4. `cofreed check-config` accepts both installed configs;
#   5. `systemctl start cofreed-sim` returns (Type=notify: after READY=1) and the unit is active,
#      as the user cofree, with a status text; 3 s later it is still active (watchdog fed);
#   6. `systemctl stop` ends it cleanly and its MCAP log in /var/log/cofree is finalized
#      (`cofreed inspect` reads it).
#
# Usage: tests/qemu/deb.sh [PATH.deb]   (default: scripts/build-deb.sh --profile dev builds it)
# Idempotent: the kernel, the root file system and its cpio are cached under target/qemu/.
# Environment: COFREE_QEMU_KERNEL, COFREE_QEMU_TIMEOUT (s, 400), COFREE_DEB_SUITE (default:
# the host's VERSION_CODENAME).
set -euo pipefail

T0=$(date +%s.%N)
QEMU_TEST_NAME=deb-test
# shellcheck source=tests/qemu/common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"
TIMEOUT=${COFREE_QEMU_TIMEOUT:-400}

# 1. The package.
DEB=${1:-}
if [ -z "$DEB" ]; then
    DEB=$("$ROOT/scripts/build-deb.sh" --profile dev | tail -n1)
fi
[ -f "$DEB" ] || { log "no package at $DEB"; exit 2; }

# 2. The guest's root file system (cached: it changes only with the suite).
for tool in mmdebstrap bsdtar; do
    if ! command -v "$tool" >/dev/null; then
        pkg=$tool
        [ "$tool" = bsdtar ] && pkg=libarchive-tools
        log "installing $pkg"
        $SUDO apt-get install -y -qq --no-install-recommends "$pkg" >/dev/null ||
            { $SUDO apt-get update -qq && $SUDO apt-get install -y -qq --no-install-recommends "$pkg" >/dev/null; }
    fi
done
SUITE=${COFREE_DEB_SUITE:-$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")}
ROOTFS_CPIO="$WORK/rootfs-$SUITE.cpio.gz"
if [ ! -f "$ROOTFS_CPIO" ]; then
    log "building a $SUITE root file system with systemd (mmdebstrap)"
    # the package's dependencies (Depends:) are in it: the guest has no network
    $SUDO mmdebstrap --quiet --variant=minbase --include=systemd-sysv,libstdc++6 \
        --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
        --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
        "$SUITE" "$WORK/rootfs-$SUITE.tar"
    # cpio (newc) straight from the tar, owners kept, without unpacking it as root
    bsdtar --format newc -cf - "@$WORK/rootfs-$SUITE.tar" | gzip -1 >"$ROOTFS_CPIO.tmp"
    mv "$ROOTFS_CPIO.tmp" "$ROOTFS_CPIO"
    rm -f "$WORK/rootfs-$SUITE.tar"
fi

# 3. What the test adds: the package, the check script and the unit that runs it.
T_BUILD=$(date +%s.%N)
OV="$WORK/deb-overlay"
rm -rf "$OV"
mkdir -p "$OV/root" "$OV/usr/local/sbin" "$OV/etc/systemd/system/multi-user.target.wants"
cp "$DEB" "$OV/root/cofree.deb"
cat >"$OV/usr/local/sbin/cofree-deb-test" <<'EOF'
#!/bin/sh
# Runs in the guest (cofree-deb-test.service); every check prints COFREE_CHECK <name> <ok|FAIL>.
exec >/dev/ttyS0 2>&1
rc=0
check() { # check NAME COMMAND...: runs it, records the outcome
    name=$1; shift
    if "$@"; then echo "COFREE_CHECK $name ok"; else echo "COFREE_CHECK $name FAIL"; rc=1; fi
}
echo "COFREE_BEGIN"
check dpkg-install dpkg -i /root/cofree.deb
check user-and-group sh -c 'id -u cofree >/dev/null && getent group cofree >/dev/null'
check iceoryx2-dir sh -c '[ "$(stat -c "%U:%G %a" /tmp/iceoryx2)" = "root:cofree 2770" ]'
check log-dir sh -c '[ "$(stat -c "%U:%G %a" /var/log/cofree)" = "cofree:cofree 750" ]'
check nothing-enabled sh -c '! systemctl -q is-enabled cofreed.service cofreed-sim.service'
check nothing-started sh -c '! systemctl -q is-active cofreed.service cofreed-sim.service'
check check-config-real cofreed check-config /etc/cofree/cofreed.toml
check check-config-sim cofreed check-config /etc/cofree/cofreed-sim.toml
t0=$(cut -d' ' -f1 /proc/uptime)
check start-ready systemctl start cofreed-sim.service
t1=$(cut -d' ' -f1 /proc/uptime)
echo "COFREE_START_S $t0 $t1"
systemctl show -p ActiveState -p SubState -p StatusText -p MainPID -p NRestarts -p User cofreed-sim.service
check active systemctl -q is-active cofreed-sim.service
check runs-as-cofree sh -c '[ "$(stat -c %U /proc/$(systemctl show -P MainPID cofreed-sim.service))" = cofree ]'
sleep 3
check still-active systemctl -q is-active cofreed-sim.service
check no-restarts sh -c '[ "$(systemctl show -P NRestarts cofreed-sim.service)" = 0 ]'
check stop systemctl stop cofreed-sim.service
check stopped-cleanly sh -c '[ "$(systemctl show -P Result cofreed-sim.service)" = success ]'
log=$(ls -t /var/log/cofree/*.mcap 2>/dev/null | head -n1)
echo "COFREE_LOG $log"
check log-finalized sh -c "[ -n '$log' ] && cofreed inspect '$log' >/tmp/inspect.txt"
head -n 20 /tmp/inspect.txt 2>/dev/null
echo "COFREE_JOURNAL_BEGIN"
journalctl -b -u cofreed-sim.service --no-pager -o short-monotonic | tail -n 40
echo "COFREE_RC=$rc"
systemctl poweroff --force --force
EOF
chmod 755 "$OV/usr/local/sbin/cofree-deb-test"
cat >"$OV/etc/systemd/system/cofree-deb-test.service" <<'EOF'
[Unit]
Description=CoFree package test
After=basic.target systemd-sysusers.service systemd-tmpfiles-setup.service
[Service]
Type=oneshot
ExecStart=/usr/local/sbin/cofree-deb-test
[Install]
WantedBy=multi-user.target
EOF
ln -s ../cofree-deb-test.service "$OV/etc/systemd/system/multi-user.target.wants/cofree-deb-test.service"
# a login prompt on the console would only interleave with the test's lines
ln -s /dev/null "$OV/etc/systemd/system/serial-getty@ttyS0.service"
# the kernel unpacks concatenated cpio archives in order: the root file system, then this
(cd "$OV" && bsdtar --format newc --uid 0 --gid 0 -cf - .) | gzip -1 >"$WORK/deb-overlay.cpio.gz"
cat "$ROOTFS_CPIO" "$WORK/deb-overlay.cpio.gz" >"$WORK/deb-initrd.gz"
T_BOOT=$(date +%s.%N)

# 4. Boot: systemd straight from the initramfs (no /etc/initrd-release: it runs as the system's
# init, not in initrd mode).
log "booting $KVER with systemd (TCG)"
set +e
timeout "$TIMEOUT" qemu-system-x86_64 -accel tcg -cpu max -smp 2 -m 2048 -nographic -no-reboot \
    -kernel "$VMLINUZ" -initrd "$WORK/deb-initrd.gz" \
    -append "console=ttyS0 rdinit=/sbin/init panic=-1 loglevel=3 systemd.show_status=error" \
    -nic none </dev/null | tee "$WORK/deb-console.log"
qrc=${PIPESTATUS[0]}
set -e
T_END=$(date +%s.%N)

awk -v a="$T0" -v b="$T_BUILD" -v c="$T_BOOT" -v d="$T_END" 'BEGIN {
    printf "deb-test: wall %.1f s (package and root file system %.1f s, initramfs %.1f s, boot+test %.1f s)\n", d-a, b-a, c-b, d-c }' >&2
rc=$(grep -a -o 'COFREE_RC=[0-9]*' "$WORK/deb-console.log" | tail -n1 | cut -d= -f2)
if [ -z "$rc" ]; then
    log "FAIL: no result from the guest (qemu exit $qrc, console in $WORK/deb-console.log)"
    exit 1
fi
grep -a '^COFREE_CHECK' "$WORK/deb-console.log" >&2
if [ "$rc" != 0 ]; then
    log "FAIL: a check failed (console in $WORK/deb-console.log)"
    exit 1
fi
log "PASS"
