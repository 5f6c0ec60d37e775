"""The python-fcl baseline labeller (`fcl.distance` per enabled pair)."""

from __future__ import annotations

import copy
import math

import numpy as np

from .scene import Scene, check_chunks, load_scene


class FclLabeller:
    """Labels chunks with python-fcl: one `fcl.distance` call per enabled pair per waypoint,
    shared request/result objects, body poses from the numpy forward kinematics.

    Unsigned distance mode (FCL's signed mode is unreliable): a colliding pair returns -1,
    reported as a step distance of 0.0 (in collision, depth unknown)."""

    def __init__(self, scene: Scene | None = None, solver: str = "libccd"):
        import fcl

        self.fcl = fcl
        self.scene = copy.deepcopy(scene if scene is not None else load_scene())
        solvers = {"libccd": fcl.GJKSolverType.GST_LIBCCD, "indep": fcl.GJKSolverType.GST_INDEP}
        self.request = fcl.DistanceRequest(
            enable_nearest_points=False, enable_signed_distance=False, gjk_solver_type=solvers[solver]
        )
        self.result = fcl.DistanceResult()
        self._build()

    def _build(self):
        """Creates one collision object per body and the list of enabled object pairs."""
        fcl = self.fcl
        geoms = []
        for b in self.scene.bodies:
            if b.shape == "box":
                geoms.append(fcl.Box(*b.size))
            elif b.shape == "sphere":
                geoms.append(fcl.Sphere(b.size[0]))
            elif b.shape == "capsule":
                geoms.append(fcl.Capsule(b.size[0], b.size[1]))
            else:
                geoms.append(fcl.Cylinder(b.size[0], b.size[1]))
        self.objects = [fcl.CollisionObject(g, fcl.Transform()) for g in geoms]
        self.pair_objects = [(self.objects[i], self.objects[j]) for i, j in self.scene.pairs]

    def attach(self, arm: str, shape: str, size, pose4x4):
        """Adds (or replaces) the object held by `arm` (see `Scene.attach`)."""
        self.scene.attach(arm, shape, size, pose4x4)
        self._build()

    def label(self, q0: np.ndarray, chunks: np.ndarray) -> dict:
        """Same contract as `PyBulletLabeller.label`."""
        chunks = check_chunks(q0, chunks)
        n, h, _ = chunks.shape
        poses = self.scene.body_poses(chunks.reshape(n * h, -1))
        rot = np.ascontiguousarray(poses[:, :, :3, :3])
        pos = np.ascontiguousarray(poses[:, :, :3, 3])
        distance, req, res = self.fcl.distance, self.request, self.result
        out = np.empty(n * h)
        for k in range(n * h):
            for b, o in enumerate(self.objects):
                o.setRotation(rot[k, b])
                o.setTranslation(pos[k, b])
            d = math.inf
            for oa, ob in self.pair_objects:
                x = distance(oa, ob, req, res)
                d = min(d, x)
            out[k] = max(d, 0.0)
        step = out.reshape(n, h)
        return {"step_min_dist": step, "collision": (step <= 0.0).any(axis=1)}
