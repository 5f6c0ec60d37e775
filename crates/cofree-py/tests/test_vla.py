"""Cross-language test of the VLA IPC: Python `cofree.vla` <-> Rust `ipc_echo` (the daemon's
`ChunkSubscriber` / `StatusPublisher`) through real iceoryx2 shared memory.

The Rust example is built with cargo (a no-op when up to date); set ``COFREE_IPC_ECHO`` to a
prebuilt binary to skip that. Skipped only when neither cargo nor a binary is available.
"""

from __future__ import annotations

import ctypes
import json
import os
import queue
import shutil
import subprocess
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

iox2 = pytest.importorskip("iceoryx2", reason="pip install iceoryx2==0.10.0")

from cofree import vla  # noqa: E402
from cofree.vla import ChunkPayload, ChunkPublisher, IpcSettings, StatusPayload, StatusSubscriber  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
Z_DIM = 16


def _echo_binary() -> Path:
    env = os.environ.get("COFREE_IPC_ECHO")
    if env:
        return Path(env)
    built = os.environ.get("COFREE_BIN_DIR")  # scripts/test.sh: the test build's examples
    if built and (Path(built) / "examples" / "ipc_echo").exists():
        return Path(built) / "examples" / "ipc_echo"
    candidates = [REPO / "target" / p / "examples" / "ipc_echo" for p in ("release", "debug")]
    cargo = shutil.which("cargo")
    if cargo:
        # dev profile: optimized in this workspace and shares the test build's dependencies
        r = subprocess.run(
            [cargo, "build", "-p", "cofree-daemon", "--example", "ipc_echo"],
            cwd=REPO,
            check=False,
            capture_output=True,
            text=True,
            timeout=1800,
        )
        if r.returncode != 0:
            pytest.fail(f"cargo build --example ipc_echo failed:\n{r.stderr[-4000:]}")
        return REPO / "target" / "debug" / "examples" / "ipc_echo"
    for c in candidates:
        if c.exists():
            return c
    pytest.skip("cargo is not on PATH and no prebuilt target/{release,debug}/examples/ipc_echo exists")


@pytest.fixture(scope="module")
def echo_bin() -> Path:
    return _echo_binary()


