#!/usr/bin/env python3
"""Generate `piper_dual.urdf`: two AgileX PiPER arms with grippers, mounted like the
Cobot Magic follower arms.

Sources (see shared facts, PiPER section 9/10):
- joint origins: current AgileX description, *variant B* (matches firmware >= S-V1.6-3,
  SDK DH `dh_is_offset=1`): joint2 pitch -0.1359, joint3 yaw -1.7939;
- joint limits: SDK soft limits (`piper_param_manager.py`). The MoveIt/Isaac URDF gives
  J1 upper = 2.168, a typo for 2.618; we use +-2.618. J4 +-1.745 and J6 +-2.0944 follow the
  SDK/current URDF, not the legacy +-1.832 / +-3.14;
- joint velocity: 3.0 rad/s, the firmware's maximum joint speed setting (0x474 range 0-3 rad/s),
  not the URDF's 5 rad/s placeholder, which the arm cannot reach;
- fingers: joint7 prismatic 0..0.035 m (one finger), joint8 mirrors it (mimic, multiplier -1),
  so the jaw opening is 2 * joint7 and each gripper has one degree of freedom;
- visual geometry: AgileX's meshes (`urdf/meshes/*.STL`, each in its link frame);
- collision geometry: fitted to those meshes (see `fit_link`): every mesh vertex lies inside
  the primitives of its link. link6 (a 4 mm flange disc) is merged into gripper_base (same
  frame) and carries no collision geometry of its own;
- mounting: Cobot Magic follower bases at (0.23875, +-0.300, 0.775) in the footprint frame,
  facing +X, upright (rpy = 0).

Collision fit, per link (numpy only, deterministic): the mesh vertices are cut into NBINS
slabs along their principal axis; a dynamic programme over the slabs picks, for
1..MAX_PIECES pieces, the contiguous grouping whose quick closed-form primitives (capsules
and boxes along the piece's principal axes and the link axes) have the least total volume.
Each chosen piece is then fitted properly: the minimal enclosing capsule (Nelder-Mead over
its segment end points, radius = max vertex distance; a sphere when the segment is
shorter than SPHERE_BELOW) and the minimal oriented box (Nelder-Mead over its rotation),
keeping the box only when it is GENERAL_PENALTY times smaller (spheres and capsules take
the checker's cheap exact distance path). A piece of an AXIAL link that the link's joint
axis passes through is the smallest capsule on that axis instead. Cylinders are available
(COFREE_FIT_KINDS=capsule,cylinder,box) but off: the cross-check reference has no exact
cylinder-cylinder method. The number of pieces is the smallest whose union volume is
within MIN_GAIN of the smallest one found. Every final primitive is sized from *all* the
vertices of its piece (radius = max distance, box = extents), plus EPS, so the enclosure
holds by construction; the script checks it again on the printed values and writes the fit
report `urdf/collision_fit.json` (mesh volume, union volume on a 1 mm grid, excess).

Run `python3 urdf/gen_piper_dual.py` (needs numpy; 1-3 minutes on 2 cores) to
regenerate; the committed files are its output.
"""

import json
import math
import os
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE / "meshes"
PI_2 = 1.5708
PI = 3.1416

# (name, parent, child, xyz, rpy, axis, lower, upper)
ARM_JOINTS = [
    ("joint1", "base_link", "link1", (0, 0, 0.123), (0, 0, 0), (-2.618, 2.618)),
    ("joint2", "link1", "link2", (0, 0, 0), (PI_2, -0.1359, -PI), (0.0, 3.14)),
    ("joint3", "link2", "link3", (0.28503, 0, 0), (0, 0, -1.7939), (-2.967, 0.0)),
    ("joint4", "link3", "link4", (-0.021984, -0.25075, 0), (PI_2, 0, 0), (-1.745, 1.745)),
    ("joint5", "link4", "link5", (0, 0, 0), (-PI_2, 0, 0), (-1.22, 1.22)),
    ("joint6", "link5", "link6", (8.8259e-5, -0.091, 0), (PI_2, 0, 0), (-2.0944, 2.0944)),
]

