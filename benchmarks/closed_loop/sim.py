"""Closed-loop simulator of the dual PiPER: scripted-policy profiles, the daemon's control
step (`cofree.Pipeline.step`), first-order joint tracking, and swept-motion contact checks
on a "true" robot that differs from the pipeline's model.

One episode (`run_episode`):

* **world** (`TrueWorld`): the shipped dual PiPER with the scene's base calibration offsets
  (<= 5 mm, <= 0.5 deg per arm, `Robot.set_base_offset`) and the real objects, which an
  `cofree.tasks.ObjectTracker` moves with the grippers (grasps, hand-overs, releases) and
  attaches to the robot as the true collision model of every cycle;
* **pipeline**: `cofree.Pipeline(nominal robot, config, variant, model)`: the nominal model
  has no base offsets and does not know the objects' sizes (`pipeline_objects`: by default
  objects held for the whole task are modelled at `object_scale` of their size and objects
  that change hands not at all); only the visual code z reveals them;
* **policy** (`ScriptedPolicy`): every 3rd cycle (10 Hz) a 16-step Cartesian chunk towards
  the nominal motion, replanned from the measured tool poses, corrupted by the profile's
  error models (`profiles.ErrorModel`), with z = tanh(W f + n) as `cofree.datagen` builds
  it from the tracker's object poses and holders;
* **arms**: 30 Hz control; each joint tracks the command with first-order dynamics
  (time constant `TAU` = 50 ms, like the PiPER firmware's position loop) and the 3 rad/s
  joint speed limit; a joint motion within one cycle is a straight line in joint space, so
  `Robot.label(q_prev, [q_next], mode="joint")` checks exactly the executed swept motion;
* **collision**: any enabled pair (arm-arm, arm-object, object-object) in contact on that
  swept motion, with the true collision model; the episode stops at the first contact
  (the firmware's collision protection would stop the arms) and counts as failed;
* **success**: `cofree.tasks.success` on the executed joint trajectory (goal poses /
  regions: pour tilt and spout over the mouth, transfer, cups in the bowl, cap off without
  jamming, inner cup in the outer) with no collision, within the time limit of
  1.5 x the nominal duration + 3 s.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

import cofree
from cofree import datagen as DG
from cofree import tasks as T

from .policy import ScriptedPolicy
from .profiles import ErrorModel, Profile
from .scenario import (
    BLOCKED_REASONS,
    DT,
    HORIZON,
    JAW_TOL,
    KEY_DECIMALS,
    PERIOD_CYCLES,
    TAU,
    VARIANTS,
    Scenario,
    SimConfig,
    make_scenario,
    pipeline_robot,
    task_index,
)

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
    "blocked",
    "SimConfig",
    "Scenario",
    "make_scenario",
    "TrueWorld",
    "ScriptedPolicy",
    "pipeline_robot",
    "episode_setup",
    "run_episode",
]


class TrueWorld:
    """The simulated physical robot: offset bases, real objects moved by the tracker, and the
    swept-motion contact check of each executed cycle.

    `judge`: whose verdict is the ground truth, "cofree" (`Robot.label` on our primitives)
    or "mujoco" (`closed_loop.mujoco_world.MujocoJudge`: MuJoCo on the vendor meshes, the
    same pairs and allowed-contact rule); with "mujoco" our verdict is computed too and
    `judge_counts` counts the executed cycles and those where both judges, only MuJoCo, or
    only cofree saw contact."""

    def __init__(self, scene: T.Scene, contact: str = "allowed", judge: str = "cofree"):
        if contact not in ("allowed", "none"):
            raise ValueError(f"world contact: expected allowed or none, got {contact!r}")
        if judge not in ("cofree", "mujoco"):
            raise ValueError(f"world judge: expected cofree or mujoco, got {judge!r}")
        self.contact = contact
        self.judge = judge
        self.judge_counts = {"cycles": 0, "both": 0, "mujoco_only": 0, "cofree_only": 0}
        #: Smallest MuJoCo distance (m) over the executed cycles (judge "mujoco").
        self.mujoco_min_dist = math.inf
        self.mujoco: Any = None
        if judge == "mujoco":
            from .mujoco_world import MujocoJudge

            self.mujoco = MujocoJudge(scene.base_offsets)
        self.scene = scene
        self.robot = T.offset_robot(cofree.Robot.default(), scene)
        self.tracker = T.ObjectTracker(self.robot, scene)
        self.att: dict[str, Any] | None = None
        self.prev_att: dict[str, Any] | None = None
        self.key: tuple | None = None
        self.tcp = np.zeros((2, 4, 4))
        self.min_dist = math.inf

    def reset(self, q: np.ndarray) -> None:
        """Places the arms at `q` and the objects in their scene grasps."""
        self.tcp = self.robot.fk(q)[0]
        self.tracker.update(q, self.tcp)
        self._sync()

    def _sync(self) -> bool:
        att = self.tracker.attachments()
        key = T.attachment_key(att, KEY_DECIMALS)
        if key == self.key:
            return False
        self.prev_att = self.att
        self.att = att
        self.key = key
        T.apply_attachments(self.robot, att)
        if self.mujoco is not None:
            self.mujoco.set_attachments(att, self.robot.pairs)
        return True

    def step(
        self, q_prev: np.ndarray, q_next: np.ndarray, q_cmd: np.ndarray | None = None
    ) -> tuple[bool, Any]:
        """Moves the world from `q_prev` to `q_next` (one cycle) under the command `q_cmd`.
        Returns (contact on the swept motion, the first contacting pair). A gripper whose
        commanded jaw lies below its opening closes on the other arm's object, and its fingers
        may touch it (`docs/contact.md`, the definition the labels use). Where a grasp or
        release changes the collision model during the cycle, contact needs both models to
        touch (as `cofree.datagen` labels such windows)."""
        self.tcp = self.robot.fk(q_next)[0]
        self.tracker.update(q_next, self.tcp)
        changed = self._sync()
        cmd = q_next if q_cmd is None else q_cmd
        contact_rule: Any = (
            tuple(bool(cmd[12 + k] < q_prev[12 + k] - cofree.CLOSING_M) for k in range(2))
            if self.contact == "allowed"
            else "none"
        )

        def swept(robot: cofree.Robot) -> dict[str, Any]:
            return robot.label(
                q_prev,
                q_next[None, None, :],
                mode="joint",
                dt=DT,
                threads=1,
                enforce_velocity=False,
                contact=contact_rule,
            )

        lab = swept(self.robot)
        contact = bool(lab["contact"][0])
        self.min_dist = min(self.min_dist, float(lab["d_min_mm"][0]) / 1e3)
        pair = lab["first_pair"][0]
        if contact and changed and self.prev_att is not None:
            other = self.robot.copy()
            T.apply_attachments(other, self.prev_att)
            contact = bool(swept(other)["contact"][0])
        if self.mujoco is None:
            return contact, (None if pair is None else tuple(pair))
        closing = contact_rule if isinstance(contact_rule, tuple) else (False, False)
        verdict = self.mujoco.check(q_prev, q_next, closing)
        truth = verdict.contact
        if truth and changed and self.prev_att is not None:
            other = self.robot.copy()
            T.apply_attachments(other, self.prev_att)
            self.mujoco.set_attachments(self.prev_att, other.pairs)
            truth = self.mujoco.check(q_prev, q_next, closing).contact
            self.mujoco.set_attachments(self.att, self.robot.pairs)
        self.mujoco_min_dist = min(self.mujoco_min_dist, verdict.min_dist)
        n = self.judge_counts
        n["cycles"] += 1
        if truth or contact:
            n["both" if truth and contact else ("mujoco_only" if truth else "cofree_only")] += 1
        return truth, (verdict.pair if truth else None)


class ObjectDeclarer:
    """What a VLA's perception declares each gripper holds (`pipeline_objects="declared"`):
    the tracker's current attachments, with a perception error that stays constant over the
    trial (per arm: a size factor, a position and a rotation offset in the tool frame; the
    scale of `SimConfig.declared_*_sd`), seeded by (seed, task, trial, profile) only."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator):
        sd = cfg.declared_size_sd
        self.scale = 1.0 + np.clip(rng.normal(0.0, sd, 2), -3 * sd, 3 * sd)
        self.offset = []
        for _ in range(2):
            t = np.eye(4)
            t[:3, :3] = T.exp_so3(rng.normal(0.0, cfg.declared_rot_sd, 3))
            t[:3, 3] = rng.normal(0.0, cfg.declared_pos_sd, 3)
            self.offset.append(t)

    def declare(self, tracker: T.ObjectTracker) -> tuple[tuple[Any, Any], bool]:
        """The (left, right) declaration (None or (shape, size, pose in the tool frame)) and
        whether the two are joined (`ObjectTracker.joined`: a tool both grippers hold in mid
        hand-over, or the cap still on the pen: `Pipeline.step(joined=...)`)."""
        att = tracker.attachments()
        joined = tracker.joined()
        out: list[Any] = []
        for k, arm in enumerate(T.ARMS):
            a = att[arm]
            if a is None:
                out.append(None)
                continue
            size = [float(v) * float(self.scale[k]) for v in a[1]]
            out.append((a[0], size, self.offset[k] @ np.asarray(a[2], float)))
        return (out[0], out[1]), joined


