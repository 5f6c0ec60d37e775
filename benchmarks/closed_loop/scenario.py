"""The closed-loop benchmark's settings and scenes: control timing, the ablation variants,
`SimConfig`, one trial's `Scenario` (`make_scenario`) and the pipeline's nominal model of it
(`pipeline_robot`). `closed_loop.sim` re-exports every name."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

import cofree
from cofree import tasks as T

__all__ = [
    "DT",
    "TAU",
    "HORIZON",
    "PERIOD_CYCLES",
    "VARIANTS",
    "BLOCKED_REASONS",
    "JAW_TOL",
    "KEY_DECIMALS",
    "task_index",
    "SimConfig",
    "Scenario",
    "make_scenario",
    "pipeline_robot",
]

#: Control period (s): 30 Hz.
DT = 1.0 / 30.0
#: Joint tracking time constant (s).
TAU = 0.05
#: Chunk horizon (steps).
HORIZON = 16
#: Control cycles between chunks (10 Hz policy).
PERIOD_CYCLES = 3
#: The ablation variants of `cofree.Pipeline`, in table order.
VARIANTS: tuple[str, ...] = (
    "vanilla",
    "gate_only",
    "gate_recovery",
    "gate_recovery_refinement",
    "full_no_hysteresis",
    "full",
)
#: Reasons that mean "blocked by the gate" (besides the recovering state).
BLOCKED_REASONS = ("awaiting_resume", "risk_saturated", "stalled")
#: Jaw deviation (m) beyond which the policy's task clock does not advance.
JAW_TOL = 0.004
#: Rounding (decimals) of the collision models that `TrueWorld` tells apart.
KEY_DECIMALS = 5


@dataclass(frozen=True)
class SimConfig:
    """Settings shared by every episode of a benchmark run."""

    seed: int = 0
    model: str | None = "models/risk_estimator.onnx"
    pipeline_config: dict[str, Any] | None = None
    #: Gate thresholds from the model's metadata (True) or from `pipeline_config` (False).
    model_thresholds: bool = True
    pipeline_objects: str = "smaller"
    object_scale: float = 0.6
    #: Perception error of a held-object declaration (`pipeline_objects="declared"`), a
    #: constant per trial and arm: size factor 1 + N(0, sd^2) (clipped to +-3 sd), position
    #: N(0, sd^2) per axis (m) and rotation N(0, sd^2) per axis (rad) in the tool frame.
    declared_size_sd: float = 0.05
    declared_pos_sd: float = 0.003
    declared_rot_sd: float = 0.035
    time_factor: float = 1.5
    time_margin_s: float = 3.0
    progress_tol: float = 0.02
    settle_cycles: int = 15
    scene_clearance: float = 0.002
    max_scene_attempts: int = 40
    #: The world's contact definition: "allowed" (docs/contact.md: a closing gripper's
    #: fingers may touch the other arm's object) or "none" (every enabled pair, as before).
    world_contact: str = "allowed"
    #: Beams per chunk: the nominal plan plus `beams - 1` alternatives, each drawn from its
    #: own error model of the profile (as a sampling or beam-searching VLA proposes several).
    beams: int = 1
    #: The world's contact judge: "cofree" (our primitives) or "mujoco" (MuJoCo on the
    #: vendor meshes, `closed_loop.mujoco_world`; our verdict is counted alongside).
    judge: str = "cofree"


@dataclass
class Scenario:
    """One trial's scene and its scripted nominal motion."""

    task: str
    trial: int
    scene: T.Scene
    motion: T.Motion
    attempts: int
    transferred: tuple[bool, bool] = (False, False)
    info: dict[str, Any] = field(default_factory=dict)


def task_index(task: str) -> int:
    """The task id of `task` (its index in `cofree.tasks.TASKS`)."""
    return T.TASKS.index(task)


