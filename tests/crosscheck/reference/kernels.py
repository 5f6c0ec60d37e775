"""Exact signed-distance kernels between boxes, segments (spheres, capsules) and cylinders,
vectorised over a leading batch axis, and the dispatch by shape pair (`exact_sd`)."""

from __future__ import annotations

import math

import numpy as np

N_POLY = 2048  # prism sides used to bracket cylinder penetration depths


def dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def norm(a):
    return np.sqrt(dot(a, a))


def to_local(p, c, r):
    """World point(s) p into the frame (c, r); p (..., 3), c (N,3), r (N,3,3) broadcast on N."""
    return np.einsum("n...j,nji->n...i", p - c.reshape(c.shape[0], *([1] * (p.ndim - 2)), 3), r)


def sd_point_box(p, c, r, h):
    """Signed distance of points p (N, ..., 3) to boxes (c, r, half extents h) (N, ...)."""
    loc = to_local(p, c, r)
    hh = h.reshape(h.shape[0], *([1] * (loc.ndim - 2)), 3)
    d = np.abs(loc) - hh
    return norm(np.maximum(d, 0.0)) + np.minimum(d.max(axis=-1), 0.0)


def sd_point_cyl(p, c, r, hl, rad):
    """Signed distance of points p (N, ..., 3) to cylinders (axis = local z, half length hl)."""
    loc = to_local(p, c, r)
    shp = (hl.shape[0],) + (1,) * (loc.ndim - 2)
    rho = np.hypot(loc[..., 0], loc[..., 1])
    dx = rho - rad.reshape(shp)
    dz = np.abs(loc[..., 2]) - hl.reshape(shp)
    return np.hypot(np.maximum(dx, 0.0), np.maximum(dz, 0.0)) + np.minimum(np.maximum(dx, dz), 0.0)


