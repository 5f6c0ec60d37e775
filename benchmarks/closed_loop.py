"""Closed-loop simulation benchmark of CoFree (the project's issue 7).

    python benchmarks/closed_loop.py --out benchmarks/results [--trials 30] [--workers 2]
        [--tasks a,b] [--profiles a,b] [--variants a,b] [--seed 0] [--model PATH]
        [--config JSON] [--pipeline-objects smaller|none|true|declared] [--judge cofree|mujoco]
        [--no-progress]

Runs seeded trials of the five task families x policy profiles x pipeline variants through
`cofree.Pipeline.step` on a simulated dual PiPER (see `closed_loop/sim.py` and
`closed_loop.md`), in parallel over worker processes (one (task, trial) per job; results
do not depend on the worker count), and writes `closed_loop.json`, `closed_loop.md`,
`closed_loop_episodes.json` and the bar plots into `--out`.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from closed_loop import report  # noqa: E402
from closed_loop.cli import TASKS, init_worker, parse_list, sha256_file  # noqa: E402
from closed_loop.profiles import IDEAL, PROFILE_NAMES, PROFILES, profile_by_name  # noqa: E402
from closed_loop.sim import VARIANTS, SimConfig, run_unit  # noqa: E402

REPO = HERE.parent


def _job(args: tuple[str, int, list[tuple[int, Any]], list[str], SimConfig]) -> dict[str, Any]:
    task, trial, profiles, variants, cfg = args
    return run_unit(task, trial, profiles, variants, cfg)


def run(argv: list[str] | None = None) -> dict[str, Any]:
    """Parses `argv`, runs the benchmark, writes the outputs; returns the JSON document."""
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results", help="output directory")
    ap.add_argument("--trials", type=int, default=30, help="seeded trials per task x profile x variant")
    ap.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="worker processes (1: in this process)"
    )
    ap.add_argument("--tasks", default=None, help=f"comma-separated subset of {','.join(TASKS)}")
    ap.add_argument(
        "--profiles", default=None, help=f"comma-separated subset of {','.join(PROFILE_NAMES)} (or ideal)"
    )
    ap.add_argument("--variants", default=None, help=f"comma-separated subset of {','.join(VARIANTS)}")
    ap.add_argument("--seed", type=int, default=0, help="benchmark seed (scenes and error draws)")
    ap.add_argument(
        "--seeds",
        default=None,
        help="comma-separated evaluation seeds (each runs --trials scenes per task; overrides --seed)",
    )
    ap.add_argument(
        "--world-contact",
        default="allowed",
        choices=("allowed", "none"),
        help="the world's contact definition: intended contacts allowed (docs/contact.md) or none",
    )
    ap.add_argument(
        "--judge",
        default="cofree",
        choices=("cofree", "mujoco"),
        help="the world's contact judge: our primitives, or MuJoCo on the vendor meshes (both counted)",
    )
    ap.add_argument(
        "--beams",
        type=int,
        default=1,
        help="beams per chunk: the nominal plan and beams-1 alternatives from their own error draws",
    )
    ap.add_argument(
        "--model",
        default=str(REPO / "models" / "risk_estimator.onnx"),
        help="ONNX risk estimator for cofree.Pipeline(model=...); 'geometric' for the geometric estimator",
    )
    ap.add_argument(
        "--config", default=None, help="PipelineConfig overrides as JSON (one config for all trials)"
    )
    ap.add_argument(
        "--thresholds",
        default="model",
        choices=("model", "config"),
        help="gate thresholds from the model's metadata, or from --config's gate section",
    )
    ap.add_argument(
        "--pipeline-objects",
        default="smaller",
        choices=("smaller", "none", "true", "declared"),
        help="what the pipeline's model knows of the held objects (declared: the policy "
        "declares them with every chunk, with a perception error)",
    )
    ap.add_argument(
        "--object-scale", type=float, default=0.6, help="size factor of the pipeline's objects (smaller)"
    )
    ap.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    args = ap.parse_args(argv)
    if args.trials < 1 or args.workers < 1 or args.beams < 1:
        raise SystemExit("--trials, --workers and --beams must be >= 1")
    try:
        seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else [args.seed]
    except ValueError:
        raise SystemExit(f"--seeds: expected comma-separated integers, got {args.seeds!r}") from None
    tasks = parse_list(args.tasks, TASKS, "tasks")
    profile_names = (
        PROFILE_NAMES
        if args.profiles is None
        else parse_list(args.profiles, PROFILE_NAMES + (IDEAL.name,), "profiles")
    )
    profile_names = list(profile_names)
    variants = parse_list(args.variants, VARIANTS, "variants")
    all_profiles = PROFILES + (IDEAL,)
    profiles = [
        (next(i for i, p in enumerate(all_profiles) if p.name == n), profile_by_name(n))
        for n in profile_names
    ]
    model = None if args.model == "geometric" else str(Path(args.model).resolve())
    config = json.loads(args.config) if args.config else None
    cfg = SimConfig(
        seed=args.seed,
        model=model,
        pipeline_config=config,
        pipeline_objects=args.pipeline_objects,
        object_scale=args.object_scale,
        model_thresholds=args.thresholds == "model",
        beams=args.beams,
        world_contact=args.world_contact,
        judge=args.judge,
    )
    jobs = [
        (t, i, profiles, variants, dataclasses.replace(cfg, seed=sd))
        for sd in seeds
        for t in tasks
        for i in range(args.trials)
    ]
    per_job = len(profiles) * len(variants)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(jobs) * per_job, unit="episode", desc="closed-loop", file=sys.stderr, smoothing=0.05
        )
    t0 = time.perf_counter()
    units: list[dict[str, Any]] = []
    if args.workers == 1:
        init_worker()
        for j in jobs:
            units.append(_job(j))
            if bar is not None:
                bar.update(per_job)
    else:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(
            args.workers, mp_context=ctx, initializer=init_worker
        ) as pool:
            futs = [pool.submit(_job, j) for j in jobs]
            for f in concurrent.futures.as_completed(futs):
                units.append(f.result())
                if bar is not None:
                    bar.update(per_job)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    units.sort(key=lambda u: (u.get("seed", 0), TASKS.index(u["task"]), u["trial"]))
    episodes = [e for u in units for e in u["episodes"]]
    res = report.aggregate(episodes, tasks, profile_names, variants)
    meta = {
        "command": "python benchmarks/closed_loop.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "trials": args.trials,
        "episodes": len(episodes),
        "tasks": tasks,
        "profiles": {p.name: p.as_dict() for _, p in profiles},
        "variants": variants,
        "seed": seeds[0] if len(seeds) == 1 else seeds,
        "seeds": seeds,
        "beams": args.beams,
        "judge": args.judge,
        "workers": args.workers,
        "wall_s": wall,
        "model": model or "geometric",
        "model_sha256": sha256_file(Path(model)) if model else None,
        "pipeline_config": config,
        "thresholds": args.thresholds,
        "pipeline_objects": args.pipeline_objects,
        "object_scale": args.object_scale,
        "sim": {k: v for k, v in cfg.__dict__.items() if k not in ("pipeline_config", "model")},
        "scenes": {f"{u.get('seed', 0)}/{u['task']}/{u['trial']}": u["scene"] for u in units},
    }
    if args.judge == "mujoco":
        from closed_loop.mujoco_world import describe

        meta["mujoco_judge"] = describe()
    doc = {"meta": meta, "variants": res}
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "closed_loop.json", "w") as f:
        json.dump(doc, f, indent=1, sort_keys=False)
    with open(out / "closed_loop_episodes.json", "w") as f:
        json.dump(episodes, f, indent=None, separators=(",", ":"))
    md = report.markdown(res, tasks, profile_names, variants, meta)
    try:
        meta["plots"] = report.plot(res, tasks, profile_names, variants, out)
        md += "\n" + "\n".join(f"![{p}]({p})" for p in meta["plots"]) + "\n"
        with open(out / "closed_loop.json", "w") as f:
            json.dump(doc, f, indent=1, sort_keys=False)
    except Exception as e:  # noqa: BLE001 - plotting is optional (matplotlib missing or broken)
        print(f"closed_loop: no plots ({e})", file=sys.stderr)
    (out / "closed_loop.md").write_text(md)
    print(md)
    return doc


def main() -> int:
    """Console entry point."""
    run()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
