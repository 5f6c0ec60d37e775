"""One closed-loop trial through the deployed path: `cofreed run` on the simulated PiPER
firmware (CAN backend `sim`), chunks over iceoryx2 from `cofree.vla.ChunkPublisher`, the
measured joint state back on the daemon's status service.

The policy side is the in-process benchmark's (`closed_loop.sim`): the same scenario, the
same `ScriptedPolicy` and `ErrorModel` with the same seeds, the same `TrueWorld`. Only the
loop differs:

* the clock is the daemon's: every status carries the measured joint vector `q` its cycle's
  step consumed and the cycle's `CLOCK_MONOTONIC` stamp; the policy's cycle index is
  `round((stamp - stamp_0) / DT)`;
* a chunk is computed at the first status at least `PERIOD_CYCLES * DT` (100 ms, half a
  period of tolerance) after the previous one, from the true world's FK of that status's
  `q` and the tracker's objects, stamped with that status's time (its observation time), and
  published once its drawn latency has passed (`ErrorModel.latency_cycles`; a lost chunk is
  never sent, one overtaken in flight is discarded), with the policy's sequence number;
* the true world (object tracker, swept contact check of `TrueWorld.step`) advances along
  consecutive statuses' `q`, so the executed motion is the firmware's, sampled at the
  control rate; the trial stops at the first contact, 0.5 s after the task clock ends, or at
  the time limit (the in-process benchmark's, `time_factor x nominal + time_margin_s`).
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

import cofree
from cofree import tasks as T
from cofree.daemon import Daemon

from .config import pipeline_toml, sim_toml
from closed_loop.profiles import Profile
from closed_loop.sim import DT, PERIOD_CYCLES, Scenario, SimConfig, blocked, episode_setup

__all__ = ["decision_summary", "run_daemon_episode"]


def _pct_ms(values: list[float]) -> dict[str, float] | None:
    """Median, p99 and max of `values` (s) in ms."""
    if not values:
        return None
    v = np.asarray(values, float) * 1e3
    return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def run_daemon_episode(
    scn: Scenario,
    profile: Profile,
    profile_index: int,
    cfg: SimConfig,
    pipeline_config: dict[str, Any],
    plain_robot: cofree.Robot,
    w_proj: np.ndarray,
    log_dir: Path,
    *,
    time_limit_s: float | None = None,
    binary: str | None = None,
    chunk_trigger: bool = True,
) -> dict[str, Any]:
    """Runs one trial of `profile` through `cofreed` with `pipeline_config` (a full
    `PipelineConfig`, written into the daemon's `[pipeline]`), logging into `log_dir`.
    `time_limit_s` caps the benchmark's time limit; `chunk_trigger` is the daemon's
    `control.chunk_trigger` (on by default, as deployed: a chunk's arrival starts a cycle).
    Returns the trial record (outcome, loop counters, the daemon's statistics)."""
    errors, policy, world, max_cycles = episode_setup(scn, profile, profile_index, cfg, w_proj)
    q0 = scn.motion.q[0].copy()
    limit_s = max_cycles * DT if time_limit_s is None else min(max_cycles * DT, float(time_limit_s))
    extra = sim_toml(q0) + pipeline_toml(pipeline_config)
    tol = 0.5 * DT
    rec: dict[str, Any] = {}
    with Daemon(
        log_dir,
        extra=extra,
        model=cfg.model,
        max_duration_s=limit_s + 60.0,
        binary=binary,
        control={"chunk_trigger": bool(chunk_trigger)},
    ) as d:
        sub, pub = d.status, d.publisher
        t0 = None
        q_prev = None
        q_start = None
        last_cycle = None
        t_pub = None
        t_done = None
        in_flight: list[tuple[float, dict[str, Any], float]] = []
        traj: list[np.ndarray] = []
        ages: list[float] = []
        delays: list[float] = []
        statuses = gaps = no_feedback = 0
        published = lost = sent = 0
        collision = False
        pair = None
        contact_t = None
        end = "timeout"
        t = 0.0
        wall0 = time.monotonic()
        stop = False
        while not stop:
            batch = sub.wait_all(1.0)
            if not batch:
                if d.proc is not None and d.proc.poll() is not None:
                    end = "daemon_exited"
                    break
                if time.monotonic() - wall0 > limit_s + 30.0:
                    end = "no_status"
                    break
                continue
            for s in batch:
                if last_cycle is not None and s["cycle"] <= last_cycle:
                    continue
                if last_cycle is not None:
                    gaps += s["cycle"] - last_cycle - 1
                last_cycle = s["cycle"]
                q = s["q"]
                if s["feedback_lost"] or not np.all(np.isfinite(q)):
                    no_feedback += 1
                    continue
                statuses += 1
                ages.append(max(s["feedback_age_s"]))
                delays.append(time.monotonic() - s["stamp"])
                if t0 is None:
                    t0 = s["stamp"]
                    q_start = q.copy()
                    world.reset(q)
                else:
                    contact, p = world.step(q_prev, q)
                    if contact:
                        collision, pair, end = True, p, "collision"
                        contact_t = s["stamp"] - t0
                        traj.append(q)
                        stop = True
                        break
                q_prev = q
                traj.append(q)
                t = s["stamp"] - t0
                if t_pub is None or s["stamp"] >= t_pub + PERIOD_CYCLES * DT - tol:
                    t_pub = s["stamp"]
                    chunk = policy.publish(int(round(t / DT)), world.tcp, q[12:14], world.tracker)
                    published += 1
                    lat = errors.latency_cycles()
                    if lat is None:
                        lost += 1
                    else:
                        in_flight.append((s["stamp"] + lat * DT, chunk, s["stamp"]))
                ready = [x for x in in_flight if x[0] <= s["stamp"] + tol]
                if ready:
                    _due, ch, stamp = max(ready, key=lambda x: x[1]["seq"])
                    in_flight = [x for x in in_flight if x[0] > s["stamp"] + tol and x[1]["seq"] > ch["seq"]]
                    pub.publish(
                        ch["actions"],
                        seq=ch["seq"],
                        stamp=stamp,
                        task_id=ch["task_id"],
                        mode=ch["mode"],
                        dt=ch["dt"],
                        z=ch["z"],
                    )
                    sent += 1
                if policy.done:
                    t_done = t if t_done is None else t_done
                    if t - t_done >= cfg.settle_cycles * DT - tol:
                        end = "finished"
                        stop = True
                        break
                if t >= limit_s - tol:
                    end = "timeout"
                    stop = True
                    break
        d.stop()
        rec["returncode"] = d.returncode
        rec["daemon_output_tail"] = d.output[-2000:] if d.returncode else ""
        stats = d.stats or {}
    q_end = traj[-1] if traj else q0
    task_success = bool(T.success(plain_robot, scn.scene, q_end, np.array(traj))) if len(traj) > 1 else False
    rec.update(
        {
            "collision": collision,
            "success": task_success and not collision,
            "task_success": task_success,
            "end": end,
            "duration_s": t,
            "time_limit_s": limit_s,
            "contact_pair": list(pair) if pair else None,
            "contact_t": contact_t,
            "min_true_clearance_mm": world.min_dist * 1e3,
            "progress": float(min(1.0, policy.s / max(scn.motion.T - 1, 1))),
            "statuses_used": statuses,
            "status_gaps": gaps,
            "statuses_without_feedback": no_feedback,
            "start_q_error_rad": float(np.max(np.abs(q_start - q0))) if q_start is not None else None,
            "feedback_age_ms": _pct_ms(ages),
            "status_delay_ms": _pct_ms(delays),
            "chunks": {"computed": published, "lost": lost, "sent": sent},
            "daemon_stats": {
                k: stats.get(k)
                for k in (
                    "cycles",
                    "chunk_triggered_cycles",
                    "overruns",
                    "command_errors",
                    "step_time",
                    "period_error",
                    "publish_to_can",
                    "rss_peak_mb",
                )
            },
        }
    )
    return rec


def decision_summary(decisions: list[dict[str, Any]]) -> dict[str, Any]:
    """Blocked cycles, blocks, resumes and reasons of a trial's logged decisions (the
    in-process benchmark's definitions)."""
    reasons: Counter[str] = Counter()
    blocked_cycles = blocks = resumes = 0
    was = False
    for d in decisions:
        reasons[d["reason"]] += 1
        b = blocked(d)
        blocked_cycles += b
        blocks += b and not was
        resumes += d["reason"] == "resumed"
        was = b
    return {
        "blocked_cycles": blocked_cycles,
        "blocks": blocks,
        "resumes": resumes,
        "reasons": dict(sorted(reasons.items())),
    }
