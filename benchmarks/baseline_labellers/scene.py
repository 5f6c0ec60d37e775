"""The dual-PiPER scene for the baselines, read from `urdf/piper_dual.urdf` and
`urdf/piper_dual.srdf` with xml.etree; nothing is shared with the project's Rust code.

Enabled pairs follow the project's rule: bodies on different links, minus the link pairs
the SRDF disables; a grasped object is checked against everything except its own arm's hand
(link6 and the links below it) and against the other arm's object.

Joint vectors have 14 values, ordered as `JOINT_ORDER`; `joint8` of each gripper mimics
`joint7` (multiplier -1).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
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


def check_chunks(q0, chunks):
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
