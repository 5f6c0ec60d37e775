"""The MuJoCo contact judge of the closed-loop world (`benchmarks/closed_loop/mujoco_world.py`):
its frames against cofree's kinematics, its verdicts against ours, the exactness of its swept
check, and its place in `TrueWorld` and the report."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import cofree
from cofree import datagen as DG
from cofree import tasks as T

REPO = Path(__file__).resolve().parents[3]
BENCH = REPO / "benchmarks"
pytestmark = pytest.mark.skipif(
    not (BENCH / "closed_loop" / "mujoco_world.py").is_file(), reason="benchmarks not in this checkout"
)
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

#: Joints at zero, jaws open: the arms stand apart (12 mm between link2 and link5 of an arm).
HOME = np.concatenate([np.zeros(12), [0.035, 0.035]])
#: The arms driven into each other (cofree: 56 mm of penetration, left palm in right wrist).
CRASH = np.array([-1.24, 2.46, -1.99, 0, 0, 0, 0.23, 1.64, -0.45, 0, 0, 0, 0.035, 0.035])


@pytest.fixture(scope="module")
def mw():
    from closed_loop import mujoco_world

    return mujoco_world


@pytest.fixture(scope="module")
def judge(mw):
    j = mw.MujocoJudge(primitives=True)
    j.set_attachments({"left": None, "right": None}, cofree.Robot.default().pairs)
    return j


def _offsets(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {arm: T.pose(T.exp_so3(rng.normal(0, 0.01, 3)), rng.uniform(-0.005, 0.005, 3)) for arm in T.ARMS}


def test_frames_match_cofree_link_poses(mw):
    rng = np.random.default_rng(0)
    offsets = _offsets(rng)
    j = mw.MujocoJudge(base_offsets=offsets)
    robot = cofree.Robot.default()
    for arm, off in offsets.items():
        robot.set_base_offset(arm, off)
    names = robot.link_names
    for q in rng.uniform(robot.lower, robot.upper, (30, robot.dof)):
        lp = robot.link_poses(q)[0]
        fr = j.frames(q)
        for i, n in enumerate(names):
            np.testing.assert_allclose(fr[n], lp[i], atol=1e-9, err_msg=n)


def test_primitives_in_mujoco_match_cofree(judge):
    """MuJoCo on our own primitives gives cofree's minimum distance (an independent check of
    the pairs and of our geometry)."""
    robot = cofree.Robot.default()
    rng = np.random.default_rng(1)
    qs = rng.uniform(robot.lower, robot.upper, (40, robot.dof))
    ours = robot.min_distance(qs, threads=1)
    for q, d in zip(qs, ours):
        theirs = min(judge.distances(q, geoms="primitives").values())
        if d > 0:
            assert theirs == pytest.approx(d, abs=1e-9)
        else:
            assert theirs <= 1e-9


def test_clear_contact_for_both_judges(judge):
    robot = cofree.Robot.default()
    assert robot.min_distance(CRASH)[0] < -0.02
    v = judge.check(CRASH, CRASH)
    assert v.contact and v.min_dist < 0.0
    assert {v.pair[0].split("_")[0], v.pair[1].split("_")[0]} == {"left", "right"}
    # the swept motion from the home pose into the crash: both judges see it
    lab = robot.label(HOME, CRASH[None, None], mode="joint", enforce_velocity=False, contact="none")
    assert bool(lab["contact"][0])
    assert judge.check(HOME, CRASH).contact


def test_far_apart_is_no_contact(judge):
    robot = cofree.Robot.default()
    q1 = HOME.copy()
    q1[[0, 6]] = [0.3, -0.3]  # both arms turn outwards
    lab = robot.label(HOME, q1[None, None], mode="joint", enforce_velocity=False, contact="none")
    assert not bool(lab["contact"][0])
    v = judge.check(HOME, q1)
    assert not v.contact and v.min_dist > 0.0
    assert v.substeps > 10


def test_our_primitives_hold_every_mesh_triangle(mw, judge):
    """Every vendor mesh triangle, not only every vertex, lies inside our primitives
    (`urdf/gen_piper_dual.py` grows the fit until it does): random points on every triangle
    are inside. Where the mesh comes closest to our surface (link5's joint-6 housing, which
    long triangles once left by 13 mm), a 2 mm sphere touching the mesh is contact for
    MuJoCo and for us."""
    pro = mw.protrusion("parts", samples=16)
    assert all(p["vertices"] <= 0.0 for p in pro.values()), pro
    assert all(p["surface"] <= 0.0 for p in pro.values()), {k: p["surface"] for k, p in pro.items()}
    robot = cofree.Robot.default()
    lp = robot.link_poses(HOME)[0]
    names = robot.link_names
    point = lp[names.index("left_link5")] @ np.append(pro["link5"]["surface_point"], 1.0)
    tcp = robot.fk(HOME)[0][1]
    grasp = np.linalg.inv(tcp) @ T.pose(None, point[:3])
    robot.attach("right", "sphere", [0.002], grasp)
    assert robot.min_distance(HOME)[0] < 0.0
    j = mw.MujocoJudge()
    j.set_attachments({"left": None, "right": ("sphere", (0.002,), grasp)}, robot.pairs)
    d = j.distances(HOME)
    assert d[("left_link5", "right_object")] < 0.0
    assert j.check(HOME, HOME).contact


def test_mujoco_distance_not_below_ours_beyond_protrusion(mw, judge):
    """Per pair, MuJoCo's distance is at least ours minus how far the two links' meshes (and
    part hulls) stick out of our primitives."""
    pro = mw.protrusion("parts", samples=4)
    out = {k: max(0.0, v["surface"], v["hull"]) for k, v in pro.items()}
    robot = cofree.Robot.default()
    rng = np.random.default_rng(2)
    for q in rng.uniform(robot.lower, robot.upper, (25, robot.dof)):
        mj = judge.distances(q)
        ours = judge.distances(q, geoms="primitives")
        for pair, d in mj.items():
            if ours[pair] >= 0.25:
                continue
            slack = sum(out.get(n.split("_", 1)[1], 0.0) for n in pair) + 5e-4
            assert d >= ours[pair] - slack, (pair, d, ours[pair])


def test_swept_check_equals_brute_force(mw):
    j = mw.MujocoJudge(hull="mesh")
    robot = cofree.Robot.default()
    robot.attach("left", "box", [0.04, 0.05, 0.12], np.eye(4))
    j.set_attachments({"left": ("box", (0.04, 0.05, 0.12), np.eye(4)), "right": None}, robot.pairs)
    rng = np.random.default_rng(3)
    contacts = 0
    for _ in range(20):
        q0 = rng.uniform(robot.lower, robot.upper)
        q1 = np.clip(q0 + rng.normal(0, 0.05, robot.dof), robot.lower, robot.upper)
        v = j.check(q0, q1)
        best, hit = math.inf, False
        for k in range(v.substeps + 1):
            d = min(j.distances(q0 + k / v.substeps * (q1 - q0), geoms="hull").values())
            best = min(best, d)
            if d <= 0.0:
                hit = True
                break
        contacts += hit
        assert v.contact == hit
        if not hit and best < j.near:
            assert v.min_dist == pytest.approx(best, abs=1e-12)
    assert 0 < contacts < 20


def test_allowed_contact_drops_finger_object_pairs(mw):
    robot = cofree.Robot.default()
    robot.attach("right", "sphere", [0.01], np.eye(4))
    j = mw.MujocoJudge()
    j.set_attachments({"left": None, "right": ("sphere", (0.01,), np.eye(4))}, robot.pairs)
    assert ("left_link7", "right_object") in j.pairs
    pid = j._tables["mesh"][2]
    mask = j._judged((True, False))
    dropped = {j.pairs[i] for i in set(pid[~mask])}
    assert dropped == {("left_link7", "right_object"), ("left_link8", "right_object")}


def test_true_world_counts_both_judges():
    from closed_loop import profiles as P
    from closed_loop import sim as S

    robot = cofree.Robot.default()
    w = DG.z_projection(64)
    cfg = S.SimConfig(seed=0, model=None, judge="mujoco")
    scn = S.make_scenario(robot, "nest_cups", 0, 0, cfg)
    rec = S.run_episode(scn, P.PROFILES[0], 0, "vanilla", cfg, robot, w)
    n = rec["judge_counts"]
    assert rec["judge"] == "mujoco" and n["cycles"] == rec["cycles"]
    assert n["both"] + n["mujoco_only"] + n["cofree_only"] <= n["cycles"]
    assert rec["collision"] == (n["both"] + n["mujoco_only"] > 0)
    assert math.isfinite(rec["mujoco_min_clearance_mm"])
    base = S.run_episode(scn, P.PROFILES[0], 0, "vanilla", S.SimConfig(seed=0, model=None), robot, w)
    assert "judge_counts" not in base
    with pytest.raises(ValueError):
        S.TrueWorld(scn.scene, judge="bullet")


def test_report_judge_section():
    from closed_loop import report

    def ep(task, variant, counts):
        return {
            "seed": 0,
            "task": task,
            "trial": 0,
            "profile": "precise",
            "variant": variant,
            "collision": counts["both"] + counts["mujoco_only"] > 0,
            "success": False,
            "task_success": False,
            "end": "finished",
            "cycles": counts["cycles"],
            "blocked_cycles": 0,
            "blocks": 0,
            "resumes": 0,
            "recovered": False,
            "reasons": {},
            "judge_counts": counts,
        }

    eps = [
        ep("nest_cups", "vanilla", {"cycles": 100, "both": 1, "mujoco_only": 0, "cofree_only": 3}),
        ep("pour_beans", "vanilla", {"cycles": 100, "both": 0, "mujoco_only": 1, "cofree_only": 0}),
        ep("pour_beans", "vanilla", {"cycles": 200, "both": 0, "mujoco_only": 0, "cofree_only": 0}),
    ]
    j = report.judges(eps, ["pour_beans", "nest_cups"], ["vanilla"])["vanilla"]
    assert j["all"]["cycles"] == 400 and j["all"]["disagree_cycles"] == pytest.approx(4 / 400)
    assert j["all"]["disagree_episodes"] == pytest.approx(2 / 3)
    assert j["pour_beans"]["mujoco_only_episodes"] == pytest.approx(0.5)
    assert j["nest_cups"]["cofree_only_episodes"] == 1.0
    res = report.aggregate(eps, ["pour_beans", "nest_cups"], ["precise"], ["vanilla"])
    assert "judge" in res["vanilla"]
    meta = {
        "trials": 1,
        "episodes": 3,
        "seed": 0,
        "workers": 1,
        "wall_s": 1.0,
        "model": "geometric",
        "pipeline_config": None,
        "pipeline_objects": "smaller",
        "object_scale": 0.6,
    }
    md = report.markdown(res, ["pour_beans", "nest_cups"], ["precise"], ["vanilla"], meta)
    assert "Contact judges" in md
