"""Object tracking and the collision model: which gripper holds which object along a joint
trajectory (`ObjectTracker`), the attached primitives derived from it, and the robot copies
that carry them (see the package docstring, "Objects and the collision model")."""

from __future__ import annotations

import math
from copy import copy as shallow_copy
from typing import Any, NamedTuple

import numpy as np

from .._native import Robot
from .scene import ARMS, Scene, SceneObject
from .se3 import inv_pose, pose


def point_in_shape(o: SceneObject, p_local: np.ndarray) -> float:
    """Signed distance (m) from a point (object frame) to the object's primitive."""
    x, y, z = p_local
    if o.shape == "sphere":
        return float(np.linalg.norm(p_local) - o.size[0])
    if o.shape == "box":
        q = np.abs(p_local) - np.asarray(o.size) / 2.0
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
    r = o.size[0]
    if o.shape == "capsule":
        h = o.size[1] / 2.0
        zc = min(max(z, -h), h)
        return float(math.sqrt(x * x + y * y + (z - zc) ** 2) - r)
    dr = math.hypot(x, y) - r
    dz = abs(z) - o.size[1] / 2.0
    return float(math.hypot(max(dr, 0.0), max(dz, 0.0)) + min(max(dr, dz), 0.0))


#: An attached primitive: (shape, size tuple, 4x4 pose in the tool frame).
Attachment = tuple


