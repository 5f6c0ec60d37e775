"""`cofree.candidate_actions`: the control step's own candidate construction, as the log
readers rebuild candidates with it."""

import numpy as np
import pytest

import cofree
from cofree import logs as L

JIT = {"position": 0.004, "rotation": 0.02, "joint": 0.05, "seed": 7}
TWIST = [*range(6), *range(7, 13)]
JAWS = [6, 13]


@pytest.fixture(scope="module")
def robot():
    return cofree.Robot.default()


def chunk(b=3, h=16, seed=0):
    return np.random.default_rng(seed).normal(size=(b, h, 14)) * 0.01


def test_sources_come_in_the_steps_order(robot):
    acts, src = cofree.candidate_actions(robot, chunk(), seq=5, candidates=8, jitter=JIT)
    assert acts.shape == (8, 16, 14)
    assert src == [("nominal", None), ("beam", 1), ("beam", 2)] + [("jitter", j) for j in range(5)]
    # never more beams than candidates
    _, src = cofree.candidate_actions(robot, chunk(), seq=5, candidates=2)
    assert src == [("nominal", None), ("beam", 1)]


def test_beams_are_the_remaining_rows_padded_with_holds(robot):
    c = chunk()
    k = 10
    acts, _ = cofree.candidate_actions(robot, c, seq=1, k=k, candidates=3)
    for b in range(3):
        np.testing.assert_array_equal(acts[b, : 16 - k], c[b, k:])
        # Cartesian hold: no motion, the last gripper targets
        held = acts[b][16 - k :]
        assert np.all(held[:, TWIST] == 0.0)
        np.testing.assert_array_equal(held[:, JAWS], np.broadcast_to(c[b, -1, JAWS], (k, 2)))
    # joint chunks hold their last targets
    acts, _ = cofree.candidate_actions(robot, c, seq=1, k=k, mode="joint", candidates=3)
    np.testing.assert_array_equal(acts[1, 16 - k :], np.broadcast_to(c[1, -1], (k, 14)))


def test_cartesian_jitter_is_a_bounded_constant_tool_offset(robot):
    c = chunk()
    acts, _ = cofree.candidate_actions(robot, c, seq=9, candidates=16, jitter=JIT)
    off = acts[3:] - acts[0]
    assert np.all(off[:, :, JAWS] == 0.0)
    np.testing.assert_allclose(off, np.broadcast_to(off[:, :1], off.shape), atol=1e-15)
    per_step = off[:, 0]
    assert np.all(np.abs(per_step[:, [0, 1, 2, 7, 8, 9]]) <= JIT["position"])
    assert np.all(np.abs(per_step[:, [3, 4, 5, 10, 11, 12]]) <= JIT["rotation"])
    assert np.all(np.abs(per_step[:, TWIST]) > 0.0)
    # variants differ from each other
    assert len({tuple(np.round(r, 12)) for r in per_step}) == len(per_step)


def test_joint_jitter_ramps_over_the_horizon_on_arm_joints(robot):
    c = chunk()
    acts, _ = cofree.candidate_actions(robot, c, seq=9, mode="joint", candidates=5, jitter=JIT)
    off = acts[3:] - acts[0]
    assert np.all(off[:, :, 12:] == 0.0)
    ramp = (np.arange(16) + 1) / 16
    np.testing.assert_allclose(off[:, :, :12], off[:, -1:, :12] * ramp[None, :, None], atol=1e-15)
    assert np.all(np.abs(off[:, -1, :12]) <= JIT["joint"])


def test_the_jitter_is_seeded_by_seq_and_seed(robot):
    c = chunk()
    a, _ = cofree.candidate_actions(robot, c, seq=4, jitter=JIT)
    b, _ = cofree.candidate_actions(robot, c, seq=4, jitter=JIT)
    np.testing.assert_array_equal(a, b)
    other, _ = cofree.candidate_actions(robot, c, seq=5, jitter=JIT)
    assert not np.array_equal(a[3:], other[3:])
    np.testing.assert_array_equal(a[:3], other[:3])
    reseeded, _ = cofree.candidate_actions(robot, c, seq=4, jitter={**JIT, "seed": 8})
    assert not np.array_equal(a[3:], reseeded[3:])


def test_the_logs_pick_a_candidate_by_its_source(robot):
    c = chunk()
    acts, _ = cofree.candidate_actions(robot, c, seq=3, k=2, candidates=16, jitter=JIT)
    np.testing.assert_array_equal(L.candidate_actions(c, 2, 16, "beam", 2, 3, JIT), acts[2])
    np.testing.assert_array_equal(L.candidate_actions(c, 2, 16, "jitter", 4, 3, JIT), acts[3 + 4])
    assert np.isnan(L.candidate_actions(c, 2, 16, "refined", None, 3, JIT)).all()


def test_the_pipeline_evaluates_the_same_sources(robot):
    p = cofree.Pipeline(robot, config={"candidates": 6})
    q = np.zeros(robot.dof)
    q[12:] = 0.02
    c = chunk(b=2) * 0.1
    out = p.step(0.0, q, {"seq": 1, "stamp": 0.0, "actions": c})
    logged = [(x["source"]["kind"], x["source"].get("index")) for x in out["decision"]["candidates"]]
    _, src = cofree.candidate_actions(robot, c, seq=1, candidates=6)
    assert logged[: len(src)] == src


@pytest.mark.parametrize(
    "kwargs",
    [
        {"actions": np.zeros((16, 13))},
        {"actions": np.zeros((0, 16, 14))},
        {"actions": np.zeros((16, 14)), "mode": "polar"},
        {"actions": np.zeros((16, 14)), "jitter": {"nope": 1}},
        {"actions": np.full((16, 14), np.nan)},
    ],
)
def test_bad_input_is_refused(robot, kwargs):
    with pytest.raises(ValueError):
        cofree.candidate_actions(robot, seq=0, **kwargs)
