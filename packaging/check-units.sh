#!/usr/bin/env bash
# Checks the packaged units without installing anything:
#  1. cofreed-sim.service is cofreed.service without the CAN parts: their [Service] and
#     [Install] sections are identical once comments, the CAN wait (systemd-networkd-wait-online)
#     and the config file name are set aside;
#  2. `systemd-analyze verify` on both (with a stub in place of /usr/bin/cofreed), where
#     systemd-analyze exists; any message is a failure (unknown keys only warn);
#  3. their exposure, `systemd-analyze security --offline=true` (printed, not judged).
# Usage: packaging/check-units.sh   (exit 0: all checks passed or skipped)
set -euo pipefail
cd "$(dirname "$0")"

section() { # section NAME FILE: the lines of [NAME], without comments and blank lines
    awk -v s="[$1]" '/^\[/ { on = ($0 == s); next } on && !/^[[:space:]]*(#|$)/' "$2"
}
normalize() {
    grep -v '^ExecStartPre=/lib/systemd/systemd-networkd-wait-online ' |
        sed 's#/etc/cofree/cofreed-sim\.toml#/etc/cofree/cofreed.toml#g'
}
fail=0
for s in Service Install; do
    if ! diff -u <(section "$s" cofreed.service | normalize) \
        <(section "$s" cofreed-sim.service | normalize); then
        echo "check-units: [$s] of cofreed-sim.service differs from cofreed.service" >&2
        fail=1
    fi
done
grep -q '^ExecStartPre=/lib/systemd/systemd-networkd-wait-online .*-i can_left:carrier -i can_right:carrier' \
    cofreed.service || { echo "check-units: cofreed.service does not wait for both links" >&2; fail=1; }
for d in can_left can_right; do
    for k in BindsTo After; do
        grep -q "^$k=.*sys-subsystem-net-devices-$d\.device" cofreed.service ||
            { echo "check-units: cofreed.service lacks $k= on $d" >&2; fail=1; }
    done
    grep -q "^Name=$d\$" "networkd/80-$d.network" ||
        { echo "check-units: networkd/80-$d.network does not match $d" >&2; fail=1; }
    grep -q "^interface = \"$d\"\$" cofreed.toml ||
        { echo "check-units: cofreed.toml does not use $d" >&2; fail=1; }
done

if command -v systemd-analyze >/dev/null; then
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    printf '#!/bin/sh\nexit 0\n' >"$tmp/cofreed"
    chmod +x "$tmp/cofreed"
    for u in cofreed cofreed-sim; do
        sed "s#/usr/bin/cofreed#$tmp/cofreed#g" "$u.service" >"$tmp/$u.service"
    done
    out=$(cd "$tmp" && systemd-analyze verify ./cofreed.service ./cofreed-sim.service 2>&1) || fail=1
    if [ -n "$out" ]; then
        echo "$out" >&2
        fail=1
    fi
    for u in cofreed cofreed-sim; do
        systemd-analyze security --offline=true "$tmp/$u.service" 2>/dev/null | tail -n 1 || true
    done
else
    echo "check-units: systemd-analyze not found, verify skipped"
fi

if [ "$fail" -ne 0 ]; then
    echo "check-units: FAILED" >&2
    exit 1
fi
echo "check-units: ok"
