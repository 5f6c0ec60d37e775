"""Calibration of the post-trained model on the logged calibration split, and the
comparison of the nominal (as shipped and re-calibrated) and the post-trained model on the
logged test windows (``posttrain_report.json``, ``posttrain_comparison.png``). Needs
PyTorch."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._util import eprint as _log
from .._util import read_json, write_json
from .relabel import EVIDENCE

__all__ = ["calibrate_posttrained", "compare_models"]


def _nominal_dir(nominal: str | Path) -> Path:
    p = Path(nominal)
    return p if p.is_dir() else p.parent


def calibrate_posttrained(
    run: str | Path, nominal: str | Path, log: Callable[..., None] = _log
) -> dict[str, Any]:
    """Temperature scaling and operating points on the calibration split with the nominal's
    method and FNR targets (`cofree.train.calibrate.calibrate`). When the calibration split
    has no contact the thresholds cannot be chosen: T is fitted, tau_up / tau_down stay the
    nominal's (``thresholds_from = "nominal"``)."""
    from ..train import metrics as M
    from ..train.calibrate import calibrate, fit_temperature
    from ..train.data import load_split
    from ..train.train import load_checkpoint, predict

    run = Path(run)
    ncal = read_json(_nominal_dir(nominal) / "calibration.json")
    kw = {
        "target_fnr_up": ncal.get("target_fnr_up", 0.01),
        "target_fnr_down": ncal.get("target_fnr_down", 0.001),
        "method": ncal.get("method", "temperature"),
        "fnr_confidence": ncal.get("fnr_confidence", 0.95),
    }
    cfg = read_json(run / "config.json")
    target = cfg["train_config"].get("target", "collision")
    cal = load_split(cfg["dataset"]["path"], "calib", target=target)
    if (cal.y > 0.5).sum() > 0 and (cal.y < 0.5).sum() > 0:
        rep = calibrate(run, log=log, **kw)
        c = rep["calibration"]
        c["thresholds_from"] = "calibration_split"
    else:
        model, _ = load_checkpoint(run / "best.pt")
        pc = predict(model, cal.model_obs(model.cfg.joint_state), cal.actions)
        t, b = (
            fit_temperature(pc["logit"], cal.y > 0.5, kw["method"])
            if len(cal)
            else (ncal["temperature"], ncal.get("bias", 0.0))
        )
        c = {
            **kw,
            "temperature": t,
            "bias": b,
            "tau_up": ncal["tau_up"],
            "tau_down": ncal["tau_down"],
            "calib_samples": len(cal),
            "calib_positives": int((cal.y > 0.5).sum()),
            "thresholds_from": "nominal",
        }
        log(
            "the calibration split has no contact (or no safe window): thresholds kept from the nominal model"
        )
    write_json(run / "calibration.json", M.json_safe(c))
    return c


