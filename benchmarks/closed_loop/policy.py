"""The scripted policy of the closed-loop benchmark (`ScriptedPolicy`): a VLA stand-in that
replans the nominal motion every chunk with a profile's errors. `closed_loop.sim` re-exports
it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cofree import tasks as T

from .profiles import ErrorModel
from .scenario import DT, HORIZON, JAW_TOL, Scenario, task_index

__all__ = ["ScriptedPolicy"]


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
