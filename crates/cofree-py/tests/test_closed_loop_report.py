"""The closed-loop benchmark's statistics (`benchmarks/closed_loop/report.py`) and its
policy beams, on constructed inputs."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
BENCH = REPO / "benchmarks"
pytestmark = pytest.mark.skipif(
    not (BENCH / "closed_loop").is_dir(), reason="benchmarks not in this checkout"
)
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))


def _episode(task, trial, profile, variant, outcome, seed=0):
    return {
        "seed": seed,
        "task": task,
        "trial": trial,
        "profile": profile,
        "variant": variant,
        "collision": outcome == "collision",
        "success": outcome == "success",
        "task_success": outcome == "success",
        "end": "timeout" if outcome == "timeout" else ("collision" if outcome == "collision" else "finished"),
        "cycles": 100,
        "blocked_cycles": 30 if variant != "vanilla" and outcome == "timeout" else 0,
        "blocks": 1 if variant != "vanilla" else 0,
        "resumes": 0,
        "recovered": False,
        "reasons": {},
    }


def test_intervals_and_transitions():
    from closed_loop import report

    eps = []
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        for trial in range(20):
            van = "collision" if rng.random() < 0.5 else "success"
            full = "timeout" if van == "collision" else "success"
            eps.append(_episode("pour_beans", trial, "precise", "vanilla", van, seed))
            eps.append(_episode("pour_beans", trial, "precise", "full", full, seed))
    res = report.aggregate(eps, ["pour_beans"], ["precise"], ["vanilla", "full"])
    v, f = res["vanilla"], res["full"]
    # the intervals hold the point estimates; the full variant never collides here
    assert v["avg_cr_ci"][0] <= v["avg_cr"] <= v["avg_cr_ci"][1]
    assert f["avg_cr_ci"] == [0.0, 0.0]
    assert f["cr_reduction_ci"] == [1.0, 1.0]
    # success is the same in both: the paired difference is exactly zero
    assert f["sr_diff_ci"] == [0.0, 0.0]
    tr = f["transitions"]["pour_beans"]
    n_col = sum(e["collision"] for e in eps if e["variant"] == "vanilla")
    assert tr == {"collision -> timeout": n_col, "success -> success": 40 - n_col}
    assert f["transitions"]["all"] == tr
    assert f["per_task"]["pour_beans"]["timeouts"] == pytest.approx(n_col / 40)
    md = report.markdown(
        res,
        ["pour_beans"],
        ["precise"],
        ["vanilla", "full"],
        {
            "trials": 20,
            "episodes": len(eps),
            "seed": [0, 1],
            "workers": 1,
            "wall_s": 0.0,
            "model": "m",
            "pipeline_config": None,
            "pipeline_objects": "smaller",
            "object_scale": 0.6,
        },
    )
    assert "collision -> timeout" in md and "95 % CI" in md


def test_beams_come_from_their_own_error_draws():
    import cofree

    from closed_loop import profiles as P
    from closed_loop import sim as S

    robot = cofree.Robot.default()
    cfg = S.SimConfig(model=None, beams=3)
    scn = S.make_scenario(robot, "pour_beans", 0, 0, cfg)
    w = S.DG.z_projection(64)
    _, policy, world, _ = S.episode_setup(scn, P.PROFILES[4], 4, cfg, w)
    q = scn.motion.q[0]
    world.reset(q)
    chunk = policy.publish(0, world.tcp, q[12:14], world.tracker)
    a = np.asarray(chunk["actions"])
    assert a.shape == (3, S.HORIZON, 14)
    assert not np.allclose(a[0], a[1]) and not np.allclose(a[1], a[2])
    # the nominal plan does not depend on the beam count
    _, single, world1, _ = S.episode_setup(scn, P.PROFILES[4], 4, S.SimConfig(model=None), w)
    world1.reset(q)
    one = np.asarray(single.publish(0, world1.tcp, q[12:14], world1.tracker)["actions"])
    np.testing.assert_array_equal(one, a[0])
