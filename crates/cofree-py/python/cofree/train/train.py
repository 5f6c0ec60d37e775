"""Pre-training of the risk estimator on `cofree-datagen` data (the paper's recipe).

Loss (paper Eq. loss): ``1.0 * BCE(logit, y_bin; pos_weight) + 0.5 * MSE((d_hat - d) /
d_scale) + 0.1 * L1(ttc_hat - ttc)``, with ``pos_weight`` > 1 weighting missed collisions
(false negatives) higher, ``d = max(d_min_mm, 0)`` and ``d_scale`` the train-split standard
deviation of ``d`` (so the distance term is the MSE of standardized distances).

Sampling: every epoch draws ``len(train)`` samples with replacement, near misses
(``|d_min| < 30 mm``) with weight ``near_miss_boost`` and the rest with weight 1.

Horizon curriculum: over the first ``curriculum_epochs`` epochs (at most half of the run)
the visible prefix of each chunk grows from ``curriculum_start`` steps to H (per optimizer
step); later steps are masked
out of the attention and the pooling, and the labels are those of the prefix
(`data.prefix_labels`). Early stopping on the calibration-split loss (full horizon, no
oversampling) counts only epochs after the curriculum.

Optimizer: AdamW (lr 1e-4, weight decay 0.01, batch 512), linear warm-up then cosine decay
to 10 % of the rate, gradient clipping at norm 1.

Files in the run directory: ``config.json`` (model and training settings, dataset hash),
``last.pt`` (every epoch; what ``--resume`` continues from), ``best.pt`` (lowest calibration
loss), ``history.json`` (per-epoch losses and calibration AUROC).

Determinism: on CPU, a run is a function of its settings and seed (for a given thread
count): the sampler and dropout are reseeded from (seed, epoch) at each epoch, which also
makes a resumed run match an uninterrupted one.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from .._util import progress, write_json
from . import metrics as M
from .data import NEAR_MISS_MM, Split, load_split, prefix_labels, read_manifest
from .model import ModelConfig, RiskEstimator, count_parameters

__all__ = ["TrainConfig", "train", "load_checkpoint", "predict", "pick_device"]


@dataclass
class TrainConfig:
    """Training settings (stored in ``config.json`` and in every checkpoint)."""

    data: str = ""
    out: str = ""
    epochs: int = 30
    batch_size: int = 512
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    schedule: str = "cosine"
    grad_clip: float = 1.0
    pos_weight: float = 3.0
    w_bce: float = 1.0
    w_dmin: float = 0.5
    w_ttc: float = 0.1
    near_miss_boost: float = 2.0
    z_noise: float = 0.0
    z_dropout: float = 0.0
    curriculum_start: int = 4
    curriculum_epochs: float = 3.0
    patience: int = 5
    max_train_samples: int | None = None
    max_eval_samples: int | None = None
    seed: int = 0
    device: str = "auto"
    threads: int | None = None
    progress: bool = True
    #: Binary label: ``contact`` (the swept motion touches) or ``collision`` (contact, or the
    #: chunk leaves the joint limits; see `data.TARGETS`).
    target: str = "collision"

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _lr_at(step: int, total: int, tc: TrainConfig) -> float:
    if step < tc.warmup_steps:
        return tc.lr * (step + 1) / tc.warmup_steps
    if tc.schedule == "constant":
        return tc.lr
    frac = min(1.0, (step - tc.warmup_steps) / max(1, total - tc.warmup_steps))
    return tc.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * frac)))


def _horizon_at(step: int, steps_per_epoch: int, horizon: int, tc: TrainConfig) -> int:
    # the ramp takes at most half of the run, so that short runs end on the full horizon
    ramp = min(tc.curriculum_epochs, 0.5 * tc.epochs) * steps_per_epoch
    start = min(max(1, tc.curriculum_start), horizon)
    if ramp <= 0 or start >= horizon:
        return horizon
    frac = step / ramp
    if frac >= 1.0:
        return horizon
    return min(horizon, start + int(math.floor((horizon - start + 1) * frac)))


def epoch_generator(seed: int, epoch: int) -> torch.Generator:
    """The sampler's generator of `epoch`, seeded from (seed, epoch); also reseeds torch's
    global generator (dropout) from them, so that every epoch (also a resumed one) is a
    function of the seed."""
    g = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    torch.manual_seed(seed * 7919 + epoch)
    return g


def loss_terms(model: RiskEstimator, out, y, d, t, tc: TrainConfig) -> dict[str, torch.Tensor]:
    logit, d_hat, t_hat = out
    pw = torch.tensor(tc.pos_weight, dtype=logit.dtype, device=logit.device)
    bce = F.binary_cross_entropy_with_logits(logit, y, pos_weight=pw)
    mse = (((d_hat - d) / model.std.d_scale) ** 2).mean()
    l1 = (t_hat - t).abs().mean()
    total = tc.w_bce * bce + tc.w_dmin * mse + tc.w_ttc * l1
    return {"loss": total, "bce": bce, "mse_d": mse, "l1_ttc": l1}


@torch.no_grad()
def predict(
    model: RiskEstimator,
    obs: np.ndarray | torch.Tensor,
    actions: np.ndarray | torch.Tensor,
    batch: int = 4096,
    device: torch.device | str | None = None,
) -> dict[str, np.ndarray]:
    """Full-horizon predictions in eval mode: logit, d_min_mm, ttc_s (numpy, float64)."""
    dev = torch.device(device) if device is not None else next(model.parameters()).device
    was = model.training
    model.eval()
    outs: list[list[np.ndarray]] = [[], [], []]
    n = obs.shape[0]
    for i in range(0, n, batch):
        o = torch.as_tensor(obs[i : i + batch]).to(dev, torch.float32)
        a = torch.as_tensor(actions[i : i + batch]).to(dev, torch.float32)
        for k, v in enumerate(model(o, a)):
            outs[k].append(v.double().cpu().numpy())
    model.train(was)
    return {
        "logit": np.concatenate(outs[0]),
        "d_min_mm": np.concatenate(outs[1]),
        "ttc_s": np.concatenate(outs[2]),
    }


@torch.no_grad()
def evaluate(
    model: RiskEstimator, t: dict[str, torch.Tensor], tc: TrainConfig, batch: int = 4096
) -> dict[str, float]:
    """Loss terms (full horizon, no oversampling) and AUROC on a split's tensors."""
    was = model.training
    model.eval()
    sums: dict[str, float] = {}
    logits = []
    n = t["y"].shape[0]
    for i in range(0, n, batch):
        b = {k: v[i : i + batch] for k, v in t.items()}
        y, d, tt = prefix_labels(b, model.cfg.horizon, model.cfg.horizon, 1.0)
        out = model(b["obs"], b["actions"])
        logits.append(out[0].double().cpu().numpy())
        for k, v in loss_terms(model, out, y, d, tt, tc).items():
            sums[k] = sums.get(k, 0.0) + float(v) * b["y"].shape[0]
    model.train(was)
    res = {k: v / n for k, v in sums.items()}
    res["auroc"] = M.auroc(t["y"].cpu().numpy(), np.concatenate(logits))
    return res


