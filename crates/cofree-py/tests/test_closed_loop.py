"""The closed-loop simulation benchmark (`benchmarks/closed_loop.py`), tiny version: JSON
structure, metric ranges, and determinism across worker counts."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
SCRIPT = REPO / "benchmarks" / "closed_loop.py"
MODEL = REPO / "models" / "risk_estimator.onnx"

pytestmark = pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/closed_loop.py not in this checkout")

TASKS = "nest_cups"
VARIANTS = "vanilla,full"


def _model_loads() -> bool:
    """The shipped estimator loads (else the benchmark is exercised with the geometric one;
    test_risk_model.py is where a broken model fails)."""
    if not MODEL.exists():
        return False
    try:
        import cofree

        cofree.RiskModel(str(MODEL))
        return True
    except Exception as e:  # noqa: BLE001
        warnings.warn(f"{MODEL} does not load ({e}); using the geometric estimator", stacklevel=1)
        return False


def _run(out: Path, workers: int) -> dict:
    args = [
        sys.executable,
        str(SCRIPT),
        "--out",
        str(out),
        "--trials",
        "2",
        "--workers",
        str(workers),
        "--tasks",
        TASKS,
        "--profiles",
        "precise",
        "--variants",
        VARIANTS,
        "--no-progress",
    ]
    if not _model_loads():
        args += ["--model", "geometric"]
    proc = subprocess.run(args, check=False, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "closed_loop.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, Path]:
    a = tmp_path_factory.mktemp("cl1")
    b = tmp_path_factory.mktemp("cl2")
    return _run(a, 1), _run(b, 2), a


def test_structure_and_ranges(runs: tuple[dict, dict, Path]) -> None:
    doc, _, out = runs
    assert set(doc) == {"meta", "variants"}
    assert doc["meta"]["trials"] == 2
    assert doc["meta"]["episodes"] == 2 * 2
    assert set(doc["variants"]) == set(VARIANTS.split(","))
    for name, v in doc["variants"].items():
        for key in ("avg_cr", "avg_sr", "blocked_steps", "recovery_success", "tasks"):
            assert key in v
        for key in ("avg_cr", "avg_sr", "blocked_steps", "recovery_success"):
            if v[key] is not None:
                assert 0.0 <= v[key] <= 1.0, (name, key, v[key])
        assert v["avg_cr"] is not None and v["avg_sr"] is not None
        if name == "vanilla":
            assert v["blocked_steps"] is None and v["recovery_success"] is None
        else:
            assert v["blocked_steps"] is not None
        cell = v["tasks"][TASKS]["precise"]
        assert cell["trials"] == 2
        assert 0.0 <= cell["cr"] <= 1.0 and 0.0 <= cell["sr"] <= 1.0
        assert cell["cr"] + cell["sr"] <= 1.0 + 1e-9  # a collided trial never succeeds
    assert (out / "closed_loop.md").read_text().startswith("# Closed-loop")
    episodes = json.loads((out / "closed_loop_episodes.json").read_text())
    assert len(episodes) == 4
    assert {e["variant"] for e in episodes} == set(VARIANTS.split(","))


def test_deterministic_across_workers(runs: tuple[dict, dict, Path]) -> None:
    one, two, _ = runs
    assert one["variants"] == two["variants"]
    assert one["meta"]["scenes"] == two["meta"]["scenes"]
