#!/usr/bin/env python3
"""Baseline clearance labellers for the CoFree dual-PiPER scene: PyBullet and python-fcl.

Both baselines label the same (start q0, 16-step joint chunk) pairs as the project's
labeller: for every waypoint, the minimum distance over the enabled body pairs, and whether
any waypoint is in collision. They are discrete: only the 16 waypoints are checked, not
the motion between them (the project's labeller adds a swept-motion check).

The scene is read from `urdf/piper_dual.urdf` and `urdf/piper_dual.srdf` with xml.etree;
nothing is shared with the project's Rust code. Enabled pairs follow the project's rule:
bodies on different links, minus the link pairs the SRDF disables; a grasped object is
checked against everything except its own arm's hand (link6 and the links below it) and
against the other arm's object.

Joint vectors have 14 values, ordered as `JOINT_ORDER`; `joint8` of each gripper mimics
`joint7` (multiplier -1).

Run `python3 benchmarks/baselines.py` for the self-test and timings (JSON on stdout).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
from baseline_labellers import FclLabeller, PyBulletLabeller, Scene, load_scene
from baseline_labellers.scene import ARMS, DT, HORIZON, JOINT_ORDER, transform

__all__ = ["FclLabeller", "PyBulletLabeller", "Scene", "load_scene", "make_chunks", "throughput"]


def throughput(labeller, q0: np.ndarray, chunks: np.ndarray, repeats: int = 1) -> float:
    """Chunks labelled per second (single thread, wall clock) after a short warm-up: the
    fastest of `repeats` timed runs over all chunks, the run least disturbed by other load."""
    warm = min(len(q0), 10)
    labeller.label(q0[:warm], chunks[:warm])
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        labeller.label(q0, chunks)
        best = min(best, time.perf_counter() - t)
    return len(q0) / best


def make_chunks(scene: Scene, n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n reproducible (q0, chunk) pairs: both arms reaching forward and inward, then a
    constant joint velocity uniform in [-1, 1] rad/s on the 12 arm joints for 16 steps at
    30 Hz, clipped to the joint limits. Returns q0 (n, 14) and chunks (n, 16, 14)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.limits()
    centre = np.array([-0.5, 1.2, -1.1, 0.0, 0.5, 0.0, 0.5, 1.2, -1.1, 0.0, -0.5, 0.0, 0.02, 0.02])
    spread = np.array([0.3, 0.3, 0.3, 0.3, 0.3, 0.5] * 2 + [0.0, 0.0])
    q0 = np.clip(centre + spread * rng.uniform(-1.0, 1.0, (n, 14)), lo, hi)
    v = np.zeros((n, 14))
    v[:, :12] = rng.uniform(-1.0, 1.0, (n, 12))
    k = np.arange(1, HORIZON + 1)[None, :, None]
    chunks = np.clip(q0[:, None, :] + v[:, None, :] * k * DT, lo, hi)
    return q0, chunks


def _compare(pb: dict, fc: dict) -> dict:
    a, b = pb["step_min_dist"], fc["step_min_dist"]
    sep = (a > 0.0) & (b > 0.0)
    diff = np.abs(a - b)[sep]
    return {
        "collision_fraction_pybullet": float(pb["collision"].mean()),
        "collision_fraction_fcl": float(fc["collision"].mean()),
        "collision_label_disagreements": int((pb["collision"] != fc["collision"]).sum()),
        "waypoints_separated_in_both": int(sep.sum()),
        "step_min_dist_max_abs_diff_separated_mm": float(diff.max() * 1e3) if diff.size else None,
        "step_min_dist_p99_abs_diff_separated_mm": (
            float(np.quantile(diff, 0.99) * 1e3) if diff.size else None
        ),
    }


def _fk_error(scene: Scene, labeller: PyBulletLabeller, q: np.ndarray) -> dict:
    """Largest tcp pose difference between PyBullet and the numpy forward kinematics."""
    fk = scene.fk(q)
    pos, rot = 0.0, 0.0
    for arm in ARMS:
        t_pb, t_np = labeller.link_poses(q, f"{arm}_tcp"), fk[f"{arm}_tcp"]
        pos = max(pos, float(np.linalg.norm(t_pb[:, :3, 3] - t_np[:, :3, 3], axis=1).max()))
        rel = np.einsum("sji,sjk->sik", t_pb[:, :3, :3], t_np[:, :3, :3])
        cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        rot = max(rot, float(np.arccos(cos).max()))
    return {"tcp_max_position_error_mm": pos * 1e3, "tcp_max_rotation_error_mrad": rot * 1e3}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per measurement (best kept)")
    args = ap.parse_args()

    scene = load_scene()
    q0, chunks = make_chunks(scene, args.chunks, args.seed)
    # The project's benchmark scene: a cup (cylinder r 3 cm, 10 cm long) in the left gripper.
    cup = ("left", "cylinder", (0.03, 0.10), transform((0.0, 0.0, 0.02)))
    report = {
        "chunks": args.chunks,
        "waypoints": args.chunks * HORIZON,
        "seed": args.seed,
        "repeats": args.repeats,
    }
    for name, obj in (("robot", None), ("robot_with_cup", cup)):
        split = PyBulletLabeller(scene, route="split")
        whole = PyBulletLabeller(scene, route="whole")
        fcl_lab = FclLabeller(scene)
        for lab in (split, whole, fcl_lab):
            if obj is not None:
                lab.attach(*obj)
        rates = {}
        for lab, tag in ((split, "split"), (whole, "whole")):
            for dist in (1.0, 0.2):
                lab.distance = dist
                rates[f"pybullet_{tag}_d{dist}"] = throughput(lab, q0, chunks, args.repeats)
            lab.distance = 1.0
        rates["fcl"] = throughput(fcl_lab, q0, chunks, args.repeats)
        labels = split.label(q0, chunks)
        entry = {
            "pairs": len(split.scene.pairs),
            "pybullet_queries_per_waypoint": {"split": len(split.queries), "whole": len(whole.queries)},
            "chunks_per_s": {k: round(v, 1) for k, v in rates.items()},
            **_compare(labels, fcl_lab.label(q0, chunks)),
            "pybullet_routes_max_abs_diff_mm": float(
                np.abs(labels["step_min_dist"] - whole.label(q0, chunks)["step_min_dist"]).max() * 1e3
            ),
            "step_min_dist_range_m": [
                float(labels["step_min_dist"].min()),
                float(labels["step_min_dist"].max()),
            ],
        }
        types, want = split.geometry_types(), split.scene_types()
        entry["pybullet_geometry_mismatches"] = {k: types.get(k) for k in want if types.get(k) != want[k]}
        if obj is None:
            entry["fk"] = _fk_error(scene, split, chunks.reshape(-1, len(JOINT_ORDER)))
        report[name] = entry
        split.close()
        whole.close()
    checks = {
        "fk_tcp_within_0.01_mm": report["robot"]["fk"]["tcp_max_position_error_mm"] < 0.01,
        # every body (capsules included) loaded as its own type, link by link
        "geometry_loaded_as_is": all(
            not report[k]["pybullet_geometry_mismatches"] for k in ("robot", "robot_with_cup")
        ),
        "routes_agree": all(
            report[k]["pybullet_routes_max_abs_diff_mm"] < 1e-6 for k in ("robot", "robot_with_cup")
        ),
        # Bullet's 1 mm box/cylinder margin rounds edges and corners (up to ~1.5 mm per pair);
        # the maximum is not checked: FCL's capsule-cylinder distance can be ~30 mm off.
        "pybullet_fcl_p99_within_2_mm": all(
            (report[k]["step_min_dist_p99_abs_diff_separated_mm"] or 0.0) < 2.0
            for k in ("robot", "robot_with_cup")
        ),
    }
    report["checks"] = checks
    print(json.dumps(report, indent=2))
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
