"""Closed-loop post-training of the risk estimator on logged `cofreed` rollouts (the paper's
second training stage), and the policy-side data it feeds.

Stages (each a subcommand of ``cofree-posttrain``; ``run`` does them all):

1. ``ingest``: logs into a `cofree.logs.RolloutBuffer` (deduplicated, numpy shards).
2. ``relabel``: every control cycle with a Cartesian chunk and a full horizon of feedback
   after it becomes one window: the observation of the measured state and, as the action
   stream, the measured motion over the next H cycles as Cartesian increments (``windows =
   "measured"``; ``"chosen"`` takes the chosen candidate's chunk instead). Labels: the
   measured joint trajectory replayed against the geometry (`Robot.label`, joint mode:
   clearance, contact, TTC) plus contact evidence from the feedback: the firmware's
   collision-protection flag, its status word, effort over a threshold, and tracking errors
   (command vs the feedback ``lag`` cycles later) over a threshold. ``evidence`` records
   which of them fired (bitmask, `EVIDENCE`). Windows are grouped into blocks of
   ``block_s`` seconds per rollout; blocks (never single windows) go to the train /
   calibration / test splits, and a window whose horizon reaches into a block of another
   split is dropped. The result is a `cofree-datagen`-format directory, so the training
   package's loaders, `calibrate` and `export_onnx` read it unchanged.
3. ``train``: post-training from the nominal checkpoint with the paper's schedule (at most
   30 epochs, batch 64, lr 1e-4, AdamW, the nominal's loss weights; the observation encoder
   frozen for the first 3 epochs; early stopping on the calibration loss), then temperature
   scaling and the operating points on the calibration split (`cofree.train.calibrate`),
   the ONNX export (`cofree.train.export`) and ``posttrain_report.json`` +
   ``posttrain_comparison.png``: nominal vs post-trained on the same test windows.
4. ``export-policy-data``: D_safe (cycles whose chosen chunk has risk <= tau_down under the
   post-trained model), risk weights ``w = exp(-kappa E)`` and safe-vs-unsafe preference
   pairs (chosen low-risk vs rejected high-risk candidates of one state), as parquet when
   pyarrow is installed, else ``.npz`` + a JSON column description.

Modules, one per stage: `cofree.posttrain.relabel` (windows and labels of one rollout),
`cofree.posttrain.dataset` (the buffer into a split data set), `cofree.posttrain.train`
(post-training and the whole ``train`` stage), `cofree.posttrain.calibrate` (calibration
and the nominal-vs-post-trained comparison), `cofree.posttrain.policy` (the policy-side
data) and `cofree.posttrain.cli` (``cofree-posttrain``, ``python -m cofree.posttrain``).
"""

from __future__ import annotations

from .calibrate import calibrate_posttrained, compare_models
from .cli import main
from .dataset import SPLITS, build_dataset
from .policy import POLICY_COLUMNS, export_policy_data
from .relabel import DT_DEFAULT, EVIDENCE, RelabelConfig, evidence_names, relabel_rollout
from .train import PostTrainConfig, post_train, train_calibrate_export

__all__ = [
    "EVIDENCE",
    "evidence_names",
    "RelabelConfig",
    "PostTrainConfig",
    "relabel_rollout",
    "build_dataset",
    "post_train",
    "compare_models",
    "export_policy_data",
    "main",
    "DT_DEFAULT",
    "SPLITS",
    "calibrate_posttrained",
    "train_calibrate_export",
    "POLICY_COLUMNS",
]
