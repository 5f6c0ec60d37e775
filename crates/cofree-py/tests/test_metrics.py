"""The estimator's metrics (`cofree.train.metrics`, NumPy) against scikit-learn's on the same
data: AUROC, the ROC curve, average precision and the expected calibration error."""

import numpy as np
import pytest

from cofree.train import metrics as M

sk = pytest.importorskip("sklearn.metrics")
calibration = pytest.importorskip("sklearn.calibration")


def _scores(seed: int, n: int, ties: bool):
    g = np.random.default_rng(seed)
    y = g.random(n) < 0.3
    p = 1.0 / (1.0 + np.exp(-(2.0 * y - 1.0 + g.normal(0.0, 1.2, n))))
    if ties:  # a quantized head: many tied scores
        p = np.round(p, 2)
    return y, p


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("ties", [False, True])
def test_auroc_roc_and_average_precision_match_scikit_learn(seed, ties):
    y, p = _scores(seed, 5000, ties)
    assert M.auroc(y, p) == pytest.approx(sk.roc_auc_score(y, p), abs=1e-12)
    fpr, tpr, thr = M.roc_curve(y, p)
    fpr_s, tpr_s, thr_s = sk.roc_curve(y, p, drop_intermediate=False)
    np.testing.assert_allclose(fpr, fpr_s, atol=1e-12)
    np.testing.assert_allclose(tpr, tpr_s, atol=1e-12)
    np.testing.assert_array_equal(thr[1:], thr_s[1:])
    assert M.average_precision(y, p) == pytest.approx(sk.average_precision_score(y, p), abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("bins", [10, 15])
def test_ece_matches_scikit_learns_calibration_curve(seed, bins):
    y, p = _scores(seed, 5000, ties=False)
    # equal-width bins; scikit-learn's bins are closed on the left, ours on the right, which
    # differ only for a score exactly on an edge (continuous scores: none)
    true, pred = calibration.calibration_curve(y, p, n_bins=bins, strategy="uniform")
    ids = np.searchsorted(np.linspace(0.0, 1.0, bins + 1)[1:-1], p)
    counts = np.bincount(ids, minlength=bins)
    counts = counts[counts > 0]
    expected = float(np.sum(np.abs(true - pred) * counts) / len(p))
    assert M.ece(y, p, bins=bins) == pytest.approx(expected, abs=1e-12)
    rel = M.reliability(y, p, bins=bins)
    seen = np.asarray(rel["count"]) > 0
    np.testing.assert_allclose(np.asarray(rel["observed"])[seen], true, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rel["confidence"])[seen], pred, atol=1e-12)
