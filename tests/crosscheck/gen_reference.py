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
import math
import os
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
URDF_REL = "urdf/piper_dual.urdf"
OUT_REL = "tests/data/crosscheck.json"

JOINT_ORDER = (
    [f"left_joint{i}" for i in range(1, 7)]
    + [f"right_joint{i}" for i in range(1, 7)]
    + ["left_joint7", "right_joint7"]
)

# Grasped objects, attached to the tool frames. size: box full extents, cylinder/capsule
# [radius, length], sphere [radius]; pose relative to `<arm>_tcp`.
OBJECTS = [
    {
        "arm": "left",
        "shape": "cylinder",
        "size": [0.03, 0.10],
        "xyz": [0.0, 0.0, 0.02],
        "rpy": [1.5708, 0.0, 0.0],
    },
    {
        "arm": "right",
        "shape": "box",
        "size": [0.03, 0.03, 0.18],
        "xyz": [0.0, 0.0, 0.05],
        "rpy": [0.0, 0.0, 0.0],
    },
]

MAX_DISTANCE = 0.30  # pairs farther apart than this are not stored
TOL = 5e-5  # agreement required between the reference and the hull check
N_POLY = 2048  # prism sides used to bracket cylinder penetration depths
NEAR_RANGE = (-0.03, 0.05)
GRIPPER_RANGE = (0.0, 0.035)


# --------------------------------------------------------------------------------------------
# URDF parsing and forward kinematics
# --------------------------------------------------------------------------------------------


def vec(text, n=3, default=0.0):
    if text is None:
        return np.full(n, default, dtype=float)
    v = np.array([float(x) for x in text.split()], dtype=float)
    assert v.shape == (n,), text
    return v


def rpy_matrix(rpy):
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform(xyz, rpy):
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy)
    t[:3, 3] = xyz
    return t


class Robot:
    def __init__(self, path: Path):
        root = ET.parse(path).getroot()
        self.links = [ln.get("name") for ln in root.findall("link")]
        self.collisions = {}  # link -> [(shape, size, transform)], in URDF order
        for ln in root.findall("link"):
            for col in ln.findall("collision"):
                org = col.find("origin")
                xyz = vec(org.get("xyz") if org is not None else None)
                rpy = vec(org.get("rpy") if org is not None else None)
                geo = col.find("geometry")[0]
                if geo.tag == "box":
                    size = list(vec(geo.get("size")))
                elif geo.tag == "sphere":
                    size = [float(geo.get("radius"))]
                elif geo.tag in ("cylinder", "capsule"):
                    size = [float(geo.get("radius")), float(geo.get("length"))]
                else:
                    raise ValueError(f"unsupported geometry {geo.tag}")
                self.collisions.setdefault(ln.get("name"), []).append((geo.tag, size, transform(xyz, rpy)))
        self.joints = {}
        for j in root.findall("joint"):
            org = j.find("origin")
            ax = j.find("axis")
            lim = j.find("limit")
            mim = j.find("mimic")
            self.joints[j.get("name")] = {
                "type": j.get("type"),
                "parent": j.find("parent").get("link"),
                "child": j.find("child").get("link"),
                "origin": transform(
                    vec(org.get("xyz") if org is not None else None),
                    vec(org.get("rpy") if org is not None else None),
                ),
                "axis": (
                    vec(ax.get("xyz") if ax is not None else None, default=0.0)
                    if ax is not None
                    else np.array([1.0, 0.0, 0.0])
                ),
                "lower": float(lim.get("lower", 0)) if lim is not None else None,
                "upper": float(lim.get("upper", 0)) if lim is not None else None,
                "mimic": (
                    (mim.get("joint"), float(mim.get("multiplier", 1)), float(mim.get("offset", 0)))
                    if mim is not None
                    else None
                ),
            }
        children = {}
        for name, j in self.joints.items():
            children.setdefault(j["parent"], []).append(name)
        parents = {j["child"] for j in self.joints.values()}
        roots = [ln for ln in self.links if ln not in parents]
        assert len(roots) == 1, roots
        self.root = roots[0]
        self.order = []  # joints in topological order
        stack = [self.root]
        while stack:
            link = stack.pop(0)
            for jn in children.get(link, []):
                self.order.append(jn)
                stack.append(self.joints[jn]["child"])

    def limits(self, names):
        return (
            np.array([self.joints[n]["lower"] for n in names]),
            np.array([self.joints[n]["upper"] for n in names]),
        )

    def fk(self, q: np.ndarray) -> dict:
        """q: (S, 14) in JOINT_ORDER. Returns link name -> (S, 4, 4) world transforms."""
        s = q.shape[0]
        val = {n: q[:, k] for k, n in enumerate(JOINT_ORDER)}
        out = {self.root: np.broadcast_to(np.eye(4), (s, 4, 4)).copy()}
        for jn in self.order:
            j = self.joints[jn]
            t = out[j["parent"]] @ j["origin"]
            if j["type"] != "fixed":
                if j["mimic"] is not None:
                    m, mult, off = j["mimic"]
                    v = mult * val[m] + off
                else:
                    v = val[jn]
                axis = j["axis"] / np.linalg.norm(j["axis"])
                motion = np.broadcast_to(np.eye(4), (s, 4, 4)).copy()
                if j["type"] in ("revolute", "continuous"):
                    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
                    motion[:, :3, :3] = (
                        np.eye(3) + np.sin(v)[:, None, None] * k + (1 - np.cos(v))[:, None, None] * (k @ k)
                    )
                elif j["type"] == "prismatic":
                    motion[:, :3, 3] = v[:, None] * axis
                else:
                    raise ValueError(j["type"])
                t = t @ motion
            out[j["child"]] = t
        return out


