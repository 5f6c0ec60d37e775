"""Running `cofreed` from Python: for tests, benchmarks and notebooks on the simulated arms.

    from cofree.daemon import Daemon
    with Daemon(log_dir="logs", extra="[control]\\nshadow = true\\n") as d:
        d.publisher.publish(actions, z=z)
        print(d.status.receive())
    # leaving the block sends SIGTERM; d.returncode, d.output, d.stats hold the outcome

Each `Daemon` uses its own iceoryx2 service names (a random prefix), so several can run at
once and none disturbs a daemon already running with the default names.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any


def repo_root() -> Path:
    """The CoFree checkout (with models/ and target/): ``$COFREE_ROOT``, else the first
    directory upwards from the working directory that holds models/risk_estimator.onnx."""
    if os.environ.get("COFREE_ROOT"):
        return Path(os.environ["COFREE_ROOT"])
    for d in [Path.cwd(), *Path.cwd().parents]:
        if (d / "models" / "risk_estimator.onnx").exists():
            return d
    return Path.cwd()


def onnxruntime_library() -> str:
    """The ONNX Runtime shared library: ``$ORT_DYLIB_PATH``, else the one inside the installed
    ``onnxruntime`` package (what the Rust side loads)."""
    if os.environ.get("ORT_DYLIB_PATH"):
        return os.environ["ORT_DYLIB_PATH"]
    import onnxruntime

    libs = sorted(glob.glob(str(Path(onnxruntime.__file__).parent / "capi" / "libonnxruntime.so*")))
    if not libs:
        raise FileNotFoundError("no libonnxruntime.so* in the onnxruntime package")
    return libs[-1]


def find_binary() -> Path:
    """``cofreed`` in ``$COFREE_BIN_DIR`` when set (scripts/test.sh: the test build's), else of
    this checkout (release, else debug), else the one on PATH."""
    if os.environ.get("COFREE_BIN_DIR"):
        p = Path(os.environ["COFREE_BIN_DIR"]) / "cofreed"
        if not p.exists():
            raise FileNotFoundError(f"COFREE_BIN_DIR is set but {p} does not exist")
        return p
    root = repo_root()
    for p in (root / "target" / "release" / "cofreed", root / "target" / "debug" / "cofreed"):
        if p.exists():
            return p
    import shutil

    on_path = shutil.which("cofreed")
    if on_path:
        return Path(on_path)
    raise FileNotFoundError("cofreed not found: build it (cargo build --release -p cofree-daemon)")


def _toml_scalar(v: Any) -> str:
    """A bool, number or string as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"[control] values are bools, numbers or strings, got {type(v).__name__}")


def sim_config(
    prefix: str,
    log_dir: str | os.PathLike[str],
    model: str | os.PathLike[str] | None = None,
    extra: str = "",
    max_duration_s: float = 0.0,
    realtime: bool = False,
    control: dict[str, Any] | None = None,
) -> str:
    """A cofreed TOML config for the simulated arms with the shipped model, services under
    `prefix`, logs in `log_dir`, plus `extra` TOML appended (sections such as
    ``[[sim.faults]]`` or ``[sim.left]``; not ``[control]``, which this function writes).
    `realtime`: ask for SCHED_FIFO + mlockall (a warning when not permitted). `control`:
    further ``[control]`` keys (e.g. ``{"chunk_trigger": False}``)."""
    model = model or repo_root() / "models" / "risk_estimator.onnx"
    control_lines = "".join(f"{k} = {_toml_scalar(v)}\n" for k, v in (control or {}).items())
    return f"""
[estimator]
kind = "onnx"
model = "{model}"
runtime = "{onnxruntime_library()}"

[control]
realtime = {"true" if realtime else "false"}
max_duration_s = {max_duration_s}
{control_lines}
[ipc]
node_name = "{prefix}-daemon"
chunk_service = "{prefix}/chunks"
chunk_event = "{prefix}/chunks/notify"
status_service = "{prefix}/status"
status_event = "{prefix}/status/notify"
objects_service = "{prefix}/objects"

[log]
dir = "{log_dir}"
fsync = false
{extra}
"""


class Daemon:
    """`cofreed run` on the simulated arms as a child process, with a chunk publisher and a
    status subscriber on its services (``cofree.vla``; ``objects``, an
    :class:`cofree.vla.ObjectsPublisher`, declares held objects). Use as a context manager; entering
    waits until the daemon publishes its first status. `extra` and `control` as in
    :func:`sim_config`."""

    def __init__(
        self,
        log_dir: str | os.PathLike[str],
        extra: str = "",
        model: str | None = None,
        max_duration_s: float = 120.0,
        binary: str | os.PathLike[str] | None = None,
        start_timeout: float = 60.0,
        realtime: bool = False,
        control: dict[str, Any] | None = None,
    ) -> None:
        self.prefix = f"cofree-{uuid.uuid4().hex[:10]}"
        self.log_dir = Path(log_dir)
        self._tmp = tempfile.TemporaryDirectory(prefix="cofreed-")
        self.config_path = Path(self._tmp.name) / "cofreed.toml"
        self.config_path.write_text(
            sim_config(self.prefix, self.log_dir, model, extra, max_duration_s, realtime, control)
        )
        self.stats_path = Path(self._tmp.name) / "stats.json"
        self.binary = Path(binary) if binary else find_binary()
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen[str] | None = None
        self.output = ""
        self.returncode: int | None = None
        self.stats: dict[str, Any] | None = None
        self.publisher: Any = None
        self.status: Any = None
        self.objects: Any = None

    def __enter__(self) -> Daemon:
        from . import vla

        self.settings = vla.IpcSettings(self.prefix, node_name=f"{self.prefix}-py")
        self.proc = subprocess.Popen(
            [
                str(self.binary),
                "run",
                "--config",
                str(self.config_path),
                "--stats-json",
                str(self.stats_path),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        t0 = time.monotonic()
        s = self.settings
        while True:
            if self.proc.poll() is not None:
                self.output = self.proc.stdout.read() if self.proc.stdout else ""
                raise RuntimeError(f"cofreed exited with {self.proc.returncode}:\n{self.output}")
            if time.monotonic() - t0 > self.start_timeout:
                self.stop()
                raise TimeoutError(f"cofreed did not publish a status within {self.start_timeout} s")
            try:
                self.status = self.status or vla.StatusSubscriber(
                    s.status_service, event=s.status_event, settings=s
                )
                if self.status.receive() is not None:
                    break
            except Exception:  # noqa: BLE001 - the status service does not exist yet
                pass
            time.sleep(0.1)
        self.publisher = vla.ChunkPublisher(s.chunk_service, event=s.chunk_event, settings=s)
        self.objects = vla.ObjectsPublisher(settings=s)
        return self

    def stop(self, timeout: float = 30.0) -> int:
        """SIGTERM, wait, collect the output and the timing statistics; returns the exit code."""
        if self.proc is not None and self.returncode is None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
            try:
                out, _ = self.proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, _ = self.proc.communicate()
            self.output = out or ""
            self.returncode = self.proc.returncode
            if self.stats_path.exists():
                self.stats = json.loads(self.stats_path.read_text())
        return -1 if self.returncode is None else self.returncode

    def wait(self, timeout: float = 120.0) -> int:
        """Waits for the daemon to stop by itself (``max_duration_s``), then collects as `stop`."""
        if self.proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=timeout)
        return self.stop()

    def __exit__(self, *exc: object) -> None:
        self.stop()
        for port in ("publisher", "status", "objects"):
            obj = getattr(self, port, None)
            if obj is not None:
                obj.close()
        self._tmp.cleanup()