# Links in URDF order. Value: the meshes whose vertices the link's collision geometry
# encloses (all in the link's frame), or [] for none. `visual` is the link's own mesh.
LINKS = {
    "base_link": ["base_link"],
    "link1": ["link1"],
    "link2": ["link2"],
    "link3": ["link3"],
    "link4": ["link4"],
    "link5": ["link5"],
    "link6": [],  # flange disc: enclosed by gripper_base's geometry (same frame)
    "gripper_base": ["gripper_base", "link6"],
    "link7": ["link7"],
    "link8": ["link8"],
    "tcp": [],
}
# Links whose joint housing (the piece the link's own joint axis passes through) is fitted as
# a capsule on that axis: link2's shoulder housing turns about joint2 right above base_link,
# 5 mm clear of it at every angle; a box there would dip its corners into the base at some
# joint angles (a false self-contact), a capsule on the axis keeps the clearance the same at
# every angle, as the real housing does.
AXIAL = {"link2"}
VISUAL = {name: name for name in LINKS if name != "tcp"}

MOUNTS = {"left": (0.23875, 0.300, 0.775), "right": (0.23875, -0.300, 0.775)}
TCP_Z = 0.1  # grasp frame: between the finger pads (pads span z = 0.059..0.136 in gripper_base)

MAX_PIECES = 4  # primitives per link at most
MIN_GAIN = float(
    os.environ.get("COFREE_FIT_MIN_GAIN", "0.25")
)  # fewest pieces within 25 % of the smallest union
GENERAL_PENALTY = 1.25  # a box or cylinder must be 1.25x smaller than the capsule
SPHERE_BELOW = 5e-4  # a capsule shorter than this (m) becomes a sphere
EPS = 1e-5  # added to every fitted radius / half extent (m)
NBINS = 16  # slabs along the principal axis
GRID = 0.001  # voxel size of the union-volume estimate (m)
KINDS = tuple(os.environ.get("COFREE_FIT_KINDS", "capsule,box").split(","))


# ------------------------------------------------------------------------------------------
# Meshes
# ------------------------------------------------------------------------------------------


def read_stl(path):
    """Triangles (n, 3, 3) of a binary STL file, as float64."""
    data = Path(path).read_bytes()
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    if len(data) != 84 + 50 * n:
        raise ValueError(f"{path}: not a binary STL ({len(data)} bytes for {n} triangles)")
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    return np.frombuffer(data, rec, n, 84)["v"].astype(np.float64)


def mesh_points(names):
    """Unique vertices and the total enclosed volume of the named meshes."""
    tris = [read_stl(MESH_DIR / f"{n}.STL") for n in names]
    pts = np.unique(np.concatenate([t.reshape(-1, 3) for t in tris]), axis=0)
    vol = sum(abs(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()) / 6 for t in tris)
    return pts, vol


# ------------------------------------------------------------------------------------------
# Primitives: dicts with `kind` and, in the link frame:
#   capsule: a, b (segment end points), r;  sphere: c, r;
#   cylinder: c (centre), d (unit axis), r, length;  box: c, R (columns = box axes), size
# ------------------------------------------------------------------------------------------


def extreme_points(p, n, seed=0):
    """Vertices extreme along n fixed pseudo-random directions: a subset of the hull's vertices."""
    if len(p) <= n:
        return p
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return p[np.unique(np.argmax(p @ d.T, axis=0))]


def seg_dist(p, a, b):
    ab = b - a
    l2 = ab @ ab
    t = np.zeros(len(p)) if l2 < 1e-18 else np.clip((p - a) @ ab / l2, 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1)


def perp_frame(d):
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def principal_axes(p):
    _, v = np.linalg.eigh(np.cov((p - p.mean(0)).T))
    return v[:, ::-1]


def axis_rotation(x):
    th = float(np.linalg.norm(x))
    if th < 1e-15:
        return np.eye(3)
    k = np.asarray(x) / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


