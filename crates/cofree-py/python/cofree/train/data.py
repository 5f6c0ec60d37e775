"""Loading `cofree-datagen` splits for the estimator, and the labels of chunk prefixes used by
the horizon curriculum.

The observation vector is ``obs = [z, ee[:, 0], ee[:, 1], gripper]`` (see `OBS_LAYOUT`);
labels are ``collision`` (y_bin), ``d_min_mm`` (signed, mm; the regression target is
``max(d_min_mm, 0)`` since the head is >= 0) and ``ttc_s`` (s, the horizon duration when
there is no contact).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._util import read_json

__all__ = [
    "Split",
    "TARGETS",
    "load_split",
    "read_manifest",
    "obs_layout",
    "make_obs",
    "prefix_labels",
    "NEAR_MISS_MM",
]

#: |d_min| below which a sample counts as a near miss (mm), as in `cofree.datagen`.
NEAR_MISS_MM = 30.0


def obs_layout(z_dim: int, joint_state: bool = False) -> list[dict[str, Any]]:
    """The columns of ``obs``, in order: name, offset, size, unit."""
    parts = [
        ("z", z_dim, "visual embedding (unitless)"),
        ("ee_left_xyz", 3, "m, world frame"),
        ("ee_left_quat_xyzw", 4, "unit quaternion, xyzw"),
        ("ee_right_xyz", 3, "m, world frame"),
        ("ee_right_quat_xyzw", 4, "unit quaternion, xyzw"),
        ("gripper_left", 1, "m, jaw joint"),
        ("gripper_right", 1, "m, jaw joint"),
    ]
    if joint_state:
        parts += [
            ("q_arms", 12, "rad: left_joint1..6, right_joint1..6"),
            ("q_jaws", 2, "m: left_joint7, right_joint7"),
        ]
    out, off = [], 0
    for name, size, unit in parts:
        out.append({"name": name, "offset": off, "size": size, "unit": unit})
        off += size
    return out


def make_obs(z: np.ndarray, ee: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """``[z (N, z_dim), ee (N, 2, 7) flattened arm by arm, gripper (N, 2)]`` as float32."""
    n = z.shape[0]
    return np.concatenate(
        [
            np.asarray(z, np.float32),
            np.asarray(ee, np.float32).reshape(n, 14),
            np.asarray(gripper, np.float32),
        ],
        axis=1,
    )


@dataclass
class Split:
    """One split in memory (numpy, float32 where continuous)."""

    name: str
    obs: np.ndarray  # (N, z_dim + 16): [z, ee, gripper]
    q0: np.ndarray  # (N, 14) joint state
    actions: np.ndarray  # (N, H, 14)
    y: np.ndarray  # (N,) 0/1 float32
    contact: np.ndarray  # (N,) 0/1 float32
    feasible: np.ndarray  # (N,) 0/1 float32
    d_min_mm: np.ndarray  # (N,) signed
    ttc_s: np.ndarray  # (N,)
    step_min_m: np.ndarray  # (N, H) m
    task_id: np.ndarray  # (N,) int64
    traj_id: np.ndarray  # (N,) int64

    def __len__(self) -> int:
        return int(self.y.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    @property
    def z_dim(self) -> int:
        return int(self.obs.shape[1] - 16)

    def model_obs(self, joint_state: bool = False) -> np.ndarray:
        """The model's ``obs`` input: ``[z, ee, gripper]``, with ``joint_state`` followed by q0."""
        if not joint_state:
            return self.obs
        return np.concatenate([self.obs, self.q0], axis=1)

    def tensors(
        self, device: torch.device | str = "cpu", joint_state: bool = False
    ) -> dict[str, torch.Tensor]:
        """All arrays as torch tensors on `device` (``obs`` as `model_obs`)."""
        out = {
            "obs": torch.from_numpy(np.ascontiguousarray(self.model_obs(joint_state), dtype=np.float32)).to(
                device
            )
        }
        for k in ("actions", "y", "contact", "feasible", "d_min_mm", "ttc_s", "step_min_m"):
            out[k] = torch.from_numpy(np.ascontiguousarray(getattr(self, k), dtype=np.float32)).to(device)
        out["task_id"] = torch.from_numpy(self.task_id).to(device)
        return out


def read_manifest(root: str | Path) -> dict[str, Any]:
    return read_json(Path(root) / "manifest.json")


#: Label choices: ``contact`` (contact on the swept motion) or ``collision`` (contact, or a
#: chunk that leaves the joint limits).
TARGETS = ("contact", "collision")


def load_split(
    root: str | Path, split: str, max_samples: int | None = None, seed: int = 0, target: str = "collision"
) -> Split:
    """Loads ``root/split`` (mmap, then copied to memory). ``max_samples``: a seeded random
    subset of that size (in original order). ``target`` picks the binary label (`TARGETS`)."""
    if target not in TARGETS:
        raise ValueError(f"target {target!r}: expected one of {TARGETS}")
    d = Path(root) / split
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such split directory (run cofree-datagen first)")

    def arr(name: str) -> np.ndarray:
        return np.load(d / f"{name}.npy", mmap_mode="r")

    n = arr("collision").shape[0]
    if n == 0:
        raise ValueError(f"{d}: the split is empty")
    idx = np.arange(n)
    if max_samples is not None and 0 < max_samples < n:
        idx = np.sort(np.random.default_rng([seed, 17]).choice(n, size=max_samples, replace=False))

    def take(name: str, dtype=np.float32) -> np.ndarray:
        a = arr(name)
        return np.array(a[idx] if len(idx) < n else a, dtype=dtype)

    return Split(
        name=split,
        obs=make_obs(take("z"), take("ee"), take("gripper")),
        q0=take("q0"),
        actions=take("actions"),
        y=take(target),
        contact=take("contact"),
        feasible=take("feasible"),
        d_min_mm=take("d_min_mm"),
        ttc_s=take("ttc_s"),
        step_min_m=take("step_min_dist"),
        task_id=take("task_id", np.int64),
        traj_id=take("traj_id", np.int64),
    )


def prefix_labels(
    b: dict[str, torch.Tensor], h: int, horizon: int, dt: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Labels of the first `h` steps of each chunk (batch tensors `b` as from
    `Split.tensors`): (y_bin, d_min target (mm, >= 0), ttc (s)). For ``h == horizon`` these
    are the data set's labels. A contact counts if it happens within the prefix
    (``ttc <= h dt``); with the ``collision`` target an infeasible chunk counts as positive
    for every prefix (where the limit violation happens is not recorded, and an infeasible
    chunk is never safe)."""
    if h >= horizon:
        return b["y"], torch.clamp(b["d_min_mm"], min=0.0), b["ttc_s"]
    t_h = h * dt
    contact = (b["contact"] > 0.5) & (b["ttc_s"] <= t_h + 1e-6)
    infeasible_pos = (b["feasible"] < 0.5) & (b["y"] > 0.5)  # only when the target includes limits
    y = torch.where(contact | infeasible_pos, torch.ones_like(b["y"]), torch.zeros_like(b["y"]))
    d = b["step_min_m"][:, :h].amin(dim=1) * 1000.0
    d = torch.where(contact, torch.zeros_like(d), torch.clamp(d, min=0.0))
    ttc = torch.where(contact, b["ttc_s"], torch.full_like(b["ttc_s"], t_h))
    return y, d, ttc