class Echo:
    """A running `ipc_echo` with its stdout JSON lines in a queue."""

    def __init__(
        self, binary: Path, prefix: str, count: int, timeout: float = 30.0, z_dim: int | None = Z_DIM
    ) -> None:
        cmd = [str(binary), "--prefix", prefix, "--count", str(count), "--timeout", str(timeout)]
        if z_dim is not None:
            cmd += ["--z-dim", str(z_dim)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[dict] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.strip()
            if line:
                self.lines.put(json.loads(line))

    def next(self, timeout: float = 10.0) -> dict:
        try:
            return self.lines.get(timeout=timeout)
        except queue.Empty:
            err = self.proc.stderr.read() if self.proc.poll() is not None and self.proc.stderr else ""
            raise AssertionError(
                f"no line from ipc_echo within {timeout} s (exit {self.proc.poll()}): {err[-2000:]}"
            ) from None

    def close(self) -> int:
        try:
            return self.proc.wait(timeout=15)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


def _sums(values: np.ndarray) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    return float(v.sum()), float(((np.arange(v.size) + 1) * v).sum())


def _prefix() -> str:
    return f"cofree-pytest/{os.getpid()}-{uuid.uuid4().hex[:12]}"


def test_layout_matches_rust() -> None:
    assert ctypes.sizeof(ChunkPayload) == 23608 and ctypes.alignment(ChunkPayload) == 8
    assert ctypes.sizeof(StatusPayload) == 440 and ctypes.alignment(StatusPayload) == 8
    assert ChunkPayload.type_name() == "CofreeActionChunk" and StatusPayload.type_name() == "CofreeStatus"
    assert ChunkPayload.z.offset == 7224 and StatusPayload.last_rejection.offset == 80
    assert (
        StatusPayload.q.offset,
        StatusPayload.feedback_stamp.offset,
        StatusPayload.feedback_age_s.offset,
    ) == (88, 200, 216)
    assert ChunkPayload.session.offset == 7220 and StatusPayload.session.offset == 84
    assert (StatusPayload.chunks_received.offset, StatusPayload.chunks_accepted.offset) == (232, 240)
    assert (StatusPayload.chunks_lost.offset, StatusPayload.rejected_by_reason.offset) == (248, 256)
    assert StatusPayload.chunks_dropped.offset == 384
    assert (StatusPayload.step_time_ms.offset, StatusPayload.period_error_ms.offset) == (392, 424)
    assert vla.LATENCY_STATS == ["p50", "p99", "p99.9", "max"]
    assert vla.STATUS_VERSION == 4 and vla.PROTOCOL_VERSION == 1
    assert iox2.get_type_name(ChunkPayload) == "CofreeActionChunk"
    assert len(vla.REASONS) == 30 and len(vla.REJECTIONS) == 14 <= vla.REJECTION_SLOTS
    # the firmware faults are appended after invalid_input, codes 20-26, then braking and
    # stalled (27, 28) and geometry_error (29), as in cofree-wire
    assert vla.REASONS[19:] == [
        "invalid_input",
        "arm_emergency_stop",
        "arm_collision",
        "joint_comm_fault",
        "driver_fault",
        "joint_limit_fault",
        "arm_fault",
        "arm_not_commandable",
        "braking",
        "stalled",
        "geometry_error",
    ]
    assert vla.REJECTIONS[12:] == ["foreign_session", "seq_jump"]


def test_status_defaults_without_feedback() -> None:
    d = vla.status_to_dict(StatusPayload(magic=vla.STATUS_MAGIC, version=vla.STATUS_VERSION))
    assert d["magic_ok"] and d["q"].shape == (14,)
    s = StatusPayload()
    for i in range(14):
        s.q[i] = float("nan")
    s.feedback_age_s[0] = s.feedback_age_s[1] = float("inf")
    s.flags = vla.FLAG_FEEDBACK_LOST
    d = vla.status_to_dict(s)
    assert (
        np.isnan(d["q"]).all() and d["feedback_age_s"] == (float("inf"), float("inf")) and d["feedback_lost"]
    )


def test_publish_validates_arguments() -> None:
    with ChunkPublisher(settings=IpcSettings(_prefix())) as pub:
        with pytest.raises(ValueError, match="actions must be"):
            pub.publish(np.zeros((8, 13)))
        with pytest.raises(ValueError, match="beams"):
            pub.publish(np.zeros((5, 8, 14)))
        with pytest.raises(ValueError, match="horizon"):
            pub.publish(np.zeros((33, 14)))
        with pytest.raises(ValueError, match="non-finite"):
            pub.publish(np.full((8, 14), np.nan))
        with pytest.raises(ValueError, match="mode"):
            pub.publish(np.zeros((8, 14)), mode="polar")
        # sequence numbers: monotonic_ns at creation, counting up; explicit ones move it on
        p = pub.make_payload(np.zeros((2, 14)), beams=np.ones((2, 2, 14)), seq=10)
        assert (p.seq, p.beams, p.horizon, p.width, p.magic) == (10, 3, 2, 14, vla.CHUNK_MAGIC)
        assert np.ctypeslib.as_array(p.actions)[1:3, :2].min() == 1.0
        assert pub.next_seq > 10


def test_objects_declaration_layout_and_checks() -> None:
    assert ctypes.sizeof(vla.ObjectsPayload) == 112 and ctypes.alignment(vla.ObjectsPayload) == 8
    assert vla.ObjectsPayload.type_name() == "CofreeHeldObjects"
    assert (vla.ObjectsPayload.kind.offset, vla.ObjectsPayload.pose.offset) == (32, 64)
    assert iox2.get_type_name(vla.ObjectsPayload) == "CofreeHeldObjects"
    # a quarter turn about y, 5 cm along the tool z
    c, s_ = 0.0, 1.0
    pose = np.array([[c, 0, s_, 0.0], [0, 1, 0, 0.0], [-s_, 0, c, 0.05], [0, 0, 0, 1]], float)
    with vla.ObjectsPublisher(settings=IpcSettings(_prefix())) as pub:
        p = pub.make_payload(left=("cylinder", (0.02, 0.1), pose), right=("box", (0.01, 0.02, 0.03)), seq=7)
        assert (p.magic, p.version, p.seq, p.flags) == (vla.OBJECTS_MAGIC, vla.OBJECTS_VERSION, 7, 0)
        assert list(p.kind) == [vla.OBJECT_KINDS["cylinder"], vla.OBJECT_KINDS["box"]]
        np.testing.assert_allclose(list(p.size[0])[:2], [0.02, 0.1], rtol=1e-6)
        np.testing.assert_allclose(list(p.pose[0]), [0, 0, 0.05, 0, np.pi / 2, 0], atol=1e-6)
        np.testing.assert_allclose(list(p.pose[1]), [0] * 6)
        # a half turn keeps its axis
        half = np.diag([1.0, -1.0, -1.0, 1.0])
        q = pub.make_payload(left=("sphere", (0.01,), half))
        np.testing.assert_allclose(np.abs(list(q.pose[0])[3:]), [np.pi, 0, 0], atol=1e-6)
        assert pub.make_payload(left=("sphere", (0.01,)), right=("sphere", (0.01,)), joined=True).flags == (
            vla.OBJECTS_FLAG_JOINED
        )
        for bad, match in [
            (("cone", (0.1,)), "shape"),
            (("box", (0.1, 0.1)), "size values"),
            (("sphere", (2.0,)), "size"),
            (("sphere", (0.01,), np.eye(3)), "4x4"),
            (("sphere", (0.01,), np.diag([1.0, 1.0, -1.0, 1.0])), "rotation"),
        ]:
            with pytest.raises(ValueError, match=match):
                pub.make_payload(left=bad)
        with pytest.raises(ValueError, match="joined"):
            pub.make_payload(left=("sphere", (0.01,)), joined=True)


def test_cross_language_round_trip(echo_bin: Path) -> None:
    prefix = _prefix()
    n_chunks = 7
    echo = Echo(echo_bin, prefix, count=n_chunks, z_dim=Z_DIM)
    try:
        ready = echo.next(timeout=30)
        assert ready["event"] == "ready" and ready["chunk_service"] == f"{prefix}/chunks"
        settings = IpcSettings(prefix)
        status = StatusSubscriber(settings=settings)
        pub = ChunkPublisher(settings=settings, first_seq=1000)
        rng = np.random.default_rng(0)
        z = rng.standard_normal(Z_DIM).astype(np.float32)

        # 1. a valid Cartesian chunk, 16 steps, nominal + 3 alternative beams
        a1 = rng.standard_normal((16, 14)).astype(np.float32) * 0.01
        alts = rng.standard_normal((3, 16, 14)).astype(np.float32) * 0.01
        seq1 = pub.publish(a1, beams=alts, task_id=7, z=z)
        assert seq1 == 1000
        got = echo.next()
        assert got["event"] == "chunk" and got["seq"] == seq1 and got["accepted"], got
        assert (got["beams"], got["horizon"], got["task_id"], got["z_dim"], got["mode"]) == (
            4,
            16,
            7,
            Z_DIM,
            "cartesian",
        )
        s, w = _sums(np.concatenate([a1[None], alts]))
        assert got["action_sum"] == pytest.approx(s, rel=1e-9, abs=1e-9)
        assert got["action_wsum"] == pytest.approx(w, rel=1e-9, abs=1e-9)
        zs, zw = _sums(z)
        assert got["z_sum"] == pytest.approx(zs, rel=1e-9, abs=1e-9)
        assert got["z_wsum"] == pytest.approx(zw, rel=1e-9, abs=1e-9)
        assert got["dt"] == pytest.approx(1 / 30, rel=1e-6)
        st = status.wait(5.0)
        assert st is not None and st["magic_ok"]
        # the newest status may already be a later one only once more chunks are sent
        assert st["last_seq"] == seq1 and st["chunks_rejected"] == 0 and st["state"] == "normal"

        # 2. NaN in the actions: rejected, naming the flattened index
        bad = a1.copy()
        bad[2, 5] = np.nan
        seq2 = pub.publish(bad, z=z, check=False)
        got = echo.next()
        assert (got["seq"], got["accepted"], got["code"]) == (seq2, False, "non_finite"), got
        assert f"actions[{2 * 14 + 5}]" in got["message"]

        # 3. wrong width (a hand-altered payload)
        p = pub.make_payload(a1, z=z)
        p.width = 13
        pub.send(p)
        got = echo.next()
        assert (got["seq"], got["accepted"], got["code"]) == (p.seq, False, "bad_width"), got
        assert "width 13" in got["message"]

        # 4. a repeated sequence number (replay of chunk 1)
        pub.publish(a1, z=z, seq=seq1)
        got = echo.next()
        assert (got["seq"], got["code"]) == (seq1, "replayed_seq"), got

        # 5. wrong embedding size, 6. stale stamp
        pub.publish(a1, z=z[:8])
        got = echo.next()
        assert got["code"] == "bad_z_dim" and "is not the model's 16" in got["message"], got
        pub.publish(a1, z=z, stamp=time.monotonic() - 5.0)
        got = echo.next()
        assert got["code"] == "stale", got

        # 7. a valid joint chunk after the rejections is accepted again
        a7 = np.tile(np.linspace(-0.5, 0.5, 14, dtype=np.float32), (8, 1))
        seq7 = pub.publish(a7, mode="joint", z=z, dt=0.05)
        got = echo.next()
        assert got["accepted"] and got["seq"] == seq7 and got["mode"] == "joint" and got["beams"] == 1, got
        assert got["action_sum"] == pytest.approx(_sums(a7)[0], rel=1e-9, abs=1e-9)

        done = echo.next()
        assert done == {
            "event": "done",
            "received": n_chunks,
            "accepted": 2,
            "rejected": 5,
            "skipped": 0,
            "last_seq": seq7,
            "timed_out": False,
        }
        # the newest status counts the rejections and names the last one
        deadline = time.monotonic() + 5
        st = None
        while time.monotonic() < deadline:
            st = status.wait(1.0) or st
            if st and st["cycle"] == n_chunks:
                break
        assert st is not None and st["cycle"] == n_chunks, st
        assert st["chunks_rejected"] == 5 and st["last_seq"] == seq7 and st["last_rejection"] == "stale"
        # every chunk counted, per reason, with this publisher's session
        assert (st["chunks_received"], st["chunks_accepted"], st["chunks_lost"], st["chunks_dropped"]) == (
            n_chunks,
            2,
            0,
            0,
        )
        assert st["rejected_by_reason"] == {
            "non_finite": 1,
            "bad_width": 1,
            "replayed_seq": 1,
            "bad_z_dim": 1,
            "stale": 1,
        }
        assert st["session"] == pub.session != 0
        assert st["reason"] == "low_risk" and not st["hold"]
        # the measured state crosses as written (ipc_echo: q[i] = cycle + i / 100)
        np.testing.assert_array_equal(st["q"], n_chunks + np.arange(14) / 100.0)
        assert st["feedback_age_s"] == (0.001, 0.002) and not st["feedback_lost"]
        assert st["feedback_stamp"] == (st["stamp"] - 0.001, st["stamp"] - 0.002)
        pub.close()
        status.close()
        assert echo.close() == 0
    finally:
        if echo.proc.poll() is None:
            echo.proc.kill()
            echo.proc.wait()


def test_echo_times_out_without_chunks(echo_bin: Path) -> None:
    echo = Echo(echo_bin, _prefix(), count=1, timeout=0.5)
    assert echo.next(timeout=30)["event"] == "ready"
    done = echo.next(timeout=10)
    assert done["event"] == "done" and done["timed_out"] and done["received"] == 0
    assert echo.close() == 0


def test_publishers_draw_a_session() -> None:
    s = IpcSettings(_prefix())
    with (
        ChunkPublisher(settings=s) as a,
        ChunkPublisher(settings=s) as b,
        ChunkPublisher(settings=s, session=0) as c,
    ):
        # random, non-zero, one per publisher (a collision has odds 2**-32)
        assert a.session != 0 and b.session not in (0, a.session)
        assert a.make_payload(np.zeros((4, 14))).session == a.session
        assert c.make_payload(np.zeros((4, 14))).session == 0
    with pytest.raises(ValueError):
        ChunkPublisher(settings=s, session=2**32)