def volume(pr):
    k = pr["kind"]
    if k == "capsule":
        return (
            math.pi * pr["r"] ** 2 * float(np.linalg.norm(pr["b"] - pr["a"])) + 4 / 3 * math.pi * pr["r"] ** 3
        )
    if k == "sphere":
        return 4 / 3 * math.pi * pr["r"] ** 3
    if k == "cylinder":
        return math.pi * pr["r"] ** 2 * pr["length"]
    return float(np.prod(pr["size"]))


def signed_distance(x, pr):
    """Signed distance (m, < 0 inside) of points x (n, 3) from a primitive."""
    k = pr["kind"]
    if k == "capsule":
        return seg_dist(x, pr["a"], pr["b"]) - pr["r"]
    if k == "sphere":
        return np.linalg.norm(x - pr["c"], axis=1) - pr["r"]
    if k == "cylinder":
        rel = x - pr["c"]
        t = rel @ pr["d"]
        radial = np.linalg.norm(rel - t[:, None] * pr["d"], axis=1) - pr["r"]
        axial = np.abs(t) - pr["length"] / 2
        out = np.hypot(np.maximum(radial, 0), np.maximum(axial, 0))
        return np.where((radial <= 0) & (axial <= 0), np.maximum(radial, axial), out)
    q = np.abs((x - pr["c"]) @ pr["R"]) - pr["size"] / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def weight(pr):
    return 1.0 if pr["kind"] in ("capsule", "sphere") else GENERAL_PENALTY


