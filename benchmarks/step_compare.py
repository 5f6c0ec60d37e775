#!/usr/bin/env python3
"""Two builds of ``bench_summary`` (FK, distance, labels, control step), before and after,
side by side in one run: rounds interleaved on one pinned core, so that a change of the
machine's load shows in both. Prints JSON (and writes it to ``--out``): per measure, the
median [min, max] over the rounds of each build's median and p99, and the ratios.

    cargo build --release -p cofree-core --example bench_summary   # in each checkout
    python3 benchmarks/step_compare.py BEFORE/bench_summary AFTER/bench_summary \\
        [--rounds 3] [--cpu 1] [--out benchmarks/results/step_compare.json]

Two settings of one build: the same binary twice, with ``--before-config`` / ``--after-config``
(the control step's ``PipelineConfig`` keys, ``bench_summary --pipeline JSON``), e.g.
``--before-config '{"ik_warm_start": false}'``.

With ``ORT_DYLIB_PATH`` set, the learned-estimator step times are measured as well.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any


def run_once(binary: str, extra: list[str], cpu: int) -> dict[str, Any]:
    """One `bench_summary` run (with arguments `extra`) pinned to `cpu`: its JSON."""
    out = subprocess.run(
        ["taskset", "-c", str(cpu), binary, *extra], capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out)


def spread(values: list[float]) -> list[float]:
    """[median, min, max], rounded to 0.1 us."""
    return [round(statistics.median(values), 1), round(min(values), 1), round(max(values), 1)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("before", help="bench_summary binary of the earlier build")
    ap.add_argument("after", help="bench_summary binary of the later build")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cpu", type=int, default=1, help="the core both builds run on")
    ap.add_argument("--before-config", help="PipelineConfig JSON of the earlier build's step")
    ap.add_argument("--after-config", help="PipelineConfig JSON of the later build's step")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    builds = {"before": args.before, "after": args.after}
    configs = {"before": args.before_config, "after": args.after_config}
    extra = {k: ["--pipeline", c] if c else [] for k, c in configs.items()}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in builds}
    for r in range(args.rounds):
        for name, binary in builds.items():
            print(f"round {r + 1}/{args.rounds}: {name}", file=sys.stderr)
            runs[name].append(run_once(binary, extra[name], args.cpu))
    measures = [k for k, v in runs["before"][0].items() if isinstance(v, dict) and "median_us" in v]
    table: dict[str, Any] = {}
    for m in measures:
        if not all(m in r for rs in runs.values() for r in rs):
            continue
        row: dict[str, Any] = {}
        for name in builds:
            for stat in ("median_us", "p99_us"):
                row[f"{name}_{stat}"] = spread([r[m][stat] for r in runs[name]])
        for stat in ("median_us", "p99_us"):
            row[f"speedup_{stat[:-3]}"] = round(row[f"before_{stat}"][0] / row[f"after_{stat}"][0], 2)
        table[m] = row
    result = {
        "builds": builds,
        "configs": {k: c for k, c in configs.items() if c},
        "rounds": args.rounds,
        "cpu": args.cpu,
        "machine": platform.machine(),
        "note": "each cell: [median, min, max] over the rounds of that build's median or p99 (us)",
        "measures": table,
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
