#!/usr/bin/env python3
"""Independent reference for signed distances between the collision shapes of
`urdf/piper_dual.urdf` (plus one grasped object per arm).

Writes `tests/data/crosscheck.json`, which the Rust geometry tests compare against.
Nothing here is shared with the Rust code: the URDF is parsed with xml.etree, forward
kinematics and every distance routine are written from scratch with numpy.

Signed distance convention: positive = separation distance, negative = minus the
penetration depth (the minimal translation distance that separates the two shapes).

Methods (see README.md next to this file):
  * sphere/capsule vs sphere/capsule: closed-form segment-segment distance minus radii.
  * sphere/capsule vs box: SAT over the exact candidate axis set decides overlap and gives
    the exact penetration depth; separated pairs use an exact feature enumeration
    (segment endpoints vs box, segment vs the 12 box edges).
  * box vs box: 15-axis SAT (exact depth when overlapping); separated pairs: exact feature
    enumeration (16 vertex-box, 144 edge-edge distances).
  * cylinder vs sphere: closed-form signed point-cylinder distance minus radius.
  * cylinder vs capsule: separated pairs: convex 1-D minimisation (golden section) of the
    signed point-cylinder distance along the segment; overlapping pairs: SAT against an
    inscribed and a circumscribed 2048-gon prism, which bracket the true depth.
  * cylinder vs box: separated pairs: exact feature enumeration (box vertices, golden-section
    along the 12 box edges, cylinder support point against the 6 box faces); overlapping
    pairs: bracketing prism SAT as above.
Every stored pair is checked against a second, independent method: the convex hull (Qhull) of
the Minkowski difference of the two shapes' polytope cores, with the origin's signed distance
taken over the hull's triangles (cylinders are bracketed by inscribed and circumscribed
prisms); segment-segment pairs use nested golden-section search. The reference must agree
with (lie inside) that check within 5e-5 m or the pair is stored as null; python-fcl is
compared as well and its disagreements are reported.

Usage: python3 tests/crosscheck/gen_reference.py [--out PATH] [--samples N] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from reference.evaluate import evaluate, fcl_distances
from reference.hull import HULL_CHECK
from reference.kernels import METHODS, norm, pair_type
from reference.model import JOINT_ORDER, OBJECTS, Robot, Scene
from reference.sampling import sample_configs

ROOT = Path(__file__).resolve().parents[2]
URDF_REL = "urdf/piper_dual.urdf"
OUT_REL = "tests/data/crosscheck.json"

MAX_DISTANCE = 0.30  # pairs farther apart than this are not stored
TOL = 5e-5  # agreement required between the reference and the hull check


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / OUT_REL))
    ap.add_argument("--samples", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=20240611)
    ap.add_argument("--no-fcl", action="store_true", help="skip the python-fcl comparison")
    ap.add_argument("--workers", type=int, default=1, help="processes for the distance and hull passes")
    args = ap.parse_args()
    t0 = time.time()
    rng = np.random.default_rng(args.seed)
    robot = Robot(ROOT / URDF_REL)
    scene = Scene(robot)
    print(f"{scene.n} bodies: {', '.join(scene.names)}")

    q, kinds = sample_configs(scene, args.samples, rng)
    print(f"sampled {len(q)} configurations in {time.time() - t0:.1f} s")
    C, R, tcp = scene.poses(q)

    pairs = np.array(
        [(i, j) for i in range(scene.n) for j in range(i + 1, scene.n) if scene.links[i] != scene.links[j]]
    )
    brad = np.array([scene.bounding_radius(b) for b in range(scene.n)])
    S = len(q)
    sidx = np.repeat(np.arange(S), len(pairs))
    bi, bj = np.tile(pairs[:, 0], S), np.tile(pairs[:, 1], S)
    lower = norm(C[sidx, bi] - C[sidx, bj]) - brad[bi] - brad[bj]
    keep = lower <= MAX_DISTANCE
    sidx, bi, bj = sidx[keep], bi[keep], bj[keep]

    workers = max(1, min(args.workers, os.cpu_count() or 1))
    d = evaluate(scene, C, R, sidx, bi, bj, "exact", workers=workers)
    print(f"exact distances for {len(d)} pairs in {time.time() - t0:.1f} s")
    keep = d <= MAX_DISTANCE
    sidx, bi, bj, d = sidx[keep], bi[keep], bj[keep], d[keep]
    types = np.array([pair_type(scene, i, j) for i, j in zip(bi, bj)])
    for t in sorted(set(types)):
        print(f"  {t:17s} {np.sum(types == t):7d} pairs")

    d_hull = evaluate(scene, C, R, sidx, bi, bj, "hull", chunk=100, workers=workers)
    print(f"hull check done in {time.time() - t0:.1f} s")
    d_fcl = None if args.no_fcl else fcl_distances(scene, C, R, sidx, bi, bj)
    print(f"fcl comparison done in {time.time() - t0:.1f} s")

    # distance of the reference value outside the hull bracket [lower, upper]
    dis_hull = np.maximum(np.maximum(d_hull[:, 0] - d, d - d_hull[:, 1]), 0.0)
    width_hull = d_hull[:, 1] - d_hull[:, 0]
    bad = dis_hull > TOL
    if np.any(bad):
        print(f"WARNING: {bad.sum()} pairs disagree with the hull check by > {TOL} m; stored as null")

    # summary
    summary = {}
    print("\nper pair type: count, penetrating count, distance range, max distance of the reference outside")
    print("the hull-check bracket and the bracket's max width (non-zero only for cylinder prisms),")
    print("python-fcl signed distance vs reference (max |diff| for separated / penetrating pairs, and")
    print("how many pairs differ by more than 0.05 mm and 1 mm)")
    hdr = (
        f"{'pair type':17s} {'pairs':>7s} {'pen':>6s} {'min [m]':>9s} {'max [m]':>8s} {'hull [m]':>10s} {'brkt [mm]':>8s} "
        f"{'fcl sep [mm]':>12s} {'fcl pen [mm]':>12s} {'>0.05mm':>8s} {'>1mm':>6s}"
    )
    print(hdr)
    for t in sorted(set(types)):
        m = types == t
        row = {
            "pairs": int(m.sum()),
            "penetrating": int((d[m] < 0).sum()),
            "min": round(float(d[m].min()), 7),
            "max": round(float(d[m].max()), 7),
            "hull_check_max_abs_diff": float(f"{dis_hull[m].max():.3g}"),
            "hull_check_max_bracket": float(f"{width_hull[m].max():.3g}"),
        }
        line = (
            f"{t:17s} {row['pairs']:7d} {row['penetrating']:6d} {row['min']:9.5f} {row['max']:8.5f} "
            f"{row['hull_check_max_abs_diff']:10.1e} {row['hull_check_max_bracket'] * 1e3:8.5f} "
        )
        if d_fcl is not None:
            df = np.abs(d_fcl - d)
            sep, pen = m & (d >= 0), m & (d < 0)
            row.update(
                {
                    "fcl_separated_max_abs_diff": float(f"{df[sep].max() if sep.any() else 0.0:.3g}"),
                    "fcl_penetrating_max_abs_diff": float(f"{df[pen].max() if pen.any() else 0.0:.3g}"),
                    "fcl_over_0.05mm": int((df[m] > 5e-5).sum()),
                    "fcl_over_1mm": int((df[m] > 1e-3).sum()),
                }
            )
            line += (
                f"{row['fcl_separated_max_abs_diff'] * 1e3:12.4f} {row['fcl_penetrating_max_abs_diff'] * 1e3:12.4f} "
                f"{row['fcl_over_0.05mm']:8d} {row['fcl_over_1mm']:6d}"
            )
        summary[t] = row
        print(line)
    print("\nmethods:")
    for t in sorted(set(types)):
        print(f"  {t}: {METHODS[t]}")
    print(f"  check (all pairs): {HULL_CHECK}")

    per_sample = [[] for _ in range(S)]
    for s, i, j, v, b in zip(sidx, bi, bj, d, bad):
        per_sample[s].append([int(i), int(j), None if b else round(float(v), 7)])
    samples = [
        {
            "kind": kinds[s],
            "q": [float(x) for x in q[s]],
            "tcp": [[round(float(x), 9) for x in tcp[s, k].ravel()] for k in range(2)],
            "pairs": per_sample[s],
        }
        for s in range(S)
    ]
    data = {
        "urdf": URDF_REL,
        "generator": "tests/crosscheck/gen_reference.py",
        "seed": args.seed,
        "joint_order": JOINT_ORDER,
        "mimic": {"left_joint8": ["left_joint7", -1.0, 0.0], "right_joint8": ["right_joint7", -1.0, 0.0]},
        "objects": OBJECTS,
        "bodies": scene.names,
        "body_links": scene.links,
        "body_shapes": scene.shapes,
        "max_distance": MAX_DISTANCE,
        "sign_convention": "positive = separation distance, negative = -(penetration depth) = minus the "
        "minimal translation distance",
        "reference_accuracy_m": 1e-7,
        "methods": {t: METHODS[t] for t in sorted(set(types))},
        "check": HULL_CHECK,
        "summary": summary,
        "samples": samples,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, separators=(",", ":")) + "\n")
    n_near = sum(k == "near" for k in kinds)
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): {S} samples ({S - n_near} uniform, {n_near} near), "
        f"{len(d)} pairs, {time.time() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
