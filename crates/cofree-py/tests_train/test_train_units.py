"""Unit tests of the estimator's parts: model shapes and masking, presets, metrics,
thresholds, temperature fit, prefix labels."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cofree.train import metrics as M
from cofree.train.calibrate import fit_temperature
from cofree.train.data import load_split, prefix_labels
from cofree.train.model import PRESETS, ModelConfig, RiskEstimator, count_parameters, preset


def _inputs(b=8, cfg=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    cfg = cfg or ModelConfig()
    return torch.randn(b, cfg.obs_dim, generator=g), torch.randn(b, cfg.horizon, 14, generator=g) * 0.01


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_build_and_heads_are_nonnegative(name):
    cfg = preset(name)
    if name == "paper":
        assert (cfg.depth, cfg.width, cfg.heads) == (4, 384, 8)
    m = RiskEstimator(cfg).eval()
    obs, act = _inputs(cfg=cfg)
    logit, d, t = m(obs, act)
    assert logit.shape == d.shape == t.shape == (8,)
    assert (d >= 0).all() and (t >= 0).all()
    assert count_parameters(m) > 0


def test_config_validation():
    with pytest.raises(ValueError, match="obs_tokens"):
        preset("small", obs_tokens=1)
    with pytest.raises(ValueError, match="multiple"):
        preset("small", width=30, heads=4)
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")
    assert ModelConfig.from_dict({**preset("mlp").to_dict(), "unknown": 1}).arch == "mlp"


@pytest.mark.parametrize("name", ["tiny", "mlp"])
def test_masked_steps_do_not_change_the_output(name):
    cfg = preset(name, dropout=0.0)
    m = RiskEstimator(cfg).eval()
    obs, act = _inputs(4, cfg)
    h = 5
    valid = (torch.arange(cfg.horizon) < h).expand(4, cfg.horizon)
    act2 = act.clone()
    act2[:, h:] += torch.randn_like(act2[:, h:])
    a = m(obs, act, valid)
    b = m(obs, act2, valid)
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-6)
    # and without the mask the later steps matter
    assert not torch.allclose(m(obs, act)[0], m(obs, act2)[0])


def test_quaternion_sign_is_irrelevant():
    cfg = preset("tiny", dropout=0.0)
    m = RiskEstimator(cfg).eval()
    obs, act = _inputs(4, cfg)
    flipped = obs.clone()
    z = cfg.z_dim
    flipped[:, z + 3 : z + 7] *= -1
    flipped[:, z + 10 : z + 14] *= -1
    for x, y in zip(m(obs, act), m(flipped, act)):
        assert torch.allclose(x, y, atol=1e-6)


def test_auroc_matches_pair_count():
    g = np.random.default_rng(0)
    y = g.random(300) < 0.3
    p = np.round(g.random(300) + y * 0.3, 2)  # ties on purpose
    pos, neg = p[y], p[~y]
    brute = ((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (
        len(pos) * len(neg)
    )
    assert M.auroc(y, p) == pytest.approx(brute, abs=1e-12)
    assert M.auroc(y, y.astype(float)) == 1.0
    assert np.isnan(M.auroc(np.zeros(5), np.arange(5.0)))


def test_average_precision_and_ece():
    y = np.array([1, 1, 0, 0], bool)
    assert M.average_precision(y, np.array([0.9, 0.8, 0.2, 0.1])) == pytest.approx(1.0)
    assert M.average_precision(y, np.array([0.1, 0.2, 0.8, 0.9])) == pytest.approx(0.5 / 3 + 0.5 / 2)
    p = np.full(1000, 0.3)
    yy = np.arange(1000) < 300
    assert M.ece(yy, p) == pytest.approx(0.0, abs=1e-12)
    assert M.ece(yy, np.full(1000, 0.8)) == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("target", [0.0, 0.001, 0.01, 0.1])
def test_threshold_for_fnr(target):
    g = np.random.default_rng(1)
    y = g.random(5000) < 0.3
    p = np.clip(g.normal(0.3 + 0.4 * y, 0.15), 0, 1)
    tau = M.threshold_for_fnr(y, p, target)
    r = M.rates(y, p, tau)
    assert r["fnr"] <= target + 1e-12
    # one positive more would exceed the target: the next-smallest positive lies above tau
    k = int(np.floor(target * y.sum()))
    assert r["false_negatives"] == k


def test_temperature_fit_recovers_a_known_temperature():
    g = np.random.default_rng(2)
    true_logit = g.normal(0, 2, 20000)
    y = g.random(20000) < 1 / (1 + np.exp(-true_logit))
    t, b = fit_temperature(true_logit * 3.0, y)
    assert t == pytest.approx(3.0, rel=0.05) and b == 0.0
    t2, b2 = fit_temperature(true_logit * 3.0 + 6.0, y, method="platt")
    assert t2 == pytest.approx(3.0, rel=0.05) and b2 == pytest.approx(-2.0, abs=0.15)


def test_prefix_labels(dataset):
    s = load_split(dataset, "train")
    t = s.tensors()
    H = s.horizon
    y, d, _ttc = prefix_labels(t, H, H, 1 / 30)
    assert torch.equal(y, t["y"])
    assert torch.equal(d, torch.clamp(t["d_min_mm"], min=0))
    prev = None
    for h in (2, 4, 8, 12, H):
        yh, dh, th = prefix_labels(t, h, H, 1 / 30)
        assert (yh <= t["y"]).all(), "a prefix cannot collide where the whole chunk does not"
        assert (dh >= torch.clamp(t["d_min_mm"], min=0) - 1e-3).all()
        assert (th <= h / 30 + 1e-6).all()
        assert (yh[t["feasible"] < 0.5] == 1).all()
        if prev is not None:
            assert (yh >= prev[0]).all() and (dh <= prev[1] + 1e-3).all()
        prev = (yh, dh)
