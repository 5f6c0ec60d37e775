"""Calibration and evaluation of a trained estimator.

1. Temperature scaling on the calibration split: ``T`` minimizes the (unweighted) negative
   log-likelihood of ``sigmoid(logit / T)`` (LBFGS on log T). ``method="platt"`` also fits a
   bias ``b`` (``sigmoid(logit / T + b)``), which undoes the prior shift of the positive
   weighting and the near-miss oversampling; the default is the paper's temperature alone.
2. Operating points on the calibration split (calibrated probabilities, block when
   ``risk > tau``): ``tau_up`` is the largest threshold with FNR <= ``target_fnr_up``
   (default 1 %), ``tau_down`` the largest with FNR <= ``target_fnr_down`` (default 0.1 %),
   so ``tau_down <= tau_up``.
3. Report on the test split: AUROC, AUPRC, FNR/FPR at both thresholds, ECE (15 equal-width
   bins), d_min MAE (mm, against ``max(d_min, 0)``; also on near misses), TTC MAE (s; also on
   collisions with contact), per task; plots ``roc.png``, ``pr.png``, ``reliability.png``.

Files written into the run directory: ``calibration.json``, ``report.json``, the plots.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._util import read_json, write_json
from ..tasks import TASKS
from . import metrics as M
from .data import NEAR_MISS_MM, Split, load_split
from .train import load_checkpoint, predict

__all__ = ["fit_temperature", "calibrate", "evaluate_split"]

TASK_NAMES = tuple(TASKS)
#: Bounds of the fitted temperature.
T_MIN, T_MAX = 1e-2, 1e2


def fit_temperature(logits: np.ndarray, y: np.ndarray, method: str = "temperature") -> tuple[float, float]:
    """(T, b) minimizing the NLL of sigmoid(logit / T + b) on (logits, y); b = 0 for
    ``method="temperature"``."""
    if method not in ("temperature", "platt"):
        raise ValueError(f"method must be 'temperature' or 'platt', got {method!r}")
    lg = torch.as_tensor(np.asarray(logits, np.float64))
    yt = torch.as_tensor(np.asarray(y, np.float64))
    log_t = torch.zeros((), dtype=torch.float64, requires_grad=True)
    bias = torch.zeros((), dtype=torch.float64, requires_grad=method == "platt")
    params = [log_t] + ([bias] if method == "platt" else [])
    opt = torch.optim.LBFGS(
        params,
        lr=0.5,
        max_iter=200,
        tolerance_grad=1e-10,
        tolerance_change=1e-12,
        line_search_fn="strong_wolfe",
    )

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(lg / torch.exp(log_t) + bias, yt)
        loss.backward()
        return loss

    opt.step(closure)
    t = float(torch.exp(log_t.detach()))
    b = float(bias.detach()) if method == "platt" else 0.0
    if not math.isfinite(t):
        t = T_MAX
    # an uninformative model drives T to infinity; keep it finite
    return float(min(max(t, T_MIN), T_MAX)), b


def _prob(logit: np.ndarray, t: float, b: float) -> np.ndarray:
    x = logit / t + b
    return 1.0 / (1.0 + np.exp(-x))


def evaluate_split(
    split: Split,
    pred: dict[str, np.ndarray],
    t: float,
    b: float,
    tau_up: float,
    tau_down: float,
    bins: int = 15,
) -> dict[str, Any]:
    """Metrics of calibrated predictions on one split."""
    y = split.y > 0.5
    p = _prob(pred["logit"], t, b)
    d_true = np.maximum(split.d_min_mm.astype(np.float64), 0.0)
    near = np.abs(split.d_min_mm) < NEAR_MISS_MM
    contact = split.contact > 0.5
    res: dict[str, Any] = {
        "samples": int(len(y)),
        "positives": int(y.sum()),
        "positive_rate": float(y.mean()),
        "auroc": M.auroc(y, p),
        "auprc": M.average_precision(y, p),
        "ece": M.ece(y, p, bins),
        "ece_bins": bins,
        "brier": float(np.mean((p - y) ** 2)),
        "at_tau_up": M.rates(y, p, tau_up),
        "at_tau_down": M.rates(y, p, tau_down),
        "d_min_mae_mm": float(np.mean(np.abs(pred["d_min_mm"] - d_true))),
        "d_min_mae_near_miss_mm": (
            float(np.mean(np.abs(pred["d_min_mm"][near] - d_true[near]))) if near.any() else float("nan")
        ),
        "ttc_mae_s": float(np.mean(np.abs(pred["ttc_s"] - split.ttc_s))),
        "ttc_mae_contact_s": (
            float(np.mean(np.abs(pred["ttc_s"][contact] - split.ttc_s[contact])))
            if contact.any()
            else float("nan")
        ),
        # what the two kinds of positives cost: geometric contact, and limit-infeasible chunks
        # without contact, each ranked against the safe chunks
        "auroc_contact_vs_safe": M.auroc(y[contact | ~y], p[contact | ~y]),
        "auroc_infeasible_no_contact_vs_safe": M.auroc(
            y[(split.feasible < 0.5) & ~contact | ~y], p[(split.feasible < 0.5) & ~contact | ~y]
        ),
        "fnr_contact_at_tau_up": float(np.mean(p[contact] <= tau_up)) if contact.any() else float("nan"),
        "infeasible_fnr_at_tau_up": (
            float(np.mean(p[split.feasible < 0.5] <= tau_up))
            if (split.feasible < 0.5).any()
            else float("nan")
        ),
    }
    per_task = {}
    for ti, name in enumerate(TASK_NAMES):
        m = split.task_id == ti
        if m.sum() == 0:
            continue
        per_task[name] = {
            "samples": int(m.sum()),
            "positives": int(y[m].sum()),
            "auroc": M.auroc(y[m], p[m]),
            "fnr_at_tau_up": M.rates(y[m], p[m], tau_up)["fnr"],
            "fpr_at_tau_up": M.rates(y[m], p[m], tau_up)["fpr"],
        }
    res["per_task"] = per_task
    return res


def _plots(
    out: Path, y: np.ndarray, p: np.ndarray, tau_up: float, tau_down: float, title: str, bins: int
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fpr, tpr, _thr = M.roc_curve(y, p)
    fig, ax = plt.subplots(figsize=(4.5, 4.2), dpi=120)
    ax.plot(fpr, tpr, lw=1.5, label=f"AUROC {M.auroc(y, p):.4f}")
    for tau, name, c in ((tau_up, "tau_up", "C3"), (tau_down, "tau_down", "C2")):
        r = M.rates(y, p, tau)
        ax.plot(
            [r["fpr"]],
            [r["tpr"]],
            "o",
            color=c,
            label=f"{name}={tau:.3g}: FNR {r['fnr']:.3%}, FPR {r['fpr']:.1%}",
        )
    ax.plot([0, 1], [0, 1], ":", color="0.6", lw=1)
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title(f"ROC ({title})")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "roc.png")
    plt.close(fig)
    files.append("roc.png")

    rec, prec = M.pr_curve(y, p)
    fig, ax = plt.subplots(figsize=(4.5, 4.2), dpi=120)
    ax.plot(rec, prec, lw=1.5, label=f"AUPRC {M.average_precision(y, p):.4f}")
    ax.axhline(float(np.mean(y)), ls=":", color="0.6", lw=1, label=f"base rate {np.mean(y):.3f}")
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"Precision-recall ({title})")
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "pr.png")
    plt.close(fig)
    files.append("pr.png")

    rel = M.reliability(y, p, bins)
    edges = np.asarray(rel["edges"])
    centers = 0.5 * (edges[1:] + edges[:-1])
    obs = np.asarray(rel["observed"], dtype=float)
    cnt = np.asarray(rel["count"])
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(4.5, 5.2), dpi=120, sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.bar(
        centers, np.nan_to_num(obs), width=1.0 / bins, edgecolor="k", lw=0.5, alpha=0.7, label="observed rate"
    )
    ax.plot([0, 1], [0, 1], ":", color="0.4", lw=1, label="perfect calibration")
    ax.set_ylabel("collision rate")
    ax.set_title(f"Reliability ({title}), ECE {M.ece(y, p, bins):.4f}")
    ax.legend(loc="upper left", fontsize=7)
    ax2.bar(centers, cnt, width=1.0 / bins, edgecolor="k", lw=0.5, color="0.6")
    ax2.set_yscale("log")
    ax2.set_xlabel("predicted risk")
    ax2.set_ylabel("samples")
    fig.tight_layout()
    fig.savefig(out / "reliability.png")
    plt.close(fig)
    files.append("reliability.png")
    return files


def calibrate(
    run: str | Path,
    target_fnr_up: float = 0.01,
    target_fnr_down: float = 0.001,
    method: str = "temperature",
    bins: int = 15,
    plots: bool = True,
    data: str | Path | None = None,
    fnr_confidence: float | None = 0.95,
    log=print,
) -> dict[str, Any]:
    """Calibrates ``run/best.pt`` on the calibration split and reports on the test split;
    writes ``calibration.json``, ``report.json`` and the plots into `run`. The thresholds
    meet their FNR targets with `fnr_confidence` (one-sided Wilson bound on the calibration
    split's positives; None: the point estimate)."""
    if not 0.0 <= target_fnr_down <= target_fnr_up < 1.0:
        raise ValueError("need 0 <= target_fnr_down <= target_fnr_up < 1")
    run = Path(run)
    run_cfg = read_json(run / "config.json")
    data_dir = Path(data) if data is not None else Path(run_cfg["dataset"]["path"])
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model, ck = load_checkpoint(run / "best.pt", device)
    target = (run_cfg.get("train_config") or {}).get("target", "collision")
    cal = load_split(data_dir, "calib", target=target)
    test = load_split(data_dir, "test", target=target)
    js = model.cfg.joint_state
    pc = predict(model, cal.model_obs(js), cal.actions)
    pt = predict(model, test.model_obs(js), test.actions)
    yc = cal.y > 0.5
    t, b = fit_temperature(pc["logit"], yc, method)
    p_cal = _prob(pc["logit"], t, b)
    nll_before = float(
        torch.nn.functional.binary_cross_entropy_with_logits(
            torch.as_tensor(pc["logit"]), torch.as_tensor(yc, dtype=torch.float64)
        )
    )
    p_eps = np.clip(p_cal, 1e-12, 1 - 1e-12)
    nll_after = float(-np.mean(yc * np.log(p_eps) + (~yc) * np.log(1 - p_eps)))
    tau_up = M.threshold_for_fnr(yc, p_cal, target_fnr_up, fnr_confidence)
    tau_down = min(M.threshold_for_fnr(yc, p_cal, target_fnr_down, fnr_confidence), tau_up)
    calib = {
        "method": method,
        "temperature": t,
        "bias": b,
        "tau_up": tau_up,
        "tau_down": tau_down,
        "target_fnr_up": target_fnr_up,
        "target_fnr_down": target_fnr_down,
        "fnr_confidence": fnr_confidence,
        "calib_nll_before": nll_before,
        "calib_nll_after": nll_after,
        "calib_samples": len(cal),
        "calib_positives": int(yc.sum()),
        "checkpoint_epoch": ck.get("best", {}).get("epoch"),
        "manifest_sha256": ck.get("manifest_sha256"),
    }
    write_json(run / "calibration.json", M.json_safe(calib), allow_nan=False)
    report: dict[str, Any] = {
        "calibration": calib,
        "calib": evaluate_split(cal, pc, t, b, tau_up, tau_down, bins),
        "test": evaluate_split(test, pt, t, b, tau_up, tau_down, bins),
        "test_reliability": M.reliability(test.y > 0.5, _prob(pt["logit"], t, b), bins),
        "test_uncalibrated": {"ece": M.ece(test.y > 0.5, _prob(pt["logit"], 1.0, 0.0), bins)},
        "calibration_methods": _methods(pc["logit"], yc, pt["logit"], test.y > 0.5, bins),
    }
    if plots:
        report["plots"] = _plots(
            run, test.y > 0.5, _prob(pt["logit"], t, b), tau_up, tau_down, "test split", bins
        )
    write_json(run / "report.json", M.json_safe(report), default=_json_default, allow_nan=False)
    r = report["test"]
    log(
        f"T = {t:.4f}{f', b = {b:+.4f}' if method == 'platt' else ''}; tau_up = {tau_up:.4g} (calib FNR <= {target_fnr_up:.2%}), "
        f"tau_down = {tau_down:.4g} (<= {target_fnr_down:.2%})"
    )
    log(
        f"test: AUROC {r['auroc']:.4f}, AUPRC {r['auprc']:.4f}, ECE {r['ece']:.4f}; at tau_up FNR {r['at_tau_up']['fnr']:.3%} "
        f"FPR {r['at_tau_up']['fpr']:.2%}; at tau_down FNR {r['at_tau_down']['fnr']:.3%} FPR {r['at_tau_down']['fpr']:.2%}; "
        f"d_min MAE {r['d_min_mae_mm']:.2f} mm, TTC MAE {r['ttc_mae_s']:.4f} s"
    )
    return report


def _methods(lc: np.ndarray, yc: np.ndarray, lt: np.ndarray, yt: np.ndarray, bins: int) -> dict[str, Any]:
    """Both calibration methods fitted on the calibration split, scored on the test split
    (the thresholds do not depend on the choice: both maps are monotonic)."""
    out = {}
    for m in ("temperature", "platt"):
        t, b = fit_temperature(lc, yc, m)
        p = np.clip(_prob(lt, t, b), 1e-12, 1 - 1e-12)
        out[m] = {
            "temperature": t,
            "bias": b,
            "test_ece": M.ece(yt, p, bins),
            "test_nll": float(-np.mean(yt * np.log(p) + (~yt) * np.log(1 - p))),
        }
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o)}")
