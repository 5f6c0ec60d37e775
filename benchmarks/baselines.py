#!/usr/bin/env python3
"""Baseline clearance labellers for the CoFree dual-PiPER scene: PyBullet and python-fcl.

Both baselines label the same (start q0, 16-step joint chunk) pairs as the project's
labeller: for every waypoint, the minimum distance over the enabled body pairs, and whether
any waypoint is in collision. They are discrete: only the 16 waypoints are checked, not
the motion between them (the project's labeller adds a swept-motion check).

The scene is read from `urdf/piper_dual.urdf` and `urdf/piper_dual.srdf` with xml.etree;
nothing is shared with the project's Rust code. Enabled pairs follow the project's rule:
bodies on different links, minus the link pairs the SRDF disables; a grasped object is
checked against everything except its own arm's hand (link6 and the links below it) and
against the other arm's object.

Joint vectors have 14 values, ordered as `JOINT_ORDER`; `joint8` of each gripper mimics
`joint7` (multiplier -1).

Run `python3 benchmarks/baselines.py` for the self-test and timings (JSON on stdout).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
URDF_PATH = ROOT / "urdf" / "piper_dual.urdf"
SRDF_PATH = ROOT / "urdf" / "piper_dual.srdf"

ARMS = ("left", "right")
JOINT_ORDER = (
    [f"left_joint{i}" for i in range(1, 7)]
    + [f"right_joint{i}" for i in range(1, 7)]
    + ["left_joint7", "right_joint7"]
)
HORIZON = 16  # waypoints per chunk
DT = 1.0 / 30.0  # seconds between waypoints
HAND_ROOT = "link6"  # the hand is this link of an arm and every link below it
SHAPES = ("box", "sphere", "capsule", "cylinder")


# --------------------------------------------------------------------------------------------
# Transforms
# --------------------------------------------------------------------------------------------


def rpy_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y))
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def transform(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 homogeneous transform Trans(xyz) * RPY(rpy)."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy)
    t[:3, 3] = xyz
    return t


def quat_from_matrix(r: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    n = math.sqrt(sum(x * x for x in q))
    return [x / n for x in q]


def arm_of(link: str) -> str:
    """The arm a link belongs to (by its `left_` / `right_` prefix)."""
    for arm in ARMS:
        if link.startswith(arm + "_"):
            return arm
    raise ValueError(f"link {link!r} belongs to no arm")


def _floats(text, n=3):
    if text is None:
        return np.zeros(n)
    v = np.array([float(x) for x in text.split()])
    if v.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return v


# --------------------------------------------------------------------------------------------
# Scene: URDF + SRDF
# --------------------------------------------------------------------------------------------


@dataclass
class Joint:
    """A URDF joint; `value` maps a 14-vector to this joint's position."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float | None
    upper: float | None
    source: int | None = None  # column of JOINT_ORDER driving this joint
    multiplier: float = 1.0  # mimic: value = multiplier * q[source] + offset
    offset: float = 0.0


@dataclass
class Body:
    """One collision primitive. `size`: box full extents, sphere (r,), capsule/cylinder
    (r, length) with the axis along local Z (capsule length = distance between the
    hemisphere centres). `local` is its pose in the frame of `link`."""

    name: str
    link: str
    arm: str
    shape: str
    size: tuple
    local: np.ndarray
    is_object: bool = False


