"""End-to-end: a tiny run through every stage (train, resume, calibrate, report, export,
parity, metadata), the determinism of training on CPU, and the compare / ship commands."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import torch
from conftest import read_json, tiny_configs

from cofree.train.data import load_split, read_manifest
from cofree.train.train import train


def _quiet(*_):
    pass


def test_training_writes_checkpoints_and_history(trained):
    run = trained["run"]
    for f in ("config.json", "last.pt", "best.pt", "history.json", "train_summary.json"):
        assert (run / f).is_file(), f
    hist = read_json(run / "history.json")
    assert [h["epoch"] for h in hist] == [0, 1]
    assert hist[-1]["horizon"] == 16
    for h in hist:
        assert math.isfinite(h["train"]["loss"]) and math.isfinite(h["calib"]["loss"])
        assert set(h["train"]) == {"loss", "bce", "mse_d", "l1_ttc"}
    cfg = read_json(run / "config.json")
    assert cfg["dataset"]["manifest_sha256"] == read_manifest(trained["data"])["manifest_sha256"]
    assert cfg["train_config"]["pos_weight"] == 3.0
    assert (cfg["train_config"]["w_bce"], cfg["train_config"]["w_dmin"], cfg["train_config"]["w_ttc"]) == (
        1.0,
        0.5,
        0.1,
    )
    ck = torch.load(run / "last.pt", weights_only=False)
    assert ck["epoch"] == 1 and "optimizer" in ck
    # the standardization statistics come from the train split
    std = ck["model"]
    assert torch.all(std["std.obs_std"] > 0) and std["std.obs_mean"].shape == (80,)


def test_resume_matches_an_uninterrupted_run(dataset, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    mc, tc = tiny_configs(dataset, a, epochs=2)
    train(mc, tc, log=_quiet)
    mc, tc = tiny_configs(dataset, b, epochs=2)
    train(mc, tc, stop_after=1, log=_quiet)
    assert len(read_json(b / "history.json")) == 1
    mc, tc = tiny_configs(dataset, b, epochs=2)
    train(mc, tc, resume=True, log=_quiet)
    sa = torch.load(a / "last.pt", weights_only=False)
    sb = torch.load(b / "last.pt", weights_only=False)
    assert sb["epoch"] == 1 and len(sb["history"]) == 2
    for k, v in sa["model"].items():
        assert torch.equal(v, sb["model"][k]), k
    with pytest.raises(FileNotFoundError):
        train(mc, tiny_configs(dataset, tmp_path / "none")[1], resume=True, log=_quiet)


def test_same_seed_same_weights_on_cpu(dataset, tmp_path, trained):
    mc, tc = tiny_configs(dataset, tmp_path / "again", epochs=2)
    train(mc, tc, log=_quiet)
    s1 = torch.load(trained["run"] / "last.pt", weights_only=False)["model"]
    s2 = torch.load(tmp_path / "again" / "last.pt", weights_only=False)["model"]
    for k in s1:
        assert torch.equal(s1[k], s2[k]), k


def test_calibration_and_report(trained):
    run, rep = trained["run"], trained["report"]
    cal = read_json(run / "calibration.json")
    assert cal["temperature"] > 0 and cal["method"] == "temperature" and cal["bias"] == 0.0
    assert 0.0 <= cal["tau_down"] <= cal["tau_up"] <= 1.0
    assert rep["calib"]["at_tau_up"]["fnr"] <= 0.01 + 1e-12
    assert rep["calib"]["at_tau_down"]["fnr"] <= 0.001 + 1e-12
    assert cal["calib_nll_after"] <= cal["calib_nll_before"] + 1e-9
    t = read_json(run / "report.json")["test"]
    for k in ("auroc", "auprc", "ece"):
        assert 0.0 <= t[k] <= 1.0, k
    assert t["positives"] > 0 and t["at_tau_up"]["threshold"] == cal["tau_up"]
    methods = rep["calibration_methods"]
    assert methods["temperature"]["temperature"] == pytest.approx(cal["temperature"])
    assert methods["temperature"]["bias"] == 0.0 and 0.0 <= methods["platt"]["test_ece"] <= 1.0
    for k in ("at_tau_up", "at_tau_down"):
        assert 0.0 <= t[k]["fnr"] <= 1.0 and 0.0 <= t[k]["fpr"] <= 1.0
    assert t["ece_bins"] == 15
    assert 0.0 <= t["d_min_mae_mm"] < 200.0 and 0.0 <= t["ttc_mae_s"] < 1.0
    assert t["samples"] == len(load_split(trained["data"], "test"))
    for f in ("roc.png", "pr.png", "reliability.png"):
        assert (run / f).stat().st_size > 1000, f
        assert (run / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_export_interface_parity_and_metadata(trained):
    import onnx
    import onnxruntime as ort

    run, meta = trained["run"], trained["meta"]
    path = run / "estimator.onnx"
    m = onnx.load(str(path))
    assert [i.name for i in m.graph.input] == ["obs", "actions"]
    assert [o.name for o in m.graph.output] == ["risk", "d_min_mm", "ttc_s"]
    assert all(i.doc_string for i in m.graph.input)
    assert not (run / "estimator.onnx.data").exists(), "weights live inside the one file"
    disk = read_json(run / "estimator.json")
    assert disk["model_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest() == meta["model_sha256"]
    for k in (
        "inputs",
        "outputs",
        "standardization",
        "calibration",
        "tau_up",
        "tau_down",
        "horizon",
        "z_dim",
        "dims",
        "model_config",
        "dataset",
        "test_metrics",
        "onnx_opset",
        "parity",
    ):
        assert k in disk, k
    assert disk["dataset"]["manifest_sha256"] == read_manifest(trained["data"])["manifest_sha256"]
    assert disk["inputs"][0]["shape"] == ["batch", 80] and disk["inputs"][1]["shape"] == ["batch", 16, 14]
    assert sum(c["size"] for c in disk["inputs"][0]["layout"]) == 80
    st = disk["standardization"]
    assert st["inside_graph"] and len(st["obs_mean"]) == len(st["obs_std"]) == 80
    assert len(st["act_mean"]) == 14 and np.array(st["cum_mean"]).shape == (16, 14)
    assert disk["calibration"]["temperature"] == read_json(run / "calibration.json")["temperature"]
    assert disk["test_metrics"]["auroc"] == read_json(run / "report.json")["test"]["auroc"]
    assert disk["parity"]["ok"] and disk["parity"]["max_abs_diff"]["risk"] <= 1e-4
    props = {p.key: p.value for p in m.metadata_props}
    assert float(props["cofree.estimator.tau_up"]) == disk["tau_up"]
    # the graph takes raw inputs and reproduces the calibrated torch model
    test = load_split(trained["data"], "test")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b in (1, 16, 100):
        risk, d, ttc = sess.run(None, {"obs": test.obs[:b], "actions": test.actions[:b]})
        assert risk.shape == d.shape == ttc.shape == (b,) and risk.dtype == np.float32
        assert ((risk >= 0) & (risk <= 1)).all() and (d >= 0).all() and (ttc >= 0).all()
    rep = read_json(run / "report.json")
    from cofree.train.calibrate import _prob
    from cofree.train.train import load_checkpoint, predict

    model, _ = load_checkpoint(run)
    pt = predict(model, test.obs, test.actions)
    risk_all = sess.run(["risk"], {"obs": test.obs, "actions": test.actions})[0]
    p_ref = _prob(pt["logit"], rep["calibration"]["temperature"], 0.0)
    assert np.max(np.abs(risk_all - p_ref)) <= 1e-4
    lat = disk["latency_16_candidates_1_thread"]
    assert lat["batch"] == 16 and lat["intra_op_threads"] == 1 and lat["median_ms"] > 0


def test_compare_and_ship_commands(dataset, tmp_path):
    from cofree.train.cli import main

    out = tmp_path / "cmp"
    rc = main(
        [
            "compare",
            "--data",
            str(dataset),
            "--out",
            str(out),
            "--configs",
            "t=tiny:max_train_samples=2000,m=mlp:mlp_hidden=32:mlp_layers=2",
            "--epochs",
            "1",
            "--batch-size",
            "256",
            "--lr",
            "1e-3",
            "--curriculum-epochs",
            "0.5",
            "--max-eval-samples",
            "500",
            "--latency-runs",
            "20",
            "--threads",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 0
    md = (out / "comparison.md").read_text()
    assert "| t: Transformer 1 x 32" in md and "| m: MLP 32 x 2" in md and "(reduced)" in md
    rows = json.loads((out / "comparison.json").read_text())["rows"]
    assert [r["label"] for r in rows] == ["t", "m"]
    assert all(r["latency"]["runs"] == 20 for r in rows)

    models = tmp_path / "models"
    rc = main(
        [
            "ship",
            "--out",
            str(models),
            "--data",
            str(dataset),
            "--work",
            str(tmp_path / "work"),
            "--preset",
            "mlp",
            "--mlp-hidden",
            "32",
            "--mlp-layers",
            "2",
            "--epochs",
            "1",
            "--batch-size",
            "256",
            "--max-train-samples",
            "2000",
            "--threads",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 0
    meta = read_json(models / "risk_estimator.json")
    assert meta["model_file"] == "risk_estimator.onnx" and meta["parity"]["ok"]
    assert (models / "risk_estimator_report" / "report.json").is_file()
    assert main(["train", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
