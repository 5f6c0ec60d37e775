"""Classification and calibration metrics in numpy (no scikit-learn needed).

Convention: a chunk is flagged risky when ``p > tau`` (the gate blocks when the risk exceeds
tau_up). FNR(tau) = share of positives (collisions) with ``p <= tau``; FPR(tau) = share of
negatives with ``p > tau``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "auroc",
    "average_precision",
    "roc_curve",
    "pr_curve",
    "ece",
    "reliability",
    "rates",
    "threshold_for_fnr",
    "wilson_upper",
    "json_safe",
]


def _check(y: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y).astype(bool).ravel()
    p = np.asarray(p, np.float64).ravel()
    if y.shape != p.shape:
        raise ValueError(f"labels {y.shape} and scores {p.shape} differ in shape")
    return y, p


def auroc(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U with average ranks for ties); NaN if a class
    is missing."""
    y, p = _check(y, p)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(p, kind="mergesort")
    ps = p[order]
    ranks = np.empty(len(p), np.float64)
    r = np.arange(1, len(p) + 1, dtype=np.float64)
    # average ranks of tied runs
    starts = np.flatnonzero(np.concatenate([[True], ps[1:] != ps[:-1]]))
    ends = np.concatenate([starts[1:], [len(p)]])
    avg = np.repeat((r[starts] + r[ends - 1]) / 2.0, ends - starts)
    ranks[order] = avg
    u = ranks[y].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def roc_curve(y: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fpr, tpr, thresholds) with decreasing thresholds (flag = p >= threshold)."""
    y, p = _check(y, p)
    order = np.argsort(-p, kind="mergesort")
    ps, ys = p[order], y[order]
    distinct = np.flatnonzero(np.concatenate([ps[1:] != ps[:-1], [True]]))
    tps = np.cumsum(ys)[distinct]
    fps = (distinct + 1) - tps
    n_pos, n_neg = max(int(y.sum()), 1), max(int((~y).sum()), 1)
    tpr = np.concatenate([[0.0], tps / n_pos])
    fpr = np.concatenate([[0.0], fps / n_neg])
    thr = np.concatenate([[np.inf], ps[distinct]])
    return fpr, tpr, thr


def pr_curve(y: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(recall, precision) over decreasing thresholds."""
    y, p = _check(y, p)
    order = np.argsort(-p, kind="mergesort")
    ps, ys = p[order], y[order]
    distinct = np.flatnonzero(np.concatenate([ps[1:] != ps[:-1], [True]]))
    tps = np.cumsum(ys)[distinct]
    n_flag = distinct + 1
    precision = tps / n_flag
    recall = tps / max(int(y.sum()), 1)
    return np.concatenate([[0.0], recall]), np.concatenate([[1.0], precision])


def average_precision(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the precision-recall curve as average precision (step-wise sum)."""
    y, _ = _check(y, p)
    if not y.any():
        return float("nan")
    recall, precision = pr_curve(y, p)
    return float(np.sum(np.diff(recall) * precision[1:]))


def reliability(y: np.ndarray, p: np.ndarray, bins: int = 15) -> dict[str, list[float]]:
    """Equal-width bins over [0, 1]: per bin the count, mean confidence and observed rate."""
    y, p = _check(y, p)
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1], right=True), 0, bins - 1)
    count = np.bincount(idx, minlength=bins).astype(np.float64)
    conf = np.bincount(idx, weights=p, minlength=bins)
    pos = np.bincount(idx, weights=y.astype(np.float64), minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.where(count > 0, conf / count, np.nan)
        rate = np.where(count > 0, pos / count, np.nan)
    return {
        "edges": edges.tolist(),
        "count": count.tolist(),
        "confidence": mean_conf.tolist(),
        "observed": rate.tolist(),
    }


def ece(y: np.ndarray, p: np.ndarray, bins: int = 15) -> float:
    """Expected calibration error: sum over equal-width bins of |rate - confidence| weighted
    by the bin's share of samples."""
    r = reliability(y, p, bins)
    count = np.asarray(r["count"])
    gap = np.abs(np.nan_to_num(np.asarray(r["observed"])) - np.nan_to_num(np.asarray(r["confidence"])))
    return float((gap * count).sum() / max(count.sum(), 1.0))


def rates(y: np.ndarray, p: np.ndarray, tau: float) -> dict[str, float]:
    """FNR, FPR, TPR, precision and flagged share at threshold `tau` (flag = p > tau)."""
    y, p = _check(y, p)
    flag = p > tau
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    fn = int((y & ~flag).sum())
    fp = int((~y & flag).sum())
    tp = n_pos - fn
    return {
        "threshold": float(tau),
        "fnr": fn / n_pos if n_pos else float("nan"),
        "fpr": fp / n_neg if n_neg else float("nan"),
        "tpr": tp / n_pos if n_pos else float("nan"),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "flagged": float(flag.mean()) if len(p) else float("nan"),
        "false_negatives": fn,
        "false_positives": fp,
    }


def json_safe(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def wilson_upper(k: int, n: int, confidence: float) -> float:
    """One-sided Wilson score upper confidence bound of a binomial rate k / n."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(confidence)
    ph = k / n
    centre = ph + z * z / (2 * n)
    spread = z * np.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n))
    return float((centre + spread) / (1 + z * z / n))


def threshold_for_fnr(y: np.ndarray, p: np.ndarray, target: float, confidence: float | None = None) -> float:
    """The largest threshold whose FNR (share of positives with p <= tau) is <= `target`:
    midway between the k-th and (k+1)-th smallest positive score, k = floor(target n_pos)
    (the k-th being 0 for k = 0). With `confidence` (e.g. 0.95), k is instead the largest
    count of misses whose one-sided Wilson upper bound on the FNR is <= `target`, so the
    rate holds on new data from the same distribution with that confidence rather than
    only on the calibration split."""
    y, p = _check(y, p)
    pos = np.sort(p[y])
    if len(pos) == 0:
        raise ValueError("no positives: cannot choose a threshold for a false-negative rate")
    k = int(np.floor(target * len(pos) + 1e-9))
    if confidence is not None:
        while k > 0 and wilson_upper(k, len(pos), confidence) > target:
            k -= 1
    k = min(k, len(pos) - 1)
    hi = pos[k]
    lo = pos[k - 1] if k > 0 else 0.0
    tau = 0.5 * (lo + hi)
    # a threshold equal to a tied score would flag fewer positives; step just below hi
    if tau >= hi:
        tau = np.nextafter(hi, -np.inf)
    return float(tau)
