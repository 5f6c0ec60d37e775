"""cofreed timing benchmark on the simulated arms: chunk publish -> CAN frame out latency,
control-loop period error, step time in the daemon against the isolated step on the same
inputs, resident memory; on an idle machine and under a CPU hog. Prints one JSON object (and
writes it to ``--out``).

    python benchmarks/daemon.py [--seconds 30] [--rate 10] [--rounds 2]
                                [--baseline OLD/cofreed --baseline-python OLD_PKG_DIR]
                                [--control JSON] [--baseline-control JSON]
                                [--out benchmarks/results/daemon.json]

The daemon (``target/release/cofreed``) runs with the shipped ONNX estimator and the in-process
simulated firmware, its control thread on CPU ``--control-cpu`` (the other threads on the other
CPUs); this script is the VLA, publishing 16-step chunks over iceoryx2 at ``--rate`` Hz.

Each condition is one daemon run:
* ``idle``: nothing else running;
* ``hog``: one busy process per CPU other than the control CPU (the cores the daemon's other
  threads, the simulated firmware and this publisher share).

Latencies are measured by the daemon: from the chunk's publish stamp (``time.monotonic()`` in
this process, the same CLOCK_MONOTONIC) to the last CAN frame of the command computed from it;
the period error is |actual start - deadline| of timer-driven cycles. After each run
``cofreed replay`` re-runs the logged step inputs in one thread of its own on the control
CPU (the isolated step, same inputs, same build, same core) and reports it beside the step
time the daemon logged.
``--baseline`` runs the same conditions with another build, in turn with this one (before and
after in one run, ``--rounds`` times each, interleaved so that a change of the machine's load
shows in both); ``--baseline-python`` names a directory holding that build's ``cofree``
package (``pip install --target DIR``) when its status layout differs from this one's. Each
run is a process of its own; the summary gives the median, min and max over the rounds.
``--control`` / ``--baseline-control`` add ``[control]`` keys to this build's / the
baseline's runs (a baseline control without ``--baseline`` compares two settings of this
build, e.g. ``--baseline-control '{"spin_s": 0}'``).

Targets: publish -> CAN p99 <= 1 ms, period error p99 <= 0.2 ms (idle), in-daemon step within
1.15x of the isolated step at p50 and p99, RSS <= 150 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {
    "publish_to_can_p99_ms": 1.0,
    "period_error_p99_ms": 0.2,
    "step_in_daemon_over_isolated_p50": 1.15,
    "step_in_daemon_over_isolated_p99": 1.15,
    "rss_peak_mb": 150.0,
}
HOG = "while True:\n    pass\n"


def start_hogs(control_cpu: int) -> list[subprocess.Popen[bytes]]:
    """One busy process pinned to each CPU but the control CPU."""
    hogs = []
    for cpu in sorted(os.sched_getaffinity(0) - {control_cpu}):
        p = subprocess.Popen([sys.executable, "-c", HOG])
        os.sched_setaffinity(p.pid, {cpu})
        hogs.append(p)
    return hogs


def one_run(
    binary: str,
    seconds: float,
    rate: float,
    control_cpu: int,
    hog: bool,
    control: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One daemon run: the daemon's statistics and the replay's step times. `control`: more
    `[control]` keys."""
    from cofree.daemon import Daemon

    hogs = start_hogs(control_cpu) if hog else []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            logs = Path(tmp) / "logs"
            with Daemon(
                logs,
                max_duration_s=seconds + 5.0,
                binary=binary,
                realtime=True,
                control={**(control or {}), "cpu": control_cpu},
            ) as d:
                z = np.zeros(64)
                t0 = time.monotonic()
                nxt = t0
                n = 0
                while time.monotonic() - t0 < seconds:
                    phase = (time.monotonic() - t0) % 6.0
                    v = 0.03 if phase < 3.0 else -0.03
                    c = np.zeros((16, 14))
                    c[:, 0] = c[:, 7] = v / 30.0
                    c[:, 6] = c[:, 13] = 0.02
                    d.publisher.publish(c, z=z)
                    n += 1
                    nxt += 1.0 / rate
                    time.sleep(max(0.0, nxt - time.monotonic()))
                d.wait(timeout=60)
                st = d.stats
            if st is None:
                raise SystemExit(f"cofreed wrote no statistics:\n{d.output}")
            replay = replay_times(binary, logs, control_cpu)
    finally:
        for p in hogs:
            p.kill()
            p.wait()
    res: dict[str, Any] = {
        "chunks_published": n,
        "daemon": st,
        "step_in_daemon_p50_ms": (st["step_time"] or {}).get("p50_ms"),
        "step_in_daemon_p99_ms": (st["step_time"] or {}).get("p99_ms"),
        "publish_to_can_p50_ms": (st["publish_to_can"] or {}).get("p50_ms"),
        "publish_to_can_p99_ms": (st["publish_to_can"] or {}).get("p99_ms"),
        "period_error_p99_ms": (st["period_error"] or {}).get("p99_ms"),
        "rss_peak_mb": st["rss_peak_mb"],
    }
    if replay is not None:
        iso, logged = replay["step_time"], replay["logged_step_time"]
        res["step_isolated"] = iso
        res["step_in_daemon"] = logged
        res["replay_differences"] = replay["differences"]
        for q in ("p50", "p99"):
            res[f"step_in_daemon_over_isolated_{q}"] = logged[f"{q}_ms"] / iso[f"{q}_ms"]
    return res


