"""Configuration sampling: uniform joint vectors and "near" ones whose arms are within a
target distance of each other."""

from __future__ import annotations

import numpy as np

from .evaluate import evaluate
from .kernels import exact_sd, norm
from .model import JOINT_ORDER

NEAR_RANGE = (-0.03, 0.05)
GRIPPER_RANGE = (0.0, 0.035)


def inter_arm_pairs(scene):
    left = [b for b in range(scene.n) if scene.arm[b] == "left"]
    right = [b for b in range(scene.n) if scene.arm[b] == "right"]
    return np.array([(i, j) if i < j else (j, i) for i in left for j in right])


def inter_arm_min(scene, q, pairs, cutoff=NEAR_RANGE[1] + 0.02):
    """Minimum signed distance between the two arms (objects included). Values above `cutoff`
    are only bounded from below (bounding spheres), which is all the sampler needs."""
    C, R, _ = scene.poses(q)
    brad = np.array([scene.bounding_radius(b) for b in range(scene.n)])
    s = np.repeat(np.arange(q.shape[0]), len(pairs))
    bi = np.tile(pairs[:, 0], q.shape[0])
    bj = np.tile(pairs[:, 1], q.shape[0])
    d = norm(C[s, bi] - C[s, bj]) - brad[bi] - brad[bj]
    close = d <= cutoff

    def fast(a, b):
        return exact_sd(a, b, npoly=128, iters=40)

    if close.any():
        d[close] = evaluate(scene, C, R, s[close], bi[close], bj[close], fast, chunk=2000)
    return d.reshape(q.shape[0], len(pairs)).min(axis=1)


def sample_configs(scene, n_total, rng):
    lo, hi = scene.robot.limits(JOINT_ORDER)
    arm = slice(0, 12)
    n_uniform = int(round(0.4 * n_total))
    n_near = n_total - n_uniform

    def uniform(k):
        q = rng.uniform(lo, hi, size=(k, 14))
        q[:, 12:] = rng.uniform(*GRIPPER_RANGE, size=(k, 2))
        return q

    q_uniform = uniform(n_uniform)
    pairs = inter_arm_pairs(scene)

    # pool of configurations where the arms overlap deeply: joint1 turned towards the other arm
    pool = []
    need = n_near
    while sum(len(p) for p in pool) < need:
        q = uniform(2000)
        q[:, 0] = rng.uniform(-2.4, 0.2, size=2000)  # left arm swings towards -y
        q[:, 6] = rng.uniform(-0.2, 2.4, size=2000)  # right arm swings towards +y
        d = inter_arm_min(scene, q, pairs)
        pool.append(q[d < NEAR_RANGE[0] - 0.01])
    near_end = np.concatenate(pool)[:need]

    # far end: uniform configurations with the arms clearly apart
    far = []
    while sum(len(p) for p in far) < need:
        q = uniform(1000)
        d = inter_arm_min(scene, q, pairs)
        far.append(q[d > NEAR_RANGE[1] + 0.01])
    far_end = np.concatenate(far)[:need]

    grip = rng.uniform(*GRIPPER_RANGE, size=(need, 2))
    near_end[:, 12:] = grip
    far_end[:, 12:] = grip
    target = rng.uniform(*NEAR_RANGE, size=need)
    s_lo, s_hi = np.zeros(need), np.ones(need)  # d(s_lo) > target > d(s_hi)
    for _ in range(18):
        mid = 0.5 * (s_lo + s_hi)
        q = far_end + mid[:, None] * (near_end - far_end)
        d = inter_arm_min(scene, q, pairs)
        above = d > target
        s_lo, s_hi = np.where(above, mid, s_lo), np.where(above, s_hi, mid)
    q_near = far_end + (0.5 * (s_lo + s_hi))[:, None] * (near_end - far_end)
    q_near[:, arm] = np.clip(q_near[:, arm], lo[arm], hi[arm])

    kinds = ["uniform"] * n_uniform + ["near"] * n_near
    q = np.concatenate([q_uniform, q_near])
    order = rng.permutation(n_total)
    return np.round(q[order], 9), [kinds[k] for k in order]
