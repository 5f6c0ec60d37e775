"""Post-training from the nominal checkpoint with the paper's hardware-adaptation schedule
(observation encoder frozen for the first epochs, early stopping on the calibration loss),
and the whole ``train`` stage of `cofree.posttrain`: post-training, calibration, the ONNX
export and the comparison (`train_calibrate_export`). Needs PyTorch."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .._util import eprint as _log
from .._util import progress as _bar
from .._util import write_json
from .calibrate import calibrate_posttrained, compare_models

__all__ = ["PostTrainConfig", "post_train", "train_calibrate_export"]


@dataclass
class PostTrainConfig:
    """The paper's hardware-adaptation schedule (defaults) and the run's paths."""

    data: str = ""
    nominal: str = ""
    out: str = ""
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_steps: int = 20
    grad_clip: float = 1.0
    #: Epochs with the observation encoder frozen (Transformer: the observation MLP and
    #: token embeddings; MLP: the first layer's weights on the observation inputs).
    freeze_epochs: int = 3
    patience: int = 5
    seed: int = 0
    threads: int | None = None
    progress: bool = True
    device: str = "cpu"


def _frozen_tensors(model) -> list[tuple[Any, Any]]:
    """(parameter, index or None) of the observation encoder."""
    if model.cfg.arch == "transformer":
        return [(p, None) for p in list(model.obs_proj.parameters()) + [model.obs_embed]]
    first = model.mlp[0]
    return [(first.weight, (slice(None), slice(0, model.cfg.obs_dim)))]


def post_train(pc: PostTrainConfig, log: Callable[..., None] = _log) -> dict[str, Any]:
    """Fine-tunes the nominal checkpoint (``pc.nominal``: a run directory or ``.pt``) on the
    relabelled data set ``pc.data`` into ``pc.out`` (``best.pt``, ``last.pt``,
    ``config.json``, ``history.json``). The nominal's standardization statistics, loss
    weights and z regularization are kept."""
    import torch

    from ..train.data import load_split, read_manifest
    from ..train.train import (
        TrainConfig,
        _save,
        dataset_info,
        epoch_generator,
        evaluate,
        load_checkpoint,
        loss_terms,
        optimizer_step,
        save_epoch,
    )

    out = Path(pc.out)
    out.mkdir(parents=True, exist_ok=True)
    if pc.threads:
        torch.set_num_threads(int(pc.threads))
    dev = torch.device(pc.device)
    model, ck = load_checkpoint(pc.nominal, dev)
    ntc = TrainConfig.from_dict(ck.get("train_config", {}))
    tc = TrainConfig.from_dict(
        {
            **asdict(ntc),
            "data": pc.data,
            "out": str(out),
            "epochs": pc.epochs,
            "batch_size": pc.batch_size,
            "lr": pc.lr,
            "weight_decay": pc.weight_decay,
            "warmup_steps": pc.warmup_steps,
            "patience": pc.patience,
            "seed": pc.seed,
            "progress": pc.progress,
            "device": pc.device,
            "curriculum_epochs": 0.0,
        }
    )
    manifest = read_manifest(pc.data)
    if int(manifest["horizon"]) != model.cfg.horizon or int(manifest["z_dim"]) != model.cfg.z_dim:
        raise ValueError(
            f"data set H={manifest['horizon']}, z_dim={manifest['z_dim']} differ from the nominal model's "
            f"H={model.cfg.horizon}, z_dim={model.cfg.z_dim}"
        )
    tr = load_split(pc.data, "train", target=tc.target)
    ca = load_split(pc.data, "calib", target=tc.target)
    js = model.cfg.joint_state
    T_tr, T_ca = tr.tensors(dev, js), ca.tensors(dev, js)
    model.z_noise, model.z_dropout = float(tc.z_noise), float(tc.z_dropout)
    opt = torch.optim.AdamW(model.parameters(), lr=pc.lr, weight_decay=pc.weight_decay)
    n = len(tr)
    spe = max(1, math.ceil(n / pc.batch_size))
    total = spe * pc.epochs
    frozen = _frozen_tensors(model)
    history: list[dict[str, Any]] = []
    ev0 = evaluate(model, T_ca, tc)
    best = {"loss": ev0["loss"], "epoch": -1}
    bad = 0
    step = 0
    state0: dict[str, Any] = {
        "model_config": model.cfg.to_dict(),
        "train_config": asdict(tc),
        "model": model.state_dict(),
        "epoch": -1,
        "step": 0,
        "best": best,
        "history": [],
        "manifest_sha256": manifest.get("manifest_sha256"),
        "nominal": str(pc.nominal),
    }
    _save(out / "best.pt", state0)
    config = {
        "model_config": model.cfg.to_dict(),
        "train_config": asdict(tc),
        "posttrain_config": asdict(pc),
        "nominal": {
            "path": str(pc.nominal),
            "epoch": ck.get("epoch"),
            "manifest_sha256": ck.get("manifest_sha256"),
        },
        "dataset": dataset_info(pc.data, manifest, n, len(ca), manifest["horizon"], manifest["dt"]),
        "device": str(dev),
        "torch": torch.__version__,
    }
    write_json(out / "config.json", config)
    log(
        f"post-training {model.cfg.arch} from {pc.nominal}: train {n}, calib {len(ca)} windows, {spe} steps/epoch; "
        f"calib loss before {ev0['loss']:.4f}"
    )
    t0 = time.perf_counter()
    for epoch in range(pc.epochs):
        if bad >= pc.patience:
            break
        te = time.perf_counter()
        g = epoch_generator(pc.seed, epoch)
        order = torch.randperm(n, generator=g).to(dev)
        freeze = epoch < pc.freeze_epochs
        saved = (
            [(p, i, (p.detach()[i] if i is not None else p.detach()).clone()) for p, i in frozen]
            if freeze
            else []
        )
        model.train()
        sums = {"loss": 0.0, "bce": 0.0, "mse_d": 0.0, "l1_ttc": 0.0}
        for s in _bar(
            range(spe),
            spe,
            f"epoch {epoch + 1}/{pc.epochs}{' (encoder frozen)' if freeze else ''}",
            pc.progress,
        ):
            b = {k: v[order[s * pc.batch_size : (s + 1) * pc.batch_size]] for k, v in T_tr.items()}
            lr = pc.lr * min(1.0, (step + 1) / max(1, pc.warmup_steps))
            lr *= 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, step / max(1, total))))
            for grp in opt.param_groups:
                grp["lr"] = lr
            o = model(b["obs"], b["actions"])
            terms = loss_terms(model, o, b["y"], torch.clamp(b["d_min_mm"], min=0.0), b["ttc_s"], tc)
            optimizer_step(model, opt, terms["loss"], pc.grad_clip)
            with torch.no_grad():  # exact freeze (AdamW's decay and momentum would move them)
                for p, i, v in saved:
                    if i is None:
                        p.copy_(v)
                    else:
                        p[i] = v
            step += 1
            for k in sums:
                sums[k] += terms[k].item()
        ev = evaluate(model, T_ca, tc)
        improved = ev["loss"] < best["loss"]
        rec: dict[str, Any] = {
            "epoch": epoch,
            "encoder_frozen": freeze,
            "lr": lr,
            "train": {k: v / spe for k, v in sums.items()},
            "calib": ev,
            "seconds": round(time.perf_counter() - te, 2),
        }
        history.append(rec)
        if improved:
            best, bad = {"loss": ev["loss"], "epoch": epoch}, 0
        elif not freeze:
            bad += 1
        state = {
            **state0,
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "epoch": epoch,
            "step": step,
            "best": best,
            "history": history,
        }
        save_epoch(out, state, history, improved)
        log(
            f"epoch {epoch + 1}/{pc.epochs}{' [frozen]' if freeze else ''}: train {rec['train']['loss']:.4f} | "
            f"calib {ev['loss']:.4f} auroc {ev['auroc']:.4f}{' *' if improved else ''}"
        )
    summary = {
        "best_epoch": best["epoch"],
        "best_calib_loss": best["loss"],
        "calib_loss_nominal": ev0["loss"],
        "epochs_run": len(history),
        "train_seconds": round(time.perf_counter() - t0, 2),
        "train_windows": n,
    }
    write_json(out / "train_summary.json", summary)
    return summary


def train_calibrate_export(
    pc: PostTrainConfig,
    onnx_out: str | Path | None = None,
    latency: bool = True,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """`post_train`, `calibrate_posttrained`, the ONNX export (``OUT/estimator.onnx`` +
    ``.json``) and `compare_models`."""
    from ..train.export import export_onnx

    summary = post_train(pc, log)
    cal = calibrate_posttrained(pc.out, pc.nominal, log)
    onnx_out = Path(onnx_out) if onnx_out is not None else Path(pc.out) / "estimator.onnx"
    meta = export_onnx(pc.out, onnx_out, latency=latency, parity_samples=512, log=log)
    cmp = compare_models(pc.data, pc.nominal, pc.out, log=log)
    return {
        "train": summary,
        "calibration": cal,
        "onnx": str(onnx_out),
        "model_sha256": meta.get("model_sha256"),
        "comparison": cmp,
    }