@dataclass
class Scene:
    """Bodies, kinematic tree and enabled pairs of the dual-arm model."""

    root: str
    links: list[str]
    joints: list[Joint]  # topological order (parents before children)
    bodies: list[Body]
    disabled: set[frozenset]  # SRDF-disabled link pairs
    hand: dict[str, set[str]]  # arm -> links of its hand
    pairs: list[tuple[int, int]] = field(default_factory=list)

    def __post_init__(self):
        self._update_pairs()

    def pair_enabled(self, a: Body, b: Body) -> bool:
        """The project's pair rule (see the module docstring)."""
        if a.is_object and b.is_object:
            return a.arm != b.arm
        if a.is_object:
            return b.link not in self.hand[a.arm]
        if b.is_object:
            return a.link not in self.hand[b.arm]
        return a.link != b.link and frozenset((a.link, b.link)) not in self.disabled

    def _update_pairs(self):
        n = len(self.bodies)
        self.pairs = [
            (i, j)
            for i in range(n)
            for j in range(i + 1, n)
            if self.pair_enabled(self.bodies[i], self.bodies[j])
        ]

    def attach(self, arm: str, shape: str, size, pose) -> Body:
        """Adds (or replaces) the object held by `arm`, at `pose` (4x4) in `<arm>_tcp`."""
        if arm not in ARMS or shape not in SHAPES:
            raise ValueError(f"bad arm {arm!r} or shape {shape!r}")
        size = tuple(float(s) for s in size)
        if len(size) != {"box": 3, "sphere": 1}.get(shape, 2):
            raise ValueError(f"bad size {size} for a {shape}")
        body = Body(
            f"{arm}_object", f"{arm}_tcp", arm, shape, size, np.array(pose, dtype=float), is_object=True
        )
        self.bodies = [b for b in self.bodies if b.name != body.name] + [body]
        self._update_pairs()
        return body

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the 14 joints of JOINT_ORDER."""
        by_name = {j.name: j for j in self.joints}
        return (
            np.array([by_name[n].lower for n in JOINT_ORDER]),
            np.array([by_name[n].upper for n in JOINT_ORDER]),
        )

    def fk(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Forward kinematics of S configurations q (S, 14): link name -> (S, 4, 4) world
        transforms, T_child = T_parent @ origin @ motion(joint value)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        s = q.shape[0]
        out = {self.root: np.broadcast_to(np.eye(4), (s, 4, 4))}
        for j in self.joints:
            t = out[j.parent] @ j.origin
            if j.type != "fixed":
                v = j.multiplier * q[:, j.source] + j.offset
                m = np.broadcast_to(np.eye(4), (s, 4, 4)).copy()
                if j.type == "prismatic":
                    m[:, :3, 3] = v[:, None] * j.axis
                else:
                    k = np.array(
                        [
                            [0.0, -j.axis[2], j.axis[1]],
                            [j.axis[2], 0.0, -j.axis[0]],
                            [-j.axis[1], j.axis[0], 0.0],
                        ]
                    )
                    m[:, :3, :3] = (
                        np.eye(3) + np.sin(v)[:, None, None] * k + (1.0 - np.cos(v))[:, None, None] * (k @ k)
                    )
                t = t @ m
            out[j.child] = t
        return out

    def body_poses(self, q: np.ndarray) -> np.ndarray:
        """World poses (S, B, 4, 4) of every body for configurations q (S, 14)."""
        links = self.fk(q)
        return np.stack([links[b.link] @ b.local for b in self.bodies], axis=1)


def load_scene(urdf: Path = URDF_PATH, srdf: Path = SRDF_PATH) -> Scene:
    """Parses the URDF (links, joints, collision primitives) and the SRDF (disabled pairs)."""
    robot = ET.parse(urdf).getroot()
    links = [ln.get("name") for ln in robot.findall("link")]
    raw = {}
    for el in robot.findall("joint"):
        org, ax = el.find("origin"), el.find("axis")
        lim, mim = el.find("limit"), el.find("mimic")
        axis = _floats(ax.get("xyz")) if ax is not None else np.array([1.0, 0.0, 0.0])
        j = Joint(
            name=el.get("name"),
            type=el.get("type"),
            parent=el.find("parent").get("link"),
            child=el.find("child").get("link"),
            origin=transform(
                _floats(org.get("xyz") if org is not None else None),
                _floats(org.get("rpy") if org is not None else None),
            ),
            axis=axis / np.linalg.norm(axis),
            lower=float(lim.get("lower", 0.0)) if lim is not None else None,
            upper=float(lim.get("upper", 0.0)) if lim is not None else None,
        )
        if j.type not in ("fixed", "revolute", "continuous", "prismatic"):
            raise ValueError(f"unsupported joint type {j.type}")
        if mim is not None:
            j.source = JOINT_ORDER.index(mim.get("joint"))
            j.multiplier = float(mim.get("multiplier", 1.0))
            j.offset = float(mim.get("offset", 0.0))
        elif j.type != "fixed":
            j.source = JOINT_ORDER.index(j.name)
        raw[j.name] = j
    children = {}
    for j in raw.values():
        children.setdefault(j.parent, []).append(j)
    (root,) = [ln for ln in links if ln not in {j.child for j in raw.values()}]
    joints, frontier = [], [root]
    while frontier:
        link = frontier.pop(0)
        for j in children.get(link, []):
            joints.append(j)
            frontier.append(j.child)

    def subtree(link):
        out, stack = set(), [link]
        while stack:
            ln = stack.pop()
            out.add(ln)
            stack += [j.child for j in children.get(ln, [])]
        return out

    bodies = []
    for ln in robot.findall("link"):
        for col in ln.findall("collision"):
            org = col.find("origin")
            geo = col.find("geometry")[0]
            if geo.tag == "box":
                size = tuple(_floats(geo.get("size")))
            elif geo.tag == "sphere":
                size = (float(geo.get("radius")),)
            elif geo.tag in ("capsule", "cylinder"):
                size = (float(geo.get("radius")), float(geo.get("length")))
            else:
                raise ValueError(f"unsupported geometry {geo.tag}")
            name = ln.get("name")
            bodies.append(
                Body(
                    name,
                    name,
                    arm_of(name),
                    geo.tag,
                    size,
                    transform(
                        _floats(org.get("xyz") if org is not None else None),
                        _floats(org.get("rpy") if org is not None else None),
                    ),
                )
            )
    disabled = {
        frozenset((d.get("link1"), d.get("link2")))
        for d in ET.parse(srdf).getroot().findall("disable_collisions")
    }
    return Scene(root, links, joints, bodies, disabled, {arm: subtree(f"{arm}_{HAND_ROOT}") for arm in ARMS})


# --------------------------------------------------------------------------------------------
# PyBullet
# --------------------------------------------------------------------------------------------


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
        chunks = _check(q0, chunks)
        n, h, _ = chunks.shape
        targets = self.targets(chunks.reshape(n * h, -1))
        out = np.empty(n * h)
        for k in range(n * h):
            self.set_configuration(targets, k)
            out[k] = self.min_distance()
        step = out.reshape(n, h)
        return {"step_min_dist": step, "collision": (step <= 0.0).any(axis=1)}

    def geometry_types(self) -> dict[str, str]:
        """Body name -> the collision geometry type PyBullet reports for it (e.g. whether a
        URDF `<capsule>` was loaded as a true capsule)."""
        pb = self.pb
        names = {
            getattr(pb, n): n
            for n in ("GEOM_BOX", "GEOM_SPHERE", "GEOM_CAPSULE", "GEOM_CYLINDER", "GEOM_MESH")
        }
        out = {}
        for b in self.scene.bodies:
            mb, idx = self.link_index[b.name if b.is_object else b.link]
            (data,) = pb.getCollisionShapeData(mb, idx, physicsClientId=self.cid)
            out[b.name] = names.get(data[2], str(data[2]))
        return out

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


# --------------------------------------------------------------------------------------------
# python-fcl
# --------------------------------------------------------------------------------------------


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
        chunks = _check(q0, chunks)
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


# --------------------------------------------------------------------------------------------
# Benchmark utilities
# --------------------------------------------------------------------------------------------


def _check(q0, chunks):
    """Validates the label() arguments; returns chunks as a float array."""
    q0, chunks = np.asarray(q0, dtype=float), np.asarray(chunks, dtype=float)
    if (
        q0.ndim != 2
        or chunks.ndim != 3
        or q0.shape[1] != len(JOINT_ORDER)
        or chunks.shape[0] != q0.shape[0]
        or chunks.shape[2] != len(JOINT_ORDER)
    ):
        raise ValueError(f"expected q0 (N, 14) and chunks (N, H, 14), got {q0.shape}, {chunks.shape}")
    return chunks


def throughput(labeller, q0: np.ndarray, chunks: np.ndarray, repeats: int = 1) -> float:
    """Chunks labelled per second (single thread, wall clock) after a short warm-up: the
    fastest of `repeats` timed runs over all chunks, the run least disturbed by other load."""
    warm = min(len(q0), 10)
    labeller.label(q0[:warm], chunks[:warm])
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        labeller.label(q0, chunks)
        best = min(best, time.perf_counter() - t)
    return len(q0) / best


def make_chunks(scene: Scene, n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n reproducible (q0, chunk) pairs: both arms reaching forward and inward, then a
    constant joint velocity uniform in [-1, 1] rad/s on the 12 arm joints for 16 steps at
    30 Hz, clipped to the joint limits. Returns q0 (n, 14) and chunks (n, 16, 14)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.limits()
    centre = np.array([-0.5, 1.2, -1.1, 0.0, 0.5, 0.0, 0.5, 1.2, -1.1, 0.0, -0.5, 0.0, 0.02, 0.02])
    spread = np.array([0.3, 0.3, 0.3, 0.3, 0.3, 0.5] * 2 + [0.0, 0.0])
    q0 = np.clip(centre + spread * rng.uniform(-1.0, 1.0, (n, 14)), lo, hi)
    v = np.zeros((n, 14))
    v[:, :12] = rng.uniform(-1.0, 1.0, (n, 12))
    k = np.arange(1, HORIZON + 1)[None, :, None]
    chunks = np.clip(q0[:, None, :] + v[:, None, :] * k * DT, lo, hi)
    return q0, chunks


def _compare(pb: dict, fc: dict) -> dict:
    a, b = pb["step_min_dist"], fc["step_min_dist"]
    sep = (a > 0.0) & (b > 0.0)
    diff = np.abs(a - b)[sep]
    return {
        "collision_fraction_pybullet": float(pb["collision"].mean()),
        "collision_fraction_fcl": float(fc["collision"].mean()),
        "collision_label_disagreements": int((pb["collision"] != fc["collision"]).sum()),
        "waypoints_separated_in_both": int(sep.sum()),
        "step_min_dist_max_abs_diff_separated_mm": float(diff.max() * 1e3) if diff.size else None,
        "step_min_dist_p99_abs_diff_separated_mm": (
            float(np.quantile(diff, 0.99) * 1e3) if diff.size else None
        ),
    }


def _fk_error(scene: Scene, labeller: PyBulletLabeller, q: np.ndarray) -> dict:
    """Largest tcp pose difference between PyBullet and the numpy forward kinematics."""
    fk = scene.fk(q)
    pos, rot = 0.0, 0.0
    for arm in ARMS:
        t_pb, t_np = labeller.link_poses(q, f"{arm}_tcp"), fk[f"{arm}_tcp"]
        pos = max(pos, float(np.linalg.norm(t_pb[:, :3, 3] - t_np[:, :3, 3], axis=1).max()))
        rel = np.einsum("sji,sjk->sik", t_pb[:, :3, :3], t_np[:, :3, :3])
        cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        rot = max(rot, float(np.arccos(cos).max()))
    return {"tcp_max_position_error_mm": pos * 1e3, "tcp_max_rotation_error_mrad": rot * 1e3}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per measurement (best kept)")
    args = ap.parse_args()

    scene = load_scene()
    q0, chunks = make_chunks(scene, args.chunks, args.seed)
    # The project's benchmark scene: a cup (cylinder r 3 cm, 10 cm long) in the left gripper.
    cup = ("left", "cylinder", (0.03, 0.10), transform((0.0, 0.0, 0.02)))
    report = {
        "chunks": args.chunks,
        "waypoints": args.chunks * HORIZON,
        "seed": args.seed,
        "repeats": args.repeats,
    }
    for name, obj in (("robot", None), ("robot_with_cup", cup)):
        split = PyBulletLabeller(scene, route="split")
        whole = PyBulletLabeller(scene, route="whole")
        fcl_lab = FclLabeller(scene)
        for lab in (split, whole, fcl_lab):
            if obj is not None:
                lab.attach(*obj)
        rates = {}
        for lab, tag in ((split, "split"), (whole, "whole")):
            for dist in (1.0, 0.2):
                lab.distance = dist
                rates[f"pybullet_{tag}_d{dist}"] = throughput(lab, q0, chunks, args.repeats)
            lab.distance = 1.0
        rates["fcl"] = throughput(fcl_lab, q0, chunks, args.repeats)
        labels = split.label(q0, chunks)
        entry = {
            "pairs": len(split.scene.pairs),
            "pybullet_queries_per_waypoint": {"split": len(split.queries), "whole": len(whole.queries)},
            "chunks_per_s": {k: round(v, 1) for k, v in rates.items()},
            **_compare(labels, fcl_lab.label(q0, chunks)),
            "pybullet_routes_max_abs_diff_mm": float(
                np.abs(labels["step_min_dist"] - whole.label(q0, chunks)["step_min_dist"]).max() * 1e3
            ),
            "step_min_dist_range_m": [
                float(labels["step_min_dist"].min()),
                float(labels["step_min_dist"].max()),
            ],
        }
        types = split.geometry_types()
        entry["pybullet_geometry_of_capsules"] = sorted(
            {types[b.name] for b in split.scene.bodies if b.shape == "capsule"}
        )
        if obj is None:
            entry["fk"] = _fk_error(scene, split, chunks.reshape(-1, len(JOINT_ORDER)))
        report[name] = entry
        split.close()
        whole.close()
    checks = {
        "fk_tcp_within_0.01_mm": report["robot"]["fk"]["tcp_max_position_error_mm"] < 0.01,
        "capsules_loaded_as_capsules": all(
            report[k]["pybullet_geometry_of_capsules"] == ["GEOM_CAPSULE"]
            for k in ("robot", "robot_with_cup")
        ),
        "routes_agree": all(
            report[k]["pybullet_routes_max_abs_diff_mm"] < 1e-6 for k in ("robot", "robot_with_cup")
        ),
        # Bullet's 1 mm box/cylinder margin rounds edges and corners (up to ~1.5 mm per pair);
        # the maximum is not checked: FCL's capsule-cylinder distance can be ~30 mm off.
        "pybullet_fcl_p99_within_2_mm": all(
            (report[k]["step_min_dist_p99_abs_diff_separated_mm"] or 0.0) < 2.0
            for k in ("robot", "robot_with_cup")
        ),
    }
    report["checks"] = checks
    print(json.dumps(report, indent=2))
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
