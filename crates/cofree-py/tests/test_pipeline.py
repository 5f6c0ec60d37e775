"""`cofree.Pipeline`: the control step from Python."""

import numpy as np
import pytest

import cofree

DT = 1 / 30


def start():
    q = np.zeros(14)
    q[[0, 1, 2, 4]] = [-0.3, 1.2, -1.0, 0.5]
    q[[6, 7, 8, 10]] = [0.3, 1.2, -1.0, -0.5]
    q[12:] = 0.02
    return q


def converging(seq, stamp, speed=0.15):
    a = np.zeros((16, 14))
    a[:, 1] = -speed * DT
    a[:, 8] = speed * DT
    a[:, 6] = a[:, 13] = 0.02
    return {"seq": seq, "stamp": stamp, "actions": a, "mode": "cartesian"}


def run(pipe, robot, cycles=150):
    q = start()
    clear, states = [], []
    for k in range(cycles):
        t = k * DT
        out = pipe.step(t, q, converging(k + 1, t) if k % 3 == 0 else None)
        q = out["command"]
        assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
        clear.append(robot.min_distance(q)[0])
        states.append(out["decision"]["state"])
    return np.array(clear), states


def test_full_system_blocks_and_recovers():
    robot = cofree.Robot.default()
    clear, states = run(cofree.Pipeline(robot), robot)
    assert clear.min() > 0
    assert "recovering" in states
    vanilla, _ = run(cofree.Pipeline(robot, variant="vanilla"), robot)
    assert vanilla.min() <= 0


def test_decision_record_and_config():
    robot = cofree.Robot.default()
    pipe = cofree.Pipeline(robot, config={"candidates": 8, "gate": {"default": {"tau_up": 0.9}}})
    assert pipe.config["candidates"] == 8
    assert pipe.config["gate"]["default"]["tau_up"] == 0.9
    out = pipe.step(0.0, start(), converging(1, 0.0, 0.01))
    d = out["decision"]
    assert len(d["candidates"]) == 8
    assert {"risk", "d_min_mm", "ttc_s", "geo_d_min_mm", "feasible", "source"} <= set(d["candidates"][0])
    assert d["reason"] in ("low_risk", "risk_scaled")


def test_bad_inputs():
    robot = cofree.Robot.default()
    pipe = cofree.Pipeline(robot)
    with pytest.raises(ValueError, match="config"):
        cofree.Pipeline(robot, config={"candidates": 0})
    with pytest.raises(ValueError, match="config"):
        cofree.Pipeline(robot, config={"no_such_key": 1})
    with pytest.raises(ValueError, match="variant"):
        cofree.Pipeline(robot, variant="turbo")
    with pytest.raises(ValueError, match=r"chunk.actions"):
        pipe.step(0.0, start(), {"seq": 1, "stamp": 0.0, "actions": np.zeros((16, 13))})
    with pytest.raises(ValueError, match="q"):
        pipe.step(0.0, np.zeros(3))
    out = pipe.step(0.0, start(), hold="shadow_mode")
    assert out["decision"]["reason"] == "shadow_mode"
    np.testing.assert_allclose(out["command"], start())


FIRMWARE_FAULTS = [
    "arm_emergency_stop",
    "arm_collision",
    "joint_comm_fault",
    "driver_fault",
    "joint_limit_fault",
    "arm_fault",
    "arm_not_commandable",
]


@pytest.mark.parametrize("reason", FIRMWARE_FAULTS)
def test_firmware_fault_holds_and_resumes_after_k_resume(reason):
    robot = cofree.Robot.default()
    pipe = cofree.Pipeline(robot)
    k_resume = pipe.config["gate"]["default"]["k_resume"]
    q = start()
    t = 0.0
    out = pipe.step(t, q, converging(1, t, 0.01))
    assert out["decision"]["state"] == "normal"
    for k in range(5):
        t += DT
        out = pipe.step(t, q, converging(k + 2, t, 0.01), hold=reason)
        assert (out["decision"]["state"], out["decision"]["reason"]) == ("fault", reason)
    held = out["command"]
    reasons = []
    for k in range(k_resume):
        t += DT
        out = pipe.step(t, q, converging(k + 10, t, 0.01))
        reasons.append(out["decision"]["reason"])
        if k < k_resume - 1:
            np.testing.assert_array_equal(out["command"], held)
    assert reasons == ["awaiting_resume"] * (k_resume - 1) + ["resumed"]


def test_contact_state_is_given_or_derived_from_the_jaws():
    robot = cofree.Robot.default()
    q = start()
    # the right jaw target closes below its opening: its fingers may touch the left's object
    closing = converging(1, 0.0, speed=0.0)
    closing["actions"][:, 13] = 0.005
    d = cofree.Pipeline(robot).step(0.0, q, closing)["decision"]
    assert d["contact"]["fingers_on_object"] == [False, True]
    # open jaws: nothing allowed
    d = cofree.Pipeline(robot).step(0.0, q, converging(1, 0.0, speed=0.0))["decision"]
    assert d["contact"]["fingers_on_object"] == [False, False]
    # a caller that knows says so, whatever the jaws
    d = cofree.Pipeline(robot).step(0.0, q, closing, contact=(True, False))["decision"]
    assert d["contact"]["fingers_on_object"] == [True, False]


def test_declared_objects_enter_the_geometry_and_joined_drops_their_pair():
    robot = cofree.Robot.default()
    q = start()
    still = converging(1, 0.0, speed=0.0)
    free = cofree.Pipeline(robot).step(0.0, q, still)["decision"]["clearance_m"]
    # a 0.3 m bar in the left tool, across towards the right arm: less clearance
    bar_pose = np.array([[0, 0, 1, 0.15], [0, 1, 0, 0], [-1, 0, 0, 0.02], [0, 0, 0, 1]], float)
    bar = ("cylinder", (0.01, 0.3), bar_pose)
    d = cofree.Pipeline(robot).step(0.0, q, still, objects=(bar, None))["decision"]
    assert d["clearance_m"] < free - 0.05, (free, d["clearance_m"])
    assert "objects_joined" not in d["contact"]
    # two declared ends of one object that overlap: contact unless joined
    p = np.eye(4)
    p[2, 3] = 0.1
    end = ("sphere", (0.05,), p)
    tcp = robot.fk(q)[0]
    # the right end placed on the left end's centre, in the right tool frame
    right_pose = np.linalg.inv(tcp[1]) @ tcp[0] @ p
    ends = (end, ("sphere", (0.05,), right_pose))
    apart = cofree.Pipeline(robot).step(0.0, q, still, objects=ends)["decision"]
    joined = cofree.Pipeline(robot).step(0.0, q, still, objects=ends, joined=True)["decision"]
    assert apart["clearance_m"] < 0.0
    assert joined["contact"]["objects_joined"] is True
    assert joined["clearance_m"] > apart["clearance_m"]
    with pytest.raises(ValueError, match="objects"):
        cofree.Pipeline(robot).step(0.0, q, still, objects=(bar,))


def test_label_contact_rule():
    robot = cofree.Robot.default()
    q = start()
    a = converging(1, 0.0, speed=0.0)["actions"][None]
    for rule in ("chunk", "none", (True, True), None):
        out = robot.label(q, a, mode="cartesian", contact=rule)
        assert out["feasible"][0]
    with pytest.raises(ValueError, match="contact"):
        robot.label(q, a, mode="cartesian", contact="sometimes")
