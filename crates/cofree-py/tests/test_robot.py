"""The `cofree.Robot` API: shapes, units, validation, and agreement with the core."""

from pathlib import Path

import numpy as np
import pytest

import cofree

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def robot():
    return cofree.Robot.default()


def mid(robot):
    return (robot.lower + robot.upper) / 2


def test_properties(robot):
    assert robot.dof == 14
    assert robot.joint_names[0] == "left_joint1"
    assert robot.joint_names[6] == "right_joint1"
    assert robot.joint_names[12:] == ["left_joint7", "right_joint7"]
    assert robot.lower.shape == (14,) and np.all(robot.lower < robot.upper)
    assert robot.upper[0] == pytest.approx(2.618)


def test_loads_the_shipped_files_like_default(robot):
    r = cofree.Robot(ROOT / "urdf/piper_dual.urdf", ROOT / "urdf/piper_dual.srdf")
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (50, 14))
    np.testing.assert_allclose(r.min_distance(q), robot.min_distance(q))
    assert r.pairs == robot.pairs


def test_explicit_arms(robot):
    r = cofree.Robot(
        ROOT / "urdf/piper_dual.urdf",
        ROOT / "urdf/piper_dual.srdf",
        left=("left_base_link", "left_link6"),
        right=("right_base_link", "right_link6"),
    )
    q = mid(robot)
    flange = r.fk(q)[0, 0]
    tcp = robot.fk(q)[0, 0]
    # the tool frame sits 0.1 m along the flange's z axis
    np.testing.assert_allclose(tcp[:3, 3], flange[:3, 3] + 0.1 * flange[:3, 2], atol=1e-9)


def test_fk_shapes(robot):
    q = mid(robot)
    assert robot.fk(q).shape == (1, 2, 4, 4)
    assert robot.fk(np.stack([q] * 5)).shape == (5, 2, 4, 4)
    T = robot.fk(q)[0, 0]
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    # the left arm is mounted at y = +0.3 m
    assert T[1, 3] > 0.1


def test_min_distance_and_clearance_agree(robot):
    q = np.random.default_rng(1).uniform(robot.lower, robot.upper, (64, 14))
    d = robot.min_distance(q)
    c = robot.clearance(q)
    np.testing.assert_allclose(c["distance"], d)
    assert len(c["pair"]) == 64 and c["witness"].shape == (64, 2, 3) and c["normal"].shape == (64, 3)
    sep = d > 1e-6
    gap = np.linalg.norm(c["witness"][:, 1] - c["witness"][:, 0], axis=1)
    np.testing.assert_allclose(gap[sep], d[sep], atol=1e-6)
    assert np.all(d >= -0.5) and np.all(d < 1.0)


def test_threads_do_not_change_results(robot):
    q = np.random.default_rng(2).uniform(robot.lower, robot.upper, (200, 14))
    np.testing.assert_array_equal(robot.min_distance(q, threads=1), robot.min_distance(q))


def test_attach_detach(robot):
    r = robot.copy()
    q = mid(robot)
    before = r.min_distance(q)[0]
    r.attach("left", "capsule", [0.02, 0.8], np.diag([1.0, 1.0, 1.0, 1.0]))
    assert "left_object" in r.body_names
    assert r.min_distance(q)[0] <= before
    r.detach("left")
    assert "left_object" not in r.body_names
    assert r.min_distance(q)[0] == pytest.approx(before)


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.min_distance(np.zeros(13)),
        lambda r: r.min_distance(np.full(14, np.nan)),
        lambda r: r.fk(np.array(["a"] * 14)),
        lambda r: r.attach("middle", "box", [0.1, 0.1, 0.1]),
        lambda r: r.attach("left", "box", [0.1, 0.1]),
        lambda r: r.attach("left", "box", [0.1, 0.1, 0.1], np.eye(3)),
        lambda r: r.label(np.zeros(14), np.zeros((2, 16, 13))),
        lambda r: r.label(np.zeros(14), np.zeros((2, 16, 14)), mode="polar"),
        lambda r: r.label(np.zeros((3, 14)), np.zeros((2, 16, 14))),
        lambda r: r.label(np.zeros(14), np.zeros((2, 16, 14)), dt=0.0),
    ],
)
def test_bad_input_raises_value_error(robot, call):
    with pytest.raises(ValueError):
        call(robot.copy())


def test_bad_input_names_the_argument(robot):
    with pytest.raises(ValueError, match="chunks"):
        robot.label(np.zeros(14), np.zeros((2, 16, 13)))
    with pytest.raises(ValueError, match="q"):
        robot.min_distance(np.full(14, np.inf))


def test_bad_urdf_names_file(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'></robot>")
    with pytest.raises(ValueError, match=r"broken.urdf"):
        cofree.Robot(bad)
    with pytest.raises(FileNotFoundError):
        cofree.Robot(tmp_path / "missing.urdf")


def test_label_joint_mode(robot):
    rng = np.random.default_rng(3)
    n, h = 64, 16
    span = robot.upper - robot.lower
    q0 = rng.uniform(robot.lower + 0.1 * span, robot.upper - 0.1 * span, (n, 14))
    v = rng.uniform(-1, 1, (n, 14))
    v[:, 12:] = 0
    steps = np.arange(1, h + 1)[None, :, None] / 30.0
    chunks = np.clip(q0[:, None, :] + v[:, None, :] * steps, robot.lower, robot.upper)
    out = robot.label(q0, chunks, mode="joint")
    assert out["collision"].shape == (n,) and out["collision"].dtype == bool
    assert out["step_min_dist"].shape == (n, h)
    assert out["joint_traj"].shape == (n, h, 14)
    np.testing.assert_allclose(out["joint_traj"][:, :, :12], chunks[:, :, :12])
    # per-step minimum = min_distance of each waypoint
    np.testing.assert_allclose(out["step_min_dist"], robot.min_distance(chunks.reshape(-1, 14)).reshape(n, h))
    contact = out["contact"]
    assert np.all(out["d_min_mm"][contact] <= 0)
    assert np.all(out["d_min_mm"][~contact] > 0)
    assert np.all(out["ttc_s"][~contact] == pytest.approx(h / 30.0))
    assert np.all(out["collision"] >= contact)
    # deterministic, also single-threaded
    again = robot.label(q0, chunks, mode="joint", threads=1)
    for k in ("collision", "d_min_mm", "ttc_s", "step_min_dist"):
        np.testing.assert_array_equal(out[k], again[k])


def test_label_cartesian_mode_infeasible_never_safe(robot):
    q0 = mid(robot)
    chunks = np.zeros((2, 16, 14))
    chunks[:, :, 6] = q0[12]
    chunks[:, :, 13] = q0[13]
    chunks[1, 0, 0] = 0.5  # half a metre in one step: no IK solution
    out = robot.label(q0, chunks, mode="cartesian")
    assert out["feasible"].tolist() == [True, False]
    assert out["collision"][1]
    np.testing.assert_allclose(out["joint_traj"][0], np.repeat(q0[None], 16, 0), atol=1e-6)
