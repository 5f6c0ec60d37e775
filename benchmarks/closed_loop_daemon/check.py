"""Checks that a deployed-path trial decided exactly what the in-process control step
decides on the same inputs.

* `rerun_log`: every `/cofree/step_input` of the daemon's MCAP log goes, in cycle order,
  through a fresh in-process `cofree.Pipeline` built as the in-process benchmark builds it
  (`closed_loop.sim.pipeline_robot`, `variant="full"`, the same model and config), and each
  decision is compared with the logged `/cofree/decision` field by field (state, reason,
  chosen candidate, risk, command; bit for bit) and as a whole record. The pipeline's
  configuration is also checked against the `[pipeline]` the daemon logged.
* `cofreed_replay`: `cofreed replay LOG --json`, the daemon's own bit-for-bit re-run.
"""

from __future__ import annotations

import json
import os
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

import cofree
from cofree import logs
from cofree.daemon import find_binary, onnxruntime_library

__all__ = ["FIELDS", "read_log", "rerun_log", "cofreed_replay"]

#: Decision fields compared one by one (the command is the step's output beside the decision).
FIELDS = ("state", "reason", "chosen", "risk", "command")


def read_log(log_dir: Path) -> dict[str, Any]:
    """Step inputs and decision records by cycle, message counts per topic (and of accepted
    / rejected chunks), the logged config (TOML parsed) and the `cofree` metadata of the
    daemon's log in `log_dir`."""
    files = logs.log_files(log_dir)
    errors: list[str] = []
    inputs: dict[int, dict[str, Any]] = {}
    decisions: dict[int, dict[str, Any]] = {}
    counts: dict[str, int] = {}
    for topic, msg in logs.iter_records(files, errors):
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/cofree/step_input":
            inputs[int(msg["cycle"])] = msg["input"]
        elif topic == "/cofree/decision":
            decisions[int(msg["cycle"])] = msg
        elif topic == "/cofree/chunk":
            counts["chunks_accepted" if msg["accepted"] else "chunks_rejected"] = (
                counts.get("chunks_accepted" if msg["accepted"] else "chunks_rejected", 0) + 1
            )
    meta = logs.read_metadata(files)
    config = tomllib.loads(meta["config_toml"]) if meta.get("config_toml") else {}
    return {
        "files": files,
        "inputs": inputs,
        "decisions": decisions,
        "config": config,
        "meta": meta,
        "counts": counts,
        "errors": errors,
    }


def _chunk(c: dict[str, Any] | None) -> dict[str, Any] | None:
    if c is None:
        return None
    return {
        "seq": int(c["seq"]),
        "stamp": float(c["stamp"]),
        "task_id": int(c["task_id"]),
        "mode": c["mode"],
        "dt": float(c["dt"]),
        "actions": np.asarray(c["actions"], float).reshape(int(c["beams"]), int(c["horizon"]), -1),
        "z": np.asarray(c["z"], float),
    }


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, (list, np.ndarray)) or isinstance(b, (list, np.ndarray)):
        x, y = np.asarray(a, float), np.asarray(b, float)
        return x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=True))
    return a == b


def rerun_log(
    log: dict[str, Any],
    robot: cofree.Robot,
    config: dict[str, Any] | None,
    model: str | None,
    variant: str = "full",
) -> dict[str, Any]:
    """Re-runs every logged step input through `cofree.Pipeline(robot, config, variant,
    model)`; returns the counts of compared decisions and mismatches per field, the first
    few mismatches, and whether the pipeline's config equals the daemon's."""
    pipe = cofree.Pipeline(robot, config=config, variant=variant, model=model)
    logged_cfg = log["config"].get("pipeline")
    config_equal = logged_cfg == pipe.config
    cycles = sorted(log["inputs"])
    per_field = dict.fromkeys(FIELDS, 0)
    records_identical = 0
    mismatched_cycles = 0
    first: list[dict[str, Any]] = []
    unmatched = len(set(cycles) ^ set(log["decisions"]))
    objects_given = 0
    for cyc in cycles:
        inp = log["inputs"][cyc]
        if any(o is not None for o in inp.get("objects") or []):
            objects_given += 1
        out = pipe.step(
            float(inp["t"]), np.asarray(inp["q"], float), _chunk(inp.get("chunk")), inp.get("hold")
        )
        rec = log["decisions"].get(cyc)
        if rec is None:
            continue
        got = {**out["decision"], "command": out["command"]}
        want = {**rec["decision"], "command": rec["command"]}
        bad = [f for f in FIELDS if not _same(got.get(f), want.get(f))]
        for f in bad:
            per_field[f] += 1
        if bad:
            mismatched_cycles += 1
            if len(first) < 5:
                first.append(
                    {
                        "cycle": cyc,
                        "fields": bad,
                        **{f"{f}_daemon": want.get(f) for f in bad if f != "command"},
                        **{f"{f}_in_process": got.get(f) for f in bad if f != "command"},
                    }
                )
        records_identical += out["decision"] == rec["decision"]
    return {
        "decisions_compared": sum(1 for c in cycles if c in log["decisions"]),
        "mismatches": mismatched_cycles,
        "mismatches_by_field": per_field,
        "decision_records_identical": int(records_identical),
        "unmatched": unmatched,
        "inputs_with_objects": objects_given,
        "config_equal": bool(config_equal),
        "first_mismatches": first,
    }


def cofreed_replay(
    log_dir: Path, binary: str | os.PathLike[str] | None = None, timeout: float = 600.0
) -> dict[str, Any]:
    """`cofreed replay LOG --json`: cycles re-run, differences and unmatched records (the
    first few differences kept), and its exit code."""
    exe = str(binary or find_binary())
    r = subprocess.run(
        [exe, "replay", str(log_dir), "--json"],
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "ORT_DYLIB_PATH": onnxruntime_library()},
    )
    try:
        rep = json.loads(r.stdout)
    except json.JSONDecodeError:
        return {"returncode": r.returncode, "error": (r.stdout + r.stderr)[-2000:]}
    diffs = rep.get("differences", [])
    return {
        "returncode": r.returncode,
        "cycles": rep.get("cycles"),
        "differences": len(diffs),
        "unmatched": rep.get("unmatched"),
        "truncated": rep.get("truncated"),
        "first_differences": diffs[:3],
    }
