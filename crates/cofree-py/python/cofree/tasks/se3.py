"""SO(3) / SE(3) helpers (NumPy, vectorized over leading axes): rotation vectors and
matrices, homogeneous transforms, quaternions, frames, and small random rotations. The
conversions between rotation vectors, matrices and quaternions are SciPy's
(`scipy.spatial.transform.Rotation`); matrices are taken as rotations as they are
(`assume_valid`: no re-orthonormalization, 7x faster for one matrix)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


def _stack(x: np.ndarray, tail: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """`x` (..., *tail dims) as a flat stack for `Rotation`, and its leading shape."""
    x = np.asarray(x, float)
    lead = x.shape[: x.ndim - tail]
    return x.reshape((-1,) + x.shape[x.ndim - tail :]), lead


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) -> rotation matrices (..., 3, 3)."""
    flat, lead = _stack(w, 1)
    return Rotation.from_rotvec(flat).as_matrix().reshape(lead + (3, 3))


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3) (angle in [0, pi])."""
    flat, lead = _stack(r, 2)
    return Rotation.from_matrix(flat, assume_valid=True).as_rotvec().reshape(lead + (3,))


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
    flat, lead = _stack(r, 2)
    return Rotation.from_matrix(flat, assume_valid=True).as_quat(canonical=True).reshape(lead + (4,))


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