class ObjectTracker:
    """Follows which gripper holds which object along a joint trajectory and derives the
    collision model (one attached primitive per gripper) at each step.

    Call `update(q)` once per step with the joint vector (the first call sets the initial
    state); `poses` are the objects' world poses, `holders` their holders (0 left, 1 right,
    -1 none), `events` a log of (step, kind, object, arm, extra) with kinds ``grip`` (a second
    gripper closes on a held object), ``take`` (a gripper takes a carried object),
    ``transfer`` (the holder lets go while another gripper holds), ``release`` (extra: the
    container it dropped into, or None), ``pick`` and ``let_go``.
    """

    #: Jaw joint slack (m) above the object's grip width that still counts as gripping.
    CLOSE_SLACK = 0.006
    #: Jaw joint above the grip width (m) that counts as released.
    OPEN_SLACK = 0.008
    #: How far (m) outside the object the tool frame may be and still grip it.
    REACH = 0.008

    def __init__(self, robot: Robot, scene: Scene):
        self.robot = robot
        self.scene = scene
        self.objects = scene.objects
        n = len(self.objects)
        self.names = [o.name for o in self.objects]
        self.holder = np.array([ARMS.index(o.held_by) if o.held_by else -1 for o in self.objects], int)
        self.grasp = [None if o.grasp is None else np.array(o.grasp, float) for o in self.objects]
        self.static = [None if o.world_pose is None else np.array(o.world_pose, float) for o in self.objects]
        self.direct = np.zeros(n, bool)
        self.second = np.full(n, -1, int)
        self.second_grasp: list[np.ndarray | None] = [None] * n
        self.poses = np.tile(np.eye(4), (n, 1, 1))
        self.events: list[tuple[int, str, str, str, Any]] = []
        self.step = -1
        self._jaw: np.ndarray | None = None
        self.tcp: np.ndarray | None = None

    def copy(self) -> ObjectTracker:
        """A copy that can be moved without touching this tracker: the robot, scene and
        objects are shared, the state (arrays, and lists of arrays) is copied."""
        c = shallow_copy(self)
        for k, v in vars(self).items():
            if isinstance(v, np.ndarray):
                setattr(c, k, v.copy())
            elif isinstance(v, list):
                setattr(c, k, [x.copy() if isinstance(x, np.ndarray) else x for x in v])
        return c

    # -- geometry ------------------------------------------------------------------------

    def _grips(self, k: int, i: int, tcp: np.ndarray, jaw: float) -> bool:
        o = self.objects[i]
        if jaw > o.grip + self.CLOSE_SLACK:
            return False
        local = inv_pose(self.poses[i]) @ np.append(tcp[:3, 3], 1.0)
        if point_in_shape(o, local[:3]) > self.REACH:
            return False
        # a cylinder gripped across its axis: the jaw closes perpendicular to the axis
        return not (
            o.shape in ("cylinder", "capsule")
            and o.grip > 0.5 * o.radius
            and abs(tcp[:3, 1] @ self.poses[i][:3, 2]) > 0.35
        )

    def _closest(self, k: int, tcp: np.ndarray) -> int:
        """The object whose primitive is nearest to gripper k's tool frame."""
        best, arg = math.inf, -1
        p = np.append(tcp[:3, 3], 1.0)
        for j, o in enumerate(self.objects):
            d = point_in_shape(o, (inv_pose(self.poses[j]) @ p)[:3])
            if d < best:
                best, arg = d, j
        return arg

    def _container_for(self, i: int) -> int | None:
        o = self.objects[i]
        bottom = self.poses[i] @ np.array([0.0, 0.0, -o.half_length, 1.0])
        for j, c in enumerate(self.objects):
            if j == i or not c.container:
                continue
            lc = inv_pose(self.poses[j]) @ bottom
            inner = c.radius - c.wall
            radial = math.hypot(lc[0], lc[1])
            tilt = math.acos(float(np.clip(self.poses[i][:3, 2] @ self.poses[j][:3, 2], -1.0, 1.0)))
            if (
                radial + o.radius <= inner
                and -c.half_length <= lc[2] <= c.half_length + 0.02
                and tilt < math.radians(10)
            ):
                return j
        return None

    def _object_pose(self, i: int, tcp: np.ndarray) -> np.ndarray:
        h = self.holder[i]
        if h >= 0:
            return tcp[h] @ self.grasp[i]
        static = self.static[i]
        return np.eye(4) if static is None else static

    # -- state ---------------------------------------------------------------------------

    def update(self, q: np.ndarray, tcp: np.ndarray | None = None) -> np.ndarray:
        """Advances one step to joint vector `q` (`tcp`: its (2, 4, 4) tool poses, if known).
        Returns the objects' world poses."""
        q = np.asarray(q, float)
        if tcp is None:
            tcp = self.robot.fk(q)[0]
        self.tcp = tcp
        self.step += 1
        jaw = q[12:14]
        n = len(self.objects)
        for i in range(n):
            self.poses[i] = self._object_pose(i, tcp)
        if self._jaw is None:
            for i in range(n):
                h = self.holder[i]
                self.direct[i] = h >= 0 and self._grips(h, i, tcp[h], jaw[h])
            self._jaw = jaw.copy()
            return self.poses
        if np.all(np.abs(jaw - self._jaw) < 1e-7):
            return self.poses
        self._jaw = jaw.copy()
        s = self.step
        for i in range(n):
            o = self.objects[i]
            h = self.holder[i]
            # releases
            if h >= 0 and self.direct[i] and jaw[h] > o.grip + self.OPEN_SLACK:
                k = self.second[i]
                if k >= 0 and self._grips(k, i, tcp[k], jaw[k]):
                    self.holder[i] = k
                    self.grasp[i] = inv_pose(tcp[k]) @ self.poses[i]
                    self.second[i] = -1
                    self.events.append((s, "transfer", o.name, ARMS[k], ARMS[h]))
                else:
                    self._release(i, tcp, s)
                continue
            if h >= 0 and self.second[i] >= 0:
                k = self.second[i]
                if jaw[k] > o.grip + self.OPEN_SLACK:
                    self.second[i] = -1
                    self.events.append((s, "let_go", o.name, ARMS[k], None))
                continue
            # grasps (each gripper closes on the object its tool frame is deepest in)
            for k in range(2):
                if k == h or not self._grips(k, i, tcp[k], jaw[k]) or self._closest(k, tcp[k]) != i:
                    continue
                if h < 0:
                    self.holder[i] = k
                    self.grasp[i] = inv_pose(tcp[k]) @ self.poses[i]
                    self.direct[i] = True
                    self.events.append((s, "pick", o.name, ARMS[k], None))
                elif self.direct[i]:
                    self.second[i] = k
                    self.events.append((s, "grip", o.name, ARMS[k], None))
                else:
                    self.events.append((s, "take", o.name, ARMS[k], ARMS[h]))
                    self.holder[i] = k
                    self.grasp[i] = inv_pose(tcp[k]) @ self.poses[i]
                    self.direct[i] = True
                break
        return self.poses

    def _release(self, i: int, tcp: np.ndarray, s: int) -> None:
        o = self.objects[i]
        h = self.holder[i]
        j = self._container_for(i)
        if j is not None:
            c = self.objects[j]
            cp = self.poses[j]
            lc = inv_pose(cp) @ self.poses[i][:, 3]
            z = -c.half_length + c.wall + o.half_length
            placed = cp @ pose(None, [lc[0], lc[1], z])
            self.poses[i] = placed
            if self.holder[j] >= 0:
                self.holder[i] = self.holder[j]
                self.grasp[i] = inv_pose(tcp[self.holder[j]]) @ placed
            else:
                self.holder[i] = -1
                self.static[i] = placed
            self.direct[i] = False
            self.events.append((s, "release", o.name, ARMS[h], c.name))
        else:
            self.holder[i] = -1
            self.static[i] = self.poses[i].copy()
            self.direct[i] = False
            self.events.append((s, "release", o.name, ARMS[h], None))

    # -- collision model -----------------------------------------------------------------

    def initial_attachments(self) -> dict[str, Attachment | None]:
        """The collision model before any motion (objects in their scene grasps)."""
        parts: dict[int, list] = {0: [], 1: []}
        for i, o in enumerate(self.objects):
            h = self.holder[i]
            if h >= 0 and o.grasp is not None:
                parts[h].append((o.shape, tuple(o.size), np.asarray(o.grasp, float)))
        return {ARMS[k]: _merge(parts[k]) for k in range(2)}

    def _sheath_rim(self, i: int, j: int) -> np.ndarray | None:
        """The open end of object `j` (a cap) in the frame of object `i` (its pen) while it is
        on the pen's axis (coaxial within 15 degrees, over the pen's cross-section), else
        None."""
        o, c = self.objects[i], self.objects[j]
        if c.sheath_of != o.name:
            return None
        cl = inv_pose(self.poses[i]) @ self.poses[j]
        rim = (cl @ np.array([0.0, 0.0, -c.half_length, 1.0]))[:3]
        if cl[2, 2] > math.cos(math.radians(15)) and math.hypot(rim[0], rim[1]) < o.radius:
            return rim
        return None

    def _sheathed(self, i: int, j: int) -> bool:
        """Whether object `j` (a cap) still sheaths object `i` (its pen): on its axis, the
        open end short of the pen's end."""
        rim = self._sheath_rim(i, j)
        return rim is not None and bool(rim[2] < self.objects[i].half_length)

    def joined(self) -> bool:
        """Whether the two grippers hold two parts of one joined thing: one object in two
        grasps (mid hand-over), or a cap that one gripper holds still on the pen that the
        other holds (`Pipeline.step(joined=...)`: their pair is an intended contact)."""
        if np.any((self.holder >= 0) & (self.second >= 0)):
            return True
        for i in range(len(self.objects)):
            for j in range(len(self.objects)):
                h, k = self.holder[i], self.holder[j]
                if i != j and h >= 0 and k >= 0 and h != k and self._sheathed(i, j):
                    return True
        return False

    def attachments(self) -> dict[str, Attachment | None]:
        """The collision model at the current step: per arm (shape, size, pose in its tool
        frame) or None."""
        if self.tcp is None:
            return self.initial_attachments()
        tcp = self.tcp
        p = self.scene.params
        parts: dict[int, list] = {0: [], 1: []}
        for i, o in enumerate(self.objects):
            h = self.holder[i]
            if h < 0:
                continue
            wp = self.poses[i]
            lo, hi = -o.half_length, o.half_length
            k = self.second[i]
            if k >= 0 and o.shape in ("cylinder", "capsule"):
                # split between the two grasps
                zh = (inv_pose(wp) @ np.append(tcp[h][:3, 3], 1.0))[2]
                zk = (inv_pose(wp) @ np.append(tcp[k][:3, 3], 1.0))[2]
                mid = 0.5 * (zh + zk)
                g = 0.5 * float(p.get("split_gap", 0.006))
                own = (lo, mid - g) if zh < zk else (mid + g, hi)
                other = (mid + g, hi) if zh < zk else (lo, mid - g)
                parts[h].append(_segment(o, wp, own, tcp[h]))
                parts[k].append(_segment(o, wp, other, tcp[k]))
                continue
            seg = (lo, hi)
            # a pen whose cap another gripper holds: model it short of the cap's open end
            for j in range(len(self.objects)):
                if self.holder[j] < 0 or self.holder[j] == h:
                    continue
                rim = self._sheath_rim(i, j)
                if rim is not None:
                    seg = (lo, min(hi, rim[2] - float(p.get("clip_gap", 0.006))))
            if seg == (lo, hi):
                parts[h].append((o.shape, tuple(o.size), inv_pose(tcp[h]) @ wp))
            elif seg[1] > seg[0] + 1e-4:
                parts[h].append(_segment(o, wp, seg, tcp[h]))
        return {ARMS[k]: _merge(parts[k]) for k in range(2)}