def dist_point_seg(p, a, b):
    ab = b - a
    den = dot(ab, ab)
    t = np.where(den > 1e-30, dot(p - a, ab) / np.where(den > 1e-30, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return norm(p - (a + t[..., None] * ab))


def dist_seg_seg(p1, q1, p2, q2):
    """Exact distance between segments [p1,q1] and [p2,q2] (Ericson, Real-Time Collision
    Detection 5.1.9), made robust for (near-)parallel and degenerate segments by also taking
    the four endpoint-to-segment distances: every candidate is a realised distance and the
    true minimum is either the interior solution or involves an endpoint."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = dot(d1, d1), dot(d2, d2), dot(d2, r)
    c, b = dot(d1, r), dot(d1, d2)
    denom = a * e - b * b
    ok = (a > 1e-30) & (e > 1e-30) & (denom > 1e-14 * a * e)
    safe = np.where(ok, denom, 1.0)
    s = np.where(ok, np.clip((b * f - c * e) / safe, 0.0, 1.0), 0.0)
    e_s = np.where(e > 1e-30, e, 1.0)
    a_s = np.where(a > 1e-30, a, 1.0)
    t = np.where(e > 1e-30, (b * s + f) / e_s, 0.0)
    s = np.where(t < 0.0, np.clip(-c / a_s, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_s, 0.0, 1.0), s))
    s = np.where(a > 1e-30, s, 0.0)
    t = np.clip(t, 0.0, 1.0)
    best = norm(p1 + d1 * s[..., None] - (p2 + d2 * t[..., None]))
    for cand in (
        dist_point_seg(p1, p2, q2),
        dist_point_seg(q1, p2, q2),
        dist_point_seg(p2, p1, q1),
        dist_point_seg(q2, p1, q1),
    ):
        best = np.minimum(best, cand)
    return best


SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(SIGNS[i] != SIGNS[j]) == 1]
)  # 12 box edges


def box_vertices(c, r, h):
    return c[:, None, :] + np.einsum("nij,nkj->nki", r, SIGNS[None, :, :] * h[:, None, :])


def unit_axes(v, eps=1e-9):
    """Normalise candidate axes; degenerate ones (|v| < eps) are flagged invalid."""
    n = norm(v)
    ok = n > eps
    return v / np.where(ok, n, 1.0)[..., None], ok


def sat_max(axes, ok, dc, width_fns):
    """max over valid unit axes of |n.dc| - sum(widths(n)) ; axes (N, A, 3)."""
    sep = np.abs(np.einsum("nai,ni->na", axes, dc))
    for fn in width_fns:
        sep = sep - fn(axes)
    sep = np.where(ok, sep, -np.inf)
    return sep.max(axis=1)


def w_box(r, h):
    return lambda n: np.einsum("nak,nk->na", np.abs(np.einsum("nai,nik->nak", n, r)), h)


def w_seg(u_half):
    return lambda n: np.abs(np.einsum("nai,ni->na", n, u_half))


def w_prism(r, hl, rho, npoly):
    def fn(n):
        loc = np.einsum("nai,nik->nak", n, r)
        perp = np.hypot(loc[..., 0], loc[..., 1])
        psi = np.arctan2(loc[..., 1], loc[..., 0])
        step = 2.0 * math.pi / npoly
        delta = np.mod(psi + 0.5 * step, step) - 0.5 * step
        return hl[:, None] * np.abs(loc[..., 2]) + rho[:, None] * perp * np.cos(delta)

    return fn


def prism_axes(r, npoly):
    """Unique side-face normals and rim-edge directions of a regular npoly-gon prism whose
    vertices sit at angles 2*pi*k/npoly in the (x, y) plane of frame r. (N, npoly/2, 3) each."""
    phi = (np.arange(npoly // 2) + 0.5) * (2.0 * math.pi / npoly)
    ex, ey = r[:, None, :, 0], r[:, None, :, 1]
    normals = np.cos(phi)[None, :, None] * ex + np.sin(phi)[None, :, None] * ey
    edges = -np.sin(phi)[None, :, None] * ex + np.cos(phi)[None, :, None] * ey
    return normals, edges


def golden_min(f, shape, iters=90):
    """Minimise convex f(t) on [0, 1] elementwise (golden section), returns the minimum value."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = np.zeros(shape), np.ones(shape)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    best = np.minimum(np.minimum(f(lo), f(hi)), np.minimum(f1, f2))
    for _ in range(iters):
        m = f1 < f2
        lo, hi = np.where(m, lo, x1), np.where(m, x2, hi)
        xn = np.where(m, hi - g * (hi - lo), lo + g * (hi - lo))
        fn = f(xn)
        x1, x2 = np.where(m, xn, x2), np.where(m, x1, xn)
        f1, f2 = np.where(m, fn, f2), np.where(m, f1, fn)
        best = np.minimum(best, fn)
    return best


# ---- pair kernels; each returns the signed distance per row ---------------------------------


def k_segseg(a, b):
    d = dist_seg_seg(a["p0"], a["p1"], b["p0"], b["p1"])
    return d - a["rad"] - b["rad"]


def sd_segment_box(p0, p1, c, r, h):
    """Signed distance between segments and boxes (exact)."""
    u = p1 - p0
    m = 0.5 * (p0 + p1)
    box_ax = np.transpose(r, (0, 2, 1))  # (N,3,3) rows = axes
    cross, ok_c = unit_axes(np.cross(u[:, None, :], box_ax))
    axes = np.concatenate([box_ax, cross], axis=1)
    ok = np.concatenate([np.ones(box_ax.shape[:2], bool), ok_c], axis=1)
    sat = sat_max(axes, ok, m - c, [w_box(r, h), w_seg(0.5 * u)])
    # separated: exact enumeration of closest features
    ends = np.stack([p0, p1], axis=1)
    d = sd_point_box(ends, c, r, h).min(axis=1)
    v = box_vertices(c, r, h)
    e0, e1 = v[:, EDGES[:, 0]], v[:, EDGES[:, 1]]
    dee = dist_seg_seg(p0[:, None], p1[:, None], e0, e1).min(axis=1)
    sep = np.maximum(np.minimum(d, dee), 0.0)
    return np.where(sat < 0.0, sat, sep)


def k_segbox(a, b):
    return sd_segment_box(a["p0"], a["p1"], b["c"], b["r"], b["h"]) - a["rad"]


def k_boxbox(a, b):
    ra, rb = a["r"], b["r"]
    ax_a, ax_b = np.transpose(ra, (0, 2, 1)), np.transpose(rb, (0, 2, 1))
    cross, ok_c = unit_axes(np.cross(ax_a[:, :, None, :], ax_b[:, None, :, :]).reshape(-1, 9, 3))
    axes = np.concatenate([ax_a, ax_b, cross], axis=1)
    ok = np.concatenate([np.ones((ra.shape[0], 6), bool), ok_c], axis=1)
    sat = sat_max(axes, ok, b["c"] - a["c"], [w_box(ra, a["h"]), w_box(rb, b["h"])])
    va, vb = box_vertices(a["c"], ra, a["h"]), box_vertices(b["c"], rb, b["h"])
    d = np.minimum(
        sd_point_box(va, b["c"], rb, b["h"]).min(axis=1), sd_point_box(vb, a["c"], ra, a["h"]).min(axis=1)
    )
    ea0, ea1 = va[:, EDGES[:, 0]][:, :, None], va[:, EDGES[:, 1]][:, :, None]
    eb0, eb1 = vb[:, EDGES[:, 0]][:, None], vb[:, EDGES[:, 1]][:, None]
    dee = dist_seg_seg(ea0, ea1, eb0, eb1).reshape(ra.shape[0], -1).min(axis=1)
    sep = np.maximum(np.minimum(d, dee), 0.0)
    return np.where(sat < 0.0, sat, sep)


def prism_sat_bracket(extra_axes, extra_ok, dc, widths, cyl, npoly):
    """SAT of a convex polytope (given by its own axes/width) against the inscribed and the
    circumscribed npoly-gon prism of the cylinder. Returns (sd_inscribed, sd_circumscribed)."""
    r, hl, rad = cyl["r"], cyl["hl"], cyl["rad"]
    normals, rim = prism_axes(r, npoly)
    cap = r[:, None, :, 2]
    own_dirs = extra_axes["dirs"]  # (N, k, 3) edge directions of the other shape
    cr1, ok1 = unit_axes(np.cross(own_dirs[:, :, None, :], cap[:, :, None, :]).reshape(r.shape[0], -1, 3))
    cr2, ok2 = unit_axes(np.cross(own_dirs[:, :, None, :], rim[:, None, :, :]).reshape(r.shape[0], -1, 3))
    axes = np.concatenate([extra_axes["normals"], cap, normals, cr1, cr2], axis=1)
    ok = np.concatenate([extra_ok, np.ones((r.shape[0], 1 + normals.shape[1]), bool), ok1, ok2], axis=1)
    out = [
        sat_max(axes, ok, dc, widths + [w_prism(r, hl, rho, npoly)])
        for rho in (rad, rad / math.cos(math.pi / npoly))
    ]
    return out[0], out[1]


def k_segcyl(a, b, npoly=N_POLY, iters=90):
    p0, p1, c, r, hl, rad = a["p0"], a["p1"], b["c"], b["r"], b["hl"], b["rad"]
    n = p0.shape[0]
    u = p1 - p0
    point_like = norm(u) < 1e-12
    sd_pt = sd_point_cyl(p0[:, None], c, r, hl, rad)[:, 0]

    def f(t):
        return sd_point_cyl((p0 + t[:, None] * u)[:, None], c, r, hl, rad)[:, 0]

    sep = golden_min(f, (n,), iters)
    udir, _ = unit_axes(u[:, None, :], 1e-12)
    sd_in, sd_out = prism_sat_bracket(
        {"normals": np.zeros((n, 0, 3)), "dirs": udir},
        np.zeros((n, 0), bool),
        0.5 * (p0 + p1) - c,
        [w_seg(0.5 * u)],
        b,
        npoly,
    )
    pen = 0.5 * (sd_in + sd_out)  # used when the circumscribed prism overlaps
    d = np.where(sd_out < 0.0, pen, sep)
    return np.where(point_like, sd_pt, d) - a["rad"]


def k_boxcyl(a, b, npoly=N_POLY, iters=90):
    c, r, h = a["c"], a["r"], a["h"]
    cc, rc, hl, rad = b["c"], b["r"], b["hl"], b["rad"]
    n = c.shape[0]
    ax = np.transpose(r, (0, 2, 1))
    sd_in, sd_out = prism_sat_bracket(
        {"normals": ax, "dirs": ax}, np.ones((n, 3), bool), cc - c, [w_box(r, h)], b, npoly
    )
    pen = 0.5 * (sd_in + sd_out)  # used when the circumscribed prism overlaps
    # separated: enumeration
    v = box_vertices(c, r, h)
    e0, e1 = v[:, EDGES[:, 0]], v[:, EDGES[:, 1]]

    def f(t):
        return sd_point_cyl(e0 + t[..., None] * (e1 - e0), cc, rc, hl, rad)

    d_edge = golden_min(f, (n, 12), iters).min(axis=1)
    d_vert = sd_point_cyl(v, cc, rc, hl, rad).min(axis=1)
    caxis = rc[:, :, 2]
    d_face = np.full(n, np.inf)
    for i in range(3):
        for sgn in (-1.0, 1.0):
            nrm = sgn * r[:, :, i]
            off = dot(nrm, c) + h[:, i]
            an = dot(caxis, nrm)
            perp = -nrm - (-an)[:, None] * caxis
            pl = norm(perp)
            pu = perp / np.where(pl > 1e-12, pl, 1.0)[:, None]
            pu = np.where((pl > 1e-12)[:, None], pu, 0.0)
            sup = cc - (np.sign(an) * hl)[:, None] * caxis + rad[:, None] * pu
            loc = np.einsum("ni,nij->nj", sup - c, r)
            others = [k for k in range(3) if k != i]
            inside = np.all(np.abs(loc[:, others]) <= h[:, others], axis=1)
            val = dot(nrm, sup) - off
            d_face = np.minimum(d_face, np.where(inside & (val >= 0.0), val, np.inf))
    sep = np.maximum(np.minimum(np.minimum(d_edge, d_vert), d_face), 0.0)
    return np.where(sd_out < 0.0, pen, sep)


# ---- dispatch by shape pair -----------------------------------------------------------------

RANK = {"seg": 0, "box": 1, "cyl": 2}
METHODS = {
    "sphere-sphere": "closed form: centre distance minus radii (segment-segment routine)",
    "capsule-sphere": "closed form: point-segment distance minus radii",
    "capsule-capsule": "closed form: segment-segment distance (Ericson 5.1.9, endpoint-robust) minus radii",
    "box-sphere": "exact: signed point-box distance minus radius",
    "box-capsule": "exact: segment-box SAT (6 axes) for overlap depth, else feature enumeration "
    "(endpoints vs box, segment vs 12 edges); minus radius",
    "box-box": "exact: 15-axis SAT for overlap depth, else feature enumeration "
    "(16 vertex-box + 144 edge-edge distances)",
    "cylinder-sphere": "exact: signed point-cylinder distance minus radius",
    "capsule-cylinder": "separated: golden-section minimisation of the (convex) signed point-cylinder "
    "distance along the segment, minus radius; overlapping: SAT against inscribed and "
    "circumscribed 2048-gon prisms (bracket < 1e-7 m), midpoint",
    "box-cylinder": "separated: feature enumeration (box vertices, golden section along the 12 box edges, "
    "cylinder support point vs 6 box faces); overlapping: SAT against inscribed and "
    "circumscribed 2048-gon prisms (bracket < 1e-7 m), midpoint",
}


def pair_type(scene, i, j):
    return "-".join(sorted([scene.shapes[i], scene.shapes[j]]))


def shape_batch(scene, b, c, r):
    """Shape parameters of body b for the rows of c (N,3), r (N,3,3)."""
    shape, size = scene.shapes[b], scene.sizes[b]
    n = c.shape[0]
    if shape in ("sphere", "capsule"):
        half = 0.0 if shape == "sphere" else 0.5 * size[1]
        ax = r[:, :, 2]
        return {"kind": "seg", "p0": c - half * ax, "p1": c + half * ax, "rad": np.full(n, size[0])}
    if shape == "box":
        return {"kind": "box", "c": c, "r": r, "h": np.broadcast_to(0.5 * size, (n, 3))}
    return {"kind": "cyl", "c": c, "r": r, "hl": np.full(n, 0.5 * size[1]), "rad": np.full(n, size[0])}


def exact_sd(a, b, npoly=N_POLY, iters=90):
    ka, kb = a["kind"], b["kind"]
    if RANK[ka] > RANK[kb]:
        a, b, ka, kb = b, a, kb, ka
    if (ka, kb) == ("seg", "seg"):
        return k_segseg(a, b)
    if (ka, kb) == ("seg", "box"):
        return k_segbox(a, b)
    if (ka, kb) == ("box", "box"):
        return k_boxbox(a, b)
    if (ka, kb) == ("seg", "cyl"):
        return k_segcyl(a, b, npoly, iters)
    if (ka, kb) == ("box", "cyl"):
        return k_boxcyl(a, b, npoly, iters)
    raise ValueError((ka, kb))
