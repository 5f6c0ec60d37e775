# Shared by run.sh (the SocketCAN test) and deb.sh (the Debian package in a systemd guest):
# QEMU, the Debian kernel package and its unpacked tree, cached under target/qemu/. Sourced,
# not run. Sets ROOT, WORK, SUDO, KVER, VMLINUZ, MODDIR, BUSYBOX and the functions log, fetch.
# Environment: COFREE_QEMU_KERNEL (default 6.1.0-58-amd64).

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
WORK="$ROOT/target/qemu"
SUDO=""
[ "$(id -u)" = 0 ] || SUDO=sudo
KVER=${COFREE_QEMU_KERNEL:-}
if ! apt-cache show linux-image-amd64 >/dev/null 2>&1 && ! ls "$WORK"/debs/linux-image-*.deb >/dev/null 2>&1; then
    $SUDO apt-get update -qq || true   # a fresh machine may have no package lists yet
fi
if [ -z "$KVER" ]; then
    # the tested kernel if the archive still has it, else the one linux-image-amd64 pulls in
    if apt-cache show linux-image-6.1.0-58-amd64 >/dev/null 2>&1 || ls "$WORK"/debs/linux-image-6.1.0-58-amd64_*.deb >/dev/null 2>&1; then
        KVER=6.1.0-58-amd64
    else
        KVER=$(apt-cache depends linux-image-amd64 2>/dev/null | sed -n 's/.*Depends: linux-image-\(.*\)$/\1/p' | head -n1)
        [ -n "$KVER" ] || { echo "qemu-test: no Debian kernel package found (apt-get update?)" >&2; exit 2; }
    fi
fi

log() { echo "${QEMU_TEST_NAME:-qemu-test}: $*" >&2; }

# 1. QEMU.
if ! command -v qemu-system-x86_64 >/dev/null; then
    log "installing qemu-system-x86"
    $SUDO apt-get install -y --no-install-recommends qemu-system-x86 ||
        { $SUDO apt-get update && $SUDO apt-get install -y --no-install-recommends qemu-system-x86; }
fi

# 2. Kernel and busybox packages (cached).
mkdir -p "$WORK/debs"
fetch() { # package -> path of its .deb in the cache
    local deb
    deb=$(ls "$WORK/debs/$1"_*.deb 2>/dev/null | head -n1 || true)
    if [ -z "$deb" ]; then
        log "downloading $1"
        (cd "$WORK/debs" && apt-get download "$1" >&2)
        deb=$(ls "$WORK/debs/$1"_*.deb | head -n1)
    fi
    echo "$deb"
}
KDEB=$(fetch "linux-image-$KVER")
BDEB=$(fetch busybox-static)
[ -d "$WORK/kernel-$KVER" ] || { dpkg-deb -x "$KDEB" "$WORK/kernel-$KVER.tmp" && mv "$WORK/kernel-$KVER.tmp" "$WORK/kernel-$KVER"; }
[ -d "$WORK/busybox" ] || { dpkg-deb -x "$BDEB" "$WORK/busybox.tmp" && mv "$WORK/busybox.tmp" "$WORK/busybox"; }
BUSYBOX="$WORK/busybox/bin/busybox"
VMLINUZ="$WORK/kernel-$KVER/boot/vmlinuz-$KVER"
MODDIR="$WORK/kernel-$KVER/lib/modules/$KVER/kernel"
[ -x "$BUSYBOX" ] && [ -f "$VMLINUZ" ] || { log "unpacked packages incomplete: rm -rf $WORK and retry"; exit 2; }

