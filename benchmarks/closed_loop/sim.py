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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import cofree
from cofree import datagen as DG
from cofree import tasks as T

from .profiles import ErrorModel, Profile

__all__ = [
    "DT",
    "TAU",
    "HORIZON",
    "PERIOD_CYCLES",
    "VARIANTS",
    "BLOCKED_REASONS",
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


class TrueWorld:
    """The simulated physical robot: offset bases, real objects moved by the tracker, and the
    swept-motion contact check of each executed cycle."""

    def __init__(self, scene: T.Scene, contact: str = "allowed"):
        if contact not in ("allowed", "none"):
            raise ValueError(f"world contact: expected allowed or none, got {contact!r}")
        self.contact = contact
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
        return contact, (None if pair is None else tuple(pair))


def pipeline_robot(scn: Scenario, cfg: SimConfig) -> cofree.Robot:
    """The pipeline's nominal model: no base offsets; held objects per `cfg.pipeline_objects`
    ("true": the real ones; "smaller": objects held for the whole task scaled by
    `cfg.object_scale` about their centres, objects that change hands left out; "none")."""
    r = cofree.Robot.default()
    if cfg.pipeline_objects == "none":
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
                f"pipeline_objects: expected none, smaller or true, got {cfg.pipeline_objects!r}"
            )
        r.attach(arm, shape, size, pose)
    return r


