"""The closed-loop simulation benchmark (`benchmarks/closed_loop.py`), tiny version: JSON
structure, metric ranges, and determinism across worker counts."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
SCRIPT = REPO / "benchmarks" / "closed_loop.py"
MODEL = REPO / "models" / "risk_estimator.onnx"

pytestmark = pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/closed_loop.py not in this checkout")

TASKS = "nest_cups"
VARIANTS = "vanilla,full"


def _model_loads() -> bool:
    """The shipped estimator loads (else the benchmark is exercised with the geometric one;
    test_risk_model.py is where a broken model fails)."""
    if not MODEL.exists():
        return False
    try:
        import cofree

        cofree.RiskModel(str(MODEL))
        return True
    except Exception as e:  # noqa: BLE001
        warnings.warn(f"{MODEL} does not load ({e}); using the geometric estimator", stacklevel=1)
        return False


def _run(out: Path, workers: int) -> dict:
    args = [
        sys.executable,
        str(SCRIPT),
        "--out",
        str(out),
        "--trials",
        "2",
        "--workers",
        str(workers),
        "--tasks",
        TASKS,
        "--profiles",
        "precise",
        "--variants",
        VARIANTS,
        "--no-progress",
    ]
    if not _model_loads():
        args += ["--model", "geometric"]
    proc = subprocess.run(args, check=False, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "closed_loop.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, Path]:
    a = tmp_path_factory.mktemp("cl1")
    b = tmp_path_factory.mktemp("cl2")
    return _run(a, 1), _run(b, 2), a


def test_structure_and_ranges(runs: tuple[dict, dict, Path]) -> None:
    doc, _, out = runs
    assert set(doc) == {"meta", "variants"}
    assert doc["meta"]["trials"] == 2
    assert doc["meta"]["episodes"] == 2 * 2
    assert set(doc["variants"]) == set(VARIANTS.split(","))
    for name, v in doc["variants"].items():
        for key in ("avg_cr", "avg_sr", "blocked_steps", "recovery_success", "tasks"):
            assert key in v
        rates = ("recovery_success", "recovery_resumed_no_collision", "recovery_resumed")
        for key in ("avg_cr", "avg_sr", "blocked_steps", *rates):
            if v[key] is not None:
                assert 0.0 <= v[key] <= 1.0, (name, key, v[key])
        if v["recovery_resumed"] is not None:
            # each is a subset of the next
            assert v["recovery_success"] <= v["recovery_resumed_no_collision"] <= v["recovery_resumed"]
        assert v["avg_cr"] is not None and v["avg_sr"] is not None
        if name == "vanilla":
            assert v["blocked_steps"] is None and v["recovery_success"] is None
        else:
            assert v["blocked_steps"] is not None
        cell = v["tasks"][TASKS]["precise"]
        assert cell["trials"] == 2
        assert 0.0 <= cell["cr"] <= 1.0 and 0.0 <= cell["sr"] <= 1.0
        assert cell["cr"] + cell["sr"] <= 1.0 + 1e-9  # a collided trial never succeeds
    assert (out / "closed_loop.md").read_text().startswith("# Closed-loop")
    episodes = json.loads((out / "closed_loop_episodes.json").read_text())
    assert len(episodes) == 4
    assert {e["variant"] for e in episodes} == set(VARIANTS.split(","))


def test_deterministic_across_workers(runs: tuple[dict, dict, Path]) -> None:
    one, two, _ = runs
    assert one["variants"] == two["variants"]
    assert one["meta"]["scenes"] == two["meta"]["scenes"]


def _wrist_episode(damping: float | None) -> tuple[dict, int]:
    """Trial 0 of `nest_cups` (seed 0), precise policy, vanilla, geometric estimator: the
    inner cup's arm passes close to its wrist singularity (joint 5 near 0). With IK damping
    `damping` (None: the pipeline's default); returns the episode and the number of cycles
    a wrist joint (4 or 6) of either arm spent within 0.01 rad of its stop."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import cofree

    from closed_loop import sim
    from closed_loop.profiles import PROFILES, profile_by_name
    from closed_loop.scenario import SimConfig, make_scenario

    config = None
    if damping is not None:
        # the pipeline's own trajectory settings, but for the damping
        config = {"trajectory": {"ik": {"damping": damping}}}
    cfg = SimConfig(seed=0, model=None, pipeline_config=config, model_thresholds=False)
    robot = cofree.Robot.default()
    scn = make_scenario(robot, "nest_cups", 0, 0, cfg)
    index = [p.name for p in PROFILES].index("precise")
    lo, hi = robot.lower, robot.upper
    at_stop = 0

    def record(t, q, arrived, out, world) -> None:
        nonlocal at_stop
        at_stop += any(q[d] <= lo[d] + 0.01 or q[d] >= hi[d] - 0.01 for d in (3, 5, 9, 11))

    ep = sim.run_episode(
        scn,
        profile_by_name("precise"),
        index,
        "vanilla",
        cfg,
        robot,
        sim.DG.z_projection(64),
        recorder=record,
    )
    return ep, at_stop


def test_wrist_singularity_does_not_wind_joint_4_into_its_stop() -> None:
    # a lightly damped IK answers the turn the wrist cannot make near its singularity by
    # spinning joints 4 and 6 apart, chunk after chunk, until joint 4 sits at its stop and
    # the arm no longer follows the policy: the task times out
    light, stuck = _wrist_episode(0.01)
    assert light["end"] == "timeout" and stuck > 100, (light["end"], stuck)
    # the pipeline's damping leaves that part of the turn as lag, and the task completes
    ep, at_stop = _wrist_episode(None)
    assert ep["success"], ep
    assert at_stop == 0, at_stop


def _pour_episode(lag_position: float | None) -> dict:
    """Trial 4 of `pour_beans` (seed 0, skewed profile) under the full pipeline with the
    geometric estimator, with the IK lag tolerance `lag_position` (None: the pipeline's)."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import cofree

    from closed_loop import sim
    from closed_loop.profiles import PROFILES, profile_by_name
    from closed_loop.scenario import SimConfig, make_scenario

    config = None if lag_position is None else {"trajectory": {"lag_position": lag_position}}
    cfg = SimConfig(seed=0, model=None, pipeline_config=config, model_thresholds=False)
    robot = cofree.Robot.default()
    scn = make_scenario(robot, "pour_beans", 4, 0, cfg)
    index = [p.name for p in PROFILES].index("skewed")
    return sim.run_episode(scn, profile_by_name("skewed"), index, "full", cfg, robot, sim.DG.z_projection(64))


def test_tracking_lag_of_a_pour_is_not_a_block() -> None:
    # the pour's tilt asks for more than the joint speed limits give: the IK, solving within
    # them, lags the chunk's poses by 5-8 cm. At a 5 cm tolerance every candidate is
    # infeasible, the gate holds and stalls, and the pour times out
    strict = _pour_episode(0.05)
    assert not strict["success"], strict
    assert strict["reasons"].get("infeasible", 0) > 100 and strict["reasons"].get("stalled", 0) > 0, strict
    # the commanded (lagging) joint motion is what the geometry checks, within every joint
    # limit: at the pipeline's tolerance the pour goes on and succeeds
    ep = _pour_episode(None)
    assert ep["success"], ep
    assert ep["reasons"].get("infeasible", 0) == 0, ep["reasons"]


def _pen_cap_episode(trial: int, profile: str, join: bool) -> dict:
    """Trial `trial` of `remove_pen_cap` (seed 0) under the full pipeline with declared
    objects, 4 beams, the closed-loop estimator and the task's benchmark thresholds, with
    the sliding join of joined objects on or off."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import cofree

    from closed_loop import sim
    from closed_loop.profiles import PROFILES, profile_by_name
    from closed_loop.scenario import SimConfig, make_scenario

    config = {
        "gate": {"per_task": {"3": {"tau_up": 0.35, "tau_down": 0.14, "k_resume": 5, "d_hard": 0.002}}},
        "join": {"enabled": join},
    }
    cfg = SimConfig(
        seed=0,
        model=str(REPO / "models" / "closed_loop" / "risk_estimator.onnx"),
        pipeline_config=config,
        model_thresholds=False,
        pipeline_objects="declared",
        beams=4,
    )
    robot = cofree.Robot.default()
    scn = make_scenario(robot, "remove_pen_cap", trial, 0, cfg)
    index = [p.name for p in PROFILES].index(profile)
    return sim.run_episode(scn, profile_by_name(profile), index, "full", cfg, robot, sim.DG.z_projection(64))


@pytest.mark.parametrize(("trial", "profile"), [(0, "skewed"), (4, "laggy")])
def test_the_sliding_join_keeps_a_cap_on_its_pen_axis(trial: int, profile: str) -> None:
    # the cap and the pen are declared joined, so their contact is allowed and unchecked;
    # the policy drifts the cap across the pen's axis while it pulls, and the cap jams
    # sideways on the pen (the world's contact of the two objects)
    free = _pen_cap_episode(trial, profile, join=False)
    assert free["collision"] and free["contact_pair"] == ["left_object", "right_object"], free
    # bound to slide along the axis, the same pull takes the cap off
    held = _pen_cap_episode(trial, profile, join=True)
    assert held["success"] and not held["collision"], held