def compare_models(
    data: str | Path,
    nominal: str | Path,
    run: str | Path,
    out: str | Path | None = None,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """Nominal (its own calibration), nominal re-calibrated on the logged calibration split,
    and the post-trained model on the same logged test windows: `evaluate_split` metrics
    (AUROC, AUPRC, ECE, Brier, FNR/FPR at each model's thresholds, d_min / TTC MAE) and the
    contact rate per evidence kind; writes ``posttrain_report.json`` and
    ``posttrain_comparison.png`` into `out` (default `run`)."""
    from ..train import metrics as M
    from ..train.calibrate import _prob, evaluate_split, fit_temperature
    from ..train.data import load_split
    from ..train.train import load_checkpoint, predict

    run = Path(run)
    out = Path(out) if out is not None else run
    cfg = read_json(run / "config.json")
    target = cfg["train_config"].get("target", "collision")
    test = load_split(data, "test", target=target)
    cal = load_split(data, "calib", target=target)
    ncal = read_json(_nominal_dir(nominal) / "calibration.json")
    pcal = read_json(run / "calibration.json")
    nm, _ = load_checkpoint(nominal)
    pm, _ = load_checkpoint(run / "best.pt")
    js = nm.cfg.joint_state
    pn_t, pp_t = predict(nm, test.model_obs(js), test.actions), predict(pm, test.model_obs(js), test.actions)
    pn_c = predict(nm, cal.model_obs(js), cal.actions)
    yc = cal.y > 0.5
    if yc.any() and (~yc).any():
        t_re, b_re = fit_temperature(pn_c["logit"], yc, ncal.get("method", "temperature"))
    else:
        t_re, b_re = ncal["temperature"], ncal.get("bias", 0.0)
    models = {
        "nominal": (pn_t, ncal["temperature"], ncal.get("bias", 0.0), ncal["tau_up"], ncal["tau_down"]),
        "nominal_recalibrated": (pn_t, t_re, b_re, ncal["tau_up"], ncal["tau_down"]),
        "posttrained": (pp_t, pcal["temperature"], pcal.get("bias", 0.0), pcal["tau_up"], pcal["tau_down"]),
    }
    ev = np.load(Path(data) / "test" / "evidence.npy")
    res: dict[str, Any] = {
        "test_windows": len(test),
        "test_contacts": int((test.y > 0.5).sum()),
        "evidence_counts": {k: int(((ev & b) > 0).sum()) for k, b in EVIDENCE.items()},
        "models": {},
        "note": "logged test windows of the post-training data set",
    }
    probs = {}
    for name, (pr, t, b, tu, td) in models.items():
        if len(test) == 0:
            break
        r = evaluate_split(test, pr, t, b, tu, td)
        r.pop("per_task", None)
        r["temperature"], r["bias"], r["tau_up"], r["tau_down"] = t, b, tu, td
        p = _prob(pr["logit"], t, b)
        r["mean_risk_contact"] = float(p[test.y > 0.5].mean()) if (test.y > 0.5).any() else float("nan")
        r["mean_risk_safe"] = float(p[test.y < 0.5].mean()) if (test.y < 0.5).any() else float("nan")
        r["recall_by_evidence_at_tau_up"] = {
            k: float(np.mean(p[(ev & bit) > 0] > tu)) if ((ev & bit) > 0).any() else None
            for k, bit in EVIDENCE.items()
        }
        res["models"][name] = r
        probs[name] = p
    if len(test):
        res["z_contribution"] = {
            "nominal": z_contribution(nm, test, ncal["temperature"], ncal.get("bias", 0.0), ncal["tau_up"]),
            "posttrained": z_contribution(
                pm, test, pcal["temperature"], pcal.get("bias", 0.0), pcal["tau_up"]
            ),
        }
    res = M.json_safe(res)
    write_json(out / "posttrain_report.json", res)
    if probs:
        _comparison_plot(out / "posttrain_comparison.png", test.y > 0.5, probs, models)
        res["plot"] = "posttrain_comparison.png"
    for name, r in res["models"].items():
        log(
            f"{name:>22}: AUROC {r['auroc']}, ECE {r['ece']:.4f}, Brier {r['brier']:.4f}, "
            f"FNR@tau_up {r['at_tau_up']['fnr']}, FPR@tau_up {r['at_tau_up']['fpr']}, d_min MAE {r['d_min_mae_mm']:.1f} mm"
        )
    return res


def z_contribution(
    model: Any, split: Any, temperature: float, bias: float, tau_up: float, seed: int = 0
) -> dict[str, Any]:
    """What the visual code z contributes to a model's ranking on `split`: AUROC, and FNR / FPR
    at `tau_up`, with z as logged, with z set to zero, and with z shuffled across samples
    (seeded). A model that ignores z scores the same in all three."""
    from ..train import metrics as M
    from ..train.calibrate import _prob
    from ..train.train import predict

    js = model.cfg.joint_state
    obs = split.model_obs(js)
    zd = split.z_dim
    out: dict[str, Any] = {"samples": len(split), "z_dim": zd}
    y = split.y > 0.5
    variants = {"with_z": obs}
    zero = obs.copy()
    zero[:, :zd] = 0.0
    variants["z_zeroed"] = zero
    shuf = obs.copy()
    shuf[:, :zd] = obs[np.random.default_rng(seed).permutation(len(obs)), :zd]
    variants["z_shuffled"] = shuf
    for name, o in variants.items():
        p = _prob(predict(model, o, split.actions)["logit"], temperature, bias)
        r = M.rates(y, p, tau_up)
        out[name] = {"auroc": M.auroc(y, p), "fnr_at_tau_up": r.get("fnr"), "fpr_at_tau_up": r.get("fpr")}
    return M.json_safe(out)


def _comparison_plot(
    path: Path, y: np.ndarray, probs: dict[str, np.ndarray], models: dict[str, tuple]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..train import metrics as M

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), dpi=110)
    ax = axes[0]
    for name, p in probs.items():
        if y.any() and (~y).any():
            fpr, tpr, _ = M.roc_curve(y, p)
            ax.plot(fpr, tpr, lw=1.5, label=f"{name} (AUROC {M.auroc(y, p):.3f})")
    ax.plot([0, 1], [0, 1], ":", color="0.6")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title("ROC, logged test windows")
    if len(ax.lines) > 1:
        ax.legend(fontsize=7, loc="lower right")
    ax = axes[1]
    for name, p in probs.items():
        r = M.reliability(y, p, 10)
        e = np.asarray(r["edges"])
        ax.plot(
            0.5 * (e[1:] + e[:-1]),
            np.asarray(r["observed"], float),
            "o-",
            ms=3,
            label=f"{name} (ECE {M.ece(y, p, 10):.3f})",
        )
    ax.plot([0, 1], [0, 1], ":", color="0.6")
    ax.set_xlabel("predicted risk")
    ax.set_ylabel("observed contact rate")
    ax.set_title("Reliability")
    ax.legend(fontsize=7, loc="upper left")
    ax = axes[2]
    for name, p in probs.items():
        ax.plot(p, lw=1, label=name)
        ax.axhline(models[name][3], ls="--", lw=0.7, color=ax.lines[-1].get_color())
    ax.fill_between(
        np.arange(len(y)), 0, 1, where=y, color="C3", alpha=0.15, label="contact label", step="mid"
    )
    ax.set_xlabel("test window")
    ax.set_ylabel("calibrated risk")
    ax.set_title("Risk per window (dashed: tau_up)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
