"""Batched evaluation of a kernel over (sample, body, body) rows, optionally in worker
processes, and the python-fcl comparison."""

from __future__ import annotations

import numpy as np

from .hull import hull_check
from .kernels import exact_sd, shape_batch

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
