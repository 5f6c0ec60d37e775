"""What a once-per-period cycle costs against a back-to-back one: the shipped estimator's
inference (ONNX Runtime, one thread, a batch of N = 16 candidates, the daemon's session
settings) timed back to back, after sleeping one control period, after busy-waiting one
period, and run two or three times after the sleep (the later runs timed). Prints one JSON
object (and writes it to ``--out``).

    python benchmarks/cold_step.py [--runs 300] [--cpu 1] [--out FILE]

The daemon's control thread sleeps about 31 ms of every 33; `benchmarks/daemon.py` finds its
step 2-4x slower than the same step replayed back to back. This isolates where that comes
from: if a busy-wait (which keeps the core out of idle states and its clock up) were as fast
as back to back, the idle states would be the cause; if a second run right after the sleep
is fast, the cold caches are.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 1.0 / 30.0


def session(model: Path) -> Any:
    """An ONNX Runtime session with the daemon's settings (one intra-op thread)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])


def measure(s: Any, feeds: dict[str, np.ndarray], mode: str, runs: int) -> list[float]:
    """Microseconds of the timed inference of each of `runs` cycles in `mode`."""
    out = []
    for _ in range(runs):
        if mode != "back_to_back":
            if mode == "after_spin":
                end = time.perf_counter() + PERIOD
                while time.perf_counter() < end:
                    pass
            else:
                time.sleep(PERIOD)
            for _ in range({"after_sleep": 0, "second_after_sleep": 1, "third_after_sleep": 2}.get(mode, 0)):
                s.run(None, feeds)
        t = time.perf_counter()
        s.run(None, feeds)
        out.append((time.perf_counter() - t) * 1e6)
    return out


def main() -> int:
    """Console entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(ROOT / "models" / "risk_estimator.onnx"))
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--candidates", type=int, default=16)
    ap.add_argument("--cpu", type=int, default=max(os.sched_getaffinity(0)), help="CPU to pin to")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    s = session(Path(args.model))
    rng = np.random.default_rng(0)
    feeds = {}
    for i in s.get_inputs():
        shape = [args.candidates if not isinstance(d, int) else d for d in i.shape]
        feeds[i.name] = rng.uniform(-1.0, 1.0, shape).astype(np.float32)
    for _ in range(50):
        s.run(None, feeds)
    modes = ["back_to_back", "after_sleep", "after_spin", "second_after_sleep", "third_after_sleep"]
    model = Path(args.model).resolve()
    result: dict[str, Any] = {
        "model": str(model.relative_to(ROOT)) if model.is_relative_to(ROOT) else str(model),
        "candidates": args.candidates,
        "period_s": PERIOD,
        "cpu": args.cpu,
        "runs": args.runs,
        "inference_us": {},
    }
    # interleaved twice, so that a change of the machine's load shows in every mode
    samples: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(2):
        for m in modes:
            samples[m] += measure(s, feeds, m, args.runs // 2)[5:]
    for m in modes:
        x = np.asarray(samples[m])
        result["inference_us"][m] = {
            "p50": round(float(np.median(x)), 1),
            "p90": round(float(np.percentile(x, 90)), 1),
            "p99": round(float(np.percentile(x, 99)), 1),
        }
    b2b = result["inference_us"]["back_to_back"]["p50"]
    result["p50_over_back_to_back"] = {m: round(v["p50"] / b2b, 2) for m, v in result["inference_us"].items()}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
