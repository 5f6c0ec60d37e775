"""Defaults of the shipped estimator, importable without PyTorch (the command line builds
its help from them)."""

__all__ = ["SHIP_PRESET", "SHIP_NAME", "SHIP_DEFAULTS"]

#: The configuration shipped by default (see docs/estimator.md, "Results").
SHIP_PRESET = "mlp"
SHIP_NAME = "risk_estimator"
#: Defaults of ``python -m cofree.train ship`` that differ from ``train`` / ``calibrate``:
#: more data (generalization across scenes is what limits the estimator), the CPU-budget
#: learning rate, the regularized visual code, and temperature + bias calibration (the
#: positive weighting and the oversampling shift the prior, which a temperature alone
#: cannot undo), and the ``contact`` target (joint-limit feasibility is checked exactly by the
#: control step's IK, so the estimator only has to learn what geometry it cannot see), and
#: tau_down at 0.5 % FNR (0.1 % put it so low that intentional close contact, a hand-over or a
#: cap removal, never resumed; 0.5 % gives tau_down / tau_up ~ 0.38, the paper's 0.30 / 0.85).
SHIP_DEFAULTS = {
    "samples": 2_000_000,
    "epochs": 20,
    "lr": 1e-3,
    "z_noise": 1.0,
    "z_dropout": 0.3,
    "method": "platt",
    "target": "contact",
    "seed": 11,
    "target_fnr_down": 0.005,
}
