"""The dual-arm URDF parsed with xml.etree, its forward kinematics in numpy, and the scene's
collision bodies (URDF collision elements plus one grasped object per arm)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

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
