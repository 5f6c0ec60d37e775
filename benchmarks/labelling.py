#!/usr/bin/env python3
"""Labelling throughput side by side: `cofree` vs. PyBullet and python-fcl on the same scene
(the shipped dual PiPER holding a cup in the left gripper) and the same 16-step joint
chunks, one thread each, in one run. Prints JSON: chunks/s per labeller and cofree's ratio
to each baseline; the baselines check the 16 waypoints only, cofree also the swept motion
between them.

Two sets, side by side: ``scene`` (the random reaching chunks as drawn) and ``near`` (chunks
of a 20x larger draw whose arms pass within ``NEAR_M`` = 30 mm of contact or touch, as
datagen's near-miss oversampling makes most of a training set; there the swept check's
bisection does most of cofree's work).

    python3 benchmarks/labelling.py [--chunks 600] [--repeats 3] [--sets scene,near]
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


NEAR_M = 0.03


def near_contact(robot, scene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """`n` chunks of a 20x larger draw whose minimum distance over the horizon (cofree's
    label, swept motion included) is below NEAR_M, and the fraction of the draw they are."""
    q0, chunks = baselines.make_chunks(scene, 20 * n, seed + 1)
    lab = robot.label(q0, chunks, mode="joint", threads=1, enforce_velocity=False)
    near = np.flatnonzero(lab["d_min_mm"] < NEAR_M * 1e3)
    if len(near) < n:
        raise SystemExit(f"only {len(near)} of {len(q0)} chunks pass within {NEAR_M * 1e3:.0f} mm")
    return q0[near[:n]], chunks[near[:n]], len(near) / len(q0)


def best_rate(fn, n: int, repeats: int) -> float:
    """Best of `repeats` timed runs (chunks/s), after one warm-up run."""
    fn()
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t))
    return max(rates)


def one_set(robot, pyb, fcl, q0, chunks, repeats: int) -> dict:
    """Rates, ratios and agreement of the three labellers on one set of chunks."""
    # cofree: the velocity check is off so that the same waypoints are labelled
    ours = lambda: robot.label(q0, chunks, mode="joint", threads=1, enforce_velocity=False)  # noqa: E731
    rates = {
        "cofree": best_rate(ours, len(q0), repeats),
        "pybullet_getClosestPoints_0.2m": best_rate(lambda: pyb.label(q0, chunks), len(q0), repeats),
        "fcl_distance": best_rate(lambda: fcl.label(q0, chunks), len(q0), repeats),
    }
    a = ours()
    b = pyb.label(q0, chunks)
    waypoint_clear = (
        np.isfinite(b["step_min_dist"]) & (b["step_min_dist"] < 0.2) & (b["step_min_dist"] > 0.005)
    )
    diff = np.abs(a["step_min_dist"] - b["step_min_dist"])[waypoint_clear]
    return {
        "chunks": len(q0),
        "chunks_per_s": {k: round(v, 1) for k, v in rates.items()},
        "cofree_speedup": {k: round(rates["cofree"] / v, 1) for k, v in rates.items() if k != "cofree"},
        "within_30mm_or_touching": float((a["d_min_mm"] < NEAR_M * 1e3).mean()),
        "collision_rate": {
            "cofree_waypoints_and_sweeps": float(a["collision"].mean()),
            "pybullet_waypoints": float(b["collision"].mean()),
        },
        "max_abs_diff_vs_pybullet_mm": round(float(diff.max()) * 1000, 3) if diff.size else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sets", default="scene,near", help="comma-separated: scene, near")
    args = ap.parse_args()

    scene = baselines.load_scene()
    robot = cofree.Robot.default()
    robot.attach(*CUP, CUP_POSE)
    pyb = baselines.PyBulletLabeller(distance=0.2, route="split")
    pyb.attach(*CUP, CUP_POSE)
    fcl = baselines.FclLabeller()
    fcl.attach(*CUP, CUP_POSE)

    sets = {}
    for name in [x.strip() for x in args.sets.split(",") if x.strip()]:
        if name == "near":
            q0, chunks, frac = near_contact(robot, scene, args.chunks, args.seed)
            sets[name] = {
                "fraction_of_draw": round(frac, 4),
                **one_set(robot, pyb, fcl, q0, chunks, args.repeats),
            }
        else:
            q0, chunks = baselines.make_chunks(scene, args.chunks, args.seed)
            sets[name] = one_set(robot, pyb, fcl, q0, chunks, args.repeats)
    out = {
        "scene": {
            "robot": "dual PiPER + cup (cylinder) in the left gripper",
            "enabled_pairs": len(robot.pairs),
            "horizon": 16,
            "threads": 1,
            "machine": platform.processor() or platform.machine(),
        },
        "target_speedup_over_pybullet": 100,
        "sets": sets,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
