"""The systemd notify protocol as `cofreed` speaks it: READY=1 once started, and WATCHDOG=1
four times per `WATCHDOG_USEC` (not every cycle), or ten times a second under a notify
socket that names no watchdog for this process. A datagram socket stands in for systemd."""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import subprocess
import time
from pathlib import Path

import pytest

from cofree.daemon import find_binary, sim_config


def _notifications(tmp_path: Path, watchdog_usec: int | None) -> list[tuple[float, str]]:
    sock_path = tmp_path / "notify"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(sock_path))
    s.settimeout(0.2)
    cfg = tmp_path / "cofreed.toml"
    cfg.write_text(
        sim_config(f"cofree-wd-{os.getpid()}-{watchdog_usec}", tmp_path / "logs", None, "", 3.0, False, None)
    )
    env = dict(os.environ, NOTIFY_SOCKET=str(sock_path))
    cmd = [str(find_binary()), "run", "--config", str(cfg)]
    if watchdog_usec is not None:
        # systemd names the main process in WATCHDOG_PID: exec keeps the shell's pid
        env["WATCHDOG_USEC"] = str(watchdog_usec)
        cmd = ["sh", "-c", 'WATCHDOG_PID=$$ exec "$@"', "sh", *cmd]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    got = []
    t0 = time.monotonic()
    try:
        while p.poll() is None and time.monotonic() - t0 < 30:
            with contextlib.suppress(TimeoutError):
                got.append((time.monotonic(), s.recv(4096).decode()))
    finally:
        p.kill()
        err = p.communicate()[1]
        s.close()
    assert p.returncode == 0, err[-3000:]
    return got


@pytest.mark.parametrize(("usec", "every"), [(1_000_000, 0.25), (None, 0.1)])
def test_watchdog_pings_at_the_rate_asked_for(tmp_path, usec, every):
    got = _notifications(tmp_path, usec)
    assert any("READY=1" in m for _, m in got), got
    pings = [t for t, m in got if "WATCHDOG=1" in m]
    # about 3 s of run: never a ping per cycle (30 Hz), never a gap systemd would kill for
    # (the times are when this process read them, so only their mean and worst are judged)
    assert len(pings) >= 2.0 / every * 0.6, pings
    mean = (pings[-1] - pings[0]) / (len(pings) - 1)
    assert every * 0.9 <= mean <= every + 0.1, mean
    assert max(b - a for a, b in itertools.pairwise(pings)) <= every + 0.3