def nelder_mead(f, x0, step, iters):
    n = len(x0)
    xs = [np.asarray(x0, float)] + [x0 + step * np.eye(n)[i] for i in range(n)]
    fs = [f(x) for x in xs]
    for _ in range(iters):
        order = np.argsort(fs)
        xs, fs = [xs[i] for i in order], [fs[i] for i in order]
        if fs[-1] - fs[0] <= 1e-9 * abs(fs[0]):
            break
        c = np.mean(xs[:-1], axis=0)
        xr = c + (c - xs[-1])
        fr = f(xr)
        if fr < fs[0]:
            xe = c + 2 * (c - xs[-1])
            fe = f(xe)
            xs[-1], fs[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < fs[-2]:
            xs[-1], fs[-1] = xr, fr
        else:
            xc = c + 0.5 * (xs[-1] - c)
            fc = f(xc)
            if fc < fs[-1]:
                xs[-1], fs[-1] = xc, fc
            else:
                xs = [xs[0]] + [xs[0] + 0.5 * (x - xs[0]) for x in xs[1:]]
                fs = [fs[0]] + [f(x) for x in xs[1:]]
    i = int(np.argmin(fs))
    return xs[i], fs[i]


def quick_primitives(h):
    """Closed-form enclosing primitives of points h along the principal and link axes."""
    out = []
    for d in list(principal_axes(h).T) + list(np.eye(3)):
        u, w = perp_frame(d)
        t = h @ d
        q = np.stack([h @ u, h @ w], 1)
        c2 = 0.5 * (q.min(0) + q.max(0))
        rho = np.linalg.norm(q - c2, axis=1)
        base = c2[0] * u + c2[1] * w
        out.append(
            {
                "kind": "cylinder",
                "c": base + 0.5 * (t.min() + t.max()) * d,
                "d": d,
                "r": rho.max(),
                "length": t.max() - t.min(),
            }
        )
        for s in (1.0, 1.1, 1.25, 1.5):
            r = rho.max() * s
            lift = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
            t0, t1 = (t + lift).min(), (t - lift).max()
            if t1 < t0:
                t0 = t1 = 0.5 * (t0 + t1)
            out.append({"kind": "capsule", "a": base + t0 * d, "b": base + t1 * d, "r": r})
    for rot in (np.eye(3), principal_axes(h)):
        loc = h @ rot
        lo, hi = loc.min(0), loc.max(0)
        out.append({"kind": "box", "c": rot @ ((lo + hi) / 2), "R": rot, "size": hi - lo})
    return out


def fit_capsule(p, h, start):
    def f(x):
        return (
            math.pi * seg_dist(h, x[:3], x[3:]).max() ** 2 * np.linalg.norm(x[3:] - x[:3])
            + 4 / 3 * math.pi * seg_dist(h, x[:3], x[3:]).max() ** 3
        )

    x, _ = nelder_mead(f, np.r_[start["a"], start["b"]], 0.005, 2000)
    a, b = x[:3], x[3:]
    if np.linalg.norm(b - a) < SPHERE_BELOW:
        c = 0.5 * (a + b)
        return {"kind": "sphere", "c": c, "r": float(np.linalg.norm(p - c, axis=1).max()) + EPS}
    return {"kind": "capsule", "a": a, "b": b, "r": float(seg_dist(p, a, b).max()) + EPS}


def fit_cylinder(p, h, start):
    d0 = start["d"]
    u0, w0 = perp_frame(d0)

    def shape(x, pts):
        d = d0 + x[0] * u0 + x[1] * w0
        d /= np.linalg.norm(d)
        c = start["c"] + x[2] * u0 + x[3] * w0
        rel = pts - c
        t = rel @ d
        r = np.linalg.norm(rel - t[:, None] * d, axis=1).max()
        return d, c, t, r

    def f(x):
        _, _, t, r = shape(x, h)
        return math.pi * r * r * (t.max() - t.min())

    x, _ = nelder_mead(f, np.zeros(4), 0.01, 1500)
    d, c, t, r = shape(x, p)
    return {
        "kind": "cylinder",
        "c": c + 0.5 * (t.max() + t.min()) * d,
        "d": d,
        "r": float(r) + EPS,
        "length": float(t.max() - t.min()) + 2 * EPS,
    }


def fit_box(p, h, start):
    r0 = start["R"]

    def f(x):
        loc = h @ (r0 @ axis_rotation(x))
        return float(np.prod(loc.max(0) - loc.min(0)))

    x, _ = nelder_mead(f, np.zeros(3), 0.05, 800)
    rot = r0 @ axis_rotation(x)
    loc = p @ rot
    lo, hi = loc.min(0), loc.max(0)
    return {"kind": "box", "c": rot @ ((lo + hi) / 2), "R": rot, "size": hi - lo + 2 * EPS}


def fit_piece(p):
    """The best enclosing primitive of points p (see the module doc)."""
    h = extreme_points(p, 1500)
    quick = quick_primitives(h)
    fits = []
    for kind, fit in (("capsule", fit_capsule), ("cylinder", fit_cylinder), ("box", fit_box)):
        if kind in KINDS:
            start = min((q for q in quick if q["kind"] == kind), key=volume)
            fits.append(fit(p, h, start))
    return min(fits, key=lambda pr: volume(pr) * weight(pr))


def on_axis(p):
    """True if the link's joint axis (its Z axis through the origin) passes through the piece."""
    lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    return bool(np.all(lo <= 0.0) and np.all(hi >= 0.0))


def axis_capsule(p):
    """Smallest capsule (or sphere) whose segment lies on the link's Z axis and encloses p."""
    t, rho = p[:, 2], np.hypot(p[:, 0], p[:, 1])
    best = None
    for s in np.linspace(1.0, 2.0, 201):
        r = rho.max() * s
        lift = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
        t0, t1 = (t + lift).min(), (t - lift).max()
        if t1 < t0:
            t0 = t1 = 0.5 * (t0 + t1)
        v = math.pi * r * r * (t1 - t0) + 4 / 3 * math.pi * r**3
        if best is None or v < best[0]:
            best = (v, t0, t1)
    a, b = np.array([0.0, 0.0, best[1]]), np.array([0.0, 0.0, best[2]])
    if best[2] - best[1] < SPHERE_BELOW:
        c = 0.5 * (a + b)
        return {"kind": "sphere", "c": c, "r": float(np.linalg.norm(p - c, axis=1).max()) + EPS}
    return {"kind": "capsule", "a": a, "b": b, "r": float(seg_dist(p, a, b).max()) + EPS}


def fit_link(p, axial=False):
    """Primitives enclosing the points p: a list for each number of pieces 1..MAX_PIECES.
    With `axial`, a piece that the joint axis passes through is an axis capsule."""
    t = p @ principal_axes(p)[:, 0]
    edges = np.quantile(t, np.linspace(0, 1, NBINS + 1))
    slab = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, NBINS - 1)
    hull = [extreme_points(p[slab == i], 200) for i in range(NBINS)]
    cost = {}
    for i in range(NBINS):
        for j in range(i, NBINS):
            h = extreme_points(np.concatenate(hull[i : j + 1]), 300)
            if axial and on_axis(h):
                cost[i, j] = volume(axis_capsule(h))
            else:
                cost[i, j] = min(volume(q) * weight(q) for q in quick_primitives(h) if q["kind"] in KINDS)
    best = {(1, j): (cost[0, j], [(0, j)]) for j in range(NBINS)}
    for k in range(2, MAX_PIECES + 1):
        for j in range(NBINS):
            opts = [
                (best[k - 1, i - 1][0] + cost[i, j], best[k - 1, i - 1][1] + [(i, j)])
                for i in range(k - 1, j + 1)
            ]
            best[k, j] = min(opts, key=lambda o: o[0]) if opts else (math.inf, [])
    out = []
    for k in range(1, MAX_PIECES + 1):
        pieces = [p[(slab >= i) & (slab <= j)] for i, j in best[k, NBINS - 1][1]]
        out.append([axis_capsule(q) if axial and on_axis(q) else fit_piece(q) for q in pieces])
    return out


