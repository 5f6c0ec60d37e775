"""Command line: ``python -m cofree.train {train,calibrate,export,bench,compare,ship} ...``
(see ``docs/estimator.md``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .._util import add_version

__all__ = ["main"]


def _model_args(p: argparse.ArgumentParser, default_preset: str) -> None:
    g = p.add_argument_group("model")
    g.add_argument(
        "--preset",
        default=default_preset,
        help="named configuration: paper (4 x 384, 8 heads), t128, small (2 x 64), t32, mlp (256 x 3), "
        f"mlp512 (512 x 3), tiny (default {default_preset})",
    )
    g.add_argument("--arch", choices=["transformer", "mlp"], help="override the preset's architecture")
    g.add_argument("--width", type=int)
    g.add_argument("--depth", type=int)
    g.add_argument("--heads", type=int)
    g.add_argument("--obs-tokens", type=int, help="observation tokens K (>= 4)")
    g.add_argument("--ffn-mult", type=float, help="SwiGLU hidden size / width")
    g.add_argument("--dropout", type=float)
    g.add_argument("--mlp-hidden", type=int)
    g.add_argument("--mlp-layers", type=int)
    g.add_argument("--action-features", choices=["delta", "delta+cumsum"])
    g.add_argument(
        "--joint-state",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="append the 14 joint positions q to obs (D_obs = z_dim + 30)",
    )


def _train_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("training")
    g.add_argument("--epochs", type=int, default=30)
    g.add_argument("--batch-size", type=int, default=512)
    g.add_argument("--lr", type=float, default=1e-4)
    g.add_argument("--weight-decay", type=float, default=0.01)
    g.add_argument("--schedule", choices=["cosine", "constant"], default="cosine")
    g.add_argument("--warmup-steps", type=int, default=100)
    g.add_argument(
        "--pos-weight", type=float, default=3.0, help="BCE weight of positives (missed collisions)"
    )
    g.add_argument(
        "--near-miss-boost", type=float, default=2.0, help="sampling weight of |d_min| < 30 mm samples"
    )
    g.add_argument(
        "--z-noise",
        type=float,
        default=0.0,
        help="training-time Gaussian noise (std, standardized units) on the visual code z",
    )
    g.add_argument(
        "--z-dropout",
        type=float,
        default=0.0,
        help="training-time share of samples whose z is replaced by its mean",
    )
    g.add_argument("--curriculum-start", type=int, default=4, help="first visible horizon of the curriculum")
    g.add_argument(
        "--curriculum-epochs", type=float, default=3.0, help="epochs over which the horizon ramps to H"
    )
    g.add_argument(
        "--patience", type=int, default=5, help="early stopping: epochs without calib-loss improvement"
    )
    g.add_argument("--max-train-samples", type=int, help="train on a seeded random subset of this size")
    g.add_argument("--max-eval-samples", type=int, help="early-stopping loss on a subset of the calib split")
    g.add_argument(
        "--target",
        choices=["contact", "collision"],
        default="collision",
        help="binary label: contact on the swept motion, or contact or a joint-limit violation",
    )
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    g.add_argument("--threads", type=int, help="torch CPU threads")
    g.add_argument("--no-progress", action="store_true")


def _model_config(a: argparse.Namespace):
    from .model import preset

    return preset(
        a.preset,
        arch=a.arch,
        width=a.width,
        depth=a.depth,
        heads=a.heads,
        obs_tokens=a.obs_tokens,
        ffn_mult=a.ffn_mult,
        dropout=a.dropout,
        mlp_hidden=a.mlp_hidden,
        mlp_layers=a.mlp_layers,
        action_features=a.action_features,
        joint_state=a.joint_state,
    )


def _train_config(a: argparse.Namespace, data: str = "", out: str = ""):
    from .train import TrainConfig

    return TrainConfig(
        data=data,
        out=out,
        epochs=a.epochs,
        batch_size=a.batch_size,
        lr=a.lr,
        weight_decay=a.weight_decay,
        schedule=a.schedule,
        warmup_steps=a.warmup_steps,
        pos_weight=a.pos_weight,
        near_miss_boost=a.near_miss_boost,
        z_noise=a.z_noise,
        z_dropout=a.z_dropout,
        curriculum_start=a.curriculum_start,
        curriculum_epochs=a.curriculum_epochs,
        patience=a.patience,
        max_train_samples=a.max_train_samples,
        max_eval_samples=a.max_eval_samples,
        seed=a.seed,
        device=a.device,
        threads=a.threads,
        progress=not a.no_progress,
        target=a.target,
    )


def _calib_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target-fnr", type=float, default=0.01, help="calib-split FNR that fixes tau_up")
    p.add_argument("--target-fnr-down", type=float, default=0.001, help="calib-split FNR that fixes tau_down")
    p.add_argument(
        "--fnr-confidence",
        type=float,
        default=0.95,
        help="meet the FNR targets with this confidence (Wilson upper bound on the calib split; 0: point estimate)",
    )
    p.add_argument(
        "--method",
        choices=["temperature", "platt"],
        default="temperature",
        help="temperature scaling (T) or temperature and bias (T, b)",
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="cofree-train", description="CoFree risk-estimator training pipeline")
    add_version(ap)
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("train", help="train a model into a run directory")
    p.add_argument("--data", required=True, help="cofree-datagen output directory")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument(
        "--stop-after", type=int, help="return after this many epochs (continue later with --resume)"
    )
    _model_args(p, "small")
    _train_args(p)

    p = sub.add_parser("calibrate", help="temperature scaling, thresholds, test report")
    p.add_argument("--run", required=True)
    p.add_argument("--data", help="data directory (default: the one the run was trained on)")
    _calib_args(p)
    p.add_argument("--no-plots", action="store_true")

    p = sub.add_parser("export", help="ONNX + metadata JSON + parity check")
    p.add_argument("--run", required=True)
    p.add_argument("--out", help="ONNX path (default RUN/estimator.onnx)")
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--parity-samples", type=int, default=512)
    p.add_argument("--no-latency", action="store_true")

    p = sub.add_parser("bench", help="onnxruntime latency of ranking candidates on one core")
    p.add_argument("onnx", nargs="+")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--runs", type=int, default=500)
    p.add_argument("--threads", type=int, default=1)

    p = sub.add_parser("compare", help="train/evaluate/time several configurations on the same data")
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--configs",
        default="paper,small,mlp",
        help="comma-separated specs [label=]preset[:key=value...] (see cofree.train.compare)",
    )
    p.add_argument(
        "--paper-epochs", type=int, default=1, help="epochs for the paper-size model (slow on CPU)"
    )
    p.add_argument(
        "--paper-max-train-samples", type=int, default=16000, help="train subset for the paper-size model"
    )
    p.add_argument("--latency-runs", type=int, default=500)
    p.add_argument("--resume", action="store_true")
    _train_args(p)

    from .defaults import SHIP_DEFAULTS, SHIP_PRESET

    p = sub.add_parser("ship", help="datagen + train + calibrate + export of the shipped model")
    p.add_argument("--out", required=True, help="directory for risk_estimator.onnx / .json / _report/")
    p.add_argument("--samples", type=int, default=SHIP_DEFAULTS["samples"])
    p.add_argument("--data", help="use this data set instead of generating one")
    p.add_argument("--work", default="build/estimator", help="data set and checkpoints")
    _calib_args(p)
    _model_args(p, SHIP_PRESET)
    _train_args(p)
    p.set_defaults(**{k: v for k, v in SHIP_DEFAULTS.items() if k != "samples"})

    a = ap.parse_args(argv)
    try:
        return _run(a)
    except ImportError as e:
        if e.name not in ("torch", "onnx", "onnxruntime", "matplotlib"):
            raise
        print(
            f"cofree.train {a.cmd}: needs {e.name} (the `train` extra: pip install 'cofree-py[train]')",
            file=sys.stderr,
        )
        return 2
    except (FileNotFoundError, ValueError) as e:
        print(f"cofree.train {a.cmd}: {e}", file=sys.stderr)
        return 2


def _run(a: argparse.Namespace) -> int:
    if a.cmd == "train":
        from .train import train

        s = train(_model_config(a), _train_config(a, a.data, a.out), resume=a.resume, stop_after=a.stop_after)
        print(json.dumps(s, indent=2))
    elif a.cmd == "calibrate":
        from .calibrate import calibrate

        calibrate(
            a.run,
            target_fnr_up=a.target_fnr,
            target_fnr_down=a.target_fnr_down,
            method=a.method,
            fnr_confidence=a.fnr_confidence or None,
            plots=not a.no_plots,
            data=a.data,
        )
    elif a.cmd == "export":
        from .export import export_onnx

        export_onnx(
            a.run,
            a.out or Path(a.run) / "estimator.onnx",
            opset=a.opset,
            parity_samples=a.parity_samples,
            latency=not a.no_latency,
        )
    elif a.cmd == "bench":
        from .export import bench_latency

        for path in a.onnx:
            r = bench_latency(path, batch=a.batch, runs=a.runs, threads=a.threads)
            print(
                f"{path}: batch {a.batch}, {a.threads} thread(s): median {r['median_ms']:.3f} ms, "
                f"p99 {r['p99_ms']:.3f} ms"
            )
    elif a.cmd == "compare":
        from .compare import compare, markdown_table

        rows = compare(
            a.data,
            a.out,
            [s for s in a.configs.split(",") if s],
            _train_config(a),
            paper_epochs=a.paper_epochs,
            paper_max_train_samples=a.paper_max_train_samples,
            latency_runs=a.latency_runs,
            resume=a.resume,
        )
        print(markdown_table(rows))
    elif a.cmd == "ship":
        from .ship import ship

        ship(
            a.out,
            _model_config(a),
            _train_config(a),
            samples=a.samples,
            seed=a.seed,
            data=a.data,
            work=a.work,
            target_fnr_up=a.target_fnr,
            target_fnr_down=a.target_fnr_down,
            calibration_method=a.method,
            fnr_confidence=a.fnr_confidence or None,
            progress=not a.no_progress,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