class Scene:
    """Collision bodies (URDF collisions + grasped objects) and their world poses."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.names, self.links, self.shapes, self.sizes, self.local = [], [], [], [], []
        for ln in robot.links:
            # body names as the Rust model gives them: the link, then `link#k` for the k-th
            # further collision element
            for k, (shape, size, tf) in enumerate(robot.collisions.get(ln, [])):
                self._add(ln if k == 0 else f"{ln}#{k}", ln, shape, size, tf)
        for obj in OBJECTS:
            self._add(
                f"{obj['arm']}_object",
                f"{obj['arm']}_tcp",
                obj["shape"],
                obj["size"],
                transform(np.array(obj["xyz"], float), obj["rpy"]),
            )
        self.arm = ["left" if n.startswith("left_") else "right" for n in self.names]
        self.n = len(self.names)

    def _add(self, name, link, shape, size, tf):
        self.names.append(name)
        self.links.append(link)
        self.shapes.append(shape)
        self.sizes.append(np.array(size, float))
        self.local.append(tf)

    def poses(self, q):
        fk = self.robot.fk(q)
        tf = np.stack([fk[ln] @ loc for ln, loc in zip(self.links, self.local)], axis=1)  # (S,B,4,4)
        tcp = np.stack([fk["left_tcp"], fk["right_tcp"]], axis=1)
        return tf[..., :3, 3].copy(), tf[..., :3, :3].copy(), tcp

    def bounding_radius(self, b):
        shape, size = self.shapes[b], self.sizes[b]
        if shape == "box":
            return 0.5 * float(np.linalg.norm(size))
        if shape == "sphere":
            return float(size[0])
        if shape == "capsule":
            return float(size[0] + 0.5 * size[1])
        return float(math.hypot(size[0], 0.5 * size[1]))


# --------------------------------------------------------------------------------------------
# Geometry kernels (vectorised over a leading batch axis)
# --------------------------------------------------------------------------------------------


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


# ---- independent check: convex hull of the Minkowski difference ---------------------------
#
# A and B are (polytope cores) swept by radii rA, rB. The signed distance of A and B equals the
# signed distance of the origin to K = core(A) - core(B), minus rA + rB. K is built as the convex
# hull (Qhull) of all vertex differences; the origin's distance is the minimum over K's
# triangles of the exact point-triangle distance, negated when the origin is inside.
# Cylinders use their inscribed HULL_POLY-gon prism (error < R (1 - cos(pi/HULL_POLY))).
# Segment-segment pairs (a flat K) use nested golden-section minimisation instead.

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


# --------------------------------------------------------------------------------------------
# Pair evaluation
# --------------------------------------------------------------------------------------------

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


_CTX = {}


def _run_task(task):
    name, i, j, s = task
    scene, C, R = _CTX["scene"], _CTX["C"], _CTX["R"]
    a = shape_batch(scene, i, C[s, i], R[s, i])
    b = shape_batch(scene, j, C[s, j], R[s, j])
    return _CTX["fns"][name](a, b)


def evaluate(scene, C, R, sidx, bi, bj, fn, chunk=400, workers=1):
    """Apply fn(shape_a, shape_b) to rows (sample sidx, body bi, body bj), grouped by body pair.
    fn is a callable or, for parallel runs, a key of KERNELS."""
    out = None
    keys = bi * scene.n + bj
    tasks, rows_of = [], []
    for key in np.unique(keys):
        rows = np.nonzero(keys == key)[0]
        i, j = divmod(int(key), scene.n)
        for k in range(0, len(rows), chunk):
            rr = rows[k : k + chunk]
            tasks.append((fn if isinstance(fn, str) else None, i, j, sidx[rr]))
            rows_of.append(rr)
    _CTX.update(scene=scene, C=C, R=R, fns=dict(KERNELS))
    if not isinstance(fn, str):
        _CTX["fns"][None] = fn
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            results = pool.map(_run_task, tasks, chunksize=1)
    else:
        results = [_run_task(t) for t in tasks]
    for rr, res in zip(rows_of, results):
        if out is None:
            out = np.empty((len(sidx),) + res.shape[1:])
        out[rr] = res
    return out


KERNELS = {"exact": exact_sd, "hull": hull_check}


# --------------------------------------------------------------------------------------------
# python-fcl comparison
# --------------------------------------------------------------------------------------------


def fcl_distances(scene, C, R, sidx, bi, bj):
    try:
        import fcl
    except ImportError:
        return None
    geoms = []
    for shape, size in zip(scene.shapes, scene.sizes):
        if shape == "box":
            geoms.append(fcl.Box(*size))
        elif shape == "sphere":
            geoms.append(fcl.Sphere(size[0]))
        elif shape == "capsule":
            geoms.append(fcl.Capsule(size[0], size[1]))
        else:
            geoms.append(fcl.Cylinder(size[0], size[1]))
    objs = [fcl.CollisionObject(g, fcl.Transform()) for g in geoms]
    req = fcl.DistanceRequest(enable_signed_distance=True)
    out = np.empty(len(sidx))
    cur = -1
    for k in np.argsort(sidx, kind="stable"):
        s = sidx[k]
        if s != cur:
            for b, o in enumerate(objs):
                o.setTransform(fcl.Transform(R[s, b], C[s, b]))
            cur = s
        res = fcl.DistanceResult()
        out[k] = fcl.distance(objs[bi[k]], objs[bj[k]], req, res)
    return out


# --------------------------------------------------------------------------------------------
# Configuration sampling
# --------------------------------------------------------------------------------------------


def inter_arm_pairs(scene):
    left = [b for b in range(scene.n) if scene.arm[b] == "left"]
    right = [b for b in range(scene.n) if scene.arm[b] == "right"]
    return np.array([(i, j) if i < j else (j, i) for i in left for j in right])


def inter_arm_min(scene, q, pairs, cutoff=NEAR_RANGE[1] + 0.02):
    """Minimum signed distance between the two arms (objects included). Values above `cutoff`
    are only bounded from below (bounding spheres), which is all the sampler needs."""
    C, R, _ = scene.poses(q)
    brad = np.array([scene.bounding_radius(b) for b in range(scene.n)])
    s = np.repeat(np.arange(q.shape[0]), len(pairs))
    bi = np.tile(pairs[:, 0], q.shape[0])
    bj = np.tile(pairs[:, 1], q.shape[0])
    d = norm(C[s, bi] - C[s, bj]) - brad[bi] - brad[bj]
    close = d <= cutoff

    def fast(a, b):
        return exact_sd(a, b, npoly=128, iters=40)

    if close.any():
        d[close] = evaluate(scene, C, R, s[close], bi[close], bj[close], fast, chunk=2000)
    return d.reshape(q.shape[0], len(pairs)).min(axis=1)


def sample_configs(scene, n_total, rng):
    lo, hi = scene.robot.limits(JOINT_ORDER)
    arm = slice(0, 12)
    n_uniform = int(round(0.4 * n_total))
    n_near = n_total - n_uniform

    def uniform(k):
        q = rng.uniform(lo, hi, size=(k, 14))
        q[:, 12:] = rng.uniform(*GRIPPER_RANGE, size=(k, 2))
        return q

    q_uniform = uniform(n_uniform)
    pairs = inter_arm_pairs(scene)

    # pool of configurations where the arms overlap deeply: joint1 turned towards the other arm
    pool = []
    need = n_near
    while sum(len(p) for p in pool) < need:
        q = uniform(2000)
        q[:, 0] = rng.uniform(-2.4, 0.2, size=2000)  # left arm swings towards -y
        q[:, 6] = rng.uniform(-0.2, 2.4, size=2000)  # right arm swings towards +y
        d = inter_arm_min(scene, q, pairs)
        pool.append(q[d < NEAR_RANGE[0] - 0.01])
    near_end = np.concatenate(pool)[:need]

    # far end: uniform configurations with the arms clearly apart
    far = []
    while sum(len(p) for p in far) < need:
        q = uniform(1000)
        d = inter_arm_min(scene, q, pairs)
        far.append(q[d > NEAR_RANGE[1] + 0.01])
    far_end = np.concatenate(far)[:need]

    grip = rng.uniform(*GRIPPER_RANGE, size=(need, 2))
    near_end[:, 12:] = grip
    far_end[:, 12:] = grip
    target = rng.uniform(*NEAR_RANGE, size=need)
    s_lo, s_hi = np.zeros(need), np.ones(need)  # d(s_lo) > target > d(s_hi)
    for _ in range(18):
        mid = 0.5 * (s_lo + s_hi)
        q = far_end + mid[:, None] * (near_end - far_end)
        d = inter_arm_min(scene, q, pairs)
        above = d > target
        s_lo, s_hi = np.where(above, mid, s_lo), np.where(above, s_hi, mid)
    q_near = far_end + (0.5 * (s_lo + s_hi))[:, None] * (near_end - far_end)
    q_near[:, arm] = np.clip(q_near[:, arm], lo[arm], hi[arm])

    kinds = ["uniform"] * n_uniform + ["near"] * n_near
    q = np.concatenate([q_uniform, q_near])
    order = rng.permutation(n_total)
    return np.round(q[order], 9), [kinds[k] for k in order]


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------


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
