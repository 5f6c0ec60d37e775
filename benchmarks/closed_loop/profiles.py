"""Policy profiles: the scripted task motions plus documented error models.

No VLA runs here. A *profile* stands in for a VLA backbone: it follows the scripted nominal
motion of `cofree.tasks` closed loop (replanned from the measured state every 0.1 s) and
corrupts its targets with five error models, each with its own severity:

``drift`` (correlated drift)
    Per arm, a 3-D Ornstein-Uhlenbeck offset of the tool targets (stationary standard
    deviation ``drift_sigma`` m per axis, time constant ``drift_tau`` s, sampled at every
    chunk) plus a constant bias of ``drift_bias`` m towards the other arm (world -y for the
    left arm, +y for the right), faded in over the arm's first (approach) phase: the policy's
    estimate of where things are wanders slowly and leans into the shared workspace.
``overshoot`` (overshoot into the shared workspace)
    At the end of every phase that moves an arm towards its work pose (``approach``,
    ``reach``, ``align``, ``lower``), the target runs past the phase's end pose along the
    phase's displacement direction by up to ``overshoot`` m (per trial and arm a factor
    U(0.5, 1.5)): a smooth bump that rises over the last 40 % of the phase and decays over
    the following 0.6 s.
``skew`` (timing skew between the arms)
    One arm runs ahead of the other by a constant time offset U(-skew, skew) s (each arm
    half of it, opposite signs): the arms reach their meeting poses out of step.
``grasp`` (grasp-pose noise)
    A constant per-trial offset of each tool's work poses relative to the objects: position
    N(0, grasp_sigma^2) per axis (m), rotation N(0, grasp_rot^2) per axis (rad), faded in
    over the approach phase; and jaw timing: the jaw commands of each arm run early or late
    by U(-jaw_shift, jaw_shift) s.
``latency`` (late and lost chunks)
    Each chunk is computed from the state observed at its publication cycle, stamped with
    that time and delivered ``latency`` + |N(0, latency_jitter^2)| s later (rounded to
    control cycles), so the daemon skips the steps that are already past; a chunk is lost
    with probability ``drop``; a chunk overtaken by a newer one in flight is discarded by
    the sender.

All randomness of an episode comes from generators seeded by (benchmark seed, task, trial,
profile) only, never by the variant: every variant sees the same scene, the same error
draws and the same visual-code noise (common random numbers).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["BASE_ERRORS", "Profile", "PROFILES", "PROFILE_NAMES", "IDEAL", "ErrorModel", "profile_by_name"]


@dataclass(frozen=True)
class Profile:
    """Severities of the error models of one policy profile (see the module docstring)."""

    name: str
    description: str
    drift_sigma: float = 0.0
    drift_tau: float = 1.5
    drift_bias: float = 0.0
    overshoot: float = 0.0
    skew: float = 0.0
    grasp_sigma: float = 0.0
    grasp_rot: float = 0.0
    jaw_shift: float = 0.0
    latency: float = 0.0
    latency_jitter: float = 0.0
    drop: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """The profile as a plain dict (for the JSON output)."""
        return asdict(self)


#: Error severities of a unit-severity profile.
BASE_ERRORS: dict[str, float] = {
    "drift_sigma": 0.0015,
    "drift_bias": 0.0015,
    "overshoot": 0.008,
    "skew": 0.12,
    "grasp_sigma": 0.0008,
    "grasp_rot": 0.006,
    "jaw_shift": 0.06,
    "latency": 0.04,
    "latency_jitter": 0.015,
    "drop": 0.03,
}


def _profile(name: str, description: str, severity: float, emphasis: dict[str, float]) -> Profile:
    """`severity` x BASE_ERRORS, with the profile's signature errors multiplied by
    `emphasis`; latency is capped at 0.1 s (+ jitter) and drops at 15 %."""
    kw = {k: v * severity * emphasis.get(k, 1.0) for k, v in BASE_ERRORS.items()}
    kw["latency"] = min(kw["latency"], 0.10)
    kw["latency_jitter"] = min(kw["latency_jitter"], 0.03)
    kw["drop"] = min(kw["drop"], 0.15)
    return Profile(name, description, **kw)


#: Six profiles standing in for VLA backbones, from the most to the least precise: a
#: severity ladder over all error models, each profile with its own signature error.
PROFILES: tuple[Profile, ...] = (
    _profile("precise", "small errors of every kind (a strong policy)", 0.8, {}),
    _profile("laggy", "late and lost chunks", 1.0, {"latency": 2.0, "latency_jitter": 2.0, "drop": 3.0}),
    _profile("skewed", "timing skew between the arms, jaw timing", 1.2, {"skew": 2.0, "jaw_shift": 2.0}),
    _profile("overshooting", "overshoot into the shared workspace", 1.5, {"overshoot": 2.0}),
    _profile(
        "drifting",
        "correlated drift leaning into the shared workspace",
        1.8,
        {"drift_sigma": 2.0, "drift_bias": 2.0},
    ),
    _profile("coarse", "large errors of every kind (a weak policy)", 2.6, {}),
)

#: A perfect policy (no errors): a simulator check, not one of the six profiles.
IDEAL = Profile("ideal", "no errors (simulator check)")

PROFILE_NAMES: tuple[str, ...] = tuple(p.name for p in PROFILES)

#: Phases whose end poses an overshoot runs past.
OVERSHOOT_PHASES = ("approach", "reach", "align", "lower")


def profile_by_name(name: str) -> Profile:
    """The profile called `name` (one of PROFILES, or "ideal")."""
    for p in PROFILES + (IDEAL,):
        if p.name == name:
            return p
    raise ValueError(f"unknown profile {name!r}; expected one of {PROFILE_NAMES + ('ideal',)}")


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class ErrorModel:
    """The error draws of one episode of a profile on one nominal motion.

    `offsets(arm, u)` gives the tool-target offset (position (3,), rotation vector (3,)) at
    fractional reference index `u` (drift included at its current value); `index(arm, s)`
    maps the policy clock `s` (reference steps) to the arm's reference index (timing skew);
    `jaw_index(arm, s)` the same for the jaw (jaw timing). `advance()` moves the drift
    process on by one chunk period; `latency_cycles()` draws a chunk's delivery delay (None:
    lost).
    """

    def __init__(self, profile: Profile, motion: Any, rng: np.random.Generator, dt: float, period: float):
        self.p = profile
        self.dt = dt
        self.period = period
        T = motion.q.shape[0]
        self.T = T
        g_const, self.g_drift, self.g_lat = rng.spawn(3)
        phase = np.asarray(motion.phase)
        names = motion.phase_names
        tcp = motion.tcp
        steps = np.arange(T, dtype=float)
        # per arm: the first phase that moves it (approach) and the retreat phase
        self.ramp = np.zeros((2, T))
        self.over = np.zeros((2, T, 3))
        scale = g_const.uniform(0.5, 1.5, 2)
        for k in range(2):
            moving = []
            for pid, name in enumerate(names):
                idx = np.flatnonzero(phase == pid)
                if len(idx) == 0:
                    continue
                a, b = int(idx[0]), int(idx[-1])
                disp = tcp[b, k, :3, 3] - tcp[max(a - 1, 0), k, :3, 3]
                if np.linalg.norm(disp) > 0.01:
                    moving.append((pid, a, b, disp))
                if name in OVERSHOOT_PHASES and np.linalg.norm(disp) > 0.01 and profile.overshoot > 0:
                    u = disp / np.linalg.norm(disp)
                    n = b - a + 1
                    rise = _smoothstep((steps - (a + 0.6 * n)) / max(0.4 * n, 1.0))
                    fall = 1.0 - _smoothstep((steps - b) / max(0.6 / dt, 1.0))
                    bump = np.where(steps <= b, rise, fall)
                    self.over[k] += profile.overshoot * scale[k] * bump[:, None] * u[None]
            if moving:
                a0, b0 = moving[0][1], moving[0][2]
                self.ramp[k] = _smoothstep((steps - a0) / max(b0 - a0, 1))
            else:
                self.ramp[k] = 1.0
        self.grasp_p = g_const.normal(0.0, 1.0, (2, 3)) * profile.grasp_sigma
        self.grasp_r = g_const.normal(0.0, 1.0, (2, 3)) * profile.grasp_rot
        self.skew = float(g_const.uniform(-profile.skew, profile.skew)) if profile.skew > 0 else 0.0
        self.jaw_shift = (
            g_const.uniform(-profile.jaw_shift, profile.jaw_shift, 2)
            if profile.jaw_shift > 0
            else np.zeros(2)
        )
        inward = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
        self.bias = inward * profile.drift_bias
        self.drift = self.g_drift.normal(0.0, 1.0, (2, 3)) * profile.drift_sigma
        self._decay = math.exp(-period / profile.drift_tau) if profile.drift_tau > 0 else 0.0

    def advance(self) -> None:
        """One chunk period of the drift process (Ornstein-Uhlenbeck, exact discretization)."""
        noise = self.g_drift.normal(0.0, 1.0, (2, 3))
        self.drift = self.drift * self._decay + noise * self.p.drift_sigma * math.sqrt(1.0 - self._decay**2)

    def latency_cycles(self) -> int | None:
        """Delivery delay of the next chunk in control cycles, or None when it is lost."""
        lost = self.g_lat.random() < self.p.drop
        jitter = abs(self.g_lat.normal()) * self.p.latency_jitter
        if lost:
            return None
        return int(round((self.p.latency + jitter) / self.dt))

    def index(self, arm: int, s: np.ndarray | float) -> np.ndarray:
        """Reference index of `arm` at policy clock(s) `s` (timing skew)."""
        sign = 1.0 if arm == 0 else -1.0
        return np.clip(np.asarray(s, float) + sign * 0.5 * self.skew / self.dt, 0.0, self.T - 1)

    def jaw_index(self, arm: int, s: np.ndarray | float) -> np.ndarray:
        """Reference index of `arm`'s jaw command at policy clock(s) `s` (skew + jaw timing)."""
        return np.clip(self.index(arm, s) + self.jaw_shift[arm] / self.dt, 0.0, self.T - 1)

    def offsets(self, arm: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position offsets (n, 3) m, rotation-vector offsets (n, 3) rad) at reference
        indices `u` (n,), the drift at its current value."""
        i = np.clip(np.rint(np.asarray(u, float)), 0, self.T - 1).astype(int)
        w = self.ramp[arm, i][:, None]
        dp = self.over[arm, i] + w * (self.grasp_p[arm] + self.bias[arm] + self.drift[arm])[None]
        return dp, w * self.grasp_r[arm][None]