def blocked(decision: dict[str, Any]) -> bool:
    """Whether the pipeline's `decision` holds the arms (recovering, or a blocking reason)."""
    return decision["state"] in ("recovering", "braking") or decision["reason"] in BLOCKED_REASONS


def episode_setup(
    scn: Scenario, profile: Profile, profile_index: int, cfg: SimConfig, w_proj: np.ndarray
) -> tuple[ErrorModel, ScriptedPolicy, TrueWorld, int]:
    """The error model, policy and true world of one trial of `profile` on `scn`, seeded by
    (seed, task, trial, profile) only, and its time limit in cycles (every variant, and the
    deployed-path runs, get the same draws)."""
    base = np.random.SeedSequence([cfg.seed, 2, task_index(scn.task), scn.trial, profile_index])
    err_seq, z_seq = base.spawn(2)
    errors = ErrorModel(profile, scn.motion, np.random.default_rng(err_seq), DT, PERIOD_CYCLES * DT)
    # the alternative beams: their own draws, seeded apart from the nominal plan's (which
    # therefore stays the same whatever the beam count)
    alts = [
        ErrorModel(
            profile,
            scn.motion,
            np.random.default_rng([cfg.seed, 3, task_index(scn.task), scn.trial, profile_index, b]),
            DT,
            PERIOD_CYCLES * DT,
        )
        for b in range(1, max(cfg.beams, 1))
    ]
    policy = ScriptedPolicy(scn, errors, w_proj, np.random.default_rng(z_seq), cfg.progress_tol, alts)
    max_cycles = int(math.ceil(cfg.time_factor * scn.motion.T + cfg.time_margin_s / DT))
    return errors, policy, TrueWorld(scn.scene, cfg.world_contact, cfg.judge), max_cycles