class ScriptedPolicy:
    """A VLA stand-in: the nominal motion, replanned closed loop every chunk, with the
    profile's errors.

    The policy keeps a task clock `s` (reference steps). At every chunk it advances the
    clock by the elapsed cycles, but only as far as both measured tools stay within
    `progress_tol` of where the policy meant them to be and both jaws within `JAW_TOL` of
    their commands (a blocked or pushed-away arm stalls the task clock, as a VLA conditioned
    on its observation would). The chunk's target poses
    are the reference poses at the arms' indices (timing skew) plus the error offsets; the
    deviation of the measured pose from the current target is blended out over the first
    steps (at most 0.12 m/s and 0.8 rad/s of correction), and the chunk is the increments
    between consecutive targets, starting from the measured tool poses (the data set's
    layout: per step and arm dx dy dz (m, world), rotation vector (rad, world), jaw (m)).
    """

    def __init__(
        self,
        scn: Scenario,
        errors: ErrorModel,
        w_proj: np.ndarray,
        z_rng: np.random.Generator,
        progress_tol: float,
        alternatives: list[ErrorModel] | None = None,
    ):
        m = scn.motion
        self.scene = scn.scene
        self.task_id = task_index(scn.task)
        self.ref_p = m.tcp[:, :, :3, 3]
        self.ref_R = m.tcp[:, :, :3, :3]
        self.ref_jaw = np.concatenate([m.q[:1, 12:14], m.cartesian[:, [6, 13]]], 0)
        self.T = m.q.shape[0]
        self.err = errors
        #: The error models of the beams: the nominal plan's first, then one per alternative.
        self.beam_errors = [errors, *(alternatives or [])]
        self.w = w_proj
        self.z_rng = z_rng
        self.tol = progress_tol
        self.s = 0.0
        self.last_cycle = 0
        self.seq = 0

    def _targets(
        self, arm: int, s: np.ndarray, err: ErrorModel | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Intended tool positions (n, 3), rotations (n, 3, 3) and jaw commands (n,) of `arm`
        at policy clocks `s` (n,): reference (interpolated; rotation of the nearer step) plus
        the offsets of error model `err` (default: the nominal plan's)."""
        err = err or self.err
        u = err.index(arm, s)
        i0 = np.floor(u).astype(int)
        i1 = np.minimum(i0 + 1, self.T - 1)
        f = (u - i0)[:, None]
        p = (1.0 - f) * self.ref_p[i0, arm] + f * self.ref_p[i1, arm]
        R = self.ref_R[np.where(f[:, 0] < 0.5, i0, i1), arm]
        dp, dr = err.offsets(arm, u)
        uj = err.jaw_index(arm, s)
        j0 = np.floor(uj).astype(int)
        j1 = np.minimum(j0 + 1, self.T - 1)
        fj = uj - j0
        jaw = (1.0 - fj) * self.ref_jaw[j0, arm] + fj * self.ref_jaw[j1, arm]
        return p + dp, T.exp_so3(dr) @ R, jaw

    def _positions(self, arm: int, s: np.ndarray, err: ErrorModel) -> np.ndarray:
        """Intended tool positions (n, 3) of `arm` at policy clocks `s` (n,) under `err`."""
        u = err.index(arm, s)
        i0 = np.floor(u).astype(int)
        i1 = np.minimum(i0 + 1, self.T - 1)
        f = (u - i0)[:, None]
        return (1.0 - f) * self.ref_p[i0, arm] + f * self.ref_p[i1, arm] + err.offsets(arm, u)[0]

    def _jaws(self, arm: int, s: np.ndarray, err: ErrorModel) -> np.ndarray:
        """Intended jaw commands (n,) of `arm` at policy clocks `s` (n,) under `err`."""
        uj = err.jaw_index(arm, s)
        j0 = np.floor(uj).astype(int)
        j1 = np.minimum(j0 + 1, self.T - 1)
        fj = uj - j0
        return (1.0 - fj) * self.ref_jaw[j0, arm] + fj * self.ref_jaw[j1, arm]

    @property
    def done(self) -> bool:
        """The task clock has passed the end of the reference for both arms."""
        return all(float(self.err.index(k, self.s)) >= self.T - 1 for k in range(2))

    def _advance(self, cycle: int, tcp: np.ndarray, jaw: np.ndarray) -> None:
        n = cycle - self.last_cycle
        self.last_cycle = cycle
        if n <= 0:
            return
        cands = self.s + n * np.array([1.0, 2.0 / 3.0, 1.0 / 3.0])
        # the arms are where one of the plans meant them to be
        ok = np.zeros(len(cands), bool)
        for err in self.beam_errors:
            here = np.ones(len(cands), bool)
            for k in range(2):
                here &= (
                    np.linalg.norm(self._positions(k, cands, err) - tcp[k, :3, 3][None], axis=1) <= self.tol
                )
                # the jaw must have followed too (a held gripper stalls the task clock)
                here &= np.abs(self._jaws(k, cands, err) - jaw[k]) <= JAW_TOL
            ok |= here
        if ok.any():
            self.s = float(cands[int(np.argmax(ok))])

    def z(self, tracker: T.ObjectTracker) -> np.ndarray:
        """The synthetic visual code of the current scene state (as `cofree.datagen`)."""
        f = T.object_features(self.scene, tracker.poses[None], tracker.holder[None])[0]
        return np.tanh(self.w @ f + self.z_rng.normal(0.0, 0.05, self.w.shape[0]))

    def publish(
        self, cycle: int, tcp: np.ndarray, jaw: np.ndarray, tracker: T.ObjectTracker
    ) -> dict[str, Any]:
        """The chunk computed at `cycle` from the measured tool poses `tcp` (2, 4, 4) and jaws."""
        self._advance(cycle, tcp, jaw)
        for err in self.beam_errors:
            err.advance()
        actions = np.stack([self._plan(tcp, jaw, err) for err in self.beam_errors])
        self.seq += 1
        return {
            "seq": self.seq,
            "stamp": cycle * DT,
            "actions": actions if len(actions) > 1 else actions[0],
            "mode": "cartesian",
            "dt": DT,
            "task_id": self.task_id,
            "z": self.z(tracker),
        }

    def _plan(self, tcp: np.ndarray, jaw: np.ndarray, err: ErrorModel) -> np.ndarray:
        """One beam (H, 14): the increments from the measured tool poses to the targets of
        error model `err`, the deviation blended out."""
        H = HORIZON
        poses = np.zeros((H + 1, 2, 4, 4))
        poses[:, :, 3, 3] = 1.0
        jaws = np.zeros((H + 1, 2))
        poses[0] = tcp
        jaws[0] = jaw
        js = self.s + np.arange(H + 1, dtype=float)
        w = np.zeros(H + 1)
        for k in range(2):
            p, R, jw = self._targets(k, js, err)
            dev_p = tcp[k, :3, 3] - p[0]
            dev_r = T.log_so3(tcp[k, :3, :3] @ R[0].T)
            n_blend = max(
                6,
                int(math.ceil(np.linalg.norm(dev_p) / (0.12 * DT))),
                int(math.ceil(np.linalg.norm(dev_r) / (0.8 * DT))),
            )
            n_blend = min(n_blend, H)
            w = np.maximum(0.0, 1.0 - np.arange(H + 1) / n_blend)[:, None]
            poses[1:, k, :3, 3] = (p + w * dev_p[None])[1:]
            poses[1:, k, :3, :3] = (T.exp_so3(w * dev_r[None]) @ R)[1:]
            jaws[1:, k] = jw[1:]
        return T.increments(poses, np.clip(jaws, 0.0, T.JAW_OPEN))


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
    return errors, policy, TrueWorld(scn.scene, cfg.world_contact), max_cycles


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
            lat = errors.latency_cycles()
            if lat is not None:
                in_flight.append((c + lat, chunk))
        arrived = None
        ready = [x for x in in_flight if x[0] <= c]
        if ready:
            arrived = max(ready, key=lambda x: x[1]["seq"])[1]
            in_flight = [x for x in in_flight if x[0] > c and x[1]["seq"] > arrived["seq"]]
        out = pipe.step(t, q, arrived)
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
    return {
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
