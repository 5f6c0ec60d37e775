"""The PyBullet baseline labeller (`getClosestPoints`, DIRECT mode)."""

from __future__ import annotations

import copy
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .scene import URDF_PATH, Body, Scene, check_chunks, load_scene, quat_from_matrix


@contextmanager
def _quiet():
    """Silences C-level stdout/stderr (PyBullet's URDF importer warns about every link
    without inertial data)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)


def _pybullet():
    with _quiet():
        import pybullet
    return pybullet


class PyBulletLabeller:
    """Labels chunks with PyBullet `getClosestPoints` (DIRECT mode, no simulation steps).

    route="split" (the faster one): one fixed-base multibody per arm, written from the URDF
    subtree under each arm's mount joint and loaded at the mount pose. Two multibodies whose
    bodies are all pairwise enabled (left arm / right arm, an object / the other arm, the two
    objects) are queried with one body-vs-body call; every other enabled pair (intra-arm
    pairs, an object against its own arm) with one call naming both link indices.
    route="whole": the URDF as one multibody, one call per enabled pair.

    Pairs farther apart than `distance` (m) return no point; a waypoint with no pair within
    `distance` reports +inf. The cutoff changes the speed, not the values below it.
    """

    def __init__(self, scene: Scene | None = None, distance: float = 1.0, route: str = "split"):
        if route not in ("split", "whole"):
            raise ValueError(f"unknown route {route!r}")
        self.pb = _pybullet()
        self.scene = copy.deepcopy(scene if scene is not None else load_scene())
        self.distance = distance
        self.route = route
        self.cid = self.pb.connect(self.pb.DIRECT)
        self.link_index = {}  # link name -> (multibody id, link index; -1 = base)
        self.setters = []  # (multibody id, joint indices, joint objects)
        self.objects = {}  # arm -> (multibody id, position, orientation in the tcp frame)
        if route == "split":
            self._load_split()
        else:
            self._load(URDF_PATH, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
        for body in self.scene.bodies:
            if body.is_object:
                self._add_object(body)
        self._plan()

    def close(self):
        """Disconnects the PyBullet client."""
        self.pb.disconnect(physicsClientId=self.cid)

    def _load(self, path, position, orientation):
        """Loads one fixed-base multibody and records its link and joint indices."""
        pb = self.pb
        with _quiet():
            mb = pb.loadURDF(str(path), position, orientation, useFixedBase=True, physicsClientId=self.cid)
        base = pb.getBodyInfo(mb, physicsClientId=self.cid)[0].decode()
        self.link_index[base] = (mb, -1)
        by_name = {j.name: j for j in self.scene.joints}
        indices, joints = [], []
        for k in range(pb.getNumJoints(mb, physicsClientId=self.cid)):
            info = pb.getJointInfo(mb, k, physicsClientId=self.cid)
            self.link_index[info[12].decode()] = (mb, k)
            if info[2] != pb.JOINT_FIXED:
                indices.append(k)
                joints.append(by_name[info[1].decode()])
        self.setters.append((mb, indices, joints))

    def _load_split(self):
        """Writes the URDF subtree under each mount joint to a temporary file and loads it at
        the mount pose."""
        robot = ET.parse(URDF_PATH).getroot()
        with tempfile.TemporaryDirectory() as tmp:
            for mount in (j for j in self.scene.joints if j.parent == self.scene.root):
                if mount.type != "fixed":
                    raise ValueError(f"arm mount {mount.name} is not fixed")
                keep = {mount.child}
                for j in self.scene.joints:  # topological order: parents first
                    if j.parent in keep:
                        keep.add(j.child)
                arm = ET.Element("robot", name=mount.child)
                for el in robot:
                    if (el.tag == "link" and el.get("name") in keep) or (
                        el.tag == "joint" and el.find("parent").get("link") in keep
                    ):
                        e = copy.deepcopy(el)
                        # collision only: the visual meshes' relative paths do not resolve
                        # from the temporary directory
                        for v in e.findall("visual"):
                            e.remove(v)
                        arm.append(e)
                path = Path(tmp) / f"{mount.child}.urdf"
                ET.ElementTree(arm).write(path)
                self._load(path, mount.origin[:3, 3].tolist(), quat_from_matrix(mount.origin[:3, :3]))

    def attach(self, arm: str, shape: str, size, pose4x4):
        """Adds (or replaces) the object held by `arm` (see `Scene.attach`); it is moved to
        its pose in `<arm>_tcp` at every waypoint."""
        self._add_object(self.scene.attach(arm, shape, size, pose4x4))
        self._plan()

    def _add_object(self, body: Body):
        """Creates the PyBullet body of a held object (replacing the arm's previous one)."""
        pb, arm, shape = self.pb, body.arm, body.shape
        if arm in self.objects:
            pb.removeBody(self.objects[arm][0], physicsClientId=self.cid)
        r = body.size[0]
        if shape == "box":
            cs = pb.createCollisionShape(
                pb.GEOM_BOX, halfExtents=[s / 2 for s in body.size], physicsClientId=self.cid
            )
        elif shape == "sphere":
            cs = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=self.cid)
        else:
            kind = pb.GEOM_CAPSULE if shape == "capsule" else pb.GEOM_CYLINDER
            cs = pb.createCollisionShape(kind, radius=r, height=body.size[1], physicsClientId=self.cid)
        mb = pb.createMultiBody(0.0, cs, physicsClientId=self.cid)
        self.objects[arm] = (mb, body.local[:3, 3].tolist(), quat_from_matrix(body.local[:3, :3]))
        self.link_index[body.name] = (mb, -1)

    def _plan(self):
        """Turns the enabled pairs into a list of (bodyA, bodyB, linkA, linkB) queries;
        linkA = linkB = None means one body-vs-body call."""
        place = [self.link_index[b.name if b.is_object else b.link] for b in self.scene.bodies]
        colliders = {}
        for mb, link in place:
            colliders.setdefault(mb, set()).add(link)
        groups = {}
        for i, j in self.scene.pairs:
            (ma, la), (mb, lb) = sorted((place[i], place[j]))
            groups.setdefault((ma, mb), set()).add((la, lb))
        self.queries = []
        for (ma, mb), links in sorted(groups.items()):
            whole = ma != mb and len(links) == len(colliders[ma]) * len(colliders[mb])
            if whole and self.route == "split":
                self.queries.append((ma, mb, None, None))
            else:
                self.queries += [(ma, mb, la, lb) for la, lb in sorted(links)]

    def set_configuration(self, targets, k: int):
        """Sets waypoint k of the precomputed joint targets and moves the objects."""
        pb, cid = self.pb, self.cid
        for (mb, indices, _), values in zip(self.setters, targets):
            pb.resetJointStatesMultiDof(mb, indices, values[k], physicsClientId=cid)
        for arm, (mb, pos, orn) in self.objects.items():
            tcp_mb, tcp = self.link_index[f"{arm}_tcp"]
            state = pb.getLinkState(tcp_mb, tcp, physicsClientId=cid)
            p, o = pb.multiplyTransforms(state[4], state[5], pos, orn, physicsClientId=cid)
            pb.resetBasePositionAndOrientation(mb, p, o, physicsClientId=cid)

    def targets(self, q: np.ndarray) -> list:
        """Per multibody, the joint targets of configurations q (S, 14) in the nested-list
        form resetJointStatesMultiDof takes (mimic joints included)."""
        out = []
        for _, _, joints in self.setters:
            v = np.stack([j.multiplier * q[:, j.source] + j.offset for j in joints], axis=1)
            out.append(v[:, :, None].tolist())
        return out

    def min_distance(self) -> float:
        """Minimum distance over the enabled pairs at the current configuration."""
        gcp, cid, dist = self.pb.getClosestPoints, self.cid, self.distance
        d = math.inf
        for ma, mb, la, lb in self.queries:
            if la is None:
                points = gcp(ma, mb, dist, physicsClientId=cid)
            else:
                points = gcp(ma, mb, dist, la, lb, physicsClientId=cid)
            for pt in points:
                d = min(d, pt[8])
        return d

    def label(self, q0: np.ndarray, chunks: np.ndarray) -> dict:
        """q0 (N, 14), chunks (N, 16, 14) -> {"step_min_dist": (N, 16) m, "collision": (N,)}.

        q0 is accepted for signature parity with the project's labeller (whose swept check
        starts there); this discrete baseline checks the 16 waypoints only."""
        chunks = check_chunks(q0, chunks)
        n, h, _ = chunks.shape
        targets = self.targets(chunks.reshape(n * h, -1))
        out = np.empty(n * h)
        for k in range(n * h):
            self.set_configuration(targets, k)
            out[k] = self.min_distance()
        step = out.reshape(n, h)
        return {"step_min_dist": step, "collision": (step <= 0.0).any(axis=1)}

    def geometry_types(self) -> dict[str, list[str]]:
        """Link (or object) name -> the collision geometry types PyBullet reports for it,
        sorted (e.g. whether a URDF `<capsule>` was loaded as a true capsule). A link with
        several `<collision>` elements has one entry per element; PyBullet does not keep
        their URDF order, so compare them as a multiset (`scene_types`)."""
        pb = self.pb
        names = {
            getattr(pb, n): n
            for n in ("GEOM_BOX", "GEOM_SPHERE", "GEOM_CAPSULE", "GEOM_CYLINDER", "GEOM_MESH")
        }
        out: dict[str, list[str]] = {}
        for link in {b.name if b.is_object else b.link for b in self.scene.bodies}:
            mb, idx = self.link_index[link]
            shapes = pb.getCollisionShapeData(mb, idx, physicsClientId=self.cid)
            out[link] = sorted(names.get(d[2], str(d[2])) for d in shapes)
        return out

    def scene_types(self) -> dict[str, list[str]]:
        """The types `geometry_types` must report if PyBullet loaded every body as itself."""
        out: dict[str, list[str]] = {}
        for b in self.scene.bodies:
            out.setdefault(b.name if b.is_object else b.link, []).append(f"GEOM_{b.shape.upper()}")
        return {k: sorted(v) for k, v in out.items()}

    def link_poses(self, q: np.ndarray, link: str) -> np.ndarray:
        """World pose (S, 4, 4) of a URDF link frame as PyBullet computes it."""
        pb = self.pb
        mb, idx = self.link_index[link]
        q = np.atleast_2d(np.asarray(q, dtype=float))
        targets = self.targets(q)
        out = np.tile(np.eye(4), (len(q), 1, 1))
        for k in range(len(out)):
            self.set_configuration(targets, k)
            if idx < 0:
                pos, orn = pb.getBasePositionAndOrientation(mb, physicsClientId=self.cid)
            else:
                pos, orn = pb.getLinkState(mb, idx, computeForwardKinematics=True, physicsClientId=self.cid)[
                    4:6
                ]
            out[k, :3, :3] = np.reshape(pb.getMatrixFromQuaternion(orn), (3, 3))
            out[k, :3, 3] = pos
        return out
