#!/usr/bin/env python3
"""Labelling throughput side by side: `cofree` vs. PyBullet and python-fcl on the same scene
(the shipped dual PiPER holding a cup in the left gripper) and the same 16-step joint
chunks, one thread each, in one run. Prints JSON: chunks/s per labeller and cofree's ratio
to each baseline; the baselines check the 16 waypoints only, cofree also the swept motion
between them.

    python3 benchmarks/labelling.py [--chunks 600] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import cofree

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baselines

CUP = ("left", "cylinder", [0.03, 0.10])
CUP_POSE = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.02], [0.0, 0.0, 0.0, 1.0]]
)


def best_rate(fn, n: int, repeats: int) -> float:
    """Best of `repeats` timed runs (chunks/s), after one warm-up run."""
    fn()
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t))
    return max(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scene = baselines.load_scene()
    q0, chunks = baselines.make_chunks(scene, args.chunks, args.seed)
    robot = cofree.Robot.default()
    robot.attach(*CUP, CUP_POSE)

    pyb = baselines.PyBulletLabeller(distance=0.2, route="split")
    pyb.attach(*CUP, CUP_POSE)
    fcl = baselines.FclLabeller()
    fcl.attach(*CUP, CUP_POSE)

    # cofree: the velocity check is off so that the same waypoints are labelled
    ours = lambda: robot.label(q0, chunks, mode="joint", threads=1, enforce_velocity=False)  # noqa: E731
    rates = {
        "cofree": best_rate(ours, len(q0), args.repeats),
        "pybullet_getClosestPoints_0.2m": best_rate(lambda: pyb.label(q0, chunks), len(q0), args.repeats),
        "fcl_distance": best_rate(lambda: fcl.label(q0, chunks), len(q0), args.repeats),
    }
    a = ours()
    b = pyb.label(q0, chunks)
    waypoint_clear = (
        np.isfinite(b["step_min_dist"]) & (b["step_min_dist"] < 0.2) & (b["step_min_dist"] > 0.005)
    )
    diff = np.abs(a["step_min_dist"] - b["step_min_dist"])[waypoint_clear]
    out = {
        "scene": {
            "robot": "dual PiPER + cup (cylinder) in the left gripper",
            "enabled_pairs": len(robot.pairs),
            "chunks": len(q0),
            "horizon": int(chunks.shape[1]),
            "threads": 1,
            "machine": platform.processor() or platform.machine(),
        },
        "chunks_per_s": {k: round(v, 1) for k, v in rates.items()},
        "cofree_speedup": {k: round(rates["cofree"] / v, 1) for k, v in rates.items() if k != "cofree"},
        "collision_rate": {
            "cofree_waypoints_and_sweeps": float(a["collision"].mean()),
            "pybullet_waypoints": float(b["collision"].mean()),
        },
        "max_abs_diff_vs_pybullet_mm": round(float(diff.max()) * 1000, 3) if diff.size else None,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
