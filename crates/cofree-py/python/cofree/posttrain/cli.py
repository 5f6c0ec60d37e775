"""``cofree-posttrain`` / ``python -m cofree.posttrain``: ``ingest``, ``relabel``, ``train``,
``export-policy-data`` and ``run`` (all of them), as described in `cofree.posttrain`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .._util import add_version
from .._util import eprint as _log
from ..logs import RolloutBuffer
from .dataset import build_dataset
from .policy import export_policy_data
from .relabel import RelabelConfig
from .train import PostTrainConfig, train_calibrate_export

__all__ = ["main"]


def _relabel_args(p: argparse.ArgumentParser) -> None:
    d = RelabelConfig()
    p.add_argument("--windows", choices=("measured", "chosen"), default=d.windows)
    p.add_argument("--effort-threshold", type=float, default=d.effort_threshold_nm, help="N m")
    p.add_argument("--tracking-threshold", type=float, default=d.tracking_threshold_rad, help="rad")
    p.add_argument("--tracking-lag", type=int, default=d.tracking_lag, help="cycles")
    p.add_argument("--block-s", type=float, default=d.block_s, help="seconds per split block")
    p.add_argument("--split", default="0.6,0.2,0.2", help="train,calib,test fractions of the blocks")
    p.add_argument("--split-seed", type=int, default=d.seed)


def _relabel_config(a: argparse.Namespace) -> RelabelConfig:
    fr = tuple(float(x) for x in a.split.split(","))
    if len(fr) != 3:
        raise SystemExit("--split needs three fractions")
    return RelabelConfig(
        windows=a.windows,
        effort_threshold_nm=a.effort_threshold,
        tracking_threshold_rad=a.tracking_threshold,
        tracking_lag=a.tracking_lag,
        block_s=a.block_s,
        split_fractions=fr,
        seed=a.split_seed,
    )


def _train_args(p: argparse.ArgumentParser) -> None:
    d = PostTrainConfig()
    p.add_argument("--nominal", required=True, help="nominal run directory (best.pt + calibration.json)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--freeze-epochs", type=int, default=d.freeze_epochs)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--device", default=d.device)
    p.add_argument("--no-latency", action="store_true", help="skip the export's latency benchmark")


def _post_config(a: argparse.Namespace, data: str, out: str) -> PostTrainConfig:
    if a.epochs > 30:
        _log("note: the paper's schedule uses at most 30 epochs")
    return PostTrainConfig(
        data=data,
        nominal=a.nominal,
        out=out,
        epochs=a.epochs,
        batch_size=a.batch_size,
        lr=a.lr,
        freeze_epochs=a.freeze_epochs,
        patience=a.patience,
        seed=a.seed,
        threads=a.threads,
        progress=not a.quiet,
        device=a.device,
    )


def _ingest(buf: RolloutBuffer, logs: list[str], quiet: bool) -> None:
    for p in logs:
        r = buf.add(p, progress=not quiet)
        _log(
            f"{p}: {r['action']} {r['rollout_id']} ({r['cycles']} cycles){' - ' + r['why'] if r['why'] else ''}"
        )


def main(argv: list[str] | None = None) -> int:
    """``cofree-posttrain {ingest,relabel,train,export-policy-data,run}``."""
    # the description: the first paragraph of the package docstring
    doc = sys.modules[__package__].__doc__ or ""
    ap = argparse.ArgumentParser(prog="cofree-posttrain", description=doc.split("\n\n")[0])
    add_version(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("ingest", help="add cofreed logs (files or directories) to a rollout buffer")
    p.add_argument("--buffer", required=True)
    p.add_argument("logs", nargs="+")
    p = sub.add_parser("relabel", help="relabel the buffer's rollouts into a post-training data set")
    p.add_argument("--buffer", required=True)
    p.add_argument("--out", default=None, help="data set directory (default BUFFER/dataset)")
    _relabel_args(p)
    p = sub.add_parser("train", help="post-train from the nominal checkpoint, calibrate, export, compare")
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    _train_args(p)
    p = sub.add_parser("export-policy-data", help="D_safe, risk weights and preference pairs")
    p.add_argument("--buffer", required=True)
    p.add_argument("--run", required=True, help="scoring run (post-trained) directory")
    p.add_argument("--out", required=True)
    p.add_argument("--kappa", type=float, default=5.0)
    p.add_argument("--format", choices=("auto", "parquet", "npz"), default="auto")
    p = sub.add_parser("run", help="ingest + relabel + train + export-policy-data")
    p.add_argument("--buffer", required=True)
    p.add_argument(
        "--out", required=True, help="run directory (data set in OUT/dataset, policy data in OUT/policy)"
    )
    p.add_argument("--kappa", type=float, default=5.0)
    p.add_argument("logs", nargs="*")
    _relabel_args(p)
    _train_args(p)
    a = ap.parse_args(argv)
    if a.cmd == "ingest":
        _ingest(RolloutBuffer(a.buffer), a.logs, a.quiet)
    elif a.cmd == "relabel":
        build_dataset(
            RolloutBuffer(a.buffer),
            a.out or Path(a.buffer) / "dataset",
            _relabel_config(a),
            progress=not a.quiet,
        )
    elif a.cmd == "train":
        r = train_calibrate_export(_post_config(a, a.data, a.out), latency=not a.no_latency)
        print(json.dumps({k: r[k] for k in ("train", "onnx", "model_sha256")}, indent=2))
    elif a.cmd == "export-policy-data":
        print(
            json.dumps(
                export_policy_data(
                    RolloutBuffer(a.buffer), a.run, a.out, a.kappa, a.format, progress=not a.quiet
                ),
                indent=2,
            )
        )
    elif a.cmd == "run":
        buf = RolloutBuffer(a.buffer)
        _ingest(buf, a.logs, a.quiet)
        out = Path(a.out)
        rc = _relabel_config(a)
        build_dataset(buf, out / "dataset", rc, progress=not a.quiet)
        r = train_calibrate_export(
            _post_config(a, str(out / "dataset"), str(out / "model")), latency=not a.no_latency
        )
        export_policy_data(buf, out / "model", out / "policy", a.kappa, relabel=rc, progress=not a.quiet)
        print(json.dumps({k: r[k] for k in ("train", "onnx", "model_sha256")}, indent=2))
    return 0
