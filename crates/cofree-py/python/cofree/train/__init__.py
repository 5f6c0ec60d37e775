"""Training pipeline of the learned self-collision risk estimator (needs PyTorch; the
``train`` extra).

Stages, each a module and a ``python -m cofree.train`` subcommand:

* `cofree.train.data`: loading `cofree-datagen` splits, prefix labels for the curriculum;
* `cofree.train.model`: the estimator (temporal Transformer or MLP, three heads);
* `cofree.train.train`: pre-training (weighted BCE + distance MSE + TTC L1, near-miss
  oversampling, horizon curriculum, early stopping, checkpoints, resume);
* `cofree.train.calibrate`: temperature scaling, tau_up / tau_down from the ROC on the
  calibration split, the test report and plots;
* `cofree.train.export`: ONNX with the standardization and the temperature inside, the
  metadata JSON, the torch/onnxruntime parity check, the one-core latency benchmark;
* `cofree.train.compare` and `cofree.train.ship`: several configurations side by side, and
  the shipped model from scratch.

See ``docs/estimator.md``.
"""

__all__ = ["calibrate", "cli", "compare", "data", "defaults", "export", "metrics", "model", "ship", "train"]
