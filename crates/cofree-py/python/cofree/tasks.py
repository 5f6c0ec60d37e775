"""Scripted bimanual tasks on randomized scenes: the five task families of the CoFree
experiments, as nominal motions of the dual AgileX PiPER.

Task families (`TASKS`)
-----------------------
``pour_beans``
    One gripper holds the pouring cup, the other the receiving cup; the receiving cup is
    held still at the meeting point and the pouring cup is tilted about its spout over the
    receiving cup's mouth (spout 1-3 cm above its rim), held, and set upright again.
``handover_screwdriver``
    One arm holds a screwdriver (capsule) by the handle, shaft pointing out of the gripper
    towards the midline; the other arm grips the shaft, the giver lets go and withdraws
    along the tool axis, the receiver carries the tool away.
``cups_into_bowl``
    Both arms carry a cup (tube) to a bowl (rack) at the centre, lower the cups into it side
    by side and release them: the two hands converge over the bowl.
``remove_pen_cap``
    One arm holds a pen (pointing out of the gripper), the other grips the cap and pulls it
    off along the pen axis: the cap slides within millimetres of the pen.
``nest_cups``
    One arm holds the outer cup still, the other aligns the inner cup a few millimetres
    above the outer cup's rim to within the radial play and releases it into the outer cup.

Frames and units
----------------
World frame: x forward, y left, z up (m, rad, s). Tool frames are the robot's ``left_tcp`` /
``right_tcp`` (between the finger pads; +z out of the gripper, the jaw closes along y). The
gripper joint (joint7) is one finger's travel: 0 closed, 0.035 m fully open.

Motions
-------
A motion is a list of phases of task-space key poses for both tool frames (approach, meet,
act, retreat); poses are interpolated with minimum-jerk timing (rotations along the
geodesic, tilts about a pivot point), differenced into the per-step Cartesian action stream
(the VLA action format of ``Robot.label(mode="cartesian")``) and converted to joints with
the labeller's warm-started damped-least-squares IK in windows of 16 steps.

Objects and the collision model
-------------------------------
The collision checker holds at most one object per gripper. `ObjectTracker` follows which
gripper holds which object along any joint trajectory (grasp = jaw closed to the object's
width with the tool frame at the object; release = jaw opened; an object released over an
open container drops into it; a carried object, such as a cap on a pen, passes to a gripper
that closes on it) and derives the collision model at each step:

* the objects an arm carries are merged into one primitive (coaxial cylinders) or their
  bounding box;
* while two grippers hold the same rigid object (a handover), it is split between them with a
  gap of ``params["split_gap"]`` around the midpoint of the two grasps, so that neither
  grasp registers as contact with the other arm's part;
* a pen whose cap is held by the other arm is modelled up to ``params["clip_gap"]`` short of
  the cap's open end (the press-fit overlap is no contact);
* placed objects (cups in the bowl, the bowl itself) are not collision bodies: the checker
  only models the two arms and what they hold.

`success` runs the tracker over an executed joint trajectory and checks the task's goal
(geometric task completion; collisions are counted separately).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._native import Robot

__all__ = [
    "TASKS",
    "ARMS",
    "SceneObject",
    "Scene",
    "Motion",
    "ObjectTracker",
    "sample_scene",
    "apply_scene",
    "nominal_motion",
    "success",
    "robot_at",
    "object_features",
    "pose_to_pq",
]

TASKS: tuple[str, ...] = (
    "pour_beans",
    "handover_screwdriver",
    "cups_into_bowl",
    "remove_pen_cap",
    "nest_cups",
)
ARMS: tuple[str, str] = ("left", "right")
SHAPES: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule")

#: Mounting points of the two bases (world, m); both face +x.
BASE_POSITIONS = np.array([[0.23875, 0.30, 0.775], [0.23875, -0.30, 0.775]])
_SIDE = (1.0, -1.0)  # +y for the left arm

#: Jaw fully open (joint7, m).
JAW_OPEN = 0.035
#: IK window (steps per labeller call) used to convert a motion to joints.
IK_WINDOW = 16

# Joint seeds of a forward/down tool pose of the left arm; the right arm mirrors joints 1, 4, 6.
_READY_SEEDS = (
    (-0.02, 1.57, -0.44, 0.56, -1.11, -0.27),
    (-0.5, 1.66, -0.53, 0.01, -0.76, -0.01),
    (-0.56, 1.41, -0.55, -0.74, -0.91, 0.51),
    (-0.37, 1.92, -0.77, 1.53, 0.18, -1.85),
)
_MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])


# ----------------------------------------------------------------------------------------
# SO(3) / SE(3) helpers (vectorized over leading axes)
# ----------------------------------------------------------------------------------------


def _skew(w: np.ndarray) -> np.ndarray:
    w = np.asarray(w, float)
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) -> rotation matrices (..., 3, 3)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    k = _skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3) (angle in [0, pi])."""
    r = np.asarray(r, float)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(cos)
    v = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    s = np.sin(th)
    small = th < 1e-6
    f = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    w = v * f[..., None]
    near = th > math.pi - 1e-4
    if np.any(near):
        rn = r[near]
        d = np.diagonal(rn, axis1=-2, axis2=-1)
        out = np.empty((len(rn), 3))
        for k in range(len(rn)):
            j = int(np.argmax(d[k]))
            a = np.zeros(3)
            a[j] = math.sqrt(max((d[k, j] + 1.0) / 2.0, 0.0))
            for m in range(3):
                if m != j:
                    a[m] = (rn[k][j, m] + rn[k][m, j]) / (4.0 * a[j])
            if v[near][k] @ a < 0.0:
                a = -a
            out[k] = a / np.linalg.norm(a) * th[near][k]
        w[near] = out
    return w


def rot(axis: Any, angle: float) -> np.ndarray:
    """Rotation matrix about `axis` by `angle` (rad)."""
    a = np.asarray(axis, float)
    return exp_so3(a / np.linalg.norm(a) * angle)


