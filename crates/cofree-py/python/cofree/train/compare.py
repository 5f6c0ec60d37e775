"""Trains, calibrates, exports and times several estimator configurations on the same data
and writes a Markdown table (``comparison.md``) and the numbers (``comparison.json``).

A configuration spec is ``[label=]preset[:key=value[:key=value...]]``; keys are
`ModelConfig` fields (``width``, ``depth``, ``heads``, ``obs_tokens``, ``ffn_mult``,
``mlp_hidden``, ...) or `TrainConfig` fields (``epochs``, ``max_train_samples``, ``lr``,
``batch_size``, ...), e.g. ``w48=small:width=48`` or ``paper:epochs=1:max_train_samples=16000``.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from .._util import read_json, write_json
from .calibrate import calibrate
from .export import export_onnx
from .metrics import json_safe
from .model import ModelConfig, preset
from .train import TrainConfig, train

__all__ = ["parse_spec", "compare", "markdown_table"]


def _coerce(v: str) -> Any:
    if v.lower() in ("none", "null"):
        return None
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return v


def parse_spec(spec: str) -> tuple[str, str, dict[str, Any], dict[str, Any]]:
    """(label, preset, model overrides, train overrides) of a spec string."""
    label = None
    if "=" in spec.split(":", 1)[0]:
        label, spec = spec.split("=", 1)
    parts = spec.split(":")
    name = parts[0]
    mfields = {f.name for f in fields(ModelConfig)}
    tfields = {f.name for f in fields(TrainConfig)} - {"data", "out"}
    mo: dict[str, Any] = {}
    to: dict[str, Any] = {}
    for kv in parts[1:]:
        if "=" not in kv:
            raise ValueError(f"config spec {spec!r}: expected key=value, got {kv!r}")
        k, v = kv.split("=", 1)
        k = k.replace("-", "_")
        if k in mfields:
            mo[k] = _coerce(v)
        elif k in tfields:
            to[k] = _coerce(v)
        else:
            raise ValueError(f"config spec {spec!r}: unknown key {k!r}")
    return label or name, name, mo, to


def _describe(mc: ModelConfig) -> str:
    if mc.arch == "mlp":
        return f"MLP {mc.mlp_hidden} x {mc.mlp_layers}"
    return f"Transformer {mc.depth} x {mc.width}, {mc.heads} heads, K={mc.obs_tokens}"


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| config | params | train samples x epochs | train time | AUROC | AUPRC | FNR @ tau_up | FPR @ tau_up "
        "| ECE | d_min MAE (mm) | TTC MAE (s) | 16 cand., 1 thread: median / p99 (ms) |"
    )
    sep = "|" + "---|" * 12
    lines = [head, sep]
    for r in rows:
        t = r["test"]
        lat = r["latency"]
        scale = f"{r['train_samples']:,} x {r['epochs_run']}" + (" (reduced)" if r.get("reduced") else "")
        lines.append(
            f"| {r['label']}: {r['describe']} | {r['parameters'] / 1e6:.2f} M | {scale} | {r['train_seconds'] / 60:.1f} min "
            f"| {t['auroc']:.4f} | {t['auprc']:.4f} | {t['at_tau_up']['fnr']:.2%} | {t['at_tau_up']['fpr']:.2%} "
            f"| {t['ece']:.4f} | {t['d_min_mae_mm']:.2f} | {t['ttc_mae_s']:.4f} "
            f"| {lat['median_ms']:.3f} / {lat['p99_ms']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def compare(
    data: str | Path,
    out: str | Path,
    specs: list[str],
    base: TrainConfig,
    paper_epochs: int | None = None,
    paper_max_train_samples: int | None = None,
    latency_runs: int = 500,
    resume: bool = False,
    log=print,
) -> list[dict[str, Any]]:
    """Runs every spec into ``out/<label>/`` and writes ``out/comparison.{md,json}``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for spec in specs:
        label, name, mo, to = parse_spec(spec)
        mc = preset(name, **mo)
        if name == "paper":
            if paper_epochs is not None:
                to.setdefault("epochs", paper_epochs)
            if paper_max_train_samples is not None:
                to.setdefault("max_train_samples", paper_max_train_samples)
        tc = replace(base, data=str(data), out=str(out / label), **to)
        run = out / label
        log(f"== {label}: {_describe(mc)}; epochs {tc.epochs}, train samples {tc.max_train_samples or 'all'}")
        t0 = time.perf_counter()
        summary = train(mc, tc, resume=resume and (run / "last.pt").exists(), log=log)
        report = calibrate(run, log=log)
        meta = export_onnx(run, run / "estimator.onnx", latency=False, log=log)
        from .export import bench_latency

        lat = bench_latency(run / "estimator.onnx", runs=latency_runs)
        cfg = read_json(run / "config.json")
        n_used = cfg["dataset"]["train_samples_used"]
        hist = json.loads((run / "history.json").read_text())
        row = {
            "label": label,
            "spec": spec,
            "describe": _describe(mc),
            "parameters": summary["parameters"],
            "train_samples": n_used,
            "reduced": n_used < int(cfg["dataset"]["samples"] * 0.75) or tc.epochs < base.epochs,
            "epochs_run": len(hist),
            "best_epoch": summary["best_epoch"],
            "train_seconds": sum(h["seconds"] for h in hist),
            "wall_seconds": round(time.perf_counter() - t0, 1),
            "test": report["test"],
            "calibration": report["calibration"],
            "latency": lat,
            "parity_max_abs_diff": meta["parity"]["max_abs_diff"],
            "onnx": str(run / "estimator.onnx"),
        }
        rows.append(row)
        log(
            f"   {label}: AUROC {row['test']['auroc']:.4f}, FNR@tau_up {row['test']['at_tau_up']['fnr']:.2%}, "
            f"latency median {lat['median_ms']:.3f} ms"
        )
        _write(out, rows, data)
    return rows


def _write(out: Path, rows: list[dict[str, Any]], data: str | Path) -> None:
    from .data import read_manifest

    m = read_manifest(data)
    write_json(
        out / "comparison.json",
        json_safe(
            {
                "dataset": str(data),
                "manifest_sha256": m.get("manifest_sha256"),
                "rows": rows,
                "machine": platform.processor() or platform.machine(),
            }
        ),
        default=float,
    )
    md = [
        (
            f"Data: `{data}` ({m.get('samples'):,} samples, manifest_sha256 `{str(m.get('manifest_sha256'))[:16]}...`); "
            "metrics on the test split, thresholds chosen on the calibration split (tau_up: FNR <= 1 %). "
            "Latency: onnxruntime, batch of 16 candidates, intra_op_num_threads=1, 500 runs. "
            '"(reduced)" marks a configuration trained on fewer samples or epochs than the others.'
        ),
        "",
        markdown_table(rows),
    ]
    (out / "comparison.md").write_text("\n".join(md))
