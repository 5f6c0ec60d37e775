"""Closed-loop post-training (`cofree.logs`, `cofree.posttrain`) on a real log: the `cofreed`
binary on the simulated PiPERs with an injected collision-protection trip, a Python VLA
stand-in publishing for ~6 s, then ingest, relabel, post-training from the tiny nominal run
of `conftest.trained`, calibration, export and the policy data. Needs the daemon binary and
iceoryx2 (`cofree.vla`); skipped without them."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")
vla = pytest.importorskip("cofree.vla", reason="the vla extra installs iceoryx2")
from cofree.daemon import Daemon  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
DT = 1.0 / 30.0


def _chunk(vl: tuple[float, float], vr: tuple[float, float], jaw: float = 0.02) -> np.ndarray:
    a = np.zeros((16, 14))
    a[:, 0], a[:, 1] = vl[0] * DT, vl[1] * DT
    a[:, 7], a[:, 8] = vr[0] * DT, vr[1] * DT
    a[:, 6] = a[:, 13] = jaw
    return a


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    """A ~6 s daemon run: forward motion, converging tools (blocked, recovered), a 0.6 s
    collision-protection trip on the left arm, then retreat; 3 beams per chunk."""
    tmp = tmp_path_factory.mktemp("cofreed_pt")
    # the trip starts mid-block (blocks of 1 s from the first cycle), so the windows that see
    # it (the 16 cycles before it) mostly lie inside one block and survive the split
    fault = """
