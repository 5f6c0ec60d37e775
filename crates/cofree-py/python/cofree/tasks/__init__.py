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

Modules
-------
``se3`` (rotations and transforms), ``scene`` (constants, objects, scenes), ``tracker``
(object tracking and the collision model), ``ik`` (the labeller's IK), ``motion`` (nominal
motions and success), ``sampling`` (randomized, screened scenes), ``features`` (scene
features), and ``families`` (one module per task family behind `TaskFamily`).
"""

from __future__ import annotations

from .families import FAMILIES, Phase, TaskFamily, family
from .features import MAX_OBJECTS, OBJECT_FEATURES, SCENE_FEATURES, object_features
from .ik import IK_WINDOW, increments, ready_pose, solve_work_pose, track_cartesian
from .motion import Motion, min_jerk, nominal_motion, robot_at, success
from .sampling import sample_scene
from .scene import ARMS, BASE_POSITIONS, JAW_OPEN, SHAPES, TASKS, Scene, SceneObject, tool_frame
from .se3 import exp_so3, inv_pose, log_so3, mat_to_quat, pose, pose_to_pq, rot
from .tracker import (
    ObjectTracker,
    TrackedRun,
    apply_attachments,
    apply_scene,
    attachment_key,
    offset_robot,
    robot_with,
    track,
)

__all__ = [
    # tasks and scenes
    "TASKS",
    "ARMS",
    "SHAPES",
    "BASE_POSITIONS",
    "JAW_OPEN",
    "SceneObject",
    "Scene",
    "sample_scene",
    "apply_scene",
    "tool_frame",
    # task families
    "TaskFamily",
    "Phase",
    "FAMILIES",
    "family",
    # motions and success
    "Motion",
    "nominal_motion",
    "success",
    "min_jerk",
    # objects and the collision model
    "ObjectTracker",
    "TrackedRun",
    "track",
    "robot_at",
    "offset_robot",
    "robot_with",
    "apply_attachments",
    "attachment_key",
    # IK
    "IK_WINDOW",
    "increments",
    "track_cartesian",
    "solve_work_pose",
    "ready_pose",
    # scene features
    "MAX_OBJECTS",
    "OBJECT_FEATURES",
    "SCENE_FEATURES",
    "object_features",
    # rotations and transforms
    "exp_so3",
    "log_so3",
    "rot",
    "pose",
    "inv_pose",
    "mat_to_quat",
    "pose_to_pq",
]
