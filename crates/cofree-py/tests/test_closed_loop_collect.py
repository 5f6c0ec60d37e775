"""The closed-loop fine-tuning data (`benchmarks/closed_loop/collect.py`): candidates rebuilt
from the rollout reproduce the risks the pipeline logged, the labels are those of the true
robot, and the data set is a loadable `cofree-datagen`-format directory split by scene."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
BENCH = REPO / "benchmarks"
MODEL = REPO / "models" / "risk_estimator.onnx"

pytestmark = pytest.mark.skipif(
    not (BENCH / "closed_loop" / "collect.py").exists(), reason="benchmarks/closed_loop not in this checkout"
)


@pytest.fixture(scope="module")
def unit():
    sys.path.insert(0, str(BENCH))
    import cofree

    from closed_loop import collect as C
    from closed_loop import sim as S
    from closed_loop.profiles import PROFILES

    try:
        cofree.RiskModel(str(MODEL))
    except Exception as e:  # noqa: BLE001 - test_risk_model.py is where a broken model fails
        pytest.skip(f"{MODEL} does not load: {e}")
    cfg = S.SimConfig(seed=1000, model=str(MODEL), time_factor=0.5, time_margin_s=0.0)
    cc = C.CollectConfig(seed=1000, variants=("full",), far_keep=1.0)
    robot = C.nominal_robot()
    scn = S.make_scenario(robot, "pour_beans", 0, cfg.seed, cfg)
    pipe_cfg = cofree.Pipeline(S.pipeline_robot(scn, cfg), config=None, variant="full").config
    rec = C.Recorder(pipe_cfg, traj_id=0, task_id=0, rng=np.random.default_rng(0), cc=cc)

    def recorder(t, q, arrived, out, world):
        rec(t, q, arrived, out, world)

    S.run_episode(scn, PROFILES[3], 3, "full", cfg, robot, S.DG.z_projection(64), recorder=recorder)
    return C, S, rec.arrays(), cc


def test_rebuilt_candidates_reproduce_the_logged_risk(unit):
    import cofree

    _, _, a, _ = unit
    assert a is not None and len(a["q0"]) > 100
    rm = cofree.RiskModel(str(MODEL))
    # risk 1 is the pipeline's geometric floor (infeasible or touching on its own model),
    # not the estimator's output
    scored = np.where(a["logged_risk"] < 1.0)[0]
    assert len(scored) > 100
    idx = scored[np.linspace(0, len(scored) - 1, 96).astype(int)]
    for i in idx:
        q = a["q0"][i].astype(np.float64)
        r = rm.predict(q, q[12:14], a["z"][i], a["actions"][i][None].astype(np.float64))["risk"][0]
        assert abs(r - float(a["logged_risk"][i])) < 2e-5, (i, r, a["logged_risk"][i])


def test_labels_are_the_true_robots(unit):
    C, S, a, _ = unit
    # the observation's tool poses are the nominal model's FK of the reference state
    ee, _ = __import__("cofree").logs.obs_rows(C.nominal_robot(), a["q0"][:5].astype(np.float64), a["z"][:5])
    assert np.allclose(ee, a["ee"][:5], atol=1e-5)
    assert set(np.unique(a["contact"])) <= {0, 1}
    assert np.all(a["contact"] <= a["collision"])
    assert np.all((a["d_min_mm"] <= 0) | (a["contact"] == 0))
    assert a["step_min_dist"].shape[1:] == (S.HORIZON,)


def test_dataset_layout_and_split(unit, tmp_path):
    C, _, a, cc = unit
    units = [{"task": "pour_beans", "trial": i, "arrays": a, "episodes": []} for i in range(10)]
    m = C.write_dataset(units, tmp_path, cc, {"note": "test"})
    assert m["samples"] == 10 * len(a["q0"])
    assert [m["splits"][s]["trajectories"] for s in C.SPLITS] == [8, 1, 1]
    y = np.load(tmp_path / "train" / "contact.npy", mmap_mode="r")
    assert len(y) == 8 * len(a["q0"])
    for k in C.KEYS:
        assert np.load(tmp_path / "train" / f"{k}.npy", mmap_mode="r").shape[0] == len(y), k
    assert json.loads((tmp_path / "manifest.json").read_text())["manifest_sha256"] == m["manifest_sha256"]
    assert (tmp_path / "test" / "evidence.npy").exists()
    # the split depends only on (task, trial) and the seed
    assert [C._split_of("pour_beans", i, cc.seed) for i in range(20)] == [
        C._split_of("pour_beans", i, cc.seed) for i in range(20)
    ]