def union_volume(prims, lo, hi):
    """Volume of the union of primitives on a GRID voxel grid over the box lo..hi."""
    axes = [np.arange(lo[i] + GRID / 2, hi[i], GRID) for i in range(3)]
    inside = 0
    for x in axes[0]:
        yy, zz = np.meshgrid(axes[1], axes[2], indexing="ij")
        pts = np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], 1)
        m = np.zeros(len(pts), bool)
        for pr in prims:
            m |= signed_distance(pts, pr) <= 0
        inside += int(m.sum())
    return inside * GRID**3


def bounds(prims):
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for pr in prims:
        if pr["kind"] == "capsule":
            pts, r = np.array([pr["a"], pr["b"]]), pr["r"]
            lo, hi = np.minimum(lo, pts.min(0) - r), np.maximum(hi, pts.max(0) + r)
        elif pr["kind"] == "sphere":
            lo, hi = np.minimum(lo, pr["c"] - pr["r"]), np.maximum(hi, pr["c"] + pr["r"])
        else:
            ext = pr["r"] + pr["length"] / 2 if pr["kind"] == "cylinder" else np.linalg.norm(pr["size"]) / 2
            lo, hi = np.minimum(lo, pr["c"] - ext), np.maximum(hi, pr["c"] + ext)
    return lo, hi


def choose(p, candidates):
    """Fewest pieces whose union is within MIN_GAIN of the smallest union."""
    lo, hi = bounds(candidates[0])
    vols = [union_volume(c, lo, hi) for c in candidates]
    k = next(k for k, v in enumerate(vols) if v <= (1 + MIN_GAIN) * min(vols))
    return candidates[k], vols[k], vols


# ------------------------------------------------------------------------------------------
# URDF
# ------------------------------------------------------------------------------------------