def run_episode(
    scn: Scenario,
    profile: Profile,
    profile_index: int,
    variant: str,
    cfg: SimConfig,
    plain_robot: cofree.Robot,
    w_proj: np.ndarray,
    recorder: Any = None,
) -> dict[str, Any]:
    """Runs one trial of `profile` under `variant` on `scn` and returns its record.
    `recorder(t, q, arrived, out, world)`, if given, is called after every control step with
    the measured state, the chunk that arrived this cycle (or None), the step's output and
    the true world before it moves (the training-data collector of `closed_loop.collect`)."""
    errors, policy, world, max_cycles = episode_setup(scn, profile, profile_index, cfg, w_proj)
    declarer = None
    if cfg.pipeline_objects == "declared":
        declarer = ObjectDeclarer(
            cfg,
            np.random.default_rng([cfg.seed, 4, task_index(scn.task), scn.trial, profile_index]),
        )
    declared: tuple[tuple[Any, Any], bool] = ((None, None), False)
    q = scn.motion.q[0].copy()
    world.reset(q)
    pipe = cofree.Pipeline(
        pipeline_robot(scn, cfg),
        config=cfg.pipeline_config,
        variant=variant,
        model=cfg.model,
        model_thresholds=cfg.model_thresholds,
    )
    lower, upper = plain_robot.lower, plain_robot.upper
    vmax = plain_robot.velocity
    decay = math.exp(-DT / TAU)
    in_flight: list[tuple[int, dict[str, Any]]] = []
    q_cmd = q.copy()
    traj = [q.copy()]
    reasons: Counter[str] = Counter()
    blocked_cycles = blocks = resumes = 0
    was_blocked = False
    collision = False
    pair = None
    end = "timeout"
    settle = 0
    cycles = 0
    for c in range(max_cycles):
        t = c * DT
        if c % PERIOD_CYCLES == 0:
            chunk = policy.publish(c, world.tcp, q[12:14], world.tracker)
            if declarer is not None:
                # the declaration travels with the chunk (the same latency and drops)
                chunk["objects"] = declarer.declare(world.tracker)
            lat = errors.latency_cycles()
            if lat is not None:
                in_flight.append((c + lat, chunk))
        arrived = None
        ready = [x for x in in_flight if x[0] <= c]
        if ready:
            arrived = max(ready, key=lambda x: x[1]["seq"])[1]
            in_flight = [x for x in in_flight if x[0] > c and x[1]["seq"] > arrived["seq"]]
        if arrived is not None and "objects" in arrived:
            arrived = dict(arrived)
            declared = arrived.pop("objects")
        if declarer is None:
            out = pipe.step(t, q, arrived)
        else:
            out = pipe.step(t, q, arrived, objects=declared[0], joined=declared[1])
        if recorder is not None:
            recorder(t, q, arrived, out, world)
        if out["command"] is not None:
            q_cmd = np.asarray(out["command"], float)
        d = out["decision"]
        reasons[d["reason"]] += 1
        b = blocked(d)
        if b:
            blocked_cycles += 1
            if not was_blocked:
                blocks += 1
        if d["reason"] == "resumed":
            resumes += 1
        was_blocked = b
        # first-order tracking with the joint speed limit
        q_next = q_cmd + (q - q_cmd) * decay
        q_next = q + np.clip(q_next - q, -vmax * DT, vmax * DT)
        q_next = np.clip(q_next, lower, upper)
        contact, p = world.step(q, q_next, q_cmd)
        q = q_next
        traj.append(q.copy())
        cycles = c + 1
        if contact:
            collision = True
            pair = p
            end = "collision"
            break
        if policy.done:
            settle += 1
            if settle >= cfg.settle_cycles:
                end = "finished"
                break
    task_success = bool(T.success(plain_robot, scn.scene, q, np.array(traj)))
    success = task_success and not collision
    rec = {
        "task": scn.task,
        "trial": scn.trial,
        "profile": profile.name,
        "seed": cfg.seed,
        "beams": cfg.beams,
        "variant": variant,
        "collision": collision,
        "success": success,
        "task_success": task_success,
        "end": end,
        "cycles": cycles,
        "max_cycles": max_cycles,
        "blocked_cycles": blocked_cycles,
        "blocks": blocks,
        "resumes": resumes,
        "recovered": bool(blocks > 0 and resumes > 0 and success),
        "contact_pair": list(pair) if pair else None,
        "contact_t": cycles * DT if collision else None,
        "min_true_clearance_mm": world.min_dist * 1e3,
        "progress": float(min(1.0, policy.s / max(scn.motion.T - 1, 1))),
        "reasons": dict(sorted(reasons.items())),
    }
    if world.mujoco is not None:
        # the judges' disagreement (cycles), and MuJoCo's clearance
        rec["judge"] = world.judge
        rec["judge_counts"] = dict(world.judge_counts)
        rec["mujoco_min_clearance_mm"] = world.mujoco_min_dist * 1e3
    return rec


_WORKER: dict[str, Any] = {}


def _worker_state() -> tuple[cofree.Robot, np.ndarray]:
    if not _WORKER:
        _WORKER["robot"] = cofree.Robot.default()
        _WORKER["w"] = DG.z_projection(64)
    return _WORKER["robot"], _WORKER["w"]


def run_unit(
    task: str, trial: int, profiles: list[tuple[int, Profile]], variants: list[str], cfg: SimConfig
) -> dict[str, Any]:
    """All episodes of one (task, trial): the scene is built once and every profile x variant
    runs on it. Depends only on its arguments (not on the process or worker count)."""
    robot, w = _worker_state()
    scn = make_scenario(robot, task, trial, cfg.seed, cfg)
    episodes = [run_episode(scn, prof, pi, v, cfg, robot, w) for pi, prof in profiles for v in variants]
    return {"seed": cfg.seed, "task": task, "trial": trial, "scene": scn.info, "episodes": episodes}