def _save(path: Path, obj: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def optimizer_step(
    model: torch.nn.Module, opt: torch.optim.Optimizer, loss: torch.Tensor, grad_clip: float
) -> None:
    """Back-propagates `loss` and takes one optimizer step, the gradients clipped to norm
    `grad_clip` (0: no clipping)."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    opt.step()


def save_epoch(out: Path, state: dict[str, Any], history: list[dict[str, Any]], improved: bool) -> None:
    """Writes an epoch's checkpoint to ``last.pt`` (and to ``best.pt`` if it `improved`) and
    the history so far to ``history.json``."""
    if improved:
        _save(out / "best.pt", state)
    _save(out / "last.pt", state)
    write_json(out / "history.json", history)


def dataset_info(
    data: str | Path, manifest: dict[str, Any], n_train: int, n_calib: int, horizon: Any, dt: Any
) -> dict[str, Any]:
    """The ``dataset`` entry of a run's ``config.json``."""
    return {
        "path": str(data),
        "manifest_sha256": manifest.get("manifest_sha256"),
        "samples": manifest.get("samples"),
        "train_samples_used": n_train,
        "calib_samples_used": n_calib,
        "horizon": horizon,
        "dt": dt,
    }


def load_checkpoint(
    path: str | Path, device: torch.device | str = "cpu"
) -> tuple[RiskEstimator, dict[str, Any]]:
    """A model (eval mode) and the checkpoint dict from ``best.pt`` / ``last.pt`` (or a run
    directory, meaning its ``best.pt``)."""
    p = Path(path)
    if p.is_dir():
        p = p / "best.pt"
    ck = torch.load(p, map_location=device, weights_only=False)
    model = RiskEstimator(ModelConfig.from_dict(ck["model_config"]))
    model.load_state_dict(ck["model"])
    model.to(device).eval()
    return model, ck


def train(
    mc: ModelConfig, tc: TrainConfig, resume: bool = False, stop_after: int | None = None, log=print
) -> dict[str, Any]:
    """Trains into ``tc.out`` and returns a summary (best epoch and losses, timings).

    With ``resume``, continues from ``tc.out/last.pt`` (model and training settings come from
    the checkpoint, except ``epochs``, ``patience``, ``progress``, ``device`` and ``threads``,
    which may be changed; a changed ``epochs`` also stretches the cosine schedule).
    ``stop_after``: return after this many epochs of this call (the run can be resumed
    later; the result is the same as one uninterrupted run)."""
    out = Path(tc.out)
    out.mkdir(parents=True, exist_ok=True)
    ck = None
    if resume:
        last = out / "last.pt"
        if not last.exists():
            raise FileNotFoundError(f"{last}: nothing to resume")
        ck = torch.load(last, map_location="cpu", weights_only=False)
        keep = {k: getattr(tc, k) for k in ("epochs", "patience", "progress", "device", "threads")}
        tc = TrainConfig.from_dict({**ck["train_config"], **keep})
        mc = ModelConfig.from_dict(ck["model_config"])
    mc.validate()
    if tc.threads:
        torch.set_num_threads(int(tc.threads))
    device = pick_device(tc.device)
    manifest = read_manifest(tc.data)
    horizon = int(manifest["horizon"])
    dt = float(manifest["dt"])
    if mc.horizon != horizon or mc.z_dim != int(manifest["z_dim"]):
        mc.horizon, mc.z_dim = horizon, int(manifest["z_dim"])
        mc.validate()

    t0 = time.perf_counter()
    tr: Split = load_split(tc.data, "train", tc.max_train_samples, tc.seed, tc.target)
    ca: Split = load_split(tc.data, "calib", tc.max_eval_samples, tc.seed, tc.target)
    T_tr = tr.tensors(device, mc.joint_state)
    T_ca = ca.tensors(device, mc.joint_state)
    load_s = time.perf_counter() - t0

    torch.manual_seed(tc.seed)
    model = RiskEstimator(mc).to(device)
    model.z_noise = float(tc.z_noise)
    model.z_dropout = float(tc.z_dropout)
    if ck is None:
        model.std.fit(
            T_tr["obs"].cpu(),
            T_tr["actions"].cpu(),
            torch.clamp(T_tr["d_min_mm"], min=0).cpu(),
            T_tr["ttc_s"].cpu(),
        )
        model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    n = len(tr)
    steps_per_epoch = max(1, math.ceil(n / tc.batch_size))
    total_steps = steps_per_epoch * tc.epochs
    history: list[dict[str, Any]] = []
    start_epoch = 0
    step = 0
    best = {"loss": math.inf, "epoch": -1}
    bad = 0
    if ck is not None:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        history = ck["history"]
        start_epoch = ck["epoch"] + 1
        step = ck["step"]
        best = ck["best"]
        bad = ck["bad_epochs"]
        log(
            f"resuming {out} at epoch {start_epoch} (best calib loss {best['loss']:.4f} at epoch {best['epoch']})"
        )

    weights = torch.ones(n, dtype=torch.float64)
    near = (T_tr["d_min_mm"].abs() < NEAR_MISS_MM).cpu()
    weights[near] = float(tc.near_miss_boost)
    config = {
        "model_config": mc.to_dict(),
        "train_config": asdict(tc),
        "parameters": count_parameters(model),
        "dataset": dataset_info(tc.data, manifest, n, len(ca), horizon, dt),
        "device": str(device),
        "torch": torch.__version__,
    }
    write_json(out / "config.json", config)
    log(
        f"model {mc.arch} ({count_parameters(model):,} parameters) on {device}; train {n}, calib {len(ca)} samples; "
        f"{steps_per_epoch} steps/epoch; data loaded in {load_s:.1f} s"
    )

    stopped_early = False
    t_train = time.perf_counter()
    epoch = start_epoch - 1
    end_epoch = tc.epochs if stop_after is None else min(tc.epochs, start_epoch + max(0, stop_after))
    for epoch in range(start_epoch, end_epoch):
        if bad >= tc.patience:
            stopped_early = True
            break
        te = time.perf_counter()
        g = epoch_generator(tc.seed, epoch)
        order = torch.multinomial(weights, n, replacement=True, generator=g).to(device)
        model.train()
        sums = {"loss": 0.0, "bce": 0.0, "mse_d": 0.0, "l1_ttc": 0.0}
        bar = progress(None, steps_per_epoch, f"epoch {epoch + 1}/{tc.epochs}", tc.progress, unit="batch")
        h = horizon
        for s in range(steps_per_epoch):
            idx = order[s * tc.batch_size : (s + 1) * tc.batch_size]
            b = {k: v[idx] for k, v in T_tr.items()}
            h = _horizon_at(step, steps_per_epoch, horizon, tc)
            y, d, tt = prefix_labels(b, h, horizon, dt)
            valid = None
            if h < horizon:
                valid = (torch.arange(horizon, device=device) < h).unsqueeze(0).expand(idx.shape[0], horizon)
            for grp in opt.param_groups:
                grp["lr"] = _lr_at(step, total_steps, tc)
            out_ = model(b["obs"], b["actions"], valid)
            terms = loss_terms(model, out_, y, d, tt, tc)
            optimizer_step(model, opt, terms["loss"], tc.grad_clip)
            step += 1
            for k in sums:
                sums[k] += terms[k].item()
            if bar is not None:
                bar.update(1)
                if s % 10 == 0:
                    bar.set_postfix(loss=f"{terms['loss'].item():.4f}", H=h)
        if bar is not None:
            bar.close()
        train_terms = {k: v / steps_per_epoch for k, v in sums.items()}
        ev = evaluate(model, T_ca, tc)
        done_curriculum = h >= horizon
        improved = ev["loss"] < best["loss"]
        rec = {
            "epoch": epoch,
            "horizon": h,
            "lr": _lr_at(step - 1, total_steps, tc),
            "train": train_terms,
            "calib": ev,
            "seconds": round(time.perf_counter() - te, 2),
        }
        history.append(rec)
        if improved:
            best = {"loss": ev["loss"], "epoch": epoch}
            bad = 0
        elif done_curriculum:
            bad += 1
        state = {
            "model_config": mc.to_dict(),
            "train_config": asdict(tc),
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "epoch": epoch,
            "step": step,
            "best": best,
            "bad_epochs": bad,
            "history": history,
            "manifest_sha256": manifest.get("manifest_sha256"),
        }
        save_epoch(out, state, history, improved)
        log(
            f"epoch {epoch + 1}/{tc.epochs} H={h}: train loss {train_terms['loss']:.4f} | calib loss {ev['loss']:.4f} "
            f"bce {ev['bce']:.4f} auroc {ev['auroc']:.4f} | {rec['seconds']:.0f} s{' *' if improved else ''}"
        )
    else:
        if bad >= tc.patience and epoch >= start_epoch:
            stopped_early = True
    summary = {
        "run": str(out),
        "best_epoch": best["epoch"],
        "best_calib_loss": best["loss"],
        "epochs_run": len(history),
        "stopped_early": stopped_early,
        "train_seconds": round(time.perf_counter() - t_train, 1),
        "parameters": count_parameters(model),
        "device": str(device),
    }
    write_json(out / "train_summary.json", summary)
    return summary
