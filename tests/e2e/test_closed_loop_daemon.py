"""End to end: one closed-loop benchmark trial through the deployed path
(`benchmarks/closed_loop_daemon.py`: the real `cofreed` binary on the simulated PiPERs, the
scripted policy over iceoryx2 fed by the status service's measured joint state), short
version. Every logged decision must be reproduced bit for bit by the in-process
`cofree.Pipeline` and by `cofreed replay`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap.reader", reason="the test extra installs mcap")
pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
from cofree.daemon import find_binary, onnxruntime_library

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "closed_loop_daemon.py"

pytestmark = pytest.mark.skipif(
    not SCRIPT.exists(), reason="benchmarks/closed_loop_daemon.py not in this checkout"
)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("cl-daemon") / "smoke.json"
    cmd = [
        sys.executable,
        str(SCRIPT),
        "--tasks",
        "handover_screwdriver",
        "--profiles",
        "precise",
        "--trials",
        "1",
        "--time-limit",
        "4",
        "--binary",
        str(find_binary()),
        "--out",
        str(out),
    ]
    r = subprocess.run(
        cmd,
        cwd=REPO,
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "ORT_DYLIB_PATH": onnxruntime_library()},
    )
    return {
        "rc": r.returncode,
        "log": r.stdout + r.stderr,
        "doc": json.loads(out.read_text()) if out.exists() else None,
    }


def test_every_decision_matches(result):
    assert result["rc"] == 0, result["log"][-4000:]
    doc = result["doc"]
    s = doc["summary"]
    assert s["trials"] == 1 and s["all_decisions_match"], result["log"][-4000:]
    (t,) = doc["trials"]
    assert t["rerun"]["config_equal"], "the daemon's [pipeline] differs from the in-process full variant's"
    assert t["log_cycles"] > 90 and t["rerun"]["decisions_compared"] == t["log_cycles"]
    assert t["rerun"]["mismatches"] == 0 and t["rerun"]["decision_records_identical"] == t["log_cycles"]
    assert (
        t["replay"]["returncode"] == 0 and t["replay"]["differences"] == 0 and t["replay"]["unmatched"] == 0
    )
    assert t["replay"]["cycles"] == t["log_cycles"]


def test_the_policy_ran_closed_loop_on_the_measured_state(result):
    assert result["doc"] is not None, result["log"][-4000:]
    (t,) = result["doc"]["trials"]
    d = t["daemon"]
    # the sim arms powered up at the scenario's start (feedback resolution 0.001 deg)
    assert d["start_q_error_rad"] is not None and d["start_q_error_rad"] < 1e-4
    assert d["statuses_used"] > 90 and d["statuses_without_feedback"] == 0
    assert d["chunks"]["sent"] >= 25 and d["end"] in ("timeout", "finished", "collision")
    assert d["feedback_age_ms"]["max"] < 50.0
    assert 0.0 < d["progress"] <= 1.0
    # every chunk sent reached the daemon and was accepted (the last one may come after its stop)
    assert d["chunks"]["sent"] - 1 <= t["log_messages"]["chunks_accepted"] <= d["chunks"]["sent"]
    assert t["log_messages"].get("chunks_rejected", 0) == 0
    # the in-process benchmark episode of the same trial ran beside it
    assert t["in_process"]["cycles"] > 0 and isinstance(t["in_process"]["collision"], bool)
    assert np.isfinite(d["min_true_clearance_mm"])
