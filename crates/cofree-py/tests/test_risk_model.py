"""`cofree.RiskModel`: the daemon's Rust inference (ort) on the shipped model, against Python
onnxruntime on the data set's observation layout, and its error handling."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import cofree
from cofree import tasks as T

ort = pytest.importorskip("onnxruntime", reason="the test extra installs onnxruntime")

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "models" / "risk_estimator.onnx"


@pytest.fixture(scope="module")
def model() -> cofree.RiskModel:
    return cofree.RiskModel(str(MODEL))


def _states(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    robot = cofree.Robot.default()
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, (n, robot.dof))
    return robot, q, rng


def _reference(meta: dict, robot: cofree.Robot, q: np.ndarray, z: np.ndarray, chunks: np.ndarray) -> dict:
    """Python onnxruntime on `obs` built as `cofree.datagen` builds it."""
    pq = T.pose_to_pq(robot.fk(q)[0])  # (2, 7) xyz + quaternion xyzw
    obs = np.concatenate([z, pq.reshape(14), q[12:14]]).astype(np.float32)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s = ort.InferenceSession(str(MODEL), so, providers=["CPUExecutionProvider"])
    n = chunks.shape[0]
    out = s.run(
        ["risk", "d_min_mm", "ttc_s"],
        {"obs": np.repeat(obs[None], n, 0), "actions": chunks.astype(np.float32)},
    )
    return dict(zip(["risk", "d_min_mm", "ttc_s"], out))


def test_rust_inference_matches_python_onnxruntime(model):
    meta = model.metadata
    robot, qs, rng = _states(8)
    worst = 0.0
    for q in qs:
        z = rng.normal(0, 0.5, meta["z_dim"])
        chunks = rng.normal(0, 0.004, (16, meta["horizon"], 14))
        got = model.predict(q, q[12:14], z, chunks)
        want = _reference(meta, robot, q, z, chunks)
        for k in ("risk", "d_min_mm", "ttc_s"):
            assert got[k].shape == (16,)
            worst = max(worst, float(np.max(np.abs(got[k] - want[k]))))
    assert worst <= 1e-5, worst


def test_predict_accepts_arm_joints_and_single_chunks(model):
    meta = model.metadata
    _, qs, rng = _states(1)
    q = qs[0]
    z = np.zeros(meta["z_dim"])
    chunk = rng.normal(0, 0.004, (meta["horizon"], 14))
    a = model.predict(q, q[12:14], z, chunk)
    b = model.predict(np.concatenate([q[:12]]), q[12:14], z, chunk[None])
    assert a["risk"].shape == (1,) and np.array_equal(a["risk"], b["risk"])
    tau_up, tau_down = model.thresholds
    assert 0.0 <= tau_down <= tau_up <= 1.0


def test_bad_inputs_raise(model):
    meta = model.metadata
    q = np.zeros(14)
    z = np.zeros(meta["z_dim"])
    chunk = np.zeros((meta["horizon"], 14))
    with pytest.raises(ValueError, match="z"):
        model.predict(q, [0.02, 0.02], z[:-1], chunk)
    with pytest.raises(ValueError, match="chunks"):
        model.predict(q, [0.02, 0.02], z, chunk[:, :7])
    bad = chunk.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        model.predict(q, [0.02, 0.02], z, bad)


def test_corrupt_or_mismatched_model_fails_at_load(tmp_path):
    data = bytearray(MODEL.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "m.onnx").write_bytes(bytes(data))
    shutil.copy(MODEL.with_suffix(".json"), tmp_path / "m.json")
    with pytest.raises(ValueError, match="does not match its metadata"):
        cofree.RiskModel(str(tmp_path / "m.onnx"))
    with pytest.raises(FileNotFoundError):
        cofree.RiskModel(str(tmp_path / "missing.onnx"))
    meta = json.loads(MODEL.with_suffix(".json").read_text())
    meta["self_test"]["ttc_s"][0] += 0.5
    shutil.copy(MODEL, tmp_path / "s.onnx")
    (tmp_path / "s.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="self-test failed"):
        cofree.RiskModel(str(tmp_path / "s.onnx"))