def pose(r: np.ndarray | None = None, p: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 homogeneous transform from a rotation (default identity) and a translation."""
    t = np.eye(4)
    if r is not None:
        t[:3, :3] = r
    t[:3, 3] = p
    return t


def inv_pose(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ t[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) xyzw with w >= 0."""
    r = np.asarray(r, float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    q = np.stack(
        [
            np.sqrt(np.maximum(0.0, 1.0 + m00 - m11 - m22)) / 2.0,
            np.sqrt(np.maximum(0.0, 1.0 - m00 + m11 - m22)) / 2.0,
            np.sqrt(np.maximum(0.0, 1.0 - m00 - m11 + m22)) / 2.0,
            np.sqrt(np.maximum(0.0, 1.0 + m00 + m11 + m22)) / 2.0,
        ],
        -1,
    )
    q[..., 0] = np.copysign(q[..., 0], r[..., 2, 1] - r[..., 1, 2])
    q[..., 1] = np.copysign(q[..., 1], r[..., 0, 2] - r[..., 2, 0])
    q[..., 2] = np.copysign(q[..., 2], r[..., 1, 0] - r[..., 0, 1])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def pose_to_pq(t: np.ndarray) -> np.ndarray:
    """Transforms (..., 4, 4) -> (..., 7): position xyz, quaternion xyzw."""
    return np.concatenate([t[..., :3, 3], mat_to_quat(t[..., :3, :3])], -1)


def _unit(v: Any) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def tool_frame(side: int, pitch: float, yaw: float) -> np.ndarray:
    """Tool orientation of arm `side` (0 left, 1 right): approach (+z) pitched `pitch` below the
    horizon and yawed `yaw` inwards from +x, jaw closing direction (y) horizontal, x down-ish."""
    s = _SIDE[side]
    a = np.array([math.cos(yaw) * math.cos(pitch), -s * math.sin(yaw) * math.cos(pitch), -math.sin(pitch)])
    return _frame_from(a, np.array([0.0, 0.0, -1.0]))


def _frame_from(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    z = _unit(z)
    x = x_hint - z * (x_hint @ z)
    n = np.linalg.norm(x)
    if n < 1e-6:  # hint parallel to the approach
        x = np.cross(z, [0.0, 1.0, 0.0])
        n = np.linalg.norm(x)
    x = x / n
    return np.stack([x, np.cross(z, x), z], 1)


def _random_rotation_small(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = _unit(rng.normal(size=3))
    return rot(axis, rng.uniform(0.0, max_angle))


def _random_ball(rng: np.random.Generator, radius: float) -> np.ndarray:
    v = _unit(rng.normal(size=3))
    return v * radius * rng.uniform() ** (1.0 / 3.0)


# ----------------------------------------------------------------------------------------
# Scenes
# ----------------------------------------------------------------------------------------


@dataclass
class SceneObject:
    """A task object. `size` as `Robot.attach` takes it: box full extents, sphere (r,),
    cylinder / capsule (r, length along the local z). `grasp`: pose in the holder's tool
    frame (when held); `world_pose`: pose in the world (when not held)."""

    name: str
    shape: str
    size: tuple[float, ...]
    held_by: str | None
    grasp: np.ndarray | None = None
    world_pose: np.ndarray | None = None
    #: Jaw joint (one finger's travel, m) when the gripper holds this object.
    grip: float = 0.0
    #: Open-topped container along its local +z (cups, bowl).
    container: bool = False
    #: Wall / bottom thickness of a container (m).
    wall: float = 0.0
    #: For a cap: the object whose +z end it covers.
    sheath_of: str | None = None

    @property
    def radius(self) -> float:
        if self.shape in ("cylinder", "capsule", "sphere"):
            return float(self.size[0])
        return float(max(self.size[0], self.size[1]) / 2.0)

    @property
    def half_length(self) -> float:
        """Half extent along the local z (capsule caps included)."""
        if self.shape == "cylinder":
            return float(self.size[1]) / 2.0
        if self.shape == "capsule":
            return float(self.size[1]) / 2.0 + float(self.size[0])
        if self.shape == "sphere":
            return float(self.size[0])
        return float(self.size[2]) / 2.0


@dataclass
class Scene:
    """A randomized task instance."""

    task: str
    seed: int
    objects: list[SceneObject]
    #: Mounting calibration offset per arm (4x4, <= 5 mm, <= 0.5 deg).
    base_offsets: dict[str, np.ndarray]
    #: Task parameters (meeting point, tilt, tolerances, approach angles, ...).
    params: dict[str, Any] = field(default_factory=dict)

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def index(self, name: str) -> int:
        return [o.name for o in self.objects].index(name)


def _cup_rim_grasp(
    tcp: np.ndarray, r: float, h: float, wall: float, rim_above: float
) -> tuple[np.ndarray, np.ndarray]:
    """Upright cup gripped at its rim wall by a tool at `tcp` (world): the cup's axis lies
    `r - wall/2` ahead of the tool frame along the horizontal approach, its rim `rim_above`
    above it. Returns (cup world pose, grasp pose in the tool frame)."""
    a = tcp[:3, 2]
    ah = _unit([a[0], a[1], 0.0])
    top = tcp[:3, 3] + ah * (r - wall / 2.0) + np.array([0.0, 0.0, rim_above])
    cup = pose(None, top - np.array([0.0, 0.0, h / 2.0]))
    return cup, inv_pose(tcp) @ cup


def _side_grasp(r_work: np.ndarray, radius: float) -> np.ndarray:
    """Cup between the finger pads, upright when the tool has orientation `r_work`; pushed
    into the jaw so that the finger tips stay 6 mm inside its far side."""
    return pose(r_work.T, [0.0, 0.0, max(0.0, 0.042 - radius)])


def _base_offsets(rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for arm in ARMS:
        out[arm] = pose(_random_rotation_small(rng, math.radians(0.5)), _random_ball(rng, 0.005))
    return out


def _meeting_point(rng: np.random.Generator, dx=(0.27, 0.35), dy=(-0.03, 0.03), dz=(0.0, 0.08)) -> np.ndarray:
    return np.array(
        [BASE_POSITIONS[0, 0] + rng.uniform(*dx), rng.uniform(*dy), BASE_POSITIONS[0, 2] + rng.uniform(*dz)]
    )


def _common_params(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "pitch": [float(rng.uniform(math.radians(35), math.radians(55))) for _ in ARMS],
        "yaw": [float(rng.uniform(math.radians(30), math.radians(50))) for _ in ARMS],
        "speed": float(rng.uniform(0.85, 1.15)),
        "ready": [
            [float(rng.uniform(0.32, 0.38)), float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.10, 0.15))]
            for _ in ARMS
        ],
    }


def _draw_scene(task: str, rng: np.random.Generator, seed: int = -1) -> Scene:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
    params = _common_params(rng)
    params["task"] = task
    objs: list[SceneObject]
    first = int(rng.integers(2))  # the arm with the "active" role
    params["active"] = ARMS[first]
    params["passive"] = ARMS[1 - first]
    if task == "pour_beans":
        params["meet"] = _meeting_point(rng, dz=(0.03, 0.12)).tolist()  # the spout
        params["pitch"][first] = float(rng.uniform(math.radians(10), math.radians(25)))
        params["yaw"][first] = float(rng.uniform(math.radians(60), math.radians(85)))
        params["yaw"][1 - first] = float(rng.uniform(math.radians(60), math.radians(85)))
        params["pitch"][1 - first] = float(rng.uniform(math.radians(20), math.radians(35)))
        params["tilt"] = float(rng.uniform(math.radians(50), math.radians(65)))
        params["tilt_min"] = math.radians(40)
        params["spout_in"] = float(rng.uniform(0.1, 0.35))  # spout inside the mouth, fraction of r
        params["spout_gap"] = float(rng.uniform(0.02, 0.035))  # spout above the receiving rim
        params["dip"] = float(rng.uniform(0.025, 0.04))  # the tilt happens this much higher
        params["side_gap"] = float(rng.uniform(0.015, 0.03))
        params["hold_s"] = float(rng.uniform(0.5, 1.0))
        objs = [
            _cup("cup_pour", rng, (0.025, 0.033), (0.07, 0.10), params["active"], side_grip=True),
            _cup("cup_recv", rng, (0.03, 0.034), (0.08, 0.11), params["passive"], side_grip=True),
        ]
    elif task == "handover_screwdriver":
        params["meet"] = _meeting_point(rng, dz=(0.02, 0.10)).tolist()
        r = float(rng.uniform(0.009, 0.013))
        length = float(rng.uniform(0.15, 0.20))
        params["grip_depth"] = float(rng.uniform(0.018, 0.028))  # handle end inside the jaw
        params["recv_from_tip"] = float(rng.uniform(0.03, 0.045))
        params["split_gap"] = 0.006
        objs = [SceneObject("screwdriver", "capsule", (r, length), params["active"], grip=r)]
    elif task == "cups_into_bowl":
        params["meet"] = _meeting_point(rng, dz=(-0.05, 0.02)).tolist()
        bowl_r = float(rng.uniform(0.10, 0.13))
        bowl_h = float(rng.uniform(0.04, 0.06))
        params["spacing"] = float(rng.uniform(0.35, 0.55))  # cup centre offset, fraction of bowl r
        params["arrangement"] = float(rng.uniform(math.radians(-25), math.radians(25)))
        params["hover"] = float(rng.uniform(0.04, 0.06))
        objs = [
            _cup("cup_left", rng, (0.022, 0.03), (0.08, 0.11), "left"),
            _cup("cup_right", rng, (0.022, 0.03), (0.08, 0.11), "right"),
            SceneObject("bowl", "cylinder", (bowl_r, bowl_h), None, container=True, wall=0.004),
        ]
    elif task == "remove_pen_cap":
        params["meet"] = _meeting_point(rng, dz=(0.02, 0.10)).tolist()
        rp = float(rng.uniform(0.004, 0.006))
        lp = float(rng.uniform(0.12, 0.15))
        rc = rp + float(rng.uniform(0.0015, 0.003))
        lc = float(rng.uniform(0.035, 0.05))
        params["grip_depth"] = float(rng.uniform(0.03, 0.045))
        params["cap_end"] = float(rng.uniform(0.003, 0.005))  # closed end of the cap beyond the tip
        params["clip_gap"] = float(rng.uniform(0.005, 0.008))
        params["pull_extra"] = float(rng.uniform(0.015, 0.03))
        params["align_tol"] = 0.003
        objs = [
            SceneObject("pen", "cylinder", (rp, lp), params["active"], grip=rp),
            SceneObject("cap", "cylinder", (rc, lc), params["active"], grip=rc, sheath_of="pen"),
        ]
    else:  # nest_cups
        params["meet"] = _meeting_point(rng, dz=(-0.02, 0.05)).tolist()
        ro = float(rng.uniform(0.03, 0.034))
        wall = 0.003
        play = float(rng.uniform(0.003, 0.006))
        ri = ro - wall - play
        params["play"] = play
        params["hover"] = float(rng.uniform(0.006, 0.012))
        params["align_tol"] = play
        params["pitch"][1 - first] = float(rng.uniform(math.radians(20), math.radians(35)))
        params["yaw"][1 - first] = float(rng.uniform(math.radians(40), math.radians(70)))
        outer = _cup("cup_outer", rng, (ro, ro), (0.08, 0.10), params["passive"], wall=wall, side_grip=True)
        inner = _cup("cup_inner", rng, (ri, ri), (0.07, 0.09), params["active"], wall=wall)
        objs = [inner, outer]
    offsets = _base_offsets(rng)
    scene = Scene(task=task, seed=int(seed), objects=objs, base_offsets=offsets, params=params)
    _place_objects(scene)
    return scene


def sample_scene(task: str, rng: np.random.Generator, seed: int = -1, attempts: int = 40) -> Scene:
    """Randomizes object sizes and poses, which gripper holds what, the meeting point, the
    approach angles and the base calibration offsets of one instance of `task`. Draws are
    screened with the shipped robot model: every key configuration of the task (both tool
    poses at once) must have an IK solution with the held objects clear of each other and of
    the arms (> 4 mm); the first draw that passes is returned (the last one otherwise, with
    `params["screened"] = False`)."""
    robot = _screen_robot()
    scene = None
    for attempt in range(attempts):
        scene = _draw_scene(task, rng, seed)
        scene.params["attempts"] = attempt + 1
        if _screen(robot, scene):
            scene.params["screened"] = True
            return scene
    assert scene is not None
    scene.params["screened"] = False
    return scene


_SCREEN_ROBOT: Robot | None = None


def _screen_robot() -> Robot:
    global _SCREEN_ROBOT
    if _SCREEN_ROBOT is None:
        _SCREEN_ROBOT = Robot.default()
    return _SCREEN_ROBOT


def _screen(robot: Robot, scene: Scene, clear: float = 0.004) -> bool:
    configs = scene.params["key"].get("configs", [])
    if not configs:
        return True
    r = apply_scene(robot, scene)
    jaw = _initial_jaw(scene)
    qs = []
    for cfg in configs:
        tg = np.stack([cfg[0], cfg[1]])
        ok = False
        if qs:
            q, ok = _solve_pose(r, qs[-1], tg, iters=3)
        if not ok:
            q, ok = solve_work_pose(r, tg, jaw, seeds=10, iters=3)
        if not ok:
            return False
        qs.append(q)
    d = r.min_distance(np.array(qs), threads=1)
    return bool(np.all(d > clear))


def _cup(
    name: str, rng: np.random.Generator, r_rng, h_rng, holder, wall: float = 0.003, side_grip: bool = False
) -> SceneObject:
    r = float(rng.uniform(*r_rng))
    h = float(rng.uniform(*h_rng))
    grip = r if side_grip else wall / 2.0
    return SceneObject(name, "cylinder", (r, h), holder, grip=grip, container=True, wall=wall)


# Nominal tool poses and grasps, computed once per scene (offset-free world geometry).


def _work_frames(scene: Scene) -> list[np.ndarray]:
    p = scene.params
    return [tool_frame(i, p["pitch"][i], p["yaw"][i]) for i in range(2)]


def _grasp_across(tool_z_hint: np.ndarray, axis: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Tool pose gripping a cylinder across its `axis` at `point`: tool x along the axis,
    approach as close to `tool_z_hint` as possible."""
    z = _unit(tool_z_hint - axis * (tool_z_hint @ axis))
    x = _unit(axis)
    r = np.stack([x, np.cross(z, x), z], 1)
    return pose(r, point)


def _place_objects(scene: Scene) -> None:
    """Fills grasps, world poses and the key tool poses (`params["key"]`) of a scene."""
    p = scene.params
    rw = _work_frames(scene)
    meet = np.array(p["meet"])
    key: dict[str, Any] = {}
    act = ARMS.index(p["active"])
    pas = 1 - act
    if scene.task == "pour_beans":
        a_obj, b_obj = scene.object("cup_pour"), scene.object("cup_recv")
        ra, ha = a_obj.size
        rb, hb = b_obj.size
        # pouring cup: side grasp (the cup between the pads, upright at the work pitch);
        # the pour pitches the tool further down about its jaw axis, tipping the mouth
        # forward along the approach
        a_obj.grasp = _side_grasp(rw[act], ra)
        y_w = rw[act][:, 1]
        w = rot(y_w, p["tilt"])
        if (w[:, 2] @ rw[act][:, 2]) < 0.0:
            w = rot(y_w, -p["tilt"])
        r_pour = w @ rw[act]
        d_h = _unit([w[0, 2], w[1, 2], 0.0])
        c = w[:, 2]
        down = _unit(np.array([0.0, 0.0, -1.0]) - c * (-c[2]))  # along the rim plane, down
        g = a_obj.grasp
        spout_pour_local = (g @ np.append([0.0, 0.0, ha / 2.0], 1.0))[:3] + (r_pour.T @ down) * ra
        tool_pour = pose(r_pour, meet - r_pour @ spout_pour_local)
        # receiving cup: its mouth under the spout, rim `spout_gap` below
        centre_b = meet + d_h * (p["spout_in"] * rb)
        cup_b = pose(None, [centre_b[0], centre_b[1], meet[2] - p["spout_gap"] - hb / 2.0])
        # both grip from their own sides (large yaw): the hands stay on the outer sides
        b_obj.grasp = _side_grasp(rw[pas], rb)
        key["recv"] = cup_b @ inv_pose(b_obj.grasp)
        # pre-pour: upright beside the receiving cup, spout towards it
        spout_pre = meet - d_h * (rb * (1.0 + p["spout_in"]) + p["side_gap"]) + [0.0, 0.0, p["dip"]]
        spout_up_local = (g @ np.append([0.0, 0.0, ha / 2.0], 1.0))[:3] + (rw[act].T @ d_h) * ra
        pre = pose(rw[act], spout_pre - rw[act] @ spout_up_local)
        lift = np.array([0.0, 0.0, p["dip"]])
        key["pour"] = tool_pour
        key["tilted"] = pose(tool_pour[:3, :3], tool_pour[:3, 3] + lift)
        key["pre"] = pre
        key["above"] = pose(pre[:3, :3], pre[:3, 3] + [0.0, 0.0, 0.03])
        key["spout_pre"] = spout_pre
        key["spout_tilted"] = meet + lift
        key["configs"] = [
            {pas: key["recv"], act: key["above"]},
            {pas: key["recv"], act: key["pre"]},
            {pas: key["recv"], act: key["tilted"]},
            {pas: key["recv"], act: key["pour"]},
        ]
    elif scene.task == "handover_screwdriver":
        sd = scene.object("screwdriver")
        r, length = sd.size
        # the giver's tool axis is the screwdriver axis; it points along the giver's approach
        ga = rw[act][:, 2]
        # tip distance from the giver's tool frame
        centre_off = length / 2.0 + r - p["grip_depth"]
        sd.grasp = pose(None, [0.0, 0.0, centre_off])
        tip_off = centre_off + length / 2.0 + r
        recv_off = tip_off - p["recv_from_tip"]
        mid = (0.0 + recv_off) / 2.0
        giver = pose(rw[act], meet - ga * mid)
        recv_pt = giver[:3, 3] + ga * recv_off
        recv = _grasp_across(rw[pas][:, 2], ga, recv_pt)
        key["give"] = giver
        key["recv"] = recv
        key["recv_pre"] = pose(recv[:3, :3], recv_pt - recv[:3, 2] * 0.07)
        key["give_back"] = pose(giver[:3, :3], giver[:3, 3] - ga * 0.07)
        key["give_away"] = pose(giver[:3, :3], giver[:3, 3] - ga * 0.07 + [0.0, 0.0, 0.05])
        key["recv_away"] = pose(recv[:3, :3], recv_pt - recv[:3, 2] * 0.05 + [0.0, 0.0, -0.02])
        key["recv_grasp"] = inv_pose(recv) @ giver @ sd.grasp  # object in the receiver's frame
        key["configs"] = [{act: giver, pas: key["recv_pre"]}, {act: giver, pas: recv}]
    elif scene.task == "cups_into_bowl":
        bowl = scene.object("bowl")
        br, bh = bowl.size
        bowl.world_pose = pose(None, meet - [0.0, 0.0, bh / 2.0])
        phi = p["arrangement"]
        d = np.array([math.sin(phi), math.cos(phi), 0.0]) * p["spacing"] * (br - bowl.wall)
        for i, name in enumerate(("cup_left", "cup_right")):
            cup = scene.object(name)
            rc, hc = cup.size
            tool = pose(rw[i], np.zeros(3))
            _, cup.grasp = _cup_rim_grasp(tool, rc, hc, cup.wall, 0.006)
            centre = meet + _SIDE[i] * d
            bottom_z = meet[2] - bh + bowl.wall + 0.003
            placed = pose(None, [centre[0], centre[1], bottom_z + hc / 2.0])
            key[f"place_{i}"] = placed @ inv_pose(cup.grasp)
            above = pose(None, placed[:3, 3] + [0.0, 0.0, bh + p["hover"]])
            key[f"above_{i}"] = above @ inv_pose(cup.grasp)
            key[f"lift_{i}"] = pose(key[f"place_{i}"][:3, :3], key[f"place_{i}"][:3, 3] + [0.0, 0.0, 0.07])
        key["configs"] = [{i: key[f"{n}_{i}"] for i in range(2)} for n in ("above", "place", "lift")]
    elif scene.task == "remove_pen_cap":
        pen, cap = scene.object("pen"), scene.object("cap")
        _rp, lp = pen.size
        rc, lc = cap.size
        axis = rw[act][:, 2]
        pen_centre = lp / 2.0 - p["grip_depth"]
        pen.grasp = pose(None, [0.0, 0.0, pen_centre])
        cap_centre = pen_centre + lp / 2.0 + p["cap_end"] - lc / 2.0
        cap.grasp = pose(None, [0.0, 0.0, cap_centre])
        # the cap gripper holds the cap towards its closed end (fingers clear of the rim)
        grip_along = min(lc / 2.0 - 0.002, max(0.0, 0.028 - lc / 2.0 + 0.009))
        mid_off = cap_centre + grip_along
        holder = pose(rw[act], meet - axis * (pen_centre + lp / 2.0))
        cap_pt = holder[:3, 3] + axis * mid_off
        capper = _grasp_across(rw[pas][:, 2], axis, cap_pt)
        pull = (lc - p["cap_end"]) + p["pull_extra"]
        key["hold"] = holder
        key["cap"] = capper
        key["cap_pre"] = pose(capper[:3, :3], cap_pt - capper[:3, 2] * 0.07)
        key["pulled"] = pose(capper[:3, :3], cap_pt + axis * pull)
        key["pull"] = pull
        key["parted"] = pose(
            capper[:3, :3], cap_pt + axis * (pull + 0.04) - capper[:3, 2] * 0.04 + [0.0, 0.0, 0.03]
        )
        key["hold_back"] = pose(holder[:3, :3], holder[:3, 3] - axis * 0.04)
        key["configs"] = [
            {act: holder, pas: key["cap_pre"]},
            {act: holder, pas: capper},
            {act: holder, pas: key["pulled"]},
        ]
    else:  # nest_cups
        inner, outer = scene.object("cup_inner"), scene.object("cup_outer")
        ri, hi = inner.size
        ro, ho = outer.size
        outer.grasp = _side_grasp(rw[pas], ro)
        cup_o = pose(None, meet - [0.0, 0.0, ho / 2.0])
        key["outer"] = cup_o @ inv_pose(outer.grasp)
        tool_i = pose(rw[act], np.zeros(3))
        _, inner.grasp = _cup_rim_grasp(tool_i, ri, hi, inner.wall, 0.006)
        cup_i = pose(None, meet + [0.0, 0.0, p["hover"] + hi / 2.0])
        key["inner"] = cup_i @ inv_pose(inner.grasp)
        key["inner_above"] = pose(key["inner"][:3, :3], key["inner"][:3, 3] + [0.0, 0.0, 0.06])
        key["inner_lift"] = pose(key["inner"][:3, :3], key["inner"][:3, 3] + [0.0, 0.0, 0.08])
        key["configs"] = [{pas: key["outer"], act: key[n]} for n in ("inner_above", "inner", "inner_lift")]
    p["key"] = key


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


def _offset_robot(robot: Robot, scene: Scene) -> Robot:
    r = robot.copy()
    for arm in ARMS:
        r.detach(arm)
        r.set_base_offset(arm, scene.base_offsets[arm])
    return r


# ----------------------------------------------------------------------------------------
# Object tracking and the collision model
# ----------------------------------------------------------------------------------------


def _point_in_shape(o: SceneObject, p_local: np.ndarray) -> float:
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


_Att = tuple  # (shape, size tuple, 4x4 pose in the tool frame)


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
        self._jaw = None
        self.tcp = None

    # -- geometry ------------------------------------------------------------------------

    def _grips(self, k: int, i: int, tcp: np.ndarray, jaw: float) -> bool:
        o = self.objects[i]
        if jaw > o.grip + self.CLOSE_SLACK:
            return False
        local = inv_pose(self.poses[i]) @ np.append(tcp[:3, 3], 1.0)
        if _point_in_shape(o, local[:3]) > self.REACH:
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
            d = _point_in_shape(o, (inv_pose(self.poses[j]) @ p)[:3])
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
        if self.static[i] is None:
            return np.eye(4)
        return self.static[i]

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

    def initial_attachments(self) -> dict[str, _Att | None]:
        """The collision model before any motion (objects in their scene grasps)."""
        parts: dict[int, list] = {0: [], 1: []}
        for i, o in enumerate(self.objects):
            h = self.holder[i]
            if h >= 0 and o.grasp is not None:
                parts[h].append((o.shape, tuple(o.size), np.asarray(o.grasp, float)))
        return {ARMS[k]: _merge(parts[k]) for k in range(2)}

    def attachments(self) -> dict[str, _Att | None]:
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
            for j, c in enumerate(self.objects):
                if c.sheath_of != o.name or self.holder[j] < 0 or self.holder[j] == h:
                    continue
                cl = inv_pose(wp) @ self.poses[j]
                axis_dot = cl[2, 2]
                rim = (cl @ np.array([0.0, 0.0, -c.half_length, 1.0]))[:3]
                if axis_dot > math.cos(math.radians(15)) and math.hypot(rim[0], rim[1]) < o.radius:
                    seg = (lo, min(hi, rim[2] - float(p.get("clip_gap", 0.006))))
            if seg == (lo, hi):
                parts[h].append((o.shape, tuple(o.size), inv_pose(tcp[h]) @ wp))
            elif seg[1] > seg[0] + 1e-4:
                parts[h].append(_segment(o, wp, seg, tcp[h]))
        return {ARMS[k]: _merge(parts[k]) for k in range(2)}


def _segment(o: SceneObject, wp: np.ndarray, seg: tuple[float, float], tcp: np.ndarray) -> _Att:
    """Part of a cylinder/capsule between local z = seg[0] and seg[1], as a cylinder in the
    frame of the tool `tcp`."""
    lo, hi = seg
    c = wp @ pose(None, [0.0, 0.0, 0.5 * (lo + hi)])
    return ("cylinder", (float(o.size[0]), float(max(hi - lo, 1e-4))), inv_pose(tcp) @ c)


def _extent(att: _Att) -> tuple[np.ndarray, np.ndarray]:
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


def _merge(parts: list[_Att]) -> _Att | None:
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
    pts = []
    for att in parts:
        corners, _ = _extent(att)
        m = inv @ att[2]
        pts.append(corners @ m[:3, :3].T + m[:3, 3])
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    return ("box", tuple((hi - lo).tolist()), ref @ pose(None, 0.5 * (lo + hi)))


def _att_key(att: dict[str, _Att | None]) -> tuple:
    out = []
    for arm in ARMS:
        a = att[arm]
        if a is None:
            out.append(None)
        else:
            out.append((a[0], tuple(np.round(a[1], 4)), tuple(np.round(a[2][:3, :].ravel(), 4))))
    return tuple(out)


def _robot_with(base: Robot, att: dict[str, _Att | None]) -> Robot:
    r = base.copy()
    for arm in ARMS:
        a = att[arm]
        if a is None:
            r.detach(arm)
        else:
            r.attach(arm, a[0], list(a[1]), a[2])
    return r


def robot_at(robot: Robot, scene: Scene, motion: Motion, t: int) -> Robot:
    """A copy of `robot` with the scene's base offsets and the collision model of step `t`
    of `motion` (held objects as the tracker has them at that step)."""
    return _robot_with(_offset_robot(robot, scene), motion.attachments[int(motion.attach_index[t])])


# ----------------------------------------------------------------------------------------
# Motions
# ----------------------------------------------------------------------------------------


@dataclass
class Motion:
    """A nominal motion: joint trajectory, action stream and what it means."""

    #: (T, 14) joint trajectory at `dt`.
    q: np.ndarray
    #: (T-1, 14) per-step Cartesian increments + gripper targets producing `q` (row t
    #: moves from step t to t+1; per arm [dx, dy, dz, rx, ry, rz, jaw]).
    cartesian: np.ndarray
    #: (T,) phase ids (indices into `phase_names`).
    phase: np.ndarray
    #: What success means (see `success`).
    goal: dict[str, Any]
    #: All IK windows solved within the joint position and velocity limits.
    feasible: bool
    dt: float = 1.0 / 30.0
    phase_names: tuple[str, ...] = ()
    #: (T, 2, 4, 4) target tool poses (world).
    tcp: np.ndarray | None = None
    #: (T, n_objects, 4, 4) object world poses along the motion.
    object_poses: np.ndarray | None = None
    #: (T, n_objects) holder per object (0 left, 1 right, -1 none).
    holders: np.ndarray | None = None
    #: Distinct collision models (per arm (shape, size, pose) or None) ...
    attachments: list[dict[str, Any]] = field(default_factory=list)
    #: ... and the one in force at each step (T,).
    attach_index: np.ndarray | None = None
    #: (T,) minimum distance (m) over the enabled pairs along `q`.
    clearance: np.ndarray | None = None
    #: Tracker events of the nominal execution.
    events: list[tuple] = field(default_factory=list)

    @property
    def T(self) -> int:
        return int(self.q.shape[0])


@dataclass
class _Phase:
    name: str
    targets: dict[int, np.ndarray]
    jaw: dict[int, float] = field(default_factory=dict)
    pivot: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    min_s: float = 0.3
    hold_s: float = 0.0  # fixed duration (no motion-based timing)
    #: Arms that move in joint space to their target (its IK solution), e.g. from the
    #: ready pose to the first work pose and back.
    joint: tuple[int, ...] = ()


_LIN_SPEED = 0.15  # m/s average along a phase
_ANG_SPEED = 1.1  # rad/s average


def _min_jerk(n: int) -> np.ndarray:
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _interpolate(
    phases: list[_Phase],
    start: np.ndarray,
    jaw0: np.ndarray,
    dt: float,
    speed: float,
    robot: Robot | None = None,
    q_start: np.ndarray | None = None,
    q_goal: dict[int, dict[int, np.ndarray]] | None = None,
):
    """Tool poses (T, 2, 4, 4), jaw targets (T, 2) and phase ids (T,) of a phase list.
    Arms listed in a phase's `joint` move along a min-jerk joint path to
    `q_goal[phase][arm]` (their tool poses from `robot.fk`)."""
    cur = start.copy()
    jaw = jaw0.astype(float).copy()
    qcur = None if q_start is None else np.asarray(q_start, float).copy()
    poses = [cur.copy()[None]]
    jaws = [jaw.copy()[None]]
    ids = [np.zeros(1, int)]
    for pid, ph in enumerate(phases):
        dur = ph.hold_s
        for k, tgt in ph.targets.items():
            dp = np.linalg.norm(tgt[:3, 3] - cur[k][:3, 3])
            da = np.linalg.norm(log_so3(tgt[:3, :3] @ cur[k][:3, :3].T))
            dur = max(dur, dp / (_LIN_SPEED * speed), da / (_ANG_SPEED * speed))
            if k in ph.joint and qcur is not None:
                dq = np.abs(q_goal[pid][k] - qcur[6 * k : 6 * k + 6]).max()
                dur = max(dur, dq / (0.6 * speed))
        for k, j in ph.jaw.items():
            dur = max(dur, abs(j - jaw[k]) / 0.05)
        n = max(2, int(math.ceil(max(dur, ph.min_s) / dt)))
        s = _min_jerk(n)
        seg = np.repeat(cur[None], n, 0)
        qseg = None
        for k, tgt in ph.targets.items():
            if k in ph.joint and qcur is not None:
                if qseg is None:
                    qseg = np.repeat(qcur[None], n, 0)
                qa = qcur[6 * k : 6 * k + 6]
                qseg[:, 6 * k : 6 * k + 6] = qa[None] + s[:, None] * (q_goal[pid][k] - qa)[None]
                continue
            r0 = cur[k][:3, :3]
            w = log_so3(tgt[:3, :3] @ r0.T)
            rs = exp_so3(s[:, None] * w) @ r0
            if k in ph.pivot:
                c0, c1 = ph.pivot[k]
                c = c0[None] + s[:, None] * (c1 - c0)[None]
                dr = exp_so3(s[:, None] * w)
                pos = c + (dr @ (cur[k][:3, 3] - c0))
                pos += s[:, None] * (tgt[:3, 3] - (c1 + exp_so3(w) @ (cur[k][:3, 3] - c0)))[None]
            else:
                pos = cur[k][:3, 3][None] + s[:, None] * (tgt[:3, 3] - cur[k][:3, 3])[None]
            seg[:, k, :3, :3] = rs
            seg[:, k, :3, 3] = pos
        if qseg is not None:
            fk = robot.fk(qseg)
            for k in ph.joint:
                if k in ph.targets:
                    seg[:, k] = fk[:, k]
            qcur = qseg[-1].copy()
        jseg = np.repeat(jaw[None], n, 0)
        for k, j in ph.jaw.items():
            jseg[:, k] = jaw[k] + s * (j - jaw[k])
        poses.append(seg)
        jaws.append(jseg)
        ids.append(np.full(n, pid))
        cur = seg[-1].copy()
        jaw = jseg[-1].copy()
    return np.concatenate(poses), np.concatenate(jaws), np.concatenate(ids)


def _phase_steps(ph: _Phase, cur: np.ndarray, jaw: np.ndarray, dt: float, speed: float) -> int:
    dur = ph.hold_s
    for k, tgt in ph.targets.items():
        dp = np.linalg.norm(tgt[:3, 3] - cur[k][:3, 3])
        da = np.linalg.norm(log_so3(tgt[:3, :3] @ cur[k][:3, :3].T))
        dur = max(dur, dp / (_LIN_SPEED * speed), da / (_ANG_SPEED * speed))
    for k, j in ph.jaw.items():
        dur = max(dur, abs(j - jaw[k]) / 0.05)
    return max(2, int(math.ceil(max(dur, ph.min_s) / dt)))


def _build(robot: Robot, phases: list[_Phase], q0: np.ndarray, dt: float, speed: float):
    """Phase by phase: Cartesian interpolation tracked with the labeller's IK; a phase whose
    tracking fails (limits) or that is marked `joint` moves in joint space to the IK
    solution of its targets instead. Returns q (T, 14), tool poses (T, 2, 4, 4), jaw
    targets (T, 2), phase ids (T,), feasible."""
    q_cur = np.asarray(q0, float).copy()
    tcp_cur = robot.fk(q_cur)[0]
    jaw = q_cur[12:14].copy()
    qs, tcps, jaws, ids = [q_cur[None]], [tcp_cur[None]], [jaw[None]], [np.zeros(1, int)]
    feasible = True
    for pid, ph in enumerate(phases):
        n = _phase_steps(ph, tcp_cur, jaw, dt, speed)
        s = _min_jerk(n)
        jseg = np.repeat(jaw[None], n, 0)
        for k, j in ph.jaw.items():
            jseg[:, k] = jaw[k] + s * (j - jaw[k])
        done = False
        if not ph.joint:
            tcp_seg, _, _ = _interpolate([replace(ph, min_s=n * dt, hold_s=n * dt)], tcp_cur, jaw, dt, speed)
            tcp_seg = tcp_seg[1 : n + 1]
            if tcp_seg.shape[0] == n:
                full = np.concatenate([tcp_cur[None], tcp_seg])
                fj = np.concatenate([jaw[None], jseg])
                q_seg, ok = track_cartesian(robot, q_cur, full, fj, dt)
                e = robot.fk(q_seg[-1])[0]
                err = max(np.linalg.norm(e[a, :3, 3] - full[-1, a, :3, 3]) for a in range(2))
                if ok and err < 2e-3:
                    q_seg = q_seg[1:]
                    done = True
        if not done:
            targets = tcp_cur.copy()
            for k, tgt in ph.targets.items():
                targets[k] = tgt
            q_goal, ok = _solve_pose(robot, q_cur, targets, iters=8)
            if not ok:
                q_goal, ok = solve_work_pose(robot, targets, jaw)
            feasible &= bool(ok)
            dq = np.abs(q_goal[:12] - q_cur[:12]).max()
            n = max(n, int(math.ceil(dq / (0.8 * speed) / dt)))
            s = _min_jerk(n)
            jseg = np.repeat(jaw[None], n, 0)
            for k, j in ph.jaw.items():
                jseg[:, k] = jaw[k] + s * (j - jaw[k])
            q_seg = q_cur[None] + s[:, None] * (q_goal - q_cur)[None]
            q_seg[:, 12:] = np.clip(jseg, 0.0, JAW_OPEN)
            tcp_seg = robot.fk(q_seg)
        qs.append(q_seg)
        tcps.append(tcp_seg)
        jaws.append(jseg)
        ids.append(np.full(len(q_seg), pid))
        q_cur = q_seg[-1].copy()
        tcp_cur = tcp_seg[-1].copy() if done else robot.fk(q_cur)[0]
        jaw = jseg[-1].copy()
    return np.concatenate(qs), np.concatenate(tcps), np.concatenate(jaws), np.concatenate(ids), feasible


def increments(tcp: np.ndarray, jaw: np.ndarray) -> np.ndarray:
    """Cartesian action rows (T-1, 14) moving tool poses `tcp` (T, 2, 4, 4) step to step,
    with jaw targets `jaw` (T, 2) of the step reached."""
    n = tcp.shape[0] - 1
    out = np.zeros((n, 14))
    for k in range(2):
        out[:, 7 * k : 7 * k + 3] = tcp[1:, k, :3, 3] - tcp[:-1, k, :3, 3]
        out[:, 7 * k + 3 : 7 * k + 6] = log_so3(tcp[1:, k, :3, :3] @ np.swapaxes(tcp[:-1, k, :3, :3], -1, -2))
        out[:, 7 * k + 6] = jaw[1:, k]
    return out


def track_cartesian(
    robot: Robot, q0: np.ndarray, tcp: np.ndarray, jaw: np.ndarray, dt: float, window: int = IK_WINDOW
):
    """Joint trajectory (T, 14) following target tool poses with the labeller's IK in
    windows of `window` steps, each warm-started from the last joint state (its first row
    re-referenced to the tool pose actually reached). Returns (q, feasible)."""
    T = tcp.shape[0]
    q = np.zeros((T, robot.dof))
    q[0] = q0
    feasible = True
    rows = increments(tcp, jaw)
    for k0 in range(0, T - 1, window):
        k1 = min(T - 1, k0 + window)
        chunk = rows[k0:k1].copy()
        e = robot.fk(q[k0])[0]
        for a in range(2):
            chunk[0, 7 * a : 7 * a + 3] = tcp[k0 + 1, a, :3, 3] - e[a, :3, 3]
            chunk[0, 7 * a + 3 : 7 * a + 6] = log_so3(tcp[k0 + 1, a, :3, :3] @ e[a, :3, :3].T)
        lab = robot.label(q[k0], chunk[None], mode="cartesian", dt=dt, threads=1)
        feasible &= bool(lab["feasible"][0])
        q[k0 + 1 : k1 + 1] = lab["joint_traj"][0]
    return q, feasible


def _solve_pose(
    robot: Robot, seed: np.ndarray, targets: np.ndarray, iters: int = 4
) -> tuple[np.ndarray, bool]:
    """IK for both tool poses (2, 4, 4) from `seed` (no velocity limit)."""
    q, ok = _solve_batch(robot, np.asarray(seed, float)[None], targets, iters)
    return q[0], bool(ok[0].all())


def _solve_batch(
    robot: Robot, seeds: np.ndarray, targets: np.ndarray, iters: int = 6
) -> tuple[np.ndarray, np.ndarray]:
    """IK for both tool poses from each seed (N, 14): solutions (N, 14) and per-arm
    convergence (N, 2) (1 mm, 0.01 rad)."""
    q = np.array(seeds, float)
    n = q.shape[0]
    ok = np.zeros((n, 2), bool)
    for _ in range(iters):
        e = robot.fk(q)
        rows = np.zeros((n, 1, 14))
        for a in range(2):
            rows[:, 0, 7 * a : 7 * a + 3] = targets[a, :3, 3] - e[:, a, :3, 3]
            rows[:, 0, 7 * a + 3 : 7 * a + 6] = log_so3(
                targets[a, :3, :3] @ np.swapaxes(e[:, a, :3, :3], -1, -2)
            )
            rows[:, 0, 7 * a + 6] = q[:, 12 + a]
        lab = robot.label(q, rows, mode="cartesian", enforce_velocity=False, threads=1)
        q = lab["joint_traj"][:, 0]
        e = robot.fk(q)
        for a in range(2):
            pe = np.linalg.norm(e[:, a, :3, 3] - targets[a, :3, 3], axis=-1)
            re = np.linalg.norm(log_so3(targets[a, :3, :3] @ np.swapaxes(e[:, a, :3, :3], -1, -2)), axis=-1)
            ok[:, a] = (pe < 1e-3) & (re < 0.01)
        if ok.any(axis=0).all():
            break
    return q, ok


_SEED_BANK: np.ndarray | None = None


def _seed_bank(robot: Robot) -> np.ndarray:
    """Fixed IK seeds: the ready seeds plus uniformly random ones (constant generator)."""
    global _SEED_BANK
    if _SEED_BANK is None:
        g = np.random.default_rng(20240611)
        bank = g.uniform(robot.lower, robot.upper, (48, robot.dof))
        fixed = np.array([_seed(i) for i in range(len(_READY_SEEDS))])
        _SEED_BANK = np.concatenate([fixed, bank])
        _SEED_BANK[:, 12:] = 0.0
    return _SEED_BANK


def solve_work_pose(
    robot: Robot, targets: np.ndarray, jaw: np.ndarray, seeds: int | None = 16, iters: int = 4
) -> tuple[np.ndarray, bool]:
    """IK solution of both tool poses (2, 4, 4) with the widest joint margins (away from the
    wrist singularity), each arm chosen independently from a fixed seed bank (its first
    `seeds` entries)."""
    seeds = _seed_bank(robot)[:seeds].copy()
    seeds[:, 12:] = jaw
    q, ok = _solve_batch(robot, seeds, targets, iters)
    out = seeds[0].copy()
    good = True
    for a in range(2):
        cand = np.flatnonzero(ok[:, a])
        if len(cand) == 0:
            good = False
            continue
        sl = slice(6 * a, 6 * a + 6)
        lo, hi = robot.lower[sl], robot.upper[sl]
        marg = np.minimum(q[cand, sl] - lo, hi - q[cand, sl]).min(1)
        marg = np.minimum(marg, np.abs(q[cand, 6 * a + 4]))
        out[sl] = q[cand[int(np.argmax(marg))], sl]
    return out, good


def _seed(i: int) -> np.ndarray:
    q = np.zeros(14)
    left = np.array(_READY_SEEDS[i % len(_READY_SEEDS)])
    q[:6] = left
    q[6:12] = left * _MIRROR
    return q


def ready_pose(
    robot: Robot, scene: Scene, work: np.ndarray | None = None
) -> tuple[np.ndarray, bool, np.ndarray | None]:
    """Start configuration: each tool ~0.35 m in front of its base, ~0.1 m inwards and
    0.1-0.15 m up, in the scene's work orientation (held objects upright), found with IK
    seeded with the IK solution of the first work poses `work` (2, 4, 4) (the solution with
    the widest joint margins), so that both lie on one IK branch; jaws at the grip widths
    of the held objects. Returns (q, ok, q_work): ok when the IK converged and the clearance
    exceeds 5 cm; q_work the work-pose solution (None without `work`)."""
    p = scene.params
    rw = _work_frames(scene)
    targets = np.zeros((2, 4, 4))
    for i in range(2):
        f, inward, up = p["ready"][i]
        targets[i] = pose(rw[i], BASE_POSITIONS[i] + [f, -_SIDE[i] * inward, up])
    jaw = _initial_jaw(scene)
    if work is not None:
        q_work, ok_work = solve_work_pose(robot, work, jaw)
        seed = q_work
        start = robot.fk(q_work)[0]
    else:
        q_work, ok_work = None, True
        seed = _seed(0)
        seed[12:] = jaw
        start = robot.fk(seed)[0]
    # the ready spot, or the closest point towards it on the line from the work pose that
    # the IK reaches on the work pose's branch
    q = seed.copy()
    ok = np.zeros(2, bool)
    for frac in (1.0, 0.8, 0.6, 0.4):
        tg = targets.copy()
        for i in range(2):
            tg[i, :3, 3] = start[i, :3, 3] + frac * (targets[i, :3, 3] - start[i, :3, 3])
        qs, oks = _solve_batch(robot, seed[None], tg, 8)
        for i in range(2):
            if oks[0, i] and not ok[i]:
                q[6 * i : 6 * i + 6] = qs[0, 6 * i : 6 * i + 6]
                ok[i] = True
        if ok.all():
            break
    d = float(robot.min_distance(q)[0])
    return q, bool(ok.all() and ok_work and d > 0.05), q_work


def _joint_margin(robot: Robot, q: np.ndarray) -> float:
    lo, hi = robot.lower[:12], robot.upper[:12]
    m = np.minimum(q[:12] - lo, hi - q[:12]).min()
    # keep away from the wrist singularity (joint5 = 0)
    return float(min(m, abs(q[4]), abs(q[10])))


def _initial_jaw(scene: Scene) -> np.ndarray:
    jaw = np.full(2, JAW_OPEN)
    for o in scene.objects:
        if o.held_by is not None and o.sheath_of is None:
            jaw[ARMS.index(o.held_by)] = o.grip
    return jaw


def _phases(scene: Scene, start: np.ndarray) -> list[_Phase]:
    p = scene.params
    key = p["key"]
    act = ARMS.index(p["active"])
    pas = 1 - act
    o = {ob.name: ob for ob in scene.objects}
    home = {k: start[k] for k in range(2)} if start is not None else {}
    if scene.task == "pour_beans":
        return [
            _Phase("approach", {pas: key["recv"], act: key["above"]}),
            _Phase("align", {act: key["pre"]}),
            _Phase("tilt", {act: key["tilted"]}, pivot={act: (key["spout_pre"], key["spout_tilted"])}),
            _Phase("pour", {act: key["pour"]}),
            _Phase("hold", {}, hold_s=p["hold_s"]),
            _Phase("raise", {act: key["tilted"]}),
            _Phase("untilt", {act: key["pre"]}, pivot={act: (key["spout_tilted"], key["spout_pre"])}),
            _Phase("lift", {act: key["above"]}),
            _Phase("retreat", home),
        ]
    if scene.task == "handover_screwdriver":
        r = o["screwdriver"].grip
        return [
            _Phase("approach", {act: key["give"], pas: key["recv_pre"]}, jaw={pas: JAW_OPEN}),
            _Phase("reach", {pas: key["recv"]}),
            _Phase("grip", {}, jaw={pas: r}, min_s=0.4),
            _Phase("release", {}, jaw={act: JAW_OPEN}, min_s=0.4),
            _Phase("withdraw", {act: key["give_back"]}),
            _Phase("part", {pas: key["recv_away"], act: key["give_away"]}),
            _Phase("retreat", home),
        ]
    if scene.task == "cups_into_bowl":
        return [
            _Phase("approach", {0: key["above_0"], 1: key["above_1"]}),
            _Phase("lower", {0: key["place_0"], 1: key["place_1"]}),
            _Phase("release", {}, jaw={0: 0.02, 1: 0.02}, min_s=0.4),
            _Phase("lift", {0: key["lift_0"], 1: key["lift_1"]}),
            _Phase("retreat", home),
        ]
    if scene.task == "remove_pen_cap":
        rc = o["cap"].grip
        return [
            _Phase("approach", {act: key["hold"], pas: key["cap_pre"]}, jaw={pas: JAW_OPEN}),
            _Phase("reach", {pas: key["cap"]}),
            _Phase("grip", {}, jaw={pas: rc}, min_s=0.4),
            _Phase("pull", {pas: key["pulled"]}, min_s=1.0),
            _Phase("part", {pas: key["parted"], act: key["hold_back"]}),
            _Phase("retreat", home),
        ]
    # nest_cups
    return [
        _Phase("approach", {pas: key["outer"], act: key["inner_above"]}),
        _Phase("align", {act: key["inner"]}, min_s=0.8),
        _Phase("release", {}, jaw={act: 0.02}, min_s=0.4),
        _Phase("lift", {act: key["inner_lift"]}),
        _Phase("retreat", home),
    ]


def _phases_first(phases: list[_Phase]) -> dict[int, int]:
    """Per arm, the first phase that moves it."""
    out: dict[int, int] = {}
    for pid, ph in enumerate(phases):
        for k in ph.targets:
            out.setdefault(k, pid)
    return out


def _first_targets(phases: list[_Phase]) -> np.ndarray:
    out = np.zeros((2, 4, 4))
    for k in range(2):
        for ph in phases:
            if k in ph.targets:
                out[k] = ph.targets[k]
                break
    return out


def _goal(scene: Scene) -> dict[str, Any]:
    p = scene.params
    t = scene.task
    if t == "pour_beans":
        return {
            "kind": "pour",
            "pour_cup": "cup_pour",
            "recv_cup": "cup_recv",
            "tilt_min_rad": p["tilt_min"],
            "spout_radius_margin_m": 0.005,
            "spout_height_m": (0.0, 0.06),
            "recv_tilt_max_rad": math.radians(15),
            "final_tilt_max_rad": math.radians(25),
        }
    if t == "handover_screwdriver":
        return {"kind": "handover", "object": "screwdriver", "to": p["passive"], "clear_m": 0.03}
    if t == "cups_into_bowl":
        return {"kind": "place", "objects": ["cup_left", "cup_right"], "into": "bowl"}
    if t == "remove_pen_cap":
        return {
            "kind": "uncap",
            "pen": "pen",
            "cap": "cap",
            "to": p["passive"],
            "off_m": 0.01,
            "lateral_tol_m": p["align_tol"],
        }
    return {"kind": "nest", "object": "cup_inner", "into": "cup_outer", "lateral_tol_m": p["align_tol"]}


def _run_tracker(robot: Robot, scene: Scene, q: np.ndarray):
    """Tracks objects along q: poses (T, n, 4, 4), holders (T, n), attachment list, index,
    events, tool poses."""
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
            key = _att_key(att)
            if key not in keys:
                keys[key] = len(atts)
                atts.append(att)
            cur = keys[key]
            last_state = state
        index[t] = cur
    return poses, holders, atts, index, tr.events, tcp


def _needs_dynamic(tr: ObjectTracker) -> bool:
    """The collision model changes with the poses (a clipped pen) in this state."""
    for j, c in enumerate(tr.objects):
        if c.sheath_of is not None and tr.holder[j] >= 0:
            i = tr.names.index(c.sheath_of)
            if tr.holder[i] >= 0 and tr.holder[i] != tr.holder[j]:
                return True
    return False


def nominal_motion(robot: Robot, scene: Scene, dt: float = 1.0 / 30.0) -> Motion:
    """The scripted nominal motion of `scene` (see the module docstring): ready pose,
    approach, meet, act, retreat; `Motion.q` comes from the labeller's IK on the action
    stream, `Motion.clearance` from the collision model the tracker derives at each step."""
    base = _offset_robot(robot, scene)
    phases = _phases(scene, None)
    q0, ok0, _q_work = ready_pose(base, scene, _first_targets(phases))
    start = base.fk(q0)[0]
    phases = _phases(scene, start)
    first = _phases_first(phases)
    for k, pid in first.items():
        phases[pid].joint = phases[pid].joint + (k,)
    phases[-1].joint = (0, 1)
    q, tcp, jaw, ids, feasible = _build(base, phases, q0, dt, scene.params["speed"])
    poses, holders, atts, index, events, _ = _run_tracker(base, scene, q)
    clearance = np.zeros(q.shape[0])
    for a in np.unique(index):
        sel = index == a
        clearance[sel] = _robot_with(base, atts[a]).min_distance(q[sel], threads=1)
    return Motion(
        q=q,
        cartesian=increments(tcp, jaw),
        phase=ids,
        goal=_goal(scene),
        feasible=bool(feasible and ok0),
        dt=dt,
        phase_names=tuple(ph.name for ph in phases),
        tcp=tcp,
        object_poses=poses,
        holders=holders,
        attachments=atts,
        attach_index=index,
        clearance=clearance,
        events=list(events),
    )


# ----------------------------------------------------------------------------------------
# Success
# ----------------------------------------------------------------------------------------


def _tilt(poses: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(poses[..., 2, 2], -1.0, 1.0))


def success(robot: Robot, scene: Scene, q_final: np.ndarray, q_traj: np.ndarray) -> bool:
    """Whether the executed joint trajectory `q_traj` (T, 14) (ending in `q_final`) completes
    the task of `scene` (geometric goal; `robot` is the plain robot, offsets are applied)."""
    q_traj = np.asarray(q_traj, float)
    q_final = np.asarray(q_final, float)
    if q_traj.ndim != 2 or q_traj.shape[0] == 0 or np.abs(q_traj[-1] - q_final).max() > 1e-9:
        q_traj = np.concatenate([q_traj.reshape(-1, 14), q_final[None]])
    base = _offset_robot(robot, scene)
    poses, holders, _, _, events, tcp = _run_tracker(base, scene, q_traj)
    p = scene.params
    idx = {o.name: i for i, o in enumerate(scene.objects)}
    t = scene.task
    if t == "pour_beans":
        g = _goal(scene)
        ia, ib = idx["cup_pour"], idx["cup_recv"]
        a_obj, b_obj = scene.objects[ia], scene.objects[ib]
        if any(e[1] in ("release", "transfer", "take") for e in events):
            return False
        pa, pb = poses[:, ia], poses[:, ib]
        ta, tb = _tilt(pa), _tilt(pb)
        ra, ha = a_obj.size
        rb, hb = b_obj.size
        # lowest point of the pouring cup's rim
        top = pa[:, :3, 3] + pa[:, :3, 2] * (ha / 2.0)
        down = np.array([0.0, 0.0, -1.0])
        d = down[None] - pa[:, :3, 2] * (pa[:, :3, 2] @ down)[:, None]
        n = np.linalg.norm(d, axis=1, keepdims=True)
        spout = top + np.where(n > 1e-6, d / np.maximum(n, 1e-9), 0.0) * ra
        rim_b = pb[:, :3, 3] + pb[:, :3, 2] * (hb / 2.0)
        lateral = np.linalg.norm((spout - rim_b)[:, :2], axis=1)
        height = spout[:, 2] - rim_b[:, 2]
        lo, hi = g["spout_height_m"]
        pour = (
            (ta >= g["tilt_min_rad"])
            & (lateral <= rb - b_obj.wall - g["spout_radius_margin_m"])
            & (height >= lo)
            & (height <= hi)
            & (tb <= g["recv_tilt_max_rad"])
        )
        if not pour.any():
            return False
        after = int(np.flatnonzero(pour)[0])
        return bool(ta[-1] <= g["final_tilt_max_rad"] and after < len(ta) - 1)
    if t == "handover_screwdriver":
        i = idx["screwdriver"]
        to = ARMS.index(p["passive"])
        if not any(e[1] == "transfer" and e[3] == p["passive"] for e in events):
            return False
        if holders[-1, i] != to:
            return False
        giver = 1 - to
        o = scene.objects[i]
        local = inv_pose(poses[-1, i]) @ np.append(tcp[-1, giver, :3, 3], 1.0)
        return _point_in_shape(o, local[:3]) > 0.03
    if t == "cups_into_bowl":
        ok = set()
        for e in events:
            if e[1] == "release" and e[4] == "bowl":
                ok.add(e[2])
            elif e[2] in ok and e[1] in ("pick",):
                ok.discard(e[2])
        return ok == {"cup_left", "cup_right"} and all(holders[-1, idx[c]] == -1 for c in ok)
    if t == "remove_pen_cap":
        ip, ic = idx["pen"], idx["cap"]
        to = ARMS.index(p["passive"])
        takes = [e for e in events if e[1] == "take" and e[2] == "cap" and e[3] == p["passive"]]
        if not takes or holders[-1, ic] != to or holders[-1, ip] != 1 - to:
            return False
        pen, cap = scene.objects[ip], scene.objects[ic]
        rel = inv_pose(poses[:, ip]) @ poses[:, ic]
        rim = rel[:, :3, 3] - rel[:, :3, 2] * cap.half_length  # cap's open end in the pen frame
        lateral = np.hypot(rim[:, 0], rim[:, 1])
        t0 = takes[0][0]
        steps = np.arange(len(rim))
        off = np.flatnonzero((steps >= t0) & (rim[:, 2] > pen.half_length + 0.01))
        if len(off) == 0:
            return False
        engaged = (steps >= t0) & (steps < off[0]) & (rim[:, 2] < pen.half_length)
        # jammed / bent off axis while the cap is still on the pen
        return bool(not np.any(lateral[engaged] > p["align_tol"]))
    # nest_cups
    rel = [e for e in events if e[1] == "release" and e[2] == "cup_inner"]
    if not rel or rel[-1][4] != "cup_outer":
        return False
    ii, io = idx["cup_inner"], idx["cup_outer"]
    return bool(holders[-1, ii] == holders[-1, io])


# ----------------------------------------------------------------------------------------
# Scene features (for the synthetic visual code of the data generator)
# ----------------------------------------------------------------------------------------

#: Object slots in the feature vector.
MAX_OBJECTS = 3
#: Per object: shape one-hot (4), size (3), holder one-hot (left, right, none) (3),
#: position (3), rotation (first two columns, 6).
OBJECT_FEATURES = 19
#: Task one-hot, objects, base offsets (translation 3 + rotation vector 3 per arm).
SCENE_FEATURES = len(TASKS) + MAX_OBJECTS * OBJECT_FEATURES + 12
_WORKSPACE_CENTRE = np.array([0.55, 0.0, 0.85])


def object_features(scene: Scene, object_poses: np.ndarray, holders: np.ndarray) -> np.ndarray:
    """Scene feature vectors (T, SCENE_FEATURES) from object world poses (T, n, 4, 4) and
    holders (T, n): task one-hot; per object slot shape one-hot, size / 0.1 m, holder
    one-hot, (position - workspace centre) / 0.3 m, first two rotation columns; base offset
    translations / 5 mm and rotation vectors / 0.5 deg."""
    T = object_poses.shape[0]
    f = np.zeros((T, SCENE_FEATURES))
    f[:, TASKS.index(scene.task)] = 1.0
    for i, o in enumerate(scene.objects[:MAX_OBJECTS]):
        b = len(TASKS) + i * OBJECT_FEATURES
        f[:, b + SHAPES.index(o.shape)] = 1.0
        sz = np.zeros(3)
        sz[: len(o.size)] = o.size
        f[:, b + 4 : b + 7] = sz / 0.1
        h = holders[:, i].astype(int)
        f[np.arange(T), b + 7 + np.where(h < 0, 2, h)] = 1.0
        f[:, b + 10 : b + 13] = (object_poses[:, i, :3, 3] - _WORKSPACE_CENTRE) / 0.3
        f[:, b + 13 : b + 16] = object_poses[:, i, :3, 0]
        f[:, b + 16 : b + 19] = object_poses[:, i, :3, 1]
    b = len(TASKS) + MAX_OBJECTS * OBJECT_FEATURES
    for k, arm in enumerate(ARMS):
        off = scene.base_offsets[arm]
        f[:, b + 6 * k : b + 6 * k + 3] = off[:3, 3] / 0.005
        f[:, b + 6 * k + 3 : b + 6 * k + 6] = log_so3(off[:3, :3]) / math.radians(0.5)
    return f
