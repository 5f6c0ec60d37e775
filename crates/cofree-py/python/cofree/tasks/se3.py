"""SO(3) / SE(3) helpers (NumPy, vectorized over leading axes): rotation vectors and
matrices, homogeneous transforms, quaternions, frames, and small random rotations."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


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


def unit(v: Any) -> np.ndarray:
    """`v` scaled to unit length."""
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def frame_from(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation whose z axis is `z` and whose x axis is as close to `x_hint` as possible."""
    z = unit(z)
    x = x_hint - z * (x_hint @ z)
    n = np.linalg.norm(x)
    if n < 1e-6:  # hint parallel to the approach
        x = np.cross(z, [0.0, 1.0, 0.0])
        n = np.linalg.norm(x)
    x = x / n
    return np.stack([x, np.cross(z, x), z], 1)


def random_rotation_small(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """A rotation about a random axis by a uniform angle in [0, `max_angle`]."""
    axis = unit(rng.normal(size=3))
    return rot(axis, rng.uniform(0.0, max_angle))


def random_ball(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A point drawn uniformly from the ball of `radius` about the origin."""
    v = unit(rng.normal(size=3))
    return v * radius * rng.uniform() ** (1.0 / 3.0)
