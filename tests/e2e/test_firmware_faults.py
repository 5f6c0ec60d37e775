"""End to end: every fault class the PiPER firmware reports holds both arms.

One `cofreed` run on the simulated arms: safe chunks flow the whole time (the tools sway
forward and back), and the simulated firmware reports one fault after another (`[[sim.faults]]`,
0.6 s each, 1.6 s apart, on the left or the right arm). For each fault the test checks, from
the MCAP log and the status service:

- the decision holds with the fault's own reason, the gate is in `fault`, and the commands to
  BOTH arms stay put while it lasts (the motors are never disabled: commands keep flowing);
- the status carries the reason code and FLAG_FAULT | FLAG_HOLD;
- an event of the fault's kind names the arm and the joints, and `fault_cleared` follows;
- once cleared, motion resumes only after `k_resume` cycles (`awaiting_resume`, then `resumed`);
- `cofreed replay` reproduces every decision (the hold reason is a logged step input).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("mcap", reason="the test extra installs mcap")
vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
from cofreed_cli import replay  # noqa: E402

from cofree.daemon import Daemon  # noqa: E402
from cofree.logs import read_topics  # noqa: E402

DT = 1.0 / 30.0
Z_DIM = 64
K_RESUME = 5  # the shipped gate default

# (arm, `faults` of the sim, expected reason, joints the event names)
FAULTS = [
    ("left", "{ emergency_stop = true }", "arm_emergency_stop", None),
    ("right", "{ collision = true }", "arm_collision", [1, 2, 3, 4, 5, 6]),
    ("left", "{ comm_fault = [2, 5] }", "joint_comm_fault", [2, 5]),
    ("right", "{ over_temperature = [3] }", "driver_fault", [3]),
    ("left", "{ over_current = [1], driver_error = [4] }", "driver_fault", [1, 4]),
    ("right", "{ stall = [6] }", "driver_fault", [6]),
    ("left", "{ gripper_error = true }", "driver_fault", [7]),
    ("right", "{ limit_exceeded = [6] }", "joint_limit_fault", [6]),
    ("left", '{ status = "joint_status_abnormal" }', "arm_fault", None),
    ("right", '{ status = "main_board_over_temp" }', "arm_fault", None),
    ("left", '{ control_mode = "teach" }', "arm_not_commandable", None),
    ("right", '{ status = "teach_recording" }', "arm_not_commandable", None),
]
FIRST_S, SPACING_S, DURATION_S = 2.5, 1.6, 0.6


def _chunk(vx: float, jaw: float = 0.02) -> np.ndarray:
    a = np.zeros((16, 14))
    a[:, 0] = a[:, 7] = vx * DT
    a[:, 6] = a[:, 13] = jaw
    return a


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("faults") / "logs"
    extra = "".join(
        f'\n[[sim.faults]]\nat_s = {FIRST_S + k * SPACING_S}\nduration_s = {DURATION_S}\narm = "{arm}"\n'
        f"faults = {faults}\n"
        for k, (arm, faults, _, _) in enumerate(FAULTS)
    )
    end_s = FIRST_S + len(FAULTS) * SPACING_S + 1.0
    statuses: list[dict] = []
    with Daemon(log_dir, extra=extra, max_duration_s=end_s + 30.0) as d:
        z = np.zeros(Z_DIM)
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < end_s:
            d.publisher.publish(_chunk(0.04 * np.cos(2 * np.pi * t / 6.0)), z=z, stamp=time.monotonic())
            statuses.extend(d.status.receive_all())
            time.sleep(0.05)
        statuses.extend(d.status.receive_all())
        d.stop()
    return {"proc": d, "log_dir": log_dir, "topics": read_topics(log_dir), "statuses": statuses}


def _fault_windows(decisions: list[dict], reason: str) -> list[list[int]]:
    """Runs of consecutive cycles whose decision reason is `reason`."""
    runs: list[list[int]] = []
    for d in decisions:
        if d["decision"]["reason"] == reason:
            if runs and runs[-1][-1] == d["cycle"] - 1:
                runs[-1].append(d["cycle"])
            else:
                runs.append([d["cycle"]])
    return runs


def test_daemon_ran_cleanly(run):
    assert run["proc"].returncode == 0, run["proc"].output
    events = [e["kind"] for e in run["topics"]["/cofree/event"]]
    assert "shutdown" in events
    assert not any(e in ("feedback_lost",) for e in events), events


@pytest.mark.parametrize("k", range(len(FAULTS)), ids=[f"{f[0]}-{f[2]}-{i}" for i, f in enumerate(FAULTS)])
def test_fault_holds_both_arms_and_resumes_after_k_resume(run, k):
    reason = FAULTS[k][2]
    decisions = run["topics"]["/cofree/decision"]
    by_cycle = {d["cycle"]: d["decision"] for d in decisions}
    cmds = {c["cycle"]: np.array(c["q"]) for c in run["topics"]["/cofree/command"]}
    # this fault's window: the k-th run of fault-reason cycles among the faults of this reason
    same = [i for i, f in enumerate(FAULTS) if f[2] == reason]
    windows = [w for w in _fault_windows(decisions, reason) if len(w) >= 3]
    assert len(windows) == len(same), f"{reason}: windows {[(w[0], len(w)) for w in windows]}"
    window = windows[same.index(k)]
    # about 0.6 s at 30 Hz
    assert 10 <= len(window) <= 26, len(window)
    for c in window:
        assert by_cycle[c]["state"] == "fault", by_cycle[c]
    # the arms were moving right before (the fault stopped real motion)
    before = [cmds[c] for c in range(window[0] - 10, window[0]) if c in cmds]
    assert len(before) >= 8 and np.max(np.abs(np.diff(before, axis=0))) > 1e-4, "not moving before the fault"
    # hold: commands keep going to both arms (never a disable) and do not change
    held = [cmds[c] for c in window]
    assert len(held) == len(window), "a cycle sent no command while holding"
    assert np.max(np.abs(np.diff(held, axis=0))) < 1e-9
    # once cleared: k_resume - 1 awaiting cycles, the k-th resumes; commands still held meanwhile
    after = window[-1] + 1
    resumed = next(c for c in range(after, after + 200) if by_cycle.get(c, {}).get("reason") == "resumed")
    between = [by_cycle[c]["reason"] for c in range(after, resumed)]
    assert all(r in ("awaiting_resume", "stale_chunk", "chunk_exhausted") for r in between), between
    assert len(between) >= K_RESUME - 1, between
    if all(r == "awaiting_resume" for r in between):
        assert len(between) == K_RESUME - 1, between
    held_until = [cmds[c] for c in range(window[0], resumed) if c in cmds]
    assert np.max(np.abs(np.diff(held_until, axis=0))) < 1e-9
    # and motion goes on after the resume
    moving = [cmds[c] for c in range(resumed - 1, resumed + 10) if c in cmds]
    assert np.max(np.abs(np.diff(moving, axis=0))) > 1e-5


@pytest.mark.parametrize("k", range(len(FAULTS)), ids=[f"{f[0]}-{f[2]}-{i}" for i, f in enumerate(FAULTS)])
def test_fault_event_names_arm_and_joints(run, k):
    arm, _, reason, joints = FAULTS[k]
    events = run["topics"]["/cofree/event"]
    mine = [e for e in events if e["kind"] == reason and e["message"].startswith(f"{arm} arm:")]
    assert mine, [e for e in events if e["level"] == "error"]
    if joints is not None:
        assert any(f"joints {joints}" in e["message"] for e in mine), mine
    cleared = [
        e for e in events if e["kind"] == "fault_cleared" and e["message"].startswith(f"{arm} arm: {reason}")
    ]
    assert cleared, "no fault_cleared event"


def test_status_carries_each_reason_code_with_fault_flag(run):
    statuses = run["statuses"]
    for _, _, reason, _ in FAULTS:
        code = vla.REASONS.index(reason)
        assert code >= 20
        shown = [s for s in statuses if s["reason_code"] == code]
        assert shown, f"no status with {reason}"
        assert all(s["fault"] and s["hold"] and s["state"] == "fault" for s in shown), shown[0]
    rec = {r["reason"] for r in run["topics"]["/cofree/status"]}
    assert {f[2] for f in FAULTS} <= rec


def test_sim_arm_stops_during_emergency_stop_and_collision(run):
    """The sim's own state (its feedback): the arm that stopped stays still; the other arm too,
    because both hold."""
    decisions = run["topics"]["/cofree/decision"]
    fb = run["topics"]["/cofree/feedback"]
    for reason in ("arm_emergency_stop", "arm_collision", "joint_comm_fault"):
        window = next(w for w in _fault_windows(decisions, reason) if len(w) >= 3)
        late = set(window[len(window) // 2 :])  # after the ~50 ms tracking lag
        for side in ("left", "right"):
            q = np.array([r["q"] for r in fb if r["arm"] == side and r["cycle"] in late])
            assert len(q) >= 4 and np.max(np.ptp(q, axis=0)) < 2e-3, (reason, side, np.ptp(q, axis=0))


def test_replay_reproduces_the_fault_holds(run):
    rep = replay(run["log_dir"], timeout=300)
    assert rep["differences"] == [] and rep["unmatched"] == 0 and rep["cycles"] > 300
