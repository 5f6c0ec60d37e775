"""Closed-loop benchmark trials through the deployed path: a smoke test that `cofreed`
(iceoryx2, the 30 Hz loop, the simulated PiPER CAN firmware, MCAP logging) makes exactly the
decisions the in-process benchmark's `cofree.Pipeline.step` makes.

    python benchmarks/closed_loop_daemon.py [--out benchmarks/results/closed_loop_daemon.json]
        [--tasks remove_pen_cap,handover_screwdriver] [--profiles overshooting,precise]
        [--trials 2] [--seed 0] [--model PATH] [--config JSON] [--time-limit S] [--logs DIR]
        [--binary PATH] [--no-in-process] [--no-chunk-trigger]

For every (task, trial, profile) it builds the in-process benchmark's scenario
(`closed_loop.sim.make_scenario`, same seeds), starts `cofreed run` on the simulated arms
powered up at the scenario's start configuration, with the in-process `full` variant's
pipeline configuration (`cofree.Pipeline(variant="full", config=..., model=...).config`
written into `[pipeline]`), and runs the scripted policy against it in real time: chunks
from the measured joint state on the daemon's status service, published over
`cofree.vla.ChunkPublisher` every 100 ms, the true world advanced along the measured states
(`closed_loop_daemon/episode.py`). Afterwards it re-runs every logged step input through an
in-process `cofree.Pipeline` and compares the decisions field by field, runs `cofreed
replay` on the log, and runs the in-process benchmark episode of the same trial
(`closed_loop.sim.run_episode`).

The decisions must match exactly (exit code 1 otherwise). The trial outcomes are expected
to be close but not identical, and vary from run to run: the daemon's chunk timing is
wall-clock (a chunk arrives a few ms after the state it was computed from and, with
`control.chunk_trigger` as deployed, starts a cycle of its own, so a chunk spans four
cycles instead of three; `--no-chunk-trigger` waits for the next 30 Hz cycle instead), and
the simulated firmware tracks its CAN targets with its own dynamics (1 ms integration,
targets quantized to 0.001 deg, the jaw capped at 0.1 m/s of opening speed where the
in-process model lets the gripper joint move at the URDF's 1 m/s). Near-contact phases
(gripping the cap, the hand-over) turn such mm and ms differences into different gate
decisions downstream, so one contact more or less is within the expected spread. The
default tasks are two whose pipeline model holds no object (`pipeline_robot` returns the
plain robot, which is the daemon's robot: the shipped URDF, no objects), so the daemon and
the in-process step see the same geometry.

Outputs the JSON (`--out`: a ``.json`` path, or a directory that gets
``closed_loop_daemon.json``) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import cofree  # noqa: E402
from cofree import datagen as DG  # noqa: E402
from cofree.daemon import find_binary  # noqa: E402

from closed_loop.cli import TASKS, parse_list, sha256_file  # noqa: E402
from closed_loop.profiles import IDEAL, PROFILE_NAMES, PROFILES, profile_by_name  # noqa: E402
from closed_loop.sim import SimConfig, make_scenario, pipeline_robot, run_episode  # noqa: E402
from closed_loop_daemon import cofreed_replay, decision_summary, read_log, rerun_log, run_daemon_episode  # noqa: E402

REPO = HERE.parent
DEFAULT_TASKS = "remove_pen_cap,handover_screwdriver"
DEFAULT_PROFILES = "overshooting,precise"
#: The committed benchmark's system (`benchmarks/results/closed_loop.json`, `meta`): the
#: closed-loop fine-tuned estimator and its task-conditioned thresholds.
DEFAULT_MODEL = REPO / "models" / "closed_loop" / "risk_estimator.onnx"
DEFAULT_CONFIG = (REPO / "models" / "closed_loop" / "pipeline.json").read_text().strip()
VARIANT = "full"


def _outcome(r: dict[str, Any]) -> str:
    if r["collision"]:
        pair = r.get("contact_pair") or ["?", "?"]
        return f"collision {pair[0]}/{pair[1]} @{r['contact_t']:.2f}s"
    return ("success" if r["success"] else "fail") + f" ({r['end']}, progress {r['progress']:.2f})"


def _trial(
    task: str,
    trial: int,
    pi: int,
    profile: Any,
    cfg: SimConfig,
    robot: cofree.Robot,
    w: Any,
    log_root: Path,
    time_limit: float | None,
    binary: str,
    in_process: bool,
    chunk_trigger: bool = True,
) -> dict[str, Any]:
    scn = make_scenario(robot, task, trial, cfg.seed, cfg)
    probot = pipeline_robot(scn, cfg)
    if len(probot.body_names) != len(robot.body_names):
        raise SystemExit(
            f"{task}: the in-process pipeline's model holds an object the daemon's model does not; "
            "choose tasks whose pipeline_robot is the plain robot"
        )
    ref = cofree.Pipeline(probot, config=cfg.pipeline_config, variant=VARIANT, model=cfg.model)
    log_dir = log_root / f"{task}-{trial}-{profile.name}"
    t0 = time.perf_counter()
    dres = run_daemon_episode(
        scn,
        profile,
        pi,
        cfg,
        ref.config,
        robot,
        w,
        log_dir,
        time_limit_s=time_limit,
        binary=binary,
        chunk_trigger=chunk_trigger,
    )
    wall_daemon = time.perf_counter() - t0
    log = read_log(log_dir)
    decisions = [log["decisions"][c]["decision"] for c in sorted(log["decisions"])]
    dres.update(decision_summary(decisions))
    t1 = time.perf_counter()
    cmp = rerun_log(log, probot, cfg.pipeline_config, cfg.model, VARIANT)
    rep = cofreed_replay(log_dir, binary)
    wall_check = time.perf_counter() - t1
    thresholds = {k: log["meta"].get(k) for k in ("tau_up", "tau_down", "model_sha256")}
    rec: dict[str, Any] = {
        "task": task,
        "trial": trial,
        "profile": profile.name,
        "variant": VARIANT,
        "scene": scn.info,
        "log_cycles": len(log["inputs"]),
        "log_messages": log["counts"],
        "log_errors": log["errors"],
        "daemon_thresholds": thresholds,
        "daemon": dres,
        "rerun": cmp,
        "replay": rep,
        "wall_s": {"daemon_trial": wall_daemon, "checks": wall_check},
    }
    if in_process:
        t2 = time.perf_counter()
        ep = run_episode(scn, profile, pi, VARIANT, cfg, robot, w)
        rec["in_process"] = {
            k: ep[k]
            for k in (
                "collision",
                "success",
                "task_success",
                "end",
                "cycles",
                "max_cycles",
                "contact_pair",
                "contact_t",
                "min_true_clearance_mm",
                "progress",
                "blocked_cycles",
                "blocks",
                "resumes",
                "reasons",
            )
        }
        rec["wall_s"]["in_process"] = time.perf_counter() - t2
    return rec


def _ok(r: dict[str, Any]) -> bool:
    c, p = r["rerun"], r["replay"]
    return (
        c["mismatches"] == 0
        and c["unmatched"] == 0
        and c["config_equal"]
        and c["decisions_compared"] > 0
        and p.get("returncode") == 0
        and p.get("differences") == 0
        and p.get("unmatched") == 0
        and r["daemon"]["returncode"] == 0
    )


def table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of the trials."""
    head = (
        "| task | trial | profile | cycles | decisions compared | mismatches | replay diffs | "
        "daemon outcome | in-process outcome |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in results:
        d, c, p = r["daemon"], r["rerun"], r["replay"]
        ip = _outcome(r["in_process"]) if "in_process" in r else "-"
        lines.append(
            f"| {r['task']} | {r['trial']} | {r['profile']} | {r['log_cycles']} | {c['decisions_compared']} | "
            f"{c['mismatches']} | {p.get('differences', 'error')} | {_outcome(d)} | {ip} |"
        )
    return "\n".join(lines)


def run(argv: list[str] | None = None) -> tuple[dict[str, Any], bool]:
    """Parses `argv`, runs the trials, writes the JSON; returns it and whether every decision
    matched."""
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=REPO / "benchmarks" / "results" / "closed_loop_daemon.json",
        help="output JSON file, or a directory for closed_loop_daemon.json",
    )
    ap.add_argument("--tasks", default=DEFAULT_TASKS, help=f"comma-separated subset of {','.join(TASKS)}")
    ap.add_argument(
        "--profiles",
        default=DEFAULT_PROFILES,
        help=f"comma-separated subset of {','.join(PROFILE_NAMES)} (or ideal)",
    )
    ap.add_argument("--trials", type=int, default=2, help="trials per task x profile")
    ap.add_argument("--seed", type=int, default=0, help="benchmark seed (scenes and error draws)")
    ap.add_argument("--model", default=str(DEFAULT_MODEL), help="ONNX risk estimator")
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="PipelineConfig overrides as JSON (both sides)")
    ap.add_argument(
        "--time-limit", type=float, default=None, help="cap on each daemon trial's time limit (s)"
    )
    ap.add_argument(
        "--logs", type=Path, default=None, help="keep the daemon logs here (default: a temporary directory)"
    )
    ap.add_argument(
        "--binary",
        default=None,
        help="cofreed binary (default: target/release, else target/debug, else PATH)",
    )
    ap.add_argument("--no-in-process", action="store_true", help="skip the in-process benchmark episodes")
    ap.add_argument(
        "--no-chunk-trigger",
        action="store_true",
        help="control.chunk_trigger = false (chunks wait for the next 30 Hz cycle; default: as deployed)",
    )
    args = ap.parse_args(argv)
    if args.trials < 1:
        raise SystemExit("--trials must be >= 1")
    tasks = parse_list(args.tasks, TASKS, "tasks")
    names = parse_list(args.profiles, PROFILE_NAMES + (IDEAL.name,), "profiles")
    all_profiles = PROFILES + (IDEAL,)
    profiles = [
        (next(i for i, p in enumerate(all_profiles) if p.name == n), profile_by_name(n)) for n in names
    ]
    model = str(Path(args.model).resolve())
    config = json.loads(args.config) if args.config else None
    cfg = SimConfig(seed=args.seed, model=model, pipeline_config=config)
    binary = str(args.binary or find_binary())
    robot = cofree.Robot.default()
    w = DG.z_projection(64)
    t0 = time.perf_counter()
    results = []
    with tempfile.TemporaryDirectory(prefix="closed-loop-daemon-") as tmp:
        log_root = args.logs or Path(tmp)
        for task in tasks:
            for trial in range(args.trials):
                for pi, prof in profiles:
                    r = _trial(
                        task,
                        trial,
                        pi,
                        prof,
                        cfg,
                        robot,
                        w,
                        log_root,
                        args.time_limit,
                        binary,
                        not args.no_in_process,
                        not args.no_chunk_trigger,
                    )
                    results.append(r)
                    print(
                        f"{task} {trial} {prof.name}: {r['log_cycles']} cycles, {r['rerun']['mismatches']} mismatches, "
                        f"replay {r['replay'].get('differences')} differences; daemon {_outcome(r['daemon'])}"
                        + (f"; in-process {_outcome(r['in_process'])}" if "in_process" in r else ""),
                        file=sys.stderr,
                        flush=True,
                    )
    wall = time.perf_counter() - t0
    ok = all(_ok(r) for r in results)
    both = [r for r in results if "in_process" in r]
    summary = {
        "trials": len(results),
        "cycles": sum(r["log_cycles"] for r in results),
        "decisions_compared": sum(r["rerun"]["decisions_compared"] for r in results),
        "mismatches": sum(r["rerun"]["mismatches"] for r in results),
        "replay_differences": sum(r["replay"].get("differences") or 0 for r in results),
        "all_decisions_match": ok,
        "collisions_daemon": sum(r["daemon"]["collision"] for r in results),
        "collisions_in_process": sum(r["in_process"]["collision"] for r in both),
        "successes_daemon": sum(r["daemon"]["success"] for r in results),
        "successes_in_process": sum(r["in_process"]["success"] for r in both),
        "same_outcome": sum(
            (r["daemon"]["collision"], r["daemon"]["success"])
            == (r["in_process"]["collision"], r["in_process"]["success"])
            for r in both
        ),
    }
    doc = {
        "meta": {
            "command": "python benchmarks/closed_loop_daemon.py "
            + " ".join(argv if argv is not None else sys.argv[1:]),
            "tasks": tasks,
            "profiles": names,
            "trials": args.trials,
            "seed": args.seed,
            "variant": VARIANT,
            "model": model,
            "model_sha256": sha256_file(Path(model)),
            "pipeline_config": config,
            "binary": binary,
            "binary_sha256": sha256_file(Path(binary)),
            "time_limit_s": args.time_limit,
            "chunk_trigger": not args.no_chunk_trigger,
            "wall_s": wall,
            "cpus": os.cpu_count(),
            "note": (
                "decisions must match exactly; outcomes may differ: chunk timing is wall-clock and the simulated "
                "firmware's tracking differs from the in-process first-order model"
            ),
        },
        "summary": summary,
        "trials": results,
    }
    out: Path = args.out
    if out.suffix != ".json":
        out = out / "closed_loop_daemon.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1, default=str) + "\n")
    print(table(results))
    print(
        f"\n{summary['decisions_compared']} decisions compared, {summary['mismatches']} mismatches, "
        f"{summary['replay_differences']} replay differences; {wall:.0f} s; {out}"
    )
    return doc, ok


def main() -> int:
    """Console entry point: exit 1 on any decision mismatch."""
    _, ok = run()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
