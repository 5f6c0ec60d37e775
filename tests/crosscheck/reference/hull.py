"""The independent check: the convex hull of the Minkowski difference.

A and B are (polytope cores) swept by radii rA, rB. The signed distance of A and B equals the
signed distance of the origin to K = core(A) - core(B), minus rA + rB. K is built as the convex
hull (Qhull) of all vertex differences; the origin's distance is the minimum over K's
triangles of the exact point-triangle distance, negated when the origin is inside.
Cylinders use their inscribed HULL_POLY-gon prism (error < R (1 - cos(pi/HULL_POLY))).
Segment-segment pairs (a flat K) use nested golden-section minimisation instead.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import SIGNS, dist_point_seg, dot, golden_min, norm

HULL_POLY = 128
HULL_CHECK = (
    "independent check of every stored pair: convex hull (Qhull) of the Minkowski difference "
    "of the polytope cores (cylinders as 128-gon prisms), signed "
    "distance of the origin to it via exact point-triangle distances, minus radii; segment-segment "
    "pairs by nested golden-section search; a cylinder is bracketed by its inscribed and circumscribed "
    "prisms (width <= 2e-5 m) and the reference must lie inside the bracket"
)


def core_vertices(sh, k, outer=False):
    kind = sh["kind"]
    if kind == "seg":
        p0, p1 = sh["p0"][k], sh["p1"][k]
        pts = p0[None] if np.allclose(p0, p1, rtol=0, atol=1e-15) else np.stack([p0, p1])
        return pts, float(sh["rad"][k])
    if kind == "box":
        return sh["c"][k] + (SIGNS * sh["h"][k]) @ sh["r"][k].T, 0.0
    th = 2.0 * math.pi * np.arange(HULL_POLY) / HULL_POLY
    rho = sh["rad"][k] / (math.cos(math.pi / HULL_POLY) if outer else 1.0)
    ring = np.stack([rho * np.cos(th), rho * np.sin(th), np.zeros_like(th)], axis=1)
    loc = np.concatenate([ring + [0, 0, sh["hl"][k]], ring - [0, 0, sh["hl"][k]]])
    return sh["c"][k] + loc @ sh["r"][k].T, 0.0


def origin_triangle_distance(a, b, c):
    """Exact distance from the origin to triangles (T, 3) each."""
    n = np.cross(b - a, c - a)
    nn = norm(n)
    good = nn > 1e-300
    nu = n / np.where(good, nn, 1.0)[:, None]
    h = dot(a, nu)
    p = h[:, None] * nu  # projection of the origin onto the plane
    inside = good.copy()
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= dot(np.cross(v - u, p - u), n) >= 0.0
    edge = np.minimum(
        np.minimum(dist_point_seg(np.zeros_like(a), a, b), dist_point_seg(np.zeros_like(a), b, c)),
        dist_point_seg(np.zeros_like(a), c, a),
    )
    return np.where(inside, np.abs(h), edge).min()


def hull_sd_one(pa, pb):
    from scipy.spatial import ConvexHull

    pts = (pa[:, None, :] - pb[None, :, :]).reshape(-1, 3)
    hull = ConvexHull(pts)
    tri = pts[hull.simplices]
    d = origin_triangle_distance(tri[:, 0], tri[:, 1], tri[:, 2])
    inside = np.all(hull.equations[:, 3] < 0.0)
    return -d if inside else d


def segseg_nested(a, b, iters=60):
    p0, u0 = a["p0"], a["p1"] - a["p0"]
    q0, v0 = b["p0"], b["p1"] - b["p0"]

    def outer(s):
        p = p0 + s[:, None] * u0
        return golden_min(lambda t: norm(p - (q0 + t[:, None] * v0)), s.shape, iters)

    return golden_min(outer, (p0.shape[0],), iters) - a["rad"] - b["rad"]


def hull_check(a, b):
    """Returns (N, 2): a lower and an upper bound of the signed distance (equal unless a
    cylinder is involved, whose circumscribed and inscribed prisms bracket it)."""
    if a["kind"] == "seg" and b["kind"] == "seg":
        v = segseg_nested(a, b)
        return np.stack([v, v], axis=1)
    n = len(a["c"] if "c" in a else a["p0"])
    cyl = "cyl" in (a["kind"], b["kind"])
    out = np.empty((n, 2))
    for k in range(n):
        for col, outer in ((1, False), (0, True)):
            if outer and not cyl:
                out[k, 0] = out[k, 1]
                continue
            pa, ra = core_vertices(a, k, outer)
            pb, rb = core_vertices(b, k, outer)
            out[k, col] = hull_sd_one(pa, pb) - ra - rb
    return out
