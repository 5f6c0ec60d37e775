"""End to end: start-up order, `check-config`'s checks and the MCAP log's failures, with the
real `cofreed` on the simulated PiPERs.

* A chunk service squatted by another payload type (a Python ``ctypes`` struct with another
  type name) makes cofreed refuse to start before any motor is enabled.
* `check-config` refuses a log directory it cannot write and a ``zstd_level`` outside the
  documented range.
* A full disk (a small tmpfs; needs root to mount): control goes on, the status shows
  ``log_degraded``, no empty files appear, the recovery is logged and `inspect` reports the
  drops.
* A log cut by SIGKILL (or a finished file truncated anywhere) reads with `cofree.logs`.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
pytest.importorskip("mcap.stream_reader", reason="the test extra installs mcap")
from cofree import ipc as ipc_services  # noqa: E402
from cofree import logs  # noqa: E402
from cofree.daemon import Daemon, find_binary, onnxruntime_library, sim_config  # noqa: E402

DT = 1.0 / 30.0
Z_DIM = 64
#: Time given to the log to recover once the disk has room again (the writer's tries are
#: at most 8 s apart; here the next one is due about 4 s after the disk is freed).
RECOVER_S = 9.0


def _env() -> dict[str, str]:
    return {**os.environ, "ORT_DYLIB_PATH": onnxruntime_library()}


def _cofreed(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(find_binary()), *args], capture_output=True, text=True, env=_env(), timeout=timeout, check=False
    )


def _events(log_dir: Path) -> list[dict]:
    return [m for topic, m in logs.iter_records(logs.log_files(log_dir)) if topic == "/cofree/event"]


def _chunk(vx: float) -> np.ndarray:
    a = np.zeros((16, 14))
    a[:, 0] = a[:, 7] = vx * DT
    a[:, 6] = a[:, 13] = 0.02
    return a


class Squatter(ctypes.Structure):
    """Another program's payload on the daemon's chunk service name."""

    _fields_ = [("x", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "SomethingElse"


def test_a_squatted_chunk_service_refuses_before_any_motor_is_enabled(tmp_path):
    iox = ipc_services.import_iceoryx2()
    prefix = f"cofree-{uuid.uuid4().hex[:10]}"
    settings = vla.IpcSettings(prefix, node_name=f"{prefix}-squatter")
    node = ipc_services.open_node(iox, settings.node_name)
    squat = ipc_services.pubsub_service(iox, node, settings.chunk_service, Squatter, 0, 4, settings)
    log_dir = tmp_path / "logs"
    cfg = tmp_path / "cofreed.toml"
    cfg.write_text(sim_config(prefix, log_dir, max_duration_s=10.0))
    r = _cofreed("run", "--config", str(cfg), timeout=60)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    events = _events(log_dir)
    kinds = [e["kind"] for e in events]
    assert "enabled" not in kinds and "PiPER enabled" not in out, (
        f"an arm was enabled before the IPC check: {events}"
    )
    assert (
        settings.chunk_service in out and "no motor was enabled" in out and "another payload type" in out
    ), out
    ipc = [e for e in events if e["kind"] == "ipc"]
    assert ipc and ipc[0]["level"] == "error" and settings.chunk_service in ipc[0]["message"], events
    del squat, node


def test_check_config_refuses_an_unwritable_log_dir(tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    cfg = tmp_path / "c.toml"
    for log_dir in (a_file / "logs", Path("/proc/self/cofree-logs")):
        cfg.write_text(sim_config("cofree-check", log_dir))
        r = _cofreed("check-config", str(cfg))
        assert r.returncode != 0, r.stdout
        assert "log.dir" in r.stderr and "not writable" in r.stderr, r.stderr
    good = tmp_path / "new" / "logs"
    cfg.write_text(sim_config("cofree-check", good))
    r = _cofreed("check-config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert "writable" in r.stdout and good.is_dir() and not any(good.iterdir()), r.stdout


def test_check_config_refuses_zstd_levels_outside_the_documented_range(tmp_path):
    cfg = tmp_path / "c.toml"
    for level, ok in ((0, True), (19, True), (20, False), (22, False)):
        cfg.write_text(sim_config("cofree-check", tmp_path / "logs", extra=f"zstd_level = {level}\n"))
        r = _cofreed("check-config", str(cfg))
        assert (r.returncode == 0) == ok, (level, r.stdout, r.stderr)
        if not ok:
            assert "zstd_level" in r.stderr and "0..=19" in r.stderr, r.stderr


def _mount_tmpfs(size: str) -> Path:
    mnt = Path(tempfile.mkdtemp(prefix="cofree-tmpfs-"))
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        mnt.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    return mnt


def _fill(path: Path) -> None:
    """Writes `path` until the file system is full."""
    with open(path, "wb", buffering=0) as f:
        block = b"\0" * 4096
        try:
            while True:
                f.write(block)
        except OSError:
            pass


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_a_full_disk_degrades_the_log_but_not_control():
    mnt = _mount_tmpfs("1m")
    try:
        log_dir = mnt / "logs"
        statuses: list[dict] = []
        sizes_seen: set[tuple[str, int]] = set()
        with Daemon(log_dir, max_duration_s=60.0) as d:
            z = np.zeros(Z_DIM)

            def run_for(secs: float) -> None:
                t0 = time.monotonic()
                while time.monotonic() - t0 < secs:
                    d.publisher.publish(_chunk(0.01), z=z, stamp=time.monotonic())
                    while (s := d.status.receive()) is not None:
                        statuses.append(s)
                    for f in log_dir.glob("*.mcap"):
                        sizes_seen.add((f.name, f.stat().st_size))
                    time.sleep(0.05)

            run_for(1.5)
            _fill(mnt / "filler")
            full_from = len(statuses)
            run_for(4.0)
            full = statuses[full_from:]
            (mnt / "filler").unlink()
            free_from = len(statuses)
            run_for(RECOVER_S)
            d.stop()
        assert d.returncode == 0, d.output
        flag = [bool(s["flags"] & vla.FLAG_LOG_DEGRADED) for s in statuses]
        assert not any(flag[:full_from]), "degraded before the disk was full"
        assert any(bool(s["flags"] & vla.FLAG_LOG_DEGRADED) for s in full), (
            "no log_degraded flag on a full disk"
        )
        assert not flag[-1], "still degraded after the disk had room again"
        # control went on: cycles advanced while the disk was full
        assert full[-1]["cycle"] - full[0]["cycle"] > 90, (full[0]["cycle"], full[-1]["cycle"])
        assert len(statuses) > free_from
        # never a file without data: every file seen (while full too) held more than a header
        files = sorted(log_dir.glob("*.mcap"))
        names = {n for n, _ in sizes_seen} | {f.name for f in files}
        assert len(names) <= 3, f"a file per retry: {sorted(names)}"
        for f in files:
            assert any(True for _ in logs.iter_records([f])), f"{f.name} holds no message"
        events = _events(log_dir)
        rec = [e for e in events if e["kind"] == "log_recovered"]
        assert rec and "lost" in rec[0]["message"], [e["kind"] for e in events]
        r = _cofreed("inspect", str(log_dir), "--json")
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["dropped_log_messages"] > 0 and s["dropped_log_write"] > 0, s
        assert s["log_degraded_episodes"] >= 1 and s["log_degraded_s"] > 1.0, s
        shutdown = [e for e in events if e["kind"] == "shutdown"]
        assert shutdown, "the shutdown event is in the log"
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
        shutil.rmtree(mnt, ignore_errors=True)


def test_a_log_cut_by_sigkill_reads_with_cofree_logs(tmp_path):
    log_dir = tmp_path / "logs"
    with Daemon(log_dir, max_duration_s=60.0) as d:
        z = np.zeros(Z_DIM)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:
            d.publisher.publish(_chunk(0.01), z=z, stamp=time.monotonic())
            time.sleep(0.1)
        d.proc.send_signal(signal.SIGKILL)
        d.proc.wait(timeout=10)
    files = logs.log_files(log_dir)
    assert len(files) == 1
    ro = logs.read_rollout(log_dir)
    assert len(ro) > 30, len(ro)
    assert logs.read_metadata(files).get("config_toml")
    health = logs.read_log_health(files)
    assert health["truncated"] == [files[0].name], health

    # a finished file cut anywhere reads as a prefix, never as an error
    with Daemon(tmp_path / "full", max_duration_s=60.0) as d:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            d.publisher.publish(_chunk(0.01), z=np.zeros(Z_DIM), stamp=time.monotonic())
            time.sleep(0.1)
    whole = logs.log_files(tmp_path / "full")[0].read_bytes()
    n_whole = len(logs.read_rollout(tmp_path / "full"))
    last = 0
    cut = tmp_path / "cut.mcap"
    for off in [0, 3, 8, 9, 100, 1000, *range(2000, len(whole), max(len(whole) // 25, 1)), len(whole) - 1]:
        cut.write_bytes(whole[:off])
        if off < 8:
            assert logs.read_log_health([cut])["truncated"] == ["cut.mcap"]
            continue
        n = len(logs.read_rollout(cut))
        assert last <= n <= n_whole, (off, last, n, n_whole)
        last = n
    assert last > 0


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_a_disk_full_until_shutdown_still_reports_its_losses():
    """A 200 KiB tmpfs that the log fills by itself and that never frees: one file, no empty
    ones, and the loss (from the writer's reserve at close) reaches `inspect` with the same
    count as the shutdown report."""
    mnt = _mount_tmpfs("200k")
    try:
        log_dir = mnt / "logs"
        with Daemon(log_dir, max_duration_s=60.0) as d:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 8.0:
                d.publisher.publish(_chunk(0.01), z=np.zeros(Z_DIM), stamp=time.monotonic())
                time.sleep(0.05)
            d.stop()
        assert d.returncode == 0, d.output
        assert d.stats["cycles"] > 200, d.stats
        report = [ln for ln in d.output.splitlines() if "log finalized" in ln]
        assert report, d.output[-2000:]
        dropped = int(report[-1].split("dropped: ")[1].split(",")[0])
        assert dropped > 0, report
        files = sorted(log_dir.glob("*.mcap"))
        assert 1 <= len(files) <= 2, files
        for f in files:
            assert any(True for _ in logs.iter_records([f])), f"{f.name} holds no message"
        assert not list(log_dir.glob(".cofree-log-reserve-*")), "the reserve was left behind"
        events = _events(log_dir)
        lost = [e for e in events if e["kind"] == "log_lost"]
        assert lost and "lost" in lost[0]["message"], [e["kind"] for e in events]
        r = _cofreed("inspect", str(log_dir), "--json")
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["dropped_log_messages"] == dropped, (s["dropped_log_messages"], dropped)
        assert s["log_degraded_episodes"] == 1, s
        health = logs.read_log_health(files)
        assert health["dropped"] == dropped, health
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
        shutil.rmtree(mnt, ignore_errors=True)
