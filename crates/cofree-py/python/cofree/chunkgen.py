"""Candidate action chunks of the synthetic pre-training data (`cofree.datagen`, "Recipe"):
the nominal Cartesian stream from a start step, bounded perturbations of it (time scaling
per arm, smooth jitter, gripper noise) and boundary-seeking drifts that close the closest
pair, sized from the clearance."""

from __future__ import annotations

import math

import numpy as np

from . import tasks as T

__all__ = ["stream", "smooth_profile", "perturb", "push_directions", "boundary"]


def stream(cart: np.ndarray, q_last_jaw: np.ndarray, t0: np.ndarray, length: int) -> np.ndarray:
    """Rows cart[t0 + k] for k < length (N, length, 14), padded past the end with "hold" rows
    (zero motion, the last jaw targets)."""
    n_rows = cart.shape[0]
    idx = t0[:, None] + np.arange(length)[None]
    out = cart[np.minimum(idx, n_rows - 1)].copy()
    past = idx >= n_rows
    if past.any():
        hold = np.zeros(14)
        hold[6], hold[13] = q_last_jaw
        out[past] = hold
    return out


def smooth_profile(rng: np.random.Generator, n: int, h: int, dims: int, amp: np.ndarray) -> np.ndarray:
    """Smooth random displacement profiles (n, h, dims) starting at 0, |end| <= amp."""
    tau = np.arange(1, h + 1) / h
    c = rng.normal(size=(n, 3, dims))
    basis = np.stack([tau, np.sin(math.pi * tau), np.sin(2 * math.pi * tau) / 2.0], 0)  # (3, h)
    prof = np.einsum("nbd,bh->nhd", c, basis)
    scale = np.abs(prof).max(axis=1, keepdims=True) + 1e-9
    return prof / scale * amp[:, None, None] * rng.uniform(0.3, 1.0, (n, 1, 1))


def perturb(rng: np.random.Generator, base: np.ndarray, ext: np.ndarray, h: int) -> np.ndarray:
    """Bounded perturbations of nominal chunks. base (n, h, 14); ext (n, L, 14) the nominal
    stream continued past the horizon (for time scaling)."""
    n = int(base.shape[0])
    out = base.copy()
    L = int(ext.shape[1])
    # time scaling per arm (skew between the arms)
    for a in range(2):
        alpha = rng.uniform(0.7, 1.3, n)
        cols = slice(7 * a, 7 * a + 6)
        cum = np.concatenate([np.zeros((n, 1, 6)), np.cumsum(ext[:, :, cols], axis=1)], axis=1)  # (n, L+1, 6)
        s = np.clip(alpha[:, None] * np.arange(h + 1)[None], 0.0, L)  # (n, h+1)
        i0 = np.floor(s).astype(int)
        i1 = np.minimum(i0 + 1, L)
        f = (s - i0)[..., None]
        rows = np.arange(n)[:, None]
        c = cum[rows, i0] * (1.0 - f) + cum[rows, i1] * f
        out[:, :, cols] = np.diff(c, axis=1)
        jaw_idx = np.minimum(np.round(s[:, 1:]).astype(int) - 1, L - 1).clip(0)
        out[:, :, 7 * a + 6] = ext[rows, jaw_idx, 7 * a + 6]
    # smooth jitter
    for a in range(2):
        dp = smooth_profile(rng, n, h, 3, rng.uniform(0.0, 0.015, n))
        dr = smooth_profile(rng, n, h, 3, rng.uniform(0.0, 0.05, n))
        out[:, :, 7 * a : 7 * a + 3] += np.diff(np.concatenate([np.zeros((n, 1, 3)), dp], 1), axis=1)
        out[:, :, 7 * a + 3 : 7 * a + 6] += np.diff(np.concatenate([np.zeros((n, 1, 3)), dr], 1), axis=1)
    # gripper noise, occasionally an early or late jaw move
    for a in range(2):
        col = 7 * a + 6
        out[:, :, col] += rng.normal(0.0, 0.003, (n, 1))
        shift = rng.random(n) < 0.2
        if shift.any():
            k = rng.integers(-6, 7, shift.sum())
            src = np.clip(np.arange(h)[None] + k[:, None], 0, L - 1)
            out[shift, :, col] = ext[np.flatnonzero(shift)[:, None], src, col]
        out[:, :, col] = np.clip(out[:, :, col], 0.0, T.JAW_OPEN)
    return out


def push_directions(
    robot_groups, q: np.ndarray, idx: np.ndarray, tcp: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per start step: clearance (m) and unit push directions (n, 2, 3) per arm that close the
    closest pair."""
    n = q.shape[0]
    dirs = np.zeros((n, 2, 3))
    dist = np.zeros(n)
    for a, rb in robot_groups.items():
        sel = np.flatnonzero(idx == a)
        if len(sel) == 0:
            continue
        c = rb.clearance(q[sel])
        dist[sel] = c["distance"]
        for j, i in enumerate(sel):
            b1, b2 = c["pair"][j] if c["pair"][j] is not None else ("", "")
            nrm = np.asarray(c["normal"][j])
            arm1 = 0 if b1.startswith("left") else 1
            arm2 = 0 if b2.startswith("left") else 1
            if arm1 != arm2 and np.linalg.norm(nrm) > 0.5:
                dirs[i, arm1] = nrm
                dirs[i, arm2] = -nrm
            else:
                d = tcp[i, 1, :3, 3] - tcp[i, 0, :3, 3]
                d = d / max(np.linalg.norm(d), 1e-9)
                dirs[i, 0] = d
                dirs[i, 1] = -d
    return dist, dirs


def boundary(
    rng: np.random.Generator, base: np.ndarray, dist: np.ndarray, dirs: np.ndarray, h: int
) -> np.ndarray:
    """Boundary-seeking chunks: base chunks plus a drift closing the closest pair, sized from
    the clearance."""
    n = int(base.shape[0])
    out = base.copy()
    total = np.clip(np.maximum(dist, 0.0) * rng.uniform(0.4, 2.5, n), 0.01, 0.08)
    mode = rng.integers(0, 3, n)  # 0 left, 1 right, 2 both
    share = np.stack(
        [
            np.where(mode == 0, 1.0, np.where(mode == 2, 0.5, 0.0)),
            np.where(mode == 1, 1.0, np.where(mode == 2, 0.5, 0.0)),
        ],
        1,
    )
    ramp = T.min_jerk(h)
    step = np.diff(np.concatenate([[0.0], ramp]))  # (h,)
    for a in range(2):
        drift = (total * share[:, a])[:, None, None] * dirs[:, a][:, None, :] * step[None, :, None]
        out[:, :, 7 * a : 7 * a + 3] += drift
    return out
