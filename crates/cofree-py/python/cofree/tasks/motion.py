"""Nominal motions: phases of task-space key poses interpolated with minimum-jerk timing,
tracked with the labeller's IK (joint-space moves where tracking fails), the objects
followed along the result, and task success on an executed trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._native import Robot
from .families import Phase, family
from .ik import increments, ready_pose, solve_pose, solve_work_pose, track_cartesian
from .scene import JAW_OPEN, Scene
from .se3 import exp_so3, log_so3
from .tracker import offset_robot, robot_with, track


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
    tcp: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 4, 4)))
    #: (T, n_objects, 4, 4) object world poses along the motion.
    object_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4, 4)))
    #: (T, n_objects) holder per object (0 left, 1 right, -1 none).
    holders: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), int))
    #: Distinct collision models (per arm (shape, size, pose) or None) ...
    attachments: list[dict[str, Any]] = field(default_factory=list)
    #: ... and the one in force at each step (T,).
    attach_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    #: (T,) minimum distance (m) over the enabled pairs along `q`.
    clearance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: Tracker events of the nominal execution.
    events: list[tuple] = field(default_factory=list)

    @property
    def T(self) -> int:
        return int(self.q.shape[0])


_LIN_SPEED = 0.15  # m/s average along a phase
_ANG_SPEED = 1.1  # rad/s average


def min_jerk(n: int) -> np.ndarray:
    """Minimum-jerk progress (n,) from 0 to 1, sampled at steps 1..n of n."""
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _interpolate(
    phases: list[Phase],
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
    goals = q_goal or {}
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
                dq = np.abs(goals[pid][k] - qcur[6 * k : 6 * k + 6]).max()
                dur = max(dur, dq / (0.6 * speed))
        for k, j in ph.jaw.items():
            dur = max(dur, abs(j - jaw[k]) / 0.05)
        n = max(2, int(math.ceil(max(dur, ph.min_s) / dt)))
        s = min_jerk(n)
        seg = np.repeat(cur[None], n, 0)
        qseg = None
        for k, tgt in ph.targets.items():
            if k in ph.joint and qcur is not None:
                if qseg is None:
                    qseg = np.repeat(qcur[None], n, 0)
                qa = qcur[6 * k : 6 * k + 6]
                qseg[:, 6 * k : 6 * k + 6] = qa[None] + s[:, None] * (goals[pid][k] - qa)[None]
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
            if robot is None:
                raise ValueError("a phase with joint targets needs the robot")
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


def _phase_steps(ph: Phase, cur: np.ndarray, jaw: np.ndarray, dt: float, speed: float) -> int:
    dur = ph.hold_s
    for k, tgt in ph.targets.items():
        dp = np.linalg.norm(tgt[:3, 3] - cur[k][:3, 3])
        da = np.linalg.norm(log_so3(tgt[:3, :3] @ cur[k][:3, :3].T))
        dur = max(dur, dp / (_LIN_SPEED * speed), da / (_ANG_SPEED * speed))
    for k, j in ph.jaw.items():
        dur = max(dur, abs(j - jaw[k]) / 0.05)
    return max(2, int(math.ceil(max(dur, ph.min_s) / dt)))


def _build(robot: Robot, phases: list[Phase], q0: np.ndarray, dt: float, speed: float):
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
        s = min_jerk(n)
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
            q_goal, ok = solve_pose(robot, q_cur, targets, iters=8)
            if not ok:
                q_goal, ok = solve_work_pose(robot, targets, jaw)
            feasible &= bool(ok)
            dq = np.abs(q_goal[:12] - q_cur[:12]).max()
            n = max(n, int(math.ceil(dq / (0.8 * speed) / dt)))
            s = min_jerk(n)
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


def _phases(scene: Scene, start: np.ndarray | None) -> list[Phase]:
    """The family's phases of `scene`, returning to the start tool poses `start` (2, 4, 4)."""
    home = {k: start[k] for k in range(2)} if start is not None else {}
    return family(scene.task).phases(scene, home)


def _phases_first(phases: list[Phase]) -> dict[int, int]:
    """Per arm, the first phase that moves it."""
    out: dict[int, int] = {}
    for pid, ph in enumerate(phases):
        for k in ph.targets:
            out.setdefault(k, pid)
    return out


def _first_targets(phases: list[Phase]) -> np.ndarray:
    out = np.zeros((2, 4, 4))
    for k in range(2):
        for ph in phases:
            if k in ph.targets:
                out[k] = ph.targets[k]
                break
    return out


def nominal_motion(robot: Robot, scene: Scene, dt: float = 1.0 / 30.0) -> Motion:
    """The scripted nominal motion of `scene` (see the package docstring): ready pose,
    approach, meet, act, retreat; `Motion.q` comes from the labeller's IK on the action
    stream, `Motion.clearance` from the collision model the tracker derives at each step."""
    base = offset_robot(robot, scene)
    phases = _phases(scene, None)
    q0, ok0, _ = ready_pose(base, scene, _first_targets(phases))
    start = base.fk(q0)[0]
    phases = _phases(scene, start)
    first = _phases_first(phases)
    for k, pid in first.items():
        phases[pid].joint = phases[pid].joint + (k,)
    phases[-1].joint = (0, 1)
    q, tcp, jaw, ids, feasible = _build(base, phases, q0, dt, scene.params["speed"])
    poses, holders, atts, index, events, _ = track(base, scene, q)
    clearance = np.zeros(q.shape[0])
    for a in np.unique(index):
        sel = index == a
        clearance[sel] = robot_with(base, atts[a]).min_distance(q[sel], threads=1)
    return Motion(
        q=q,
        cartesian=increments(tcp, jaw),
        phase=ids,
        goal=family(scene.task).goal(scene),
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


def robot_at(robot: Robot, scene: Scene, motion: Motion, t: int) -> Robot:
    """A copy of `robot` with the scene's base offsets and the collision model of step `t`
    of `motion` (held objects as the tracker has them at that step)."""
    return robot_with(offset_robot(robot, scene), motion.attachments[int(motion.attach_index[t])])


def success(robot: Robot, scene: Scene, q_final: np.ndarray, q_traj: np.ndarray) -> bool:
    """Whether the executed joint trajectory `q_traj` (T, 14) (ending in `q_final`) completes
    the task of `scene` (geometric goal; `robot` is the plain robot, offsets are applied)."""
    q_traj = np.asarray(q_traj, float)
    q_final = np.asarray(q_final, float)
    if q_traj.ndim != 2 or q_traj.shape[0] == 0 or np.abs(q_traj[-1] - q_final).max() > 1e-9:
        q_traj = np.concatenate([q_traj.reshape(-1, 14), q_final[None]])
    base = offset_robot(robot, scene)
    return family(scene.task).success(scene, track(base, scene, q_traj))
