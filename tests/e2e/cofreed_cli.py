"""Runs the `cofreed` binary's subcommands (`replay`, `inspect`) for the end-to-end tests."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

from cofree.daemon import find_binary, onnxruntime_library


def cofreed(*args: str, timeout: float | None = None, ort: bool = False) -> subprocess.CompletedProcess[str]:
    """Runs ``cofreed ARGS`` and captures its output as text; `ort`: with ``ORT_DYLIB_PATH``
    set to the onnxruntime wheel's library (for the learned estimator)."""
    return subprocess.run(
        [str(find_binary()), *args],
        check=False,
        capture_output=True,
        text=True,
        env={**os.environ, "ORT_DYLIB_PATH": onnxruntime_library()} if ort else None,
        timeout=timeout,
    )


def replay(log_dir: Path, timeout: float) -> dict[str, Any]:
    """The report of ``cofreed replay LOG_DIR --json``, which must succeed."""
    r = cofreed("replay", str(log_dir), "--json", timeout=timeout, ort=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)
