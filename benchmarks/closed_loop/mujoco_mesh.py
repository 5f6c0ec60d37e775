"""Vendor meshes for the MuJoCo judge: binary STL reading, connected shells, and the convex
decomposition (`mesh_parts`) whose part hulls MuJoCo collides."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["PART_SIZE", "MAX_PARTS", "read_stl", "mesh_components", "mesh_parts"]

#: Target size (m) of a mesh part of the convex decomposition (`mesh_parts`) ...
PART_SIZE = 0.02
#: ... and the most parts of one mesh.
MAX_PARTS = 48


def read_stl(path: Path | str) -> np.ndarray:
    """The triangles (n, 3, 3) of a binary STL file (m)."""
    b = Path(path).read_bytes()
    n = int(np.frombuffer(b[80:84], np.uint32)[0])
    dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    return np.frombuffer(b[84 : 84 + 50 * n], dt)["v"].astype(float)


def mesh_components(tri: np.ndarray) -> list[np.ndarray]:
    """The connected components (shells sharing vertices) of a triangle mesh (n, 3, 3), each
    as its triangles, largest first."""
    _, inv = np.unique(tri.reshape(-1, 3).round(9), axis=0, return_inverse=True)
    inv = inv.reshape(-1, 3)
    parent = np.arange(int(inv.max()) + 1)
    changed = True
    while changed:  # label propagation: every vertex to the smallest label of its triangles
        low = parent[inv].min(1)
        new = parent.copy()
        np.minimum.at(new, inv.ravel(), np.repeat(low, 3))
        new = new[new]
        changed = not np.array_equal(new, parent)
        parent = new
    lab = parent[inv[:, 0]]
    ids, counts = np.unique(lab, return_counts=True)
    return [tri[lab == i] for i in ids[np.argsort(-counts, kind="stable")]]


def mesh_parts(tri: np.ndarray, part_size: float = PART_SIZE, max_parts: int = MAX_PARTS) -> list[np.ndarray]:
    """A convex decomposition of a triangle mesh (n, 3, 3) for the judge: every connected
    component (`mesh_components`) cut into spatially compact clusters of its triangles
    (k-means on the triangle centroids, deterministic seeding; about one cluster per
    `part_size` cube of the component's bounding box, at most `max_parts`), each returned
    as its vertices (m, 3). Every triangle lies in one cluster, so the union of the
    clusters' convex hulls encloses the mesh, and hugs it far more closely than the hull of
    the whole mesh where the mesh is concave or has separate shells."""
    return [p for comp in mesh_components(tri) for p in _clusters(comp, part_size, max_parts)]


def _clusters(tri: np.ndarray, part_size: float, max_parts: int) -> list[np.ndarray]:
    """`mesh_parts` of one connected component."""
    c = tri.mean(axis=1)
    ext = np.maximum(c.max(0) - c.min(0), 1e-9)
    k = int(min(max_parts, np.prod(np.maximum(1, np.ceil(ext / part_size)))))
    k = max(1, min(k, len(tri) // 8))
    # k-means on every n-th centroid (at most 4000), farthest-point seeded from the one
    # nearest the mean; then every triangle to its nearest centre
    fit = c[:: max(1, len(c) // 4000)]
    centers = [fit[int(np.argmin(np.linalg.norm(fit - fit.mean(0), axis=1)))]]
    dmin = np.linalg.norm(fit - centers[0], axis=1)
    for _ in range(k - 1):
        centers.append(fit[int(np.argmax(dmin))])
        dmin = np.minimum(dmin, np.linalg.norm(fit - centers[-1], axis=1))
    cen = np.array(centers)

    def nearest(x: np.ndarray) -> np.ndarray:
        return np.argmin((cen**2).sum(1)[None] - 2.0 * x @ cen.T, axis=1)

    lab = nearest(fit)
    for _ in range(50):
        for i in range(k):
            sel = lab == i
            if sel.any():
                cen[i] = fit[sel].mean(0)
        new = nearest(fit)
        if np.array_equal(new, lab):
            break
        lab = new
    lab = nearest(c)
    parts = []
    for i in range(k):
        v = np.unique(tri[lab == i].reshape(-1, 3), axis=0)
        if len(v) < 4:
            continue
        # a flat cluster has no volume for the hull: give it one of 0.1 mm
        w = v - v.mean(0)
        _, sv, vt = np.linalg.svd(w, full_matrices=False)
        if sv[-1] < 1e-5 * math.sqrt(len(v)):
            v = np.concatenate([v, v + 1e-4 * vt[-1]])
        parts.append(v)
    return parts
