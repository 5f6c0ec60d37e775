"""Shared fixtures of the estimator-training tests: one small generated data set and one
tiny trained run that every stage's test reuses. Needs the ``train`` extra (torch,
onnx, onnxruntime, matplotlib); skipped without it."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
pytest.importorskip("matplotlib")

#: Small enough for seconds, large enough (>= 10 trajectories) for non-empty calib/test splits.
SAMPLES = 15000
SEED = 1


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    from cofree import datagen

    out = tmp_path_factory.mktemp("ds")
    m = datagen.generate(out, samples=SAMPLES, seed=SEED, progress=False)
    for split in ("train", "calib", "test"):
        assert m["splits"][split]["samples"] > 0, split
    return out


def tiny_configs(data, out, epochs=2, **kw):
    from cofree.train.model import preset
    from cofree.train.train import TrainConfig

    mc = preset("tiny")
    tc = TrainConfig(
        data=str(data),
        out=str(out),
        epochs=epochs,
        batch_size=256,
        lr=1e-3,
        warmup_steps=5,
        curriculum_epochs=1.0,
        max_train_samples=4000,
        max_eval_samples=1000,
        threads=1,
        progress=False,
        seed=5,
        **kw,
    )
    return mc, tc


@pytest.fixture(scope="session")
def trained(dataset, tmp_path_factory):
    """A run directory trained for 2 epochs, calibrated and exported."""
    from cofree.train.calibrate import calibrate
    from cofree.train.export import export_onnx
    from cofree.train.train import train

    run = tmp_path_factory.mktemp("run")
    mc, tc = tiny_configs(dataset, run)
    summary = train(mc, tc, log=lambda *_: None)
    report = calibrate(run, log=lambda *_: None)
    meta = export_onnx(run, run / "estimator.onnx", parity_samples=256, log=lambda *_: None)
    return {"run": run, "summary": summary, "report": report, "meta": meta, "data": dataset}


def read_json(path):
    with open(path) as f:
        return json.load(f)
