"""What a task family provides (`TaskFamily`), the phases its motions are made of, and the
steps the families share (`place_frames`, `reach_and_grip`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..scene import JAW_OPEN, Scene, SceneObject, work_frames
from ..tracker import TrackedRun


@dataclass
class Phase:
    """One phase of a nominal motion: tool-pose targets per arm (0 left, 1 right), jaw
    targets, optional pivots (start, end) that the tool rotates about, and timing."""

    name: str
    targets: dict[int, np.ndarray]
    jaw: dict[int, float] = field(default_factory=dict)
    pivot: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    min_s: float = 0.3
    hold_s: float = 0.0  # fixed duration (no motion-based timing)
    #: Arms that move in joint space to their target (its IK solution), e.g. from the
    #: ready pose to the first work pose and back.
    joint: tuple[int, ...] = ()


class TaskFamily(Protocol):
    """One scripted task family: how its scenes are drawn and laid out, the phases of its
    nominal motion, its goal, and whether an executed trajectory reached it."""

    #: The family's name (an entry of `TASKS`).
    name: str

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        """Draws the family's parameters into `params` (which holds the common ones and the
        active and passive arms) and returns the scene's objects."""
        ...

    def place(self, scene: Scene) -> dict[str, Any]:
        """Fills the objects' grasps and world poses and returns the key tool poses
        (`scene.params["key"]`), with ``"configs"``: the key configurations the scene
        screening solves (per arm index, a target tool pose)."""
        ...

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        """The phases of the nominal motion; `home`: the arms' start tool poses (empty while
        the start is not known yet)."""
        ...

    def goal(self, scene: Scene) -> dict[str, Any]:
        """What success means (`Motion.goal`)."""
        ...

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        """Whether the tracked execution `run` completes the task."""
        ...


def place_frames(scene: Scene) -> tuple[dict[str, Any], list[np.ndarray], np.ndarray]:
    """What a family's `place` starts from: the scene's parameters, both arms' work
    orientations (`work_frames`) and the meeting point (``params["meet"]``)."""
    p = scene.params
    return p, work_frames(scene), np.array(p["meet"])


def reach_and_grip(
    act: int, pas: int, hold: np.ndarray, pre: np.ndarray, grasp: np.ndarray, width: float
) -> list[Phase]:
    """The passive arm takes hold of what the active arm presents: both approach (the active
    arm to `hold`, the passive one, jaw open, to `pre`), the passive arm reaches `grasp` and
    closes its jaw to `width`."""
    return [
        Phase("approach", {act: hold, pas: pre}, jaw={pas: JAW_OPEN}),
        Phase("reach", {pas: grasp}),
        Phase("grip", {}, jaw={pas: width}, min_s=0.4),
    ]
