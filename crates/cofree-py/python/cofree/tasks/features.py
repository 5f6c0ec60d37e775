"""Scene feature vectors: what the data generator's synthetic visual code is computed from."""

from __future__ import annotations

import math

import numpy as np

from .scene import ARMS, SHAPES, TASKS, Scene
from .se3 import log_so3

#: Object slots in the feature vector.
MAX_OBJECTS = 3
#: Per object: shape one-hot (4), size (3), holder one-hot (left, right, none) (3),
#: position (3), rotation (first two columns, 6).
OBJECT_FEATURES = 19
#: Task one-hot, objects, base offsets (translation 3 + rotation vector 3 per arm).
SCENE_FEATURES = len(TASKS) + MAX_OBJECTS * OBJECT_FEATURES + 12
_WORKSPACE_CENTRE = np.array([0.55, 0.0, 0.85])


def object_features(scene: Scene, object_poses: np.ndarray, holders: np.ndarray) -> np.ndarray:
    """Scene feature vectors (T, SCENE_FEATURES) from object world poses (T, n, 4, 4) and
    holders (T, n): task one-hot; per object slot shape one-hot, size / 0.1 m, holder
    one-hot, (position - workspace centre) / 0.3 m, first two rotation columns; base offset
    translations / 5 mm and rotation vectors / 0.5 deg."""
    T = object_poses.shape[0]
    f = np.zeros((T, SCENE_FEATURES))
    f[:, TASKS.index(scene.task)] = 1.0
    for i, o in enumerate(scene.objects[:MAX_OBJECTS]):
        b = len(TASKS) + i * OBJECT_FEATURES
        f[:, b + SHAPES.index(o.shape)] = 1.0
        sz = np.zeros(3)
        sz[: len(o.size)] = o.size
        f[:, b + 4 : b + 7] = sz / 0.1
        h = holders[:, i].astype(int)
        f[np.arange(T), b + 7 + np.where(h < 0, 2, h)] = 1.0
        f[:, b + 10 : b + 13] = (object_poses[:, i, :3, 3] - _WORKSPACE_CENTRE) / 0.3
        f[:, b + 13 : b + 16] = object_poses[:, i, :3, 0]
        f[:, b + 16 : b + 19] = object_poses[:, i, :3, 1]
    b = len(TASKS) + MAX_OBJECTS * OBJECT_FEATURES
    for k, arm in enumerate(ARMS):
        off = scene.base_offsets[arm]
        f[:, b + 6 * k : b + 6 * k + 3] = off[:3, 3] / 0.005
        f[:, b + 6 * k + 3 : b + 6 * k + 6] = log_so3(off[:3, :3]) / math.radians(0.5)
    return f
