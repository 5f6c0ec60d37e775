"""cofreed timing benchmark on the simulated arms: chunk publish -> CAN frame out latency,
control-loop period error, resident memory. Prints one JSON object (and writes it to
``--out``).

    python benchmarks/daemon.py [--seconds 30] [--rate 10] [--out benchmarks/results/daemon.json]

The daemon (``target/release/cofreed``) runs with the shipped ONNX estimator and the in-process
simulated firmware; this script is the VLA, publishing 16-step chunks over iceoryx2 at
``--rate`` Hz. Latencies are measured by the daemon: from the chunk's publish stamp
(``time.monotonic()`` in this process, the same CLOCK_MONOTONIC) to the last CAN frame of the
command computed from it; the period error is |actual start - deadline| of timer-driven
cycles. Targets: publish -> CAN p99 <= 1 ms, period error p99 <= 0.5 ms, RSS <= 150 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"publish_to_can_p99_ms": 1.0, "period_error_p99_ms": 0.5, "rss_peak_mb": 150.0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=10.0, help="chunks per second")
    ap.add_argument("--binary", default=str(ROOT / "target" / "release" / "cofreed"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "daemon.json"))
    a = ap.parse_args(argv)
    from cofree.daemon import Daemon

    with tempfile.TemporaryDirectory() as tmp:
        with Daemon(Path(tmp) / "logs", max_duration_s=a.seconds + 5.0, binary=a.binary, realtime=True) as d:
            z = np.zeros(64)
            t0 = time.monotonic()
            nxt = t0
            n = 0
            while time.monotonic() - t0 < a.seconds:
                phase = (time.monotonic() - t0) % 6.0
                v = 0.03 if phase < 3.0 else -0.03
                c = np.zeros((16, 14))
                c[:, 0] = c[:, 7] = v / 30.0
                c[:, 6] = c[:, 13] = 0.02
                d.publisher.publish(c, z=z)
                n += 1
                nxt += 1.0 / a.rate
                time.sleep(max(0.0, nxt - time.monotonic()))
            d.wait(timeout=60)
            st = d.stats
        if st is None:
            raise SystemExit(f"cofreed wrote no statistics:\n{d.output}")
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "seconds": a.seconds,
        "chunks_published": n,
        "daemon": st,
        "publish_to_can_p50_ms": (st["publish_to_can"] or {}).get("p50_ms"),
        "publish_to_can_p99_ms": (st["publish_to_can"] or {}).get("p99_ms"),
        "period_error_p99_ms": (st["period_error"] or {}).get("p99_ms"),
        "rss_peak_mb": st["rss_peak_mb"],
        "targets": TARGETS,
    }
    res["meets_targets"] = {k: (res[k] is not None and res[k] <= v) for k, v in TARGETS.items()}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