[[sim.faults]]
at_s = 2.5
duration_s = 0.6
arm = "left"
faults = { collision = true }
"""
    with Daemon(tmp / "logs", extra=fault, max_duration_s=30.0) as d:
        rng = np.random.default_rng(0)
        t0 = time.monotonic()
        while (el := time.monotonic() - t0) < 6.0:
            if el < 2.0:
                c = _chunk((0.03, 0.0), (0.03, 0.0))
            elif el < 4.0:
                c = _chunk((0.0, -0.12), (0.0, 0.12))
            else:
                c = _chunk((-0.03, 0.05), (-0.03, -0.05))
            beams = np.stack([c, 0.5 * c, c + rng.normal(0, 0.001, c.shape)])
            d.publisher.publish(beams, z=rng.normal(0, 1, 64), stamp=time.monotonic())
            while d.status.receive() is not None:
                pass
            time.sleep(0.1)
        assert d.stop() == 0, d.output
    return tmp / "logs"


@pytest.fixture(scope="module")
def pipeline(log_dir, trained, tmp_path_factory):
    """ingest -> relabel -> post-train (2 epochs) -> calibrate -> export -> policy data."""
    from cofree.logs import RolloutBuffer
    from cofree.posttrain import (
        PostTrainConfig,
        RelabelConfig,
        build_dataset,
        export_policy_data,
        train_calibrate_export,
    )

    tmp = tmp_path_factory.mktemp("posttrain")
    buf = RolloutBuffer(tmp / "buffer")
    added = buf.add(log_dir)
    again = buf.add(log_dir)
    rc = RelabelConfig(block_s=1.0)
    manifest = build_dataset(buf, tmp / "dataset", rc, progress=False, log=lambda *_: None)
    pc = PostTrainConfig(
        data=str(tmp / "dataset"),
        nominal=str(trained["run"]),
        out=str(tmp / "model"),
        epochs=2,
        freeze_epochs=1,
        threads=1,
        progress=False,
    )
    res = train_calibrate_export(pc, latency=False, log=lambda *_: None)
    policy = export_policy_data(
        buf, tmp / "model", tmp / "policy", kappa=5.0, relabel=rc, progress=False, log=lambda *_: None
    )
    return {
        "tmp": tmp,
        "buf": buf,
        "added": added,
        "again": again,
        "manifest": manifest,
        "res": res,
        "policy": policy,
    }


def test_read_rollout_aligns_cycles_and_rebuilds_candidates(log_dir):
    import onnxruntime as ort

    from cofree.logs import read_rollout

    r = read_rollout(log_dir)
    c, k = r.cycles, r.candidates
    assert len(r) > 120 and r.read_errors == []
    assert np.all(np.diff(c["cycle"]) > 0)
    assert c["obs"].shape == (len(r), 80) and c["fb_q"].shape == (len(r), 14)
    assert c["fb_collision"][:, 0].any() and not c["fb_collision"][:, 1].any()
    assert (c["state"] == "normal").any() and len(k["row"]) > 0 and k["chosen"].sum() <= len(r)
    # the rebuilt candidate chunks and observations give the logged risks exactly
    sess = ort.InferenceSession(
        str(ROOT / "models" / "risk_estimator.onnx"), providers=["CPUExecutionProvider"]
    )
    ok = np.isfinite(k["actions"]).all((1, 2)) & k["feasible"] & ~k["contact"]
    assert ok.sum() > 50
    risk = sess.run(
        ["risk"], {"obs": c["obs"][k["row"][ok]].astype(np.float32), "actions": k["actions"][ok]}
    )[0]
    assert np.max(np.abs(risk - k["risk"][ok])) < 1e-5


def test_unfinalized_log_is_read_up_to_the_last_chunk(log_dir, tmp_path):
    from cofree.logs import read_rollout

    f = sorted(log_dir.glob("*.mcap"))[-1]
    data = f.read_bytes()
    cut = tmp_path / f.name
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = read_rollout(cut)
    assert 0 < len(r) < len(read_rollout(log_dir))
    assert r.read_errors  # the truncation is reported, not raised


def test_buffer_deduplicates(pipeline, log_dir):
    assert pipeline["added"]["action"] == "added"
    assert pipeline["again"]["action"] == "skipped"
    assert len(pipeline["buf"]) == 1
    m = json.loads((pipeline["tmp"] / "buffer" / "manifest.json").read_text())
    assert (pipeline["tmp"] / "buffer" / m["rollouts"][0]["shard"]).exists()


def test_relabel_marks_collision_evidence(pipeline):
    from cofree.posttrain import EVIDENCE

    m = pipeline["manifest"]
    assert m["samples"] > 50
    counts = {k: sum(s["evidence_counts"][k] for s in m["splits"].values()) for k in EVIDENCE}
    assert counts["collision_flag"] > 0 and counts["status"] > 0, counts
    ds = pipeline["tmp"] / "dataset"
    ev = np.concatenate([np.load(ds / s / "evidence.npy") for s in ("train", "calib", "test")])
    y = np.concatenate([np.load(ds / s / "contact.npy") for s in ("train", "calib", "test")])
    ttc = np.concatenate([np.load(ds / s / "ttc_s.npy") for s in ("train", "calib", "test")])
    assert np.all((ev > 0) == (y > 0.5))  # every positive says why
    assert np.all(ttc[y > 0.5] <= 16 * DT + 1e-6) and np.allclose(ttc[y < 0.5], 16 * DT, atol=1e-5)
    # blocks, not windows, are split: no block is in two splits
    tids = [set(np.load(ds / s / "traj_id.npy").tolist()) for s in ("train", "calib", "test")]
    assert not (tids[0] & tids[1]) and not (tids[0] & tids[2]) and not (tids[1] & tids[2])


def test_post_training_exports_and_compares(pipeline):
    res = pipeline["res"]
    out = pipeline["tmp"] / "model"
    assert res["train"]["epochs_run"] == 2
    hist = json.loads((out / "history.json").read_text())
    assert hist[0]["encoder_frozen"] and not hist[1]["encoder_frozen"]
    meta = json.loads((out / "estimator.json").read_text())
    assert meta["parity"]["ok"]
    rep = json.loads((out / "posttrain_report.json").read_text())
    assert set(rep["models"]) == {"nominal", "nominal_recalibrated", "posttrained"}
    assert (out / "posttrain_comparison.png").stat().st_size > 0
    cal = json.loads((out / "calibration.json").read_text())
    assert 0 <= cal["tau_down"] <= cal["tau_up"] <= 1


def test_policy_data(pipeline):
    p = pipeline["policy"]
    out = pipeline["tmp"] / "policy"
    assert p["steps"] > 50 and 0 <= p["d_safe"] <= p["steps"]
    cols = json.loads((out / "columns.json").read_text())
    ext = ".parquet" if p["format"] == "parquet" else ".npz"
    if p["format"] == "npz":
        with np.load(out / f"steps{ext}") as z:
            assert set(cols["steps"]) <= set(z.files)
            w, r = z["weight"], z["risk"]
            assert np.allclose(w, np.exp(-5.0 * r)) and z["action"].shape[1] == 16 * 14
            assert np.all(z["safe"] == (r <= p["tau_down"]))
        if p["preference_pairs"]:
            with np.load(out / f"preferences{ext}") as z:
                assert np.all(z["chosen_risk"] < z["rejected_risk"])


def test_cli_help():
    from cofree.posttrain import main

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0


def test_relabel_accepts_joint_chunks(tmp_path):
    """The demo publishes joint-space chunks: measured windows take their actions from the
    measured motion, so its log relabels; chosen windows need Cartesian chunks and find none."""
    from cofree.logs import RolloutBuffer
    from cofree.posttrain import RelabelConfig, build_dataset

    buf = RolloutBuffer(tmp_path / "buffer")
    buf.add(ROOT / "tests" / "data" / "replay" / "demo.mcap")
    r = buf.load(buf.entries[0]["rollout_id"])
    assert r.cycles["has_chunk"].any() and (r.cycles["mode"][r.cycles["has_chunk"]] != 0).all()
    m = build_dataset(buf, tmp_path / "ds", progress=False, log=lambda *a, **k: None)
    assert m["samples"] > 100, m["samples"]
    acts = np.load(tmp_path / "ds" / "train" / "actions.npy")
    assert acts.shape[1:] == (16, 14) and np.isfinite(acts).all()
    with pytest.raises(ValueError, match="Cartesian"):
        build_dataset(
            buf, tmp_path / "ds2", RelabelConfig(windows="chosen"), progress=False, log=lambda *a, **k: None
        )