def rpy_of(rot):
    """URDF roll/pitch/yaw with rot = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    if abs(rot[2, 0]) < 1 - 1e-12:
        return (math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0]))
    return (0.0, pitch, math.atan2(-rot[0, 1], rot[1, 1]))


def z_onto(d):
    """A rotation whose Z axis is the unit vector d."""
    u, w = perp_frame(d)
    return np.stack([u, w, d], 1)


def collision_elements(pr):
    """(kind, dims, xyz, rpy) of a primitive, URDF conventions."""
    k = pr["kind"]
    if k == "sphere":
        return ("sphere", (pr["r"],), tuple(pr["c"]), (0.0, 0.0, 0.0))
    if k == "capsule":
        axis = pr["b"] - pr["a"]
        length = float(np.linalg.norm(axis))
        return ("capsule", (pr["r"], length), tuple(0.5 * (pr["a"] + pr["b"])), rpy_of(z_onto(axis / length)))
    if k == "cylinder":
        return ("cylinder", (pr["r"], pr["length"]), tuple(pr["c"]), rpy_of(z_onto(pr["d"])))
    rot = pr["R"] * np.sign(np.linalg.det(pr["R"]))  # proper rotation (flip all axes if needed)
    return ("box", tuple(pr["size"]), tuple(pr["c"]), rpy_of(rot))


def rotation_of(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def from_element(kind, dims, xyz, rpy):
    """The primitive an emitted collision element describes (values as printed)."""
    dims = [float(fmt((v,))) for v in dims]
    c = np.array([float(fmt((v,))) for v in xyz])
    rot = rotation_of([float(fmt((v,))) for v in rpy])
    if kind == "sphere":
        return {"kind": "sphere", "c": c, "r": dims[0]}
    if kind == "capsule":
        half = 0.5 * dims[1] * rot[:, 2]
        return {"kind": "capsule", "a": c - half, "b": c + half, "r": dims[0]}
    if kind == "cylinder":
        return {"kind": "cylinder", "c": c, "d": rot[:, 2], "r": dims[0], "length": dims[1]}
    return {"kind": "box", "c": c, "R": rot, "size": np.array(dims)}


def fit_all():
    """Fitted collision elements per link and the fit report."""
    collision, report = {}, {}
    for name, meshes in LINKS.items():
        collision[name] = []
        if not meshes:
            continue
        pts, mesh_vol = mesh_points(meshes)
        prims, union, vols = choose(pts, fit_link(pts, axial=name in AXIAL))
        elems = [collision_elements(pr) for pr in prims]
        # check the enclosure on the printed values
        back = [from_element(*e) for e in elems]
        protrusion = float(np.min([signed_distance(pts, pr) for pr in back], axis=0).max())
        if protrusion > 0:
            raise SystemExit(f"{name}: a vertex is {protrusion * 1e3:.4f} mm outside the fitted primitives")
        collision[name] = elems
        report[name] = {
            "meshes": meshes,
            "vertices": len(pts),
            "primitives": [e[0] for e in elems],
            "mesh_volume_cm3": round(mesh_vol * 1e6, 2),
            "union_volume_cm3": round(union * 1e6, 2),
            "excess_volume_cm3": round((union - mesh_vol) * 1e6, 2),
            "union_volume_by_pieces_cm3": [round(v * 1e6, 2) for v in vols],
            "max_protrusion_mm": round(protrusion * 1e3, 4),
        }
        print(
            f"{name:13s} {' + '.join(report[name]['primitives']):40s} mesh {mesh_vol * 1e6:7.1f} cm3  "
            f"union {union * 1e6:7.1f} cm3  (by pieces: {', '.join(f'{v * 1e6:.0f}' for v in vols)})",
            flush=True,
        )
    return collision, report


def fmt(v):
    return " ".join(f"{x:.10g}" for x in v)


def geometry(kind, dims):
    if kind == "box":
        return f'<box size="{fmt(dims)}"/>'
    if kind == "sphere":
        return f'<sphere radius="{dims[0]:.10g}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    if kind == "capsule":
        return f'<capsule radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    raise ValueError(kind)


def link(p, name, collision):
    out = [f'  <link name="{p}_{name}">']
    if name in VISUAL:
        out.append("    <visual>")
        out.append('      <origin xyz="0 0 0" rpy="0 0 0"/>')
        out.append(f'      <geometry><mesh filename="meshes/{VISUAL[name]}.STL"/></geometry>')
        out.append("    </visual>")
    for kind, dims, xyz, rpy in collision[name]:
        out.append("    <collision>")
        out.append(f'      <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
        out.append(f"      <geometry>{geometry(kind, dims)}</geometry>")
        out.append("    </collision>")
    out.append("  </link>")
    return "\n".join(out)


def joint(p, name, kind, parent, child, xyz, rpy, axis=None, limit=None, mimic=None):
    out = [f'  <joint name="{p}_{name}" type="{kind}">']
    out.append(f'    <parent link="{parent}"/>')
    out.append(f'    <child link="{child}"/>')
    out.append(f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
    if axis is not None:
        out.append(f'    <axis xyz="{fmt(axis)}"/>')
    if limit is not None:
        lo, hi, vel, eff = limit
        out.append(
            f'    <limit lower="{lo:.10g}" upper="{hi:.10g}" velocity="{vel:.10g}" effort="{eff:.10g}"/>'
        )
    if mimic is not None:
        out.append(f'    <mimic joint="{p}_{mimic[0]}" multiplier="{mimic[1]:.10g}" offset="0"/>')
    out.append("  </joint>")
    return "\n".join(out)


def arm(p, collision):
    parts = [link(p, n, collision) for n in LINKS]
    parts.append(joint(p, "mount", "fixed", "world", f"{p}_base_link", MOUNTS[p], (0, 0, 0)))
    for name, parent, child, xyz, rpy, (lo, hi) in ARM_JOINTS:
        parts.append(
            joint(
                p,
                name,
                "revolute",
                f"{p}_{parent}",
                f"{p}_{child}",
                xyz,
                rpy,
                (0, 0, 1),
                (lo, hi, 3.0, 100.0),
            )
        )
    parts.append(
        joint(p, "joint6_to_gripper_base", "fixed", f"{p}_link6", f"{p}_gripper_base", (0, 0, 0), (0, 0, 0))
    )
    parts.append(
        joint(
            p,
            "joint7",
            "prismatic",
            f"{p}_gripper_base",
            f"{p}_link7",
            (0, 0, 0.1358),
            (PI_2, 0, 0),
            (0, 0, 1),
            (0.0, 0.035, 1.0, 10.0),
        )
    )
    parts.append(
        joint(
            p,
            "joint8",
            "prismatic",
            f"{p}_gripper_base",
            f"{p}_link8",
            (0, 0, 0.1358),
            (PI_2, 0, -PI),
            (0, 0, -1),
            (-0.035, 0.0, 1.0, 10.0),
            mimic=("joint7", -1.0),
        )
    )
    parts.append(joint(p, "tcp_joint", "fixed", f"{p}_gripper_base", f"{p}_tcp", (0, 0, TCP_Z), (0, 0, 0)))
    return parts


def main():
    collision, report = fit_all()
    body = [
        '<?xml version="1.0"?>',
        "<!-- Generated by urdf/gen_piper_dual.py; edit that script, not this file. -->",
        "<!-- Visual meshes: urdf/meshes/ (AgileX, BSD; see urdf/meshes/README.md). -->",
        '<robot name="piper_dual">',
        '  <link name="world"/>',
    ]
    body += arm("left", collision) + arm("right", collision)
    body.append("</robot>")
    out = HERE / "piper_dual.urdf"
    out.write_text("\n".join(body) + "\n")
    print(f"wrote {out}")
    settings = {
        "max_pieces": MAX_PIECES,
        "min_gain": MIN_GAIN,
        "general_penalty": GENERAL_PENALTY,
        "eps_m": EPS,
        "slabs": NBINS,
        "grid_m": GRID,
        "kinds": list(KINDS),
    }
    rep = HERE / "collision_fit.json"
    rep.write_text(
        json.dumps({"generator": "urdf/gen_piper_dual.py", "settings": settings, "links": report}, indent=1)
        + "\n"
    )
    print(f"wrote {rep}")


if __name__ == "__main__":
    main()
