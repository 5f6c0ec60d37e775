"""Closed-loop fine-tuning of the estimator in the benchmark's simulator.

    python benchmarks/closed_loop_finetune.py --out RUN [--nominal models/risk_estimator_run]
        [--trials 12] [--seed 1000] [--workers 2] [--epochs 20] [--batch-size 256]
        [--tune-seed 2000] [--tune-trials 8] [--grid 0.05:0.02,0.1:0.04,...]
        [--d-hard 0.005,0.002] [--thresholds-from pipeline.json]
        [--install models/closed_loop] [--collect-only] [--no-progress]

1. Collects rollouts of every task x profile under the `vanilla` and `full` variants on
   scenes of `--seed` (the benchmark evaluates seed 0, so no evaluated scene is seen), and
   labels every candidate the pipeline scored on the true robot (`closed_loop/collect.py`):
   `RUN/dataset/`, a `cofree-datagen`-format directory split 8/1/1 by scene.
2. Post-trains the nominal estimator on it with the paper's schedule
   (`cofree.posttrain.train_calibrate_export`: encoder frozen for the first epochs,
   recalibration of T, tau_up and tau_down on the calibration split, ONNX export and the
   nominal vs. post-trained comparison on the test split): `RUN/posttrain/`.
3. Task-conditioned thresholds, chosen in closed loop: every (tau_up, tau_down) pair of
   `--grid` runs the `full` variant, and `vanilla` runs once, on the scenes of
   `--tune-seed` (neither trained on nor evaluated); each task gets, among the pairs whose
   SR there is at least vanilla's (a safety layer must not cost the task), the one with the
   lowest CR (ties: higher SR, then the lower tau_up); where no pair keeps vanilla's SR, the
   one with the highest SR (ties: lower CR). `--d-hard` adds the geometric floor to the
   grid (every pair with every floor; the chosen floor goes into the task's thresholds);
   `--thresholds-from FILE` holds each task's (tau_up, tau_down) at those of FILE's
   `gate.per_task` and tunes only the floor (ties: the higher floor). `--beams` sets the
   policy's beams per chunk. `RUN/tuning.json` has every point;
   `RUN/pipeline.json` is the `PipelineConfig` override with `gate.per_task` (the model's
   own thresholds stay the default).
4. `--install DIR` copies the exported model and its metadata to
   `DIR/risk_estimator.onnx` (+ `.json`), the thresholds to `DIR/pipeline.json` and
   `DIR/cofreed.toml` (the same as a `[pipeline.gate.per_task]` section), and the
   comparison and tuning records to `DIR/report/`.

The benchmark then runs with `--model DIR/risk_estimator.onnx --config "$(cat DIR/pipeline.json)"`.
Needs the `train` extra.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from closed_loop import collect as C  # noqa: E402
from closed_loop.cli import TASKS, init_worker  # noqa: E402
from closed_loop.profiles import PROFILES  # noqa: E402
from closed_loop.sim import SimConfig, run_unit, task_index  # noqa: E402

REPO = HERE.parent


def _job(args: tuple[str, int, SimConfig, C.CollectConfig]) -> dict[str, Any]:
    task, trial, cfg, cc = args
    return C.collect_unit(task, trial, cfg, cc)


def collect(
    out: Path,
    trials: int,
    seed: int,
    workers: int,
    model: str,
    config: dict[str, Any] | None,
    progress: bool,
    beams: int = 1,
) -> dict[str, Any]:
    """Step 1: the labelled data set in `out`. Returns its manifest."""
    cfg = SimConfig(seed=seed, model=model, pipeline_config=config, beams=beams)
    cc = C.CollectConfig(seed=seed)
    jobs = [(t, i, cfg, cc) for t in TASKS for i in range(trials)]
    t0 = time.perf_counter()
    units = _pool_map(_job, jobs, workers, "collect", progress)
    episodes = [e for u in units for e in u["episodes"]]
    meta = {
        "scenes": len(jobs),
        "trials_per_task": trials,
        "episodes": len(episodes),
        "model": model,
        "pipeline_config": config,
        "beams": beams,
        "labels": "allowed-contact model (docs/contact.md)",
        "wall_s": round(time.perf_counter() - t0, 1),
        "episode_collisions": sum(e["collision"] for e in episodes),
        "episode_successes": sum(e["success"] for e in episodes),
    }
    return C.write_dataset(units, out, cc, meta)


DEFAULT_GRID = "0.05:0.02,0.1:0.04,0.2:0.08,0.35:0.14,0.5:0.2,0.7:0.3"


def _tune_job(args: tuple[str, int, str, SimConfig]) -> dict[str, Any]:
    task, trial, variant, cfg = args
    profiles = list(enumerate(PROFILES))
    return run_unit(task, trial, profiles, [variant], cfg)


def _pool_map(fn: Any, jobs: list[Any], workers: int, desc: str, progress: bool) -> list[Any]:
    """`fn` over `jobs`, in order, on `workers` processes (1: here), with a tqdm bar."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=desc, unit="scene")
    out: list[Any] = []
    if workers <= 1:
        init_worker()
        results: Any = map(fn, jobs)
        for r in results:
            out.append(r)
            if bar:
                bar.update()
    else:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_worker) as ex:
            for r in ex.map(fn, jobs):
                out.append(r)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    return out


