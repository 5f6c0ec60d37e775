"""Relabelling of logged rollouts (`cofree.logs.Rollout`) into post-training windows: the
measured joint trajectory replayed against the geometry plus the feedback's contact
evidence (stage 2 of `cofree.posttrain`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..logs import WIDTH, Rollout, obs_rows

__all__ = ["EVIDENCE", "DT_DEFAULT", "RelabelConfig", "evidence_names", "relabel_rollout"]

#: Contact evidence bits of the ``evidence`` column.
EVIDENCE = {
    "geometry": 1,  # the replayed measured trajectory touches (Robot.label, joint mode)
    "collision_flag": 2,  # the firmware's collision-protection flag (any arm)
    "status": 4,  # the firmware's status word reads "collision"
    "effort": 8,  # a joint effort over the threshold
    "tracking": 16,  # |command - feedback lag cycles later| over the threshold (arm joints)
}
DT_DEFAULT = 1.0 / 30.0


@dataclass
class RelabelConfig:
    """Settings of the relabelling (stored in the data set's manifest)."""

    horizon: int = 16
    dt: float = DT_DEFAULT
    #: ``measured`` (the measured motion as Cartesian increments) or ``chosen`` (the chosen
    #: candidate's logged chunk).
    windows: str = "measured"
    effort_threshold_nm: float = 5.0
    tracking_threshold_rad: float = 0.1
    tracking_lag: int = 3
    #: Feedback older than this does not count as a measurement (s).
    max_feedback_age_s: float = 0.05
    block_s: float = 2.0
    split_fractions: tuple[float, float, float] = (0.6, 0.2, 0.2)
    seed: int = 0
    sweep_resolution: float = 2e-4


def evidence_names(mask: int) -> list[str]:
    """The evidence kinds set in a bitmask of the ``evidence`` column."""
    return [k for k, b in EVIDENCE.items() if mask & b]


def relabel_rollout(r: Rollout, robot: Any, cfg: RelabelConfig) -> dict[str, np.ndarray]:
    """One window per eligible cycle of `r` with its labels (arrays, first axis = window):
    ``row`` (cycle row), ``cycle``, ``t``, ``obs``, ``q0``, ``ee``, ``gripper``, ``z``,
    ``actions`` (H, 14), ``contact``, ``collision`` (= contact), ``feasible``,
    ``d_min_mm``, ``ttc_s``, ``step_min_dist`` (H, m), ``evidence`` (bitmask),
    ``geo_contact``, ``sensor_ttc_s``, ``task_id``, ``chosen_actions``."""
    c = r.cycles
    h = cfg.horizon
    n = len(r)
    cyc = c["cycle"]
    fq = c["fb_q"]
    fresh = c["fb_present"].all(1) & (c["fb_age_s"].max(1) <= cfg.max_feedback_age_s) & np.isfinite(fq).all(1)
    chosen_act = np.full((n, h, WIDTH), np.nan, np.float32)
    k = r.candidates
    if len(k["row"]):
        ch = k["chosen"]
        chosen_act[k["row"][ch]] = k["actions"][ch]
    ok = []
    for i in range(n - h):
        # measured windows take their actions from the measured motion, so a chunk of either
        # mode will do; chosen windows reuse the candidate's actions, which are the
        # estimator's Cartesian increments only for a Cartesian chunk
        if not (c["has_chunk"][i] and c["n_candidates"][i] > 0):
            continue
        if cfg.windows == "chosen" and c["mode"][i] != 0:
            continue
        if cyc[i + h] - cyc[i] != h or not fresh[i : i + h + 1].all():
            continue
        if cfg.windows == "chosen" and not np.isfinite(chosen_act[i]).all():
            continue
        ok.append(i)
    idx = np.array(ok, np.int64)
    m = len(idx)
    out: dict[str, np.ndarray] = {
        "row": idx,
        "cycle": cyc[idx],
        "t": c["t"][idx],
        "task_id": c["task_id"][idx],
    }
    if m == 0:
        return out
    traj = fq[idx[:, None] + np.arange(h + 1)[None]]  # (m, H + 1, 14) measured joint states
    q0 = traj[:, 0]
    lab = robot.label(
        q0,
        traj[:, 1:],
        mode="joint",
        dt=cfg.dt,
        enforce_velocity=False,
        sweep_resolution=cfg.sweep_resolution,
    )
    geo_contact = np.asarray(lab["contact"], bool)
    d_min = np.asarray(lab["d_min_mm"], np.float64)
    ttc = np.asarray(lab["ttc_s"], np.float64)
    step_min = np.asarray(lab["step_min_dist"], np.float64)
    # sensor evidence on the cycles after the window's start (1..H)
    fut = idx[:, None] + np.arange(1, h + 1)[None]  # (m, H)
    flag = c["fb_collision"][fut].any(-1)
    status = (c["fb_status"][fut] == "collision").any(-1)
    effort = np.abs(c["fb_effort_nm"][fut]).max(axis=(-1, -2)) > cfg.effort_threshold_nm
    cmd = c["command"]
    lag = int(cfg.tracking_lag)
    src = np.clip(fut - lag, 0, n - 1)
    err = np.abs(cmd[src][..., :12] - fq[fut][..., :12])
    track = (np.nan_to_num(err, nan=0.0).max(-1) > cfg.tracking_threshold_rad) & (src >= idx[:, None])
    sensor = flag | status | effort | track  # (m, H)
    evidence = np.zeros(m, np.int64)
    evidence |= np.where(geo_contact, EVIDENCE["geometry"], 0)
    evidence |= np.where(flag.any(1), EVIDENCE["collision_flag"], 0)
    evidence |= np.where(status.any(1), EVIDENCE["status"], 0)
    evidence |= np.where(effort.any(1), EVIDENCE["effort"], 0)
    evidence |= np.where(track.any(1), EVIDENCE["tracking"], 0)
    first = np.where(sensor.any(1), sensor.argmax(1) + 1, h + 1)
    sensor_ttc = np.where(sensor.any(1), first * cfg.dt, h * cfg.dt)
    contact = geo_contact | sensor.any(1)
    ttc_out = np.where(contact, np.minimum(np.where(geo_contact, ttc, h * cfg.dt), sensor_ttc), h * cfg.dt)
    d_out = np.where(sensor.any(1), np.minimum(d_min, 0.0), d_min)
    after = np.arange(h)[None] >= (first - 1)[:, None]
    step_min = np.where(after & sensor.any(1)[:, None], np.minimum(step_min, 0.0), step_min)
    if cfg.windows == "measured":
        from ..tasks import increments

        tcp = robot.fk(traj.reshape(-1, traj.shape[-1])).reshape(m, h + 1, 2, 4, 4)
        actions = np.stack([increments(tcp[w], traj[w][:, [12, 13]]) for w in range(m)])
        z = c["z"][idx]
        ee, obs = obs_rows(robot, q0, z)
    else:
        actions = chosen_act[idx]
        obs, ee = c["obs"][idx], c["ee"][idx]
        q0 = c["base"][idx]
    out.update(
        {
            "obs": obs.astype(np.float32),
            "q0": q0.astype(np.float32),
            "ee": ee.astype(np.float32),
            "gripper": q0[:, [12, 13]].astype(np.float32),
            "z": obs[:, : obs.shape[1] - 16].astype(np.float32),
            "actions": actions.astype(np.float32),
            "contact": contact.astype(np.float32),
            "collision": contact.astype(np.float32),
            "feasible": np.ones(m, np.float32),
            "d_min_mm": d_out.astype(np.float32),
            "ttc_s": ttc_out.astype(np.float32),
            "step_min_dist": step_min.astype(np.float32),
            "evidence": evidence,
            "geo_contact": geo_contact,
            "sensor_ttc_s": sensor_ttc.astype(np.float32),
            "chosen_actions": chosen_act[idx],
        }
    )
    return out
