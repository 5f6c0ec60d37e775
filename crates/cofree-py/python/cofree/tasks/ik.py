"""Inverse kinematics through the labeller: Cartesian action rows between tool poses, the
warm-started windowed tracking of a tool-pose trajectory, two-arm pose solutions from a
fixed seed bank, and the start (ready) configuration of a scene."""

from __future__ import annotations

import numpy as np

from .._native import Robot
from .scene import BASE_POSITIONS, SIDE, Scene, initial_jaw, work_frames
from .se3 import log_so3, pose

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


def solve_pose(
    robot: Robot, seed: np.ndarray, targets: np.ndarray, iters: int = 4
) -> tuple[np.ndarray, bool]:
    """IK for both tool poses (2, 4, 4) from `seed` (no velocity limit)."""
    q, ok = solve_batch(robot, np.asarray(seed, float)[None], targets, iters)
    return q[0], bool(ok[0].all())


def solve_batch(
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
    bank = _seed_bank(robot)[:seeds].copy()
    bank[:, 12:] = jaw
    q, ok = solve_batch(robot, bank, targets, iters)
    out = bank[0].copy()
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
    rw = work_frames(scene)
    targets = np.zeros((2, 4, 4))
    for i in range(2):
        f, inward, up = p["ready"][i]
        targets[i] = pose(rw[i], BASE_POSITIONS[i] + [f, -SIDE[i] * inward, up])
    jaw = initial_jaw(scene)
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
        qs, oks = solve_batch(robot, seed[None], tg, 8)
        for i in range(2):
            if oks[0, i] and not ok[i]:
                q[6 * i : 6 * i + 6] = qs[0, 6 * i : 6 * i + 6]
                ok[i] = True
        if ok.all():
            break
    d = float(robot.min_distance(q)[0])
    return q, bool(ok.all() and ok_work and d > 0.05), q_work