def replay_times(binary: str, logs: Path, cpu: int) -> dict[str, Any] | None:
    """The replay's isolated and logged step times (None: a build without them). The replay
    runs on `cpu`, the core the daemon's control thread had (with the hog, if any, still on
    the others), so the two step times differ by how the step ran, not where."""
    # exit status 1 only says that decisions differ; the report is on stdout either way
    r = subprocess.run(
        ["taskset", "-c", str(cpu), binary, "replay", str(logs), "--json"],
        check=False,
        capture_output=True,
        text=True,
    )
    try:
        rep = json.loads(r.stdout)
    except json.JSONDecodeError:
        return None
    if not rep.get("step_time") or not rep.get("logged_step_time"):
        return None
    rep["differences"] = len(rep.get("differences", []))
    return rep


def child(
    binary: str, cond: str, a: argparse.Namespace, pythonpath: str | None, control: str | None = None
) -> dict[str, Any]:
    """One run in a process of its own (with `pythonpath` first on the path: the ``cofree``
    package whose status layout matches that build's daemon)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        env = dict(os.environ)
        if pythonpath:
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [pythonpath, env.get("PYTHONPATH")]))
        cmd = [sys.executable, __file__, "--one", cond, "--binary", binary, "--out", str(out)]
        cmd += ["--seconds", str(a.seconds), "--rate", str(a.rate), "--control-cpu", str(a.control_cpu)]
        if control:
            cmd += ["--control", control]
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())


KEYS = [
    "publish_to_can_p50_ms",
    "publish_to_can_p99_ms",
    "period_error_p99_ms",
    "step_in_daemon_p50_ms",
    "step_in_daemon_p99_ms",
    "step_in_daemon_over_isolated_p50",
    "step_in_daemon_over_isolated_p99",
]


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median, min and max over the rounds of each headline number."""
    out: dict[str, Any] = {"rounds": len(runs)}
    for k in KEYS:
        v = [r[k] for r in runs if r.get(k) is not None]
        if v:
            out[k] = {"median": float(np.median(v)), "min": float(min(v)), "max": float(max(v))}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=10.0, help="chunks per second")
    ap.add_argument("--binary", default=str(ROOT / "target" / "release" / "cofreed"))
    ap.add_argument("--baseline", help="another cofreed build, run in turn with this one")
    ap.add_argument(
        "--baseline-python", help="a directory with that build's `cofree` package (its status layout)"
    )
    ap.add_argument("--rounds", type=int, default=1, help="runs per build and condition, interleaved")
    ap.add_argument("--control-cpu", type=int, default=max(os.sched_getaffinity(0)))
    ap.add_argument("--conditions", default="idle,hog", help="comma-separated: idle, hog")
    ap.add_argument("--control", help="more [control] keys for this build, as JSON (e.g. '{\"spin_s\": 0}')")
    ap.add_argument(
        "--baseline-control",
        help="more [control] keys for the baseline, as JSON; with no --baseline the baseline is this build",
    )
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "daemon.json"))
    a = ap.parse_args(argv)
    if a.one:
        r = one_run(
            a.binary,
            a.seconds,
            a.rate,
            a.control_cpu,
            a.one == "hog",
            json.loads(a.control) if a.control else None,
        )
        Path(a.out).write_text(json.dumps(r))
        return 0
    builds = ([("baseline", a.baseline, a.baseline_python, a.baseline_control)] if a.baseline else []) + [
        ("current", a.binary, None, a.control)
    ]
    if a.baseline_control and not a.baseline:
        builds.insert(0, ("baseline", a.binary, None, a.baseline_control))
    conditions = [c.strip() for c in a.conditions.split(",") if c.strip()]
    runs: dict[str, list[dict[str, Any]]] = {}
    for k in range(a.rounds):
        for cond in conditions:
            for label, binary, pythonpath, control in builds:
                print(
                    f"round {k + 1}/{a.rounds}: {label} / {cond}, {a.seconds:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
                runs.setdefault(f"{label}/{cond}", []).append(child(binary, cond, a, pythonpath, control))
    summary = {name: summarize(rs) for name, rs in runs.items()}
    for name, sm in summary.items():
        if name.endswith("/idle"):
            sm["meets_targets"] = {
                k: k in sm and sm[k]["median"] <= v for k, v in TARGETS.items() if k != "rss_peak_mb"
            }
            sm["meets_targets"]["rss_peak_mb"] = (
                max(r["rss_peak_mb"] for r in runs[name]) <= TARGETS["rss_peak_mb"]
            )
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "seconds": a.seconds,
        "rate_hz": a.rate,
        "control_cpu": a.control_cpu,
        "builds": {label: str(b) for label, b, _, _ in builds},
        "control": {label: json.loads(c) if c else {} for label, _, _, c in builds},
        "targets": TARGETS,
        "summary": summary,
        "runs": runs,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