def _segment(o: SceneObject, wp: np.ndarray, seg: tuple[float, float], tcp: np.ndarray) -> Attachment:
    """Part of a cylinder/capsule between local z = seg[0] and seg[1], as a cylinder in the
    frame of the tool `tcp`."""
    lo, hi = seg
    c = wp @ pose(None, [0.0, 0.0, 0.5 * (lo + hi)])
    return ("cylinder", (float(o.size[0]), float(max(hi - lo, 1e-4))), inv_pose(tcp) @ c)


def _extent(att: Attachment) -> tuple[np.ndarray, np.ndarray]:
    """Corner points (8, 3) of the primitive's bounding box in its own frame."""
    shape, size, _ = att
    if shape == "box":
        h = np.asarray(size) / 2.0
    elif shape == "sphere":
        h = np.full(3, size[0])
    elif shape == "cylinder":
        h = np.array([size[0], size[0], size[1] / 2.0])
    else:
        h = np.array([size[0], size[0], size[1] / 2.0 + size[0]])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    return corners, h


def _merge(parts: list[Attachment]) -> Attachment | None:
    """One primitive covering several attached parts: coaxial cylinders/capsules merge into
    one cylinder; anything else into the bounding box in the first part's frame."""
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    ref = parts[0][2]
    axis = ref[:3, 2]
    coaxial = all(pt[0] in ("cylinder", "capsule") for pt in parts)
    if coaxial:
        zs = []
        radius = 0.0
        for shape, size, ps in parts:
            if abs(ps[:3, 2] @ axis) < math.cos(math.radians(3)):
                coaxial = False
                break
            d = ps[:3, 3] - ref[:3, 3]
            if np.linalg.norm(d - axis * (d @ axis)) > 0.003:
                coaxial = False
                break
            half = size[1] / 2.0 + (size[0] if shape == "capsule" else 0.0)
            zs += [d @ axis - half, d @ axis + half]
            radius = max(radius, size[0])
        if coaxial:
            lo, hi = min(zs), max(zs)
            c = ref @ pose(None, [0.0, 0.0, 0.5 * (lo + hi)])
            return ("cylinder", (radius, hi - lo), c)
    inv = inv_pose(ref)
    each = []
    for att in parts:
        corners, _ = _extent(att)
        m = inv @ att[2]
        each.append(corners @ m[:3, :3].T + m[:3, 3])
    pts = np.concatenate(each)
    lo, hi = pts.min(0), pts.max(0)
    return ("box", tuple((hi - lo).tolist()), ref @ pose(None, 0.5 * (lo + hi)))


