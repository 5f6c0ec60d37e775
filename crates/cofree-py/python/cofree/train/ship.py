"""The shipped estimator from scratch: data generation, training, calibration, export.

``python -m cofree.train ship --out models/`` writes ``models/risk_estimator.onnx``, its
metadata ``models/risk_estimator.json`` and the test report with its plots
(``models/risk_estimator_report/``); intermediate files (the data set, checkpoints) go to
``--work`` (default ``build/estimator``).
"""

from __future__ import annotations

import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from .._util import write_json
from .calibrate import calibrate
from .defaults import SHIP_DEFAULTS, SHIP_NAME, SHIP_PRESET
from .export import export_onnx
from .model import ModelConfig
from .train import TrainConfig, train

__all__ = ["ship", "SHIP_PRESET", "SHIP_NAME", "SHIP_DEFAULTS"]


def ship(
    out: str | Path,
    mc: ModelConfig,
    tc: TrainConfig,
    samples: int = 200_000,
    seed: int = 0,
    data: str | Path | None = None,
    work: str | Path = "build/estimator",
    target_fnr_up: float = 0.01,
    target_fnr_down: float = 0.001,
    calibration_method: str = "temperature",
    progress: bool = True,
    fnr_confidence: float | None = 0.95,
    log=print,
) -> dict[str, Any]:
    """Runs the whole recipe; returns the export metadata (plus timings)."""
    out = Path(out)
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    if data is None:
        from ..datagen import generate

        data = work / "data"
        log(f"generating {samples} samples into {data}")
        m = generate(data, samples=samples, seed=seed, horizon=mc.horizon, z_dim=mc.z_dim, progress=progress)
        log(
            f"  {m['samples']} samples, manifest_sha256 {m['manifest_sha256'][:16]}..., {m['elapsed_s']:.0f} s"
        )
    times["datagen_s"] = round(time.perf_counter() - t0, 1)
    run = work / "run"
    t1 = time.perf_counter()
    tc = replace(tc, data=str(data), out=str(run), seed=seed)
    train(mc, tc, resume=False, log=log)
    times["train_s"] = round(time.perf_counter() - t1, 1)
    t2 = time.perf_counter()
    calibrate(
        run,
        target_fnr_up=target_fnr_up,
        target_fnr_down=target_fnr_down,
        method=calibration_method,
        fnr_confidence=fnr_confidence,
        log=log,
    )
    times["calibrate_s"] = round(time.perf_counter() - t2, 1)
    out.mkdir(parents=True, exist_ok=True)
    meta = export_onnx(run, out / f"{SHIP_NAME}.onnx", log=log)
    rep = out / f"{SHIP_NAME}_report"
    rep.mkdir(exist_ok=True)
    for f in (
        "report.json",
        "calibration.json",
        "history.json",
        "config.json",
        "roc.png",
        "pr.png",
        "reliability.png",
    ):
        if (run / f).exists():
            shutil.copy2(run / f, rep / f)
    times["total_s"] = round(time.perf_counter() - t0, 1)
    write_json(rep / "timings.json", times)
    log(
        f"shipped {out / (SHIP_NAME + '.onnx')} in {times['total_s'] / 60:.1f} min "
        f"(datagen {times['datagen_s']:.0f} s, training {times['train_s']:.0f} s)"
    )
    return {**meta, "timings": times}