def _episodes(
    jobs: list[tuple[str, int, str, SimConfig]], workers: int, desc: str, progress: bool
) -> list[dict[str, Any]]:
    return [e for u in _pool_map(_tune_job, jobs, workers, desc, progress) for e in u["episodes"]]


def _rates(eps: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for t in TASKS:
        es = [e for e in eps if e["task"] == t]
        if es:
            n = len(es)
            out[t] = {
                "cr": sum(e["collision"] for e in es) / n,
                "sr": sum(e["success"] for e in es) / n,
                "timeouts": sum(e["end"] == "timeout" for e in es) / n,
                "episodes": n,
            }
    return out


#: The tuning rule (recorded in tuning.json).
RULE = (
    "per task: among grid points with SR >= vanilla SR, the lowest CR (ties: higher SR, lower "
    "tau_up); if none, the highest SR (ties: lower CR, lower tau_up)"
)


def _taus(point: dict[str, Any], task: str) -> dict[str, float]:
    """The (tau_up, tau_down) of grid point `point` for `task`."""
    per = point.get("per_task")
    if per is not None:
        return per[task]
    return {"tau_up": point["tau_up"], "tau_down": point["tau_down"]}


def choose(points: list[dict[str, Any]], task: str, vanilla_sr: float) -> dict[str, Any]:
    """The grid point `RULE` picks for `task`."""

    def tie(p: dict[str, Any]) -> tuple[float, float]:
        d = p.get("d_hard")
        return (_taus(p, task)["tau_up"], -(d if d is not None else 1.0))

    keep = [p for p in points if p["tasks"][task]["sr"] >= vanilla_sr - 1e-12]
    if keep:
        return min(keep, key=lambda p: (p["tasks"][task]["cr"], -p["tasks"][task]["sr"], *tie(p)))
    return min(points, key=lambda p: (-p["tasks"][task]["sr"], p["tasks"][task]["cr"], *tie(p)))


def tune(
    model: str,
    seed: int,
    trials: int,
    grid: list[tuple[float, float]],
    workers: int,
    progress: bool,
    log=print,
    beams: int = 1,
    pipeline_objects: str = "smaller",
    d_hard: list[float | None] | None = None,
    fixed: dict[str, dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Step 3: per-task thresholds by closed-loop rollouts on the scenes of `seed`
    (`pipeline_objects`: what the pipeline knows of the held objects, as
    `closed_loop.py --pipeline-objects`). `d_hard`: the geometric floors to try with every
    pair (None: the pipeline's); `fixed`: per task name the (tau_up, tau_down) to hold, in
    place of `grid` (only the floor is tuned)."""
    t0 = time.perf_counter()
    floors = d_hard or [None]
    base = SimConfig(seed=seed, model=model, beams=beams, pipeline_objects=pipeline_objects)
    van = _rates(
        _episodes(
            [(t, i, "vanilla", base) for t in TASKS for i in range(trials)], workers, "tune vanilla", progress
        )
    )
    candidates: list[dict[str, Any]] = []
    for d in floors:
        if fixed is not None:
            candidates.append({"per_task": fixed, "d_hard": d})
        else:
            candidates += [{"tau_up": up, "tau_down": down, "d_hard": d} for up, down in grid]
    points = []
    for c in candidates:
        extra = {} if c["d_hard"] is None else {"d_hard": c["d_hard"]}
        if fixed is not None:
            gate = {
                "per_task": {
                    str(task_index(t)): {**fixed[t], "k_resume": 5, **extra} for t in TASKS if t in fixed
                }
            }
            name = f"fixed taus, d_hard {c['d_hard']}"
        else:
            gate = {"default": {"tau_up": c["tau_up"], "tau_down": c["tau_down"], "k_resume": 5, **extra}}
            name = f"{c['tau_up']}/{c['tau_down']}" + (
                "" if c["d_hard"] is None else f" d_hard {c['d_hard']}"
            )
        cfg = SimConfig(
            seed=seed,
            model=model,
            model_thresholds=False,
            pipeline_config={"gate": gate},
            beams=beams,
            pipeline_objects=pipeline_objects,
        )
        r = _rates(
            _episodes(
                [(t, i, "full", cfg) for t in TASKS for i in range(trials)],
                workers,
                f"tune {name}",
                progress,
            )
        )
        points.append({**c, "tasks": r})
        log(f"{name}: " + ", ".join(f"{t} CR {v['cr']:.2f} SR {v['sr']:.2f}" for t, v in r.items()))
    chosen = {}
    for t in TASKS:
        best = choose(points, t, van[t]["sr"])
        chosen[t] = {
            "task_id": task_index(t),
            **_taus(best, t),
            "tuning_cr": best["tasks"][t]["cr"],
            "tuning_sr": best["tasks"][t]["sr"],
            "vanilla_cr": van[t]["cr"],
            "vanilla_sr": van[t]["sr"],
        }
        if best.get("d_hard") is not None:
            chosen[t]["d_hard"] = best["d_hard"]
    return {
        "seed": seed,
        "trials_per_task": trials,
        "profiles": [p.name for p in PROFILES],
        "model": model,
        "rule": RULE,
        "beams": beams,
        "pipeline_objects": pipeline_objects,
        "vanilla": van,
        "points": points,
        "chosen": chosen,
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def pipeline_override(tuning: dict[str, Any]) -> dict[str, Any]:
    """The `PipelineConfig` override with the chosen per-task thresholds."""
    per = {
        str(c["task_id"]): {
            "tau_up": c["tau_up"],
            "tau_down": c["tau_down"],
            "k_resume": 5,
            **({"d_hard": c["d_hard"]} if "d_hard" in c else {}),
        }
        for c in tuning["chosen"].values()
    }
    return {"gate": {"per_task": dict(sorted(per.items(), key=lambda kv: int(kv[0])))}}


def print_chosen(tuning: dict[str, Any]) -> None:
    """Prints each task's chosen thresholds with their tuning and vanilla rates."""
    for t, c in tuning["chosen"].items():
        floor = f" d_hard {c['d_hard']}" if "d_hard" in c else ""
        print(
            f"{t}: tau_up {c['tau_up']} tau_down {c['tau_down']}{floor} (tuning CR {c['tuning_cr']:.2f} "
            f"SR {c['tuning_sr']:.2f}; vanilla CR {c['vanilla_cr']:.2f} SR {c['vanilla_sr']:.2f})"
        )


def toml_section(tuning: dict[str, Any]) -> str:
    """The same thresholds as a cofreed config section."""
    lines = [
        "# Task-conditioned gate thresholds of models/closed_loop/risk_estimator.onnx, chosen in",
        "# closed loop (benchmarks/closed_loop_finetune.py). Task ids: cofree.tasks.TASKS order.",
    ]
    for t, c in sorted(tuning["chosen"].items(), key=lambda kv: kv[1]["task_id"]):
        lines += [
            "",
            f"[pipeline.gate.per_task.{c['task_id']}]  # {t}",
            f"tau_up = {c['tau_up']}",
            f"tau_down = {c['tau_down']}",
            "k_resume = 5",
            *([f"d_hard = {c['d_hard']}"] if "d_hard" in c else []),
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="run directory (dataset/, posttrain/)")
    ap.add_argument(
        "--nominal",
        default=str(REPO / "models" / "risk_estimator_run"),
        help="the nominal training run (best.pt, calibration.json)",
    )
    ap.add_argument(
        "--model",
        default=str(REPO / "models" / "risk_estimator.onnx"),
        help="the estimator the rollouts run with",
    )
    ap.add_argument("--config", help="PipelineConfig override (JSON) for the rollouts")
    ap.add_argument("--trials", type=int, default=12, help="scenes per task")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--threads", type=int, help="torch CPU threads")
    ap.add_argument("--tune-seed", type=int, default=2000, help="scenes of the threshold tuning")
    ap.add_argument("--tune-trials", type=int, default=8, help="tuning scenes per task")
    ap.add_argument("--grid", default=DEFAULT_GRID, help="tau_up:tau_down pairs, comma-separated")
    ap.add_argument("--d-hard", help="geometric floors (m) to tune with the pairs, comma-separated")
    ap.add_argument(
        "--thresholds-from", help="a pipeline.json whose gate.per_task taus are held fixed (tune the floor)"
    )
    ap.add_argument(
        "--beams", type=int, default=1, help="policy beams per chunk in the collection and tuning rollouts"
    )
    ap.add_argument("--tune-only", action="store_true", help="only step 3, with --model as the estimator")
    ap.add_argument(
        "--pipeline-objects",
        default="smaller",
        choices=("smaller", "none", "true", "declared"),
        help="what the pipeline knows of the held objects in the tuning rollouts (--tune-only)",
    )
    ap.add_argument(
        "--install", help="copy the post-trained model to DIR/risk_estimator.onnx (+ .json, report/)"
    )
    ap.add_argument("--collect-only", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if 0 in (a.seed, a.tune_seed) or a.seed == a.tune_seed:
        raise SystemExit(
            "--seed and --tune-seed must differ from each other and from 0, the benchmark's seed"
        )
    grid = [tuple(float(v) for v in p.split(":")) for p in a.grid.split(",") if p.strip()]
    if not grid or any(len(p) != 2 or not 0 <= p[1] < p[0] <= 1 for p in grid):
        raise SystemExit("--grid: expected tau_up:tau_down pairs with 0 <= tau_down < tau_up <= 1")
    try:
        floors = [float(v) for v in a.d_hard.split(",")] if a.d_hard else None
    except ValueError:
        raise SystemExit(f"--d-hard: expected comma-separated floors (m), got {a.d_hard!r}") from None
    if floors is not None and any(not (0.0 <= f < 0.1) for f in floors):
        raise SystemExit("--d-hard: floors must be in [0, 0.1) m")
    fixed = None
    if a.thresholds_from:
        per = json.loads(Path(a.thresholds_from).read_text())["gate"]["per_task"]
        fixed = {t: {k: per[str(task_index(t))][k] for k in ("tau_up", "tau_down")} for t in TASKS}
    out = Path(a.out)
    ds = out / "dataset"
    config = json.loads(a.config) if a.config else None

    def run_tune(model: str, pipeline_objects: str = "smaller") -> dict[str, Any]:
        return tune(
            model,
            a.tune_seed,
            a.tune_trials,
            grid,
            a.workers,
            not a.no_progress,
            beams=a.beams,
            pipeline_objects=pipeline_objects,
            d_hard=floors,
            fixed=fixed,
        )

    if a.tune_only:
        tuning = run_tune(a.model, a.pipeline_objects)
        out.mkdir(parents=True, exist_ok=True)
        (out / "tuning.json").write_text(json.dumps(tuning, indent=1) + "\n")
        (out / "pipeline.json").write_text(json.dumps(pipeline_override(tuning)) + "\n")
        (out / "cofreed.toml").write_text(toml_section(tuning))
        print_chosen(tuning)
        return 0
    if not (ds / "manifest.json").is_file():
        m = collect(ds, a.trials, a.seed, a.workers, a.model, config, not a.no_progress, a.beams)
        s = m["splits"]
        print(
            f"collected {m['samples']} samples from {m['episodes']} episodes in {m['wall_s']} s "
            f"(train {s['train']['samples']} / {s['train']['positives']} contacts, calib {s['calib']['samples']}, "
            f"test {s['test']['samples']})",
            flush=True,
        )
    else:
        print(f"using the data set in {ds}", flush=True)
    if a.collect_only:
        return 0
    from cofree.posttrain import PostTrainConfig, train_calibrate_export

    onnx = out / "posttrain" / "estimator.onnx"
    if not onnx.is_file():
        pc = PostTrainConfig(
            data=str(ds),
            nominal=a.nominal,
            out=str(out / "posttrain"),
            epochs=a.epochs,
            batch_size=a.batch_size,
            lr=a.lr,
            threads=a.threads,
            progress=not a.no_progress,
        )
        res = train_calibrate_export(pc)
        print(
            json.dumps(
                {k: res[k] for k in ("train", "calibration", "onnx", "model_sha256")}, indent=2, default=str
            )
        )
    else:
        print(f"using the post-trained model {onnx}", flush=True)
    tp = out / "tuning.json"
    if not tp.is_file():
        tuning = run_tune(str(onnx.resolve()))
        tp.write_text(json.dumps(tuning, indent=1) + "\n")
    tuning = json.loads(tp.read_text())
    (out / "pipeline.json").write_text(json.dumps(pipeline_override(tuning)) + "\n")
    print_chosen(tuning)
    if a.install:
        dst = Path(a.install)
        dst.mkdir(parents=True, exist_ok=True)
        src = onnx
        shutil.copy(src, dst / "risk_estimator.onnx")
        meta = json.loads(src.with_suffix(".json").read_text())
        meta["model_file"] = "risk_estimator.onnx"
        (dst / "risk_estimator.json").write_text(json.dumps(meta, indent=2) + "\n")
        rep = dst / "report"
        rep.mkdir(exist_ok=True)
        for f in (
            "posttrain_report.json",
            "posttrain_comparison.png",
            "calibration.json",
            "history.json",
            "train_summary.json",
            "z_contribution.json",
        ):
            if (out / "posttrain" / f).is_file():
                shutil.copy(out / "posttrain" / f, rep / f)
        (rep / "dataset_manifest.json").write_text((ds / "manifest.json").read_text())
        shutil.copy(tp, rep / "tuning.json")
        shutil.copy(out / "pipeline.json", dst / "pipeline.json")
        (dst / "cofreed.toml").write_text(toml_section(tuning))
        print(f"installed {dst / 'risk_estimator.onnx'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