def attachment_key(att: dict[str, Attachment | None], decimals: int = 4) -> tuple:
    """A hashable key of the collision model `att` (per arm: shape, size and pose rounded to
    `decimals`, or None)."""
    out: list[tuple | None] = []
    for arm in ARMS:
        a = att[arm]
        if a is None:
            out.append(None)
        else:
            out.append(
                (
                    a[0],
                    tuple(np.round(a[1], decimals)),
                    tuple(np.round(np.asarray(a[2])[:3, :].ravel(), decimals)),
                )
            )
    return tuple(out)


def apply_attachments(robot: Robot, att: dict[str, Attachment | None]) -> None:
    """Gives `robot` (in place) the collision model `att`: per arm (shape, size, pose in the
    tool frame) attached, or None (detached)."""
    for arm in ARMS:
        a = att[arm]
        if a is None:
            robot.detach(arm)
        else:
            robot.attach(arm, a[0], [float(v) for v in a[1]], np.asarray(a[2], float))


def robot_with(base: Robot, att: dict[str, Attachment | None]) -> Robot:
    """A copy of `base` with the collision model `att` (see `apply_attachments`)."""
    r = base.copy()
    apply_attachments(r, att)
    return r


def offset_robot(robot: Robot, scene: Scene) -> Robot:
    """A copy of `robot` with the scene's base offsets and nothing attached."""
    r = robot.copy()
    for arm in ARMS:
        r.detach(arm)
        r.set_base_offset(arm, scene.base_offsets[arm])
    return r


