"""Task constants, scene objects and scenes, and the scene-geometry helpers the task
families share (cups and their grasps, meeting points, approach frames, the common
randomized parameters)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .se3 import frame_from, inv_pose, pose, random_ball, random_rotation_small, unit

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
#: Inward sign of each arm's y (+y for the left arm).
SIDE = (1.0, -1.0)

#: Jaw fully open (joint7, m).
JAW_OPEN = 0.035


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


def roles(scene: Scene) -> tuple[int, int]:
    """(active, passive) arm indices of `scene` (0 left, 1 right)."""
    act = ARMS.index(scene.params["active"])
    return act, 1 - act


def tool_frame(side: int, pitch: float, yaw: float) -> np.ndarray:
    """Tool orientation of arm `side` (0 left, 1 right): approach (+z) pitched `pitch` below the
    horizon and yawed `yaw` inwards from +x, jaw closing direction (y) horizontal, x down-ish."""
    s = SIDE[side]
    a = np.array([math.cos(yaw) * math.cos(pitch), -s * math.sin(yaw) * math.cos(pitch), -math.sin(pitch)])
    return frame_from(a, np.array([0.0, 0.0, -1.0]))


def work_frames(scene: Scene) -> list[np.ndarray]:
    """Both arms' work orientations (`tool_frame` at the scene's pitch and yaw)."""
    p = scene.params
    return [tool_frame(i, p["pitch"][i], p["yaw"][i]) for i in range(2)]


def cup_rim_grasp(
    tcp: np.ndarray, r: float, h: float, wall: float, rim_above: float
) -> tuple[np.ndarray, np.ndarray]:
    """Upright cup gripped at its rim wall by a tool at `tcp` (world): the cup's axis lies
    `r - wall/2` ahead of the tool frame along the horizontal approach, its rim `rim_above`
    above it. Returns (cup world pose, grasp pose in the tool frame)."""
    a = tcp[:3, 2]
    ah = unit([a[0], a[1], 0.0])
    top = tcp[:3, 3] + ah * (r - wall / 2.0) + np.array([0.0, 0.0, rim_above])
    cup = pose(None, top - np.array([0.0, 0.0, h / 2.0]))
    return cup, inv_pose(tcp) @ cup


def side_grasp(r_work: np.ndarray, radius: float) -> np.ndarray:
    """Cup between the finger pads, upright when the tool has orientation `r_work`; pushed
    into the jaw so that the finger tips stay 6 mm inside its far side."""
    return pose(r_work.T, [0.0, 0.0, max(0.0, 0.042 - radius)])


def grasp_across(tool_z_hint: np.ndarray, axis: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Tool pose gripping a cylinder across its `axis` at `point`: tool x along the axis,
    approach as close to `tool_z_hint` as possible."""
    z = unit(tool_z_hint - axis * (tool_z_hint @ axis))
    x = unit(axis)
    r = np.stack([x, np.cross(z, x), z], 1)
    return pose(r, point)


def make_cup(
    name: str, rng: np.random.Generator, r_rng, h_rng, holder, wall: float = 0.003, side_grip: bool = False
) -> SceneObject:
    """A cup (open-topped cylinder) of radius and height drawn from the ranges, held by
    `holder` at its rim wall, or across its side with `side_grip`."""
    r = float(rng.uniform(*r_rng))
    h = float(rng.uniform(*h_rng))
    grip = r if side_grip else wall / 2.0
    return SceneObject(name, "cylinder", (r, h), holder, grip=grip, container=True, wall=wall)


def base_offsets(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Mounting calibration offsets per arm (<= 5 mm, <= 0.5 deg)."""
    out = {}
    for arm in ARMS:
        out[arm] = pose(random_rotation_small(rng, math.radians(0.5)), random_ball(rng, 0.005))
    return out


def meeting_point(rng: np.random.Generator, dx=(0.27, 0.35), dy=(-0.03, 0.03), dz=(0.0, 0.08)) -> np.ndarray:
    """A meeting point ahead of the bases, offsets drawn from the ranges `dx`, `dy`, `dz` (m)."""
    return np.array(
        [BASE_POSITIONS[0, 0] + rng.uniform(*dx), rng.uniform(*dy), BASE_POSITIONS[0, 2] + rng.uniform(*dz)]
    )


def common_params(rng: np.random.Generator) -> dict[str, Any]:
    """The parameters every family draws first: approach pitch and yaw per arm, speed
    factor, and ready-pose offsets."""
    return {
        "pitch": [float(rng.uniform(math.radians(35), math.radians(55))) for _ in ARMS],
        "yaw": [float(rng.uniform(math.radians(30), math.radians(50))) for _ in ARMS],
        "speed": float(rng.uniform(0.85, 1.15)),
        "ready": [
            [float(rng.uniform(0.32, 0.38)), float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.10, 0.15))]
            for _ in ARMS
        ],
    }


def initial_jaw(scene: Scene) -> np.ndarray:
    """Jaw joints (2,) at the start: the grip widths of the held objects, open otherwise."""
    jaw = np.full(2, JAW_OPEN)
    for o in scene.objects:
        if o.held_by is not None and o.sheath_of is None:
            jaw[ARMS.index(o.held_by)] = o.grip
    return jaw