def make_scenario(robot: cofree.Robot, task: str, trial: int, seed: int, cfg: SimConfig) -> Scenario:
    """The scene of trial `trial` of `task`: the first draw of `default_rng([seed, 1, task,
    trial, attempt])` whose nominal motion keeps every enabled pair more than
    `cfg.scene_clearance` apart at every step, completes the task, and whose nominal chunks
    are all IK-feasible on the nominal model (the scripted generator occasionally produces
    a motion that collides or crosses a wrist singularity; such scenes would make every
    variant collide or every gated variant stall)."""
    last = None
    for attempt in range(cfg.max_scene_attempts):
        rng = np.random.default_rng([seed, 1, task_index(task), trial, attempt])
        scene = T.sample_scene(task, rng, seed=trial)
        motion = T.nominal_motion(robot, scene, DT)
        last = (scene, motion, attempt)
        if float(motion.clearance.min()) <= cfg.scene_clearance:
            continue
        if not T.success(robot, scene, motion.q[-1], motion.q):
            continue
        if not _chunks_feasible(robot, motion):
            continue
        break
    assert last is not None
    scene, motion, attempt = last
    # arms whose initial object another gripper takes or grips (hand-over, cap)
    transferred = [False, False]
    for _, kind, obj, _arm, _extra in motion.events:
        if kind in ("grip", "take", "transfer"):
            holder = scene.object(obj).held_by
            if holder is not None:
                transferred[T.ARMS.index(holder)] = True
    info = {
        "attempts": attempt + 1,
        "steps": int(motion.T),
        "nominal_clearance_mm": float(motion.clearance.min() * 1e3),
        "screened": bool(scene.params.get("screened", True)),
    }
    return Scenario(task, trial, scene, motion, attempt + 1, (transferred[0], transferred[1]), info)


def _chunks_feasible(robot: cofree.Robot, motion: T.Motion) -> bool:
    """Whether every nominal chunk (the next `HORIZON` rows of the action stream, every
    `PERIOD_CYCLES` steps) has a joint-limit- and velocity-feasible IK solution on the
    pipeline's nominal model from the nominal state (motions through a wrist singularity
    fail this)."""
    q, cart = motion.q, motion.cartesian
    t0 = np.arange(0, q.shape[0] - 1, PERIOD_CYCLES)
    idx = np.minimum(t0[:, None] + np.arange(HORIZON)[None], cart.shape[0] - 1)
    chunks = cart[idx].copy()
    past = (t0[:, None] + np.arange(HORIZON)[None]) >= cart.shape[0]
    chunks[past] = 0.0
    chunks[past, 6], chunks[past, 13] = q[-1, 12], q[-1, 13]
    lab = robot.label(q[t0], chunks, mode="cartesian", dt=DT, threads=1)
    return bool(np.all(lab["feasible"]))


def pipeline_robot(scn: Scenario, cfg: SimConfig) -> cofree.Robot:
    """The pipeline's nominal model: no base offsets; held objects per `cfg.pipeline_objects`
    ("true": the real ones; "smaller": objects held for the whole task scaled by
    `cfg.object_scale` about their centres, objects that change hands left out; "none";
    "declared": none in the model, the policy declares them with every chunk, see
    `sim.declare_objects`)."""
    r = cofree.Robot.default()
    if cfg.pipeline_objects in ("none", "declared"):
        return r
    att = T.ObjectTracker(r, scn.scene).initial_attachments()
    for k, arm in enumerate(T.ARMS):
        a = att[arm]
        if a is None:
            continue
        shape, size, pose = a[0], [float(v) for v in a[1]], np.asarray(a[2], float)
        if cfg.pipeline_objects == "smaller":
            if scn.transferred[k]:
                continue
            size = [v * cfg.object_scale for v in size]
        elif cfg.pipeline_objects != "true":
            raise ValueError(
                f"pipeline_objects: expected none, smaller, true or declared, got {cfg.pipeline_objects!r}"
            )
        r.attach(arm, shape, size, pose)
    return r