def apply_scene(robot: Robot, scene: Scene) -> Robot:
    """A copy of `robot` with the scene's base offsets set and its held objects attached
    (the collision model at the start of the task)."""
    r = robot.copy()
    for arm in ARMS:
        r.set_base_offset(arm, scene.base_offsets[arm])
    tr = ObjectTracker(r, scene)
    for arm, att in tr.initial_attachments().items():
        if att is not None:
            r.attach(arm, att[0], list(att[1]), att[2])
    return r


class TrackedRun(NamedTuple):
    """What `track` follows along a joint trajectory."""

    #: (T, n_objects, 4, 4) object world poses.
    poses: np.ndarray
    #: (T, n_objects) holder per object (0 left, 1 right, -1 none).
    holders: np.ndarray
    #: Distinct collision models (per arm (shape, size, pose) or None) ...
    attachments: list[dict[str, Any]]
    #: ... and the one in force at each step (T,).
    index: np.ndarray  # type: ignore[assignment]  # the field shadows tuple.index (kept: public)
    #: Tracker events (step, kind, object, arm, extra).
    events: list[tuple]
    #: (T, 2, 4, 4) tool poses.
    tcp: np.ndarray


def track(robot: Robot, scene: Scene, q: np.ndarray) -> TrackedRun:
    """Runs an `ObjectTracker` along the joint trajectory `q` (T, 14) of `robot` (the scene's
    base offsets set, nothing attached)."""
    tcp = robot.fk(q)
    tr = ObjectTracker(robot, scene)
    T = q.shape[0]
    n = len(scene.objects)
    poses = np.zeros((T, n, 4, 4))
    holders = np.zeros((T, n), np.int8)
    atts: list[dict] = []
    keys: dict[tuple, int] = {}
    index = np.zeros(T, np.int32)
    last_state = None
    for t in range(T):
        poses[t] = tr.update(q[t], tcp[t])
        holders[t] = tr.holder
        state = (tuple(tr.holder), tuple(tr.second), len(tr.events))
        if last_state is None or state != last_state or _needs_dynamic(tr):
            att = tr.attachments()
            key = attachment_key(att)
            if key not in keys:
                keys[key] = len(atts)
                atts.append(att)
            cur = keys[key]
            last_state = state
        index[t] = cur
    return TrackedRun(poses, holders, atts, index, tr.events, tcp)


def _needs_dynamic(tr: ObjectTracker) -> bool:
    """The collision model changes with the poses (a clipped pen) in this state."""
    for j, c in enumerate(tr.objects):
        if c.sheath_of is not None and tr.holder[j] >= 0:
            i = tr.names.index(c.sheath_of)
            if tr.holder[i] >= 0 and tr.holder[i] != tr.holder[j]:
                return True
    return False
