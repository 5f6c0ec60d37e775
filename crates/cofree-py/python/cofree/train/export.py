"""ONNX export of a calibrated estimator, its metadata file, the torch/onnxruntime parity
check and the one-core latency benchmark.

Interface of the exported graph (batch axis dynamic, all float32):

========== ============ ===============================================================
name       shape        meaning
========== ============ ===============================================================
obs        (B, D_obs)   raw ``[z (z_dim), ee_left (7), ee_right (7), gripper (2)]``;
                        ee = tool position (m) + quaternion xyzw; D_obs = z_dim + 16
actions    (B, H, 14)   raw Cartesian increments per step and arm ``[dx, dy, dz (m),
                        rx, ry, rz (rad), jaw target (m)]``, left arm first
risk       (B,)         calibrated collision probability within the horizon,
                        ``sigmoid(logit / T + b)`` (T, b inside the graph)
d_min_mm   (B,)         predicted minimum clearance over the horizon, mm, >= 0
ttc_s      (B,)         predicted time to first contact, s, >= 0 (H dt if none)
========== ============ ===============================================================

The standardization (quaternion sign to qw >= 0, then ``(obs - obs_mean) / obs_std``,
``(a - act_mean) / act_std`` and the running sum of increments ``(cumsum(a) - cum_mean) /
cum_std``) is inside the graph; the statistics are also listed in the metadata JSON.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._util import read_json, sha256_file, write_json
from .data import load_split, obs_layout, read_manifest
from .metrics import json_safe
from .model import CalibratedEstimator, RiskEstimator, count_parameters
from .train import load_checkpoint

__all__ = ["export_onnx", "parity", "bench_latency", "INPUTS", "OUTPUTS", "METADATA_VERSION"]

METADATA_VERSION = 1
INPUTS = {
    "obs": "raw observation [z (z_dim), ee_left xyz (m) + quat xyzw, ee_right xyz (m) + quat xyzw, gripper_left (m), gripper_right (m)], float32 (B, z_dim + 16); standardized inside the graph",
    "actions": "raw action chunk, per step [left dx dy dz (m) rx ry rz (rad) jaw (m), right ...], float32 (B, H, 14); standardized inside the graph",
}
OUTPUTS = {
    "risk": "calibrated probability of a collision (contact or infeasible chunk) within the horizon, float32 (B,); temperature scaling inside the graph",
    "d_min_mm": "predicted minimum clearance over the horizon, mm, >= 0, float32 (B,)",
    "ttc_s": "predicted time to first contact, s, >= 0 (the horizon duration when none), float32 (B,)",
}


#: Fixed samples whose onnxruntime outputs the metadata carries (`self_test`).
SELF_TEST_SAMPLES = 16


def _ort_session(path: Path, threads: int = 1):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def _torch_export(
    module: torch.nn.Module, obs: torch.Tensor, actions: torch.Tensor, path: Path, opset: int
) -> None:
    dyn = {k: {0: "batch"} for k in ("obs", "actions", "risk", "d_min_mm", "ttc_s")}
    kwargs: dict[str, Any] = {
        "input_names": list(INPUTS),
        "output_names": list(OUTPUTS),
        "dynamic_axes": dyn,
        "opset_version": opset,
        "do_constant_folding": True,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            torch.onnx.export(module, (obs, actions), str(path), dynamo=False, **kwargs)
        except TypeError:  # a torch without the `dynamo` switch: its exporter is the legacy one
            torch.onnx.export(module, (obs, actions), str(path), **kwargs)


def _annotate(path: Path, meta_small: dict[str, str]) -> None:
    """Doc strings for inputs/outputs and key/value metadata in the ONNX file itself."""
    import onnx

    m = onnx.load(str(path))
    for v in m.graph.input:
        if v.name in INPUTS:
            v.doc_string = INPUTS[v.name]
    for v in m.graph.output:
        if v.name in OUTPUTS:
            v.doc_string = OUTPUTS[v.name]
    m.doc_string = (
        "CoFree self-collision risk estimator (inputs raw; standardization and temperature inside the graph)"
    )
    m.producer_name = "cofree.train"
    del m.metadata_props[:]
    for key, value in meta_small.items():
        prop = m.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.checker.check_model(m)
    onnx.save(m, str(path))


def parity(module: torch.nn.Module, onnx_path: Path, obs: np.ndarray, actions: np.ndarray) -> dict[str, Any]:
    """Max |torch - onnxruntime| per output over the given samples, and on batches of 1 and
    16 (the dynamic axis)."""
    sess = _ort_session(onnx_path, threads=1)
    module.eval()
    res: dict[str, Any] = {"samples": int(obs.shape[0])}
    worst = dict.fromkeys(OUTPUTS, 0.0)
    for lo, hi in ((0, obs.shape[0]), (0, 1), (0, min(16, obs.shape[0]))):
        o, a = obs[lo:hi].astype(np.float32), actions[lo:hi].astype(np.float32)
        with torch.no_grad():
            ref = [t.numpy().astype(np.float64) for t in module(torch.from_numpy(o), torch.from_numpy(a))]
        got = sess.run(list(OUTPUTS), {"obs": o, "actions": a})
        for k, r, g in zip(OUTPUTS, ref, got):
            if g.shape != r.shape:
                raise AssertionError(f"onnx output {k} has shape {g.shape}, torch {r.shape}")
            worst[k] = max(worst[k], float(np.max(np.abs(g.astype(np.float64) - r))))
    res["max_abs_diff"] = worst
    res["batches"] = [int(obs.shape[0]), 1, int(min(16, obs.shape[0]))]
    return res


def bench_latency(
    onnx_path: str | Path, batch: int = 16, runs: int = 500, warmup: int = 50, threads: int = 1, seed: int = 0
) -> dict[str, Any]:
    """Wall time of one onnxruntime call ranking `batch` candidates (intra-op threads =
    `threads`): median, p90, p99 and mean in ms over `runs` calls after `warmup`."""
    import onnxruntime as ort

    sess = _ort_session(Path(onnx_path), threads=threads)
    shp = {i.name: i.shape for i in sess.get_inputs()}
    d_obs = int(shp["obs"][1])
    h, w = int(shp["actions"][1]), int(shp["actions"][2])
    g = np.random.default_rng(seed)
    feeds = {
        "obs": g.normal(size=(batch, d_obs)).astype(np.float32),
        "actions": (g.normal(size=(batch, h, w)) * 0.005).astype(np.float32),
    }
    names = [o.name for o in sess.get_outputs()]
    for _ in range(warmup):
        sess.run(names, feeds)
    ts = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter_ns()
        sess.run(names, feeds)
        ts[i] = (time.perf_counter_ns() - t0) / 1e6
    return {
        "batch": batch,
        "runs": runs,
        "intra_op_threads": threads,
        "median_ms": float(np.median(ts)),
        "p90_ms": float(np.percentile(ts, 90)),
        "p99_ms": float(np.percentile(ts, 99)),
        "mean_ms": float(ts.mean()),
        "onnxruntime": ort.__version__,
    }


def export_onnx(
    run: str | Path,
    out_path: str | Path,
    calibration: str | Path | None = None,
    opset: int = 17,
    parity_samples: int = 512,
    parity_tol: float = 1e-4,
    latency: bool = True,
    log=print,
) -> dict[str, Any]:
    """Exports ``run/best.pt`` with the calibration of ``calibration`` (default
    ``run/calibration.json``) to `out_path` (.onnx) and writes the metadata JSON beside it
    (same stem, ``.json``). Raises if the parity check exceeds `parity_tol` on ``risk``."""
    run = Path(run)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    cal_path = Path(calibration) if calibration is not None else run / "calibration.json"
    cal = read_json(cal_path)
    model, ck = load_checkpoint(run / "best.pt", "cpu")
    run_cfg = read_json(run / "config.json")
    cfg = model.cfg
    wrapper = CalibratedEstimator(model, cal["temperature"], cal.get("bias", 0.0)).eval()
    data_dir = run_cfg["dataset"]["path"]
    manifest = read_manifest(data_dir)
    test = load_split(data_dir, "test", parity_samples, seed=1)
    obs, act = test.model_obs(cfg.joint_state), test.actions
    t0 = time.perf_counter()
    _torch_export(wrapper, torch.from_numpy(obs[:2]), torch.from_numpy(act[:2]), out_path, opset)
    meta_small = {
        "cofree.estimator.metadata_version": str(METADATA_VERSION),
        "cofree.estimator.inputs": "obs,actions",
        "cofree.estimator.outputs": "risk,d_min_mm,ttc_s",
        "cofree.estimator.horizon": str(cfg.horizon),
        "cofree.estimator.z_dim": str(cfg.z_dim),
        "cofree.estimator.temperature": repr(float(cal["temperature"])),
        "cofree.estimator.tau_up": repr(float(cal["tau_up"])),
        "cofree.estimator.tau_down": repr(float(cal["tau_down"])),
        "cofree.estimator.manifest_sha256": str(manifest.get("manifest_sha256")),
    }
    _annotate(out_path, meta_small)
    export_s = time.perf_counter() - t0
    par = parity(wrapper, out_path, obs, act)
    par["tolerance_risk"] = parity_tol
    par["ok"] = bool(par["max_abs_diff"]["risk"] <= parity_tol)
    import onnx
    import onnxruntime as ort

    test_report = None
    rep_path = run / "report.json"
    if rep_path.exists():
        test_report = read_json(rep_path)
    lat = bench_latency(out_path) if latency else None
    sha = sha256_file(out_path)
    # fixed inputs and onnxruntime's outputs on them: every consumer (the Rust estimator at
    # load) re-runs them and refuses the model when its outputs differ by more than 1e-5
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(out_path), so, providers=["CPUExecutionProvider"])
    st_obs, st_act = obs[:SELF_TEST_SAMPLES], act[:SELF_TEST_SAMPLES]
    st_out = dict(
        zip(
            ["risk", "d_min_mm", "ttc_s"],
            sess.run(["risk", "d_min_mm", "ttc_s"], {"obs": st_obs, "actions": st_act}),
        )
    )
    self_test = {
        "tolerance": 1e-5,
        "obs": st_obs.astype(np.float32).tolist(),
        "actions": st_act.astype(np.float32).tolist(),
        **{k: v.astype(np.float32).tolist() for k, v in st_out.items()},
    }
    target = (run_cfg.get("train_config") or {}).get("target", "collision")
    meta = {
        "metadata_version": METADATA_VERSION,
        "model_file": out_path.name,
        "model_sha256": sha,
        "model_bytes": out_path.stat().st_size,
        "onnx_opset": opset,
        "onnx": onnx.__version__,
        "onnxruntime_tested": ort.__version__,
        "torch": torch.__version__,
        "inputs": [
            {
                "name": "obs",
                "dtype": "float32",
                "shape": ["batch", cfg.obs_dim],
                "doc": INPUTS["obs"],
                "layout": obs_layout(cfg.z_dim, cfg.joint_state),
            },
            {
                "name": "actions",
                "dtype": "float32",
                "shape": ["batch", cfg.horizon, 14],
                "doc": INPUTS["actions"],
                "layout": [
                    {"name": n, "offset": i, "size": 1}
                    for i, n in enumerate(
                        [
                            f"{arm}_{c}"
                            for arm in ("left", "right")
                            for c in ("dx", "dy", "dz", "rx", "ry", "rz", "jaw")
                        ]
                    )
                ],
            },
        ],
        "outputs": [
            {"name": k, "dtype": "float32", "shape": ["batch"], "doc": v} for k, v in OUTPUTS.items()
        ],
        "standardization": {
            "inside_graph": True,
            "quaternion": "each tool quaternion is multiplied by -1 where qw < 0 before standardizing",
            "obs": "(obs - obs_mean) / obs_std",
            "actions": (
                "(actions - act_mean) / act_std per column; running sums cumsum(actions, axis=1) as (c - cum_mean[t]) / cum_std[t]"
                if cfg.action_features == "delta+cumsum"
                else "(actions - act_mean) / act_std per column"
            ),
            **model.std.to_dict(),
        },
        "calibration": {
            "method": cal.get("method", "temperature"),
            "temperature": float(cal["temperature"]),
            "bias": float(cal.get("bias", 0.0)),
            "risk": "sigmoid(logit / temperature + bias)",
        },
        "tau_up": float(cal["tau_up"]),
        "tau_down": float(cal["tau_down"]),
        "thresholds": {
            "rule": "block when risk > tau_up; resume when risk <= tau_down",
            "tau_up_target_fnr": cal.get("target_fnr_up"),
            "tau_down_target_fnr": cal.get("target_fnr_down"),
            "chosen_on": "calib split",
        },
        "horizon": cfg.horizon,
        "dt_s": float(manifest["dt"]),
        "z_dim": cfg.z_dim,
        "dims": {"obs": cfg.obs_dim, "proprio": 16, "action": 14, "horizon": cfg.horizon},
        "model_config": cfg.to_dict(),
        "parameters": count_parameters(model),
        "train_config": run_cfg.get("train_config"),
        "best_epoch": ck.get("best", {}).get("epoch"),
        "dataset": {
            "manifest_sha256": manifest.get("manifest_sha256"),
            "generator": manifest.get("generator"),
            "generator_version": manifest.get("generator_version"),
            "samples": manifest.get("samples"),
            "seed": manifest.get("seed"),
            "train_samples_used": run_cfg["dataset"].get("train_samples_used"),
        },
        "label": {
            "target": target,
            "meaning": (
                "P(contact on the swept motion within the horizon)"
                if target == "contact"
                else "P(contact on the swept motion within the horizon, or a joint-limit violation)"
            ),
        },
        "test_metrics": test_report.get("test") if test_report else None,
        "parity": par,
        "self_test": self_test,
        "latency_16_candidates_1_thread": lat,
        "export_seconds": round(export_s, 2),
    }
    meta_path = out_path.with_suffix(".json")
    write_json(meta_path, json_safe(meta), allow_nan=False)
    log(
        f"exported {out_path} ({meta['model_bytes'] / 1e6:.2f} MB, sha256 {sha[:12]}); parity max |diff| risk "
        f"{par['max_abs_diff']['risk']:.2e}, d_min {par['max_abs_diff']['d_min_mm']:.2e} mm, ttc {par['max_abs_diff']['ttc_s']:.2e} s"
        + (
            f"; 16 candidates on 1 thread: median {lat['median_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms"
            if lat
            else ""
        )
    )
    if not par["ok"]:
        raise AssertionError(
            f"parity check failed: max |risk diff| {par['max_abs_diff']['risk']:.3e} > {parity_tol:.1e}"
        )
    return meta


def export_untrained(cfg, path: str | Path, opset: int = 17) -> Path:
    """Exports a randomly initialized model of config `cfg` (for latency probes)."""
    model = RiskEstimator(cfg).eval()
    wrapper = CalibratedEstimator(model, 1.0).eval()
    obs = torch.randn(2, cfg.obs_dim)
    act = torch.randn(2, cfg.horizon, 14) * 0.005
    path = Path(path)
    _torch_export(wrapper, obs, act, path, opset)
    return path
