"""Collision primitives fitted to the PiPER meshes, for `gen_piper_dual.py` (numpy only,
deterministic; the method is described in that script's docstring): STL reading, the
primitives (capsule, sphere, cylinder, box) with their volumes and signed distances, the
per-piece fits and the choice of the number of pieces per link."""

import math
import os
from pathlib import Path

import numpy as np

MESH_DIR = Path(__file__).resolve().parent / "meshes"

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
    """Distances of points p (n, 3) from the segment a-b."""
    ab = b - a
    l2 = ab @ ab
    t = np.zeros(len(p)) if l2 < 1e-18 else np.clip((p - a) @ ab / l2, 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1)


def perp_frame(d):
    """Two unit vectors that complete the unit vector d to a right-handed frame."""
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def principal_axes(p):
    """Principal axes of points p (n, 3), as columns, largest variance first."""
    _, v = np.linalg.eigh(np.cov((p - p.mean(0)).T))
    return v[:, ::-1]


def axis_rotation(x):
    """Rotation matrix of the rotation vector x (Rodrigues)."""
    th = float(np.linalg.norm(x))
    if th < 1e-15:
        return np.eye(3)
    k = np.asarray(x) / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


def volume(pr):
    """Volume (m^3) of a primitive."""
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
    """Volume weight of a primitive kind: GENERAL_PENALTY for boxes and cylinders, else 1."""
    return 1.0 if pr["kind"] in ("capsule", "sphere") else GENERAL_PENALTY


def nelder_mead(f, x0, step, iters):
    """Minimum (x, f(x)) of f from x0: Nelder-Mead, initial simplex of size step, at most iters steps."""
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
    """Smallest capsule (or sphere) around the hull points h from `start`, sized from all points p."""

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
    """Smallest cylinder around the hull points h from `start`, sized from all points p."""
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
    """Smallest oriented box around the hull points h from `start`, sized from all points p."""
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
    """Axis-aligned bounds (lo, hi) of a list of primitives."""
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
# Closing the fit over the triangles
# ------------------------------------------------------------------------------------------

LEAF = 5e-4  # a triangle no primitive holds whole is split until its edges are this short (m)


def mesh_triangles(names):
    """The triangles (n, 3, 3) of the named meshes, concatenated."""
    return np.concatenate([read_stl(MESH_DIR / f"{n}.STL") for n in names])


def _covered(tri, prims):
    """For triangles (n, 3, 3): True where one primitive holds all three vertices (so, being
    convex, the whole triangle)."""
    v = tri.reshape(-1, 3)
    ok = np.zeros(len(tri), bool)
    for pr in prims:
        ok |= (signed_distance(v, pr) <= 0.0).reshape(-1, 3).all(1)
    return ok


def _split(tri):
    """Each triangle (n, 3, 3) cut into four at its edge midpoints."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    return np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])


def uncovered_leaves(tri, prims, leaf=LEAF):
    """The pieces of the triangles that no single primitive holds, split down to edges of at
    most `leaf` (m): (m, 3, 3). Empty when every triangle lies in the union."""
    out = []
    todo = tri[~_covered(tri, prims)]
    while len(todo):
        edge = np.linalg.norm(todo - np.roll(todo, 1, axis=1), axis=2).max(1)
        out.append(todo[edge <= leaf])
        big = _split(todo[edge > leaf])
        todo = big[~_covered(big, prims)]
    return np.concatenate(out) if out else np.zeros((0, 3, 3))


def grow(pr, x, margin):
    """Primitive pr grown, as little as its shape allows, so that the ball of radius `margin`
    around each point of x (n, 3) lies inside it."""
    pr = dict(pr)
    if pr["kind"] in ("capsule", "sphere"):
        pr["r"] = max(pr["r"], float((signed_distance(x, pr) + pr["r"]).max()) + margin)
        return pr
    if pr["kind"] == "cylinder":
        raise ValueError("growing a cylinder is not implemented (cylinders are off)")
    q = (x - pr["c"]) @ pr["R"]
    lo = np.minimum(-pr["size"] / 2, (q - margin).min(0))
    hi = np.maximum(pr["size"] / 2, (q + margin).max(0))
    pr["c"] = pr["c"] + pr["R"] @ ((lo + hi) / 2)
    pr["size"] = hi - lo
    return pr


def enclose_triangles(tri, prims, leaf=LEAF):
    """The primitives grown until they hold every triangle of the mesh, not only its vertices.

    A triangle is held if one primitive holds its three vertices (the primitives are
    convex). The others are split down to pieces with edges of at most `leaf`; such a piece
    lies within `leaf` of each of its vertices, so it is held when one vertex lies at least
    `leaf` deep inside a primitive (a signed distance is 1-Lipschitz). For a piece where
    none does, the vertex least outside grows the primitive it is least outside of until it
    holds it that deep (capsule and sphere: radius; box: the faces it crosses). Repeated
    until nothing is left out. Returns (primitives, growth in m per primitive)."""
    prims = [dict(p) for p in prims]
    start = [dict(p) for p in prims]
    for _ in range(8):
        leaves = uncovered_leaves(tri, prims, leaf)
        if len(leaves) == 0:
            break
        v = leaves.reshape(-1, 3)
        sd = np.stack([signed_distance(v, pr) for pr in prims]).reshape(len(prims), -1, 3)
        best = sd.min(0)  # (m, 3): each vertex's depth in its best primitive
        bad = best.min(1) > -leaf
        if not bad.any():
            break
        corner = np.argmin(best[bad], axis=1)
        rows = np.flatnonzero(bad)
        x = leaves[rows, corner]
        owner = np.argmin(sd[:, rows, corner], axis=0)
        for k in np.unique(owner):
            prims[k] = grow(prims[k], x[owner == k], leaf + EPS)
    else:
        raise SystemExit("the triangle enclosure did not converge")
    growth = [growth_of(a, b) for a, b in zip(start, prims)]
    return prims, growth


def growth_of(before, after):
    """How far (m) a grown primitive's surface moved out at most."""
    if before["kind"] in ("capsule", "sphere"):
        return float(after["r"] - before["r"])
    return float(np.abs(after["size"] - before["size"]).max())


def surface_protrusion(tri, prims, samples=16, seed=0):
    """Largest signed distance (m) of `samples` random points per triangle from the union of
    prims: a check independent of the enclosure's own rule (< 0: all inside)."""
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(3), (len(tri), samples))
    pts = np.concatenate([np.einsum("tsk,tkd->tsd", w, tri).reshape(-1, 3), tri.reshape(-1, 3)])
    return float(np.min([signed_distance(pts, pr) for pr in prims], axis=0).max())
