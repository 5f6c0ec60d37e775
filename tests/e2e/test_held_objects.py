"""End to end: held-object declarations (`cofree.vla.ObjectsPublisher`, service
``cofree/objects``) reach the real `cofreed`'s collision model on the simulated PiPERs.

Timeline (seconds after the daemon is ready; safe chunks at 10 Hz throughout):

    0.0 - 1.5   nothing declared                    -> the clearance of the arms alone
    1.5 - 3.0   the left gripper holds a long bar    -> logged in every step input; the
                 pointing at the right arm              measured clearance drops by the bar
    3.0         a declaration with a NaN size        -> refused: event, arms hold
    3.5 - 5.0   the bar again                        -> hold released
    then        `cofreed replay` reproduces every decision from the logged inputs
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="the test extra installs mcap")
vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
from cofreed_cli import replay  # noqa: E402

from cofree.daemon import Daemon  # noqa: E402

Z_DIM = 64
#: A bar 0.3 m long, 2 cm thick, held 0.17 m out along the left tool's z axis and turned
#: so that it points sideways (tool x, towards the right arm in the start pose).
BAR_POSE = np.array(
    [[0.0, 0.0, 1.0, 0.15], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.02], [0.0, 0.0, 0.0, 1.0]]
)
BAR = ("cylinder", (0.01, 0.3), BAR_POSE)


def _read(log_dir: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for f in sorted(log_dir.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _schema, channel, message in mcap_reader.make_reader(fh).iter_messages():
                if channel.message_encoding == "json":  # the Foxglove view is protobuf
                    out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("cofreed-objects") / "logs"
    marks: dict[str, float] = {}
    with Daemon(log_dir, max_duration_s=30.0) as d:
        still = np.zeros((16, 14))
        still[:, 6] = still[:, 13] = 0.03
        z = np.zeros(Z_DIM)
        t0 = time.monotonic()

        def until(t_end: float, declare=None) -> None:
            while time.monotonic() - t0 < t_end:
                d.publisher.publish(still, z=z)
                if declare is not None:
                    declare()
                time.sleep(0.1)

        until(1.5)
        marks["declared"] = time.monotonic() - t0
        until(3.0, lambda: d.objects.publish(left=BAR))
        bad = d.objects.make_payload(left=BAR)
        bad.size[0][0] = math.nan
        d.objects.send(bad)
        marks["bad"] = time.monotonic() - t0
        until(3.5)
        marks["again"] = time.monotonic() - t0
        until(5.0, lambda: d.objects.publish(left=BAR))
        d.stop()
    assert d.returncode == 0, d.output
    return {"log_dir": log_dir, "topics": _read(log_dir), "stats": d.stats}


def test_a_declaration_enters_the_step_and_its_geometry(run):
    inputs = run["topics"]["/cofree/step_input"]
    held = [r for r in inputs if r["input"]["objects"][0] is not None]
    assert len(held) > 20, "no cycle with the declared object"
    shape = held[0]["input"]["objects"][0]["shape"]
    assert shape["kind"] == "cylinder" and abs(shape["length"] - 0.3) < 1e-6, shape
    assert all(r["input"]["objects"][1] is None for r in inputs)
    events = {e["kind"]: e for e in run["topics"]["/cofree/event"]}
    assert "objects_declared" in events, events.keys()
    assert "cylinder" in events["objects_declared"]["message"]
    # the arms hold still: the bar brings the measured clearance down
    status = run["topics"]["/cofree/status"]
    by_cycle = {r["cycle"]: r for r in inputs}
    free = [
        s["clearance_m"]
        for s in status
        if by_cycle.get(s["cycle"], {}).get("input", {}).get("objects", [1])[0] is None
    ]
    with_bar = [s["clearance_m"] for s in status if s["cycle"] in {r["cycle"] for r in held}]
    free = [c for c in free if c is not None]
    with_bar = [c for c in with_bar if c is not None]
    assert free and with_bar
    assert np.median(with_bar) < np.median(free) - 0.05, (np.median(free), np.median(with_bar))


def test_the_declared_object_is_drawn_in_the_scene(run):
    """The log's Foxglove scene draws the declared bar in the left tool frame, at its size."""
    pytest.importorskip("google.protobuf")
    from cofree import logs

    bars = []
    for f in sorted(run["log_dir"].glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = mcap_reader.make_reader(fh, decoder_factories=[logs.DecoderFactory()])
            for _s, _c, _m, update in reader.iter_decoded_messages(topics=["/cofree/scene"]):
                bars += [e for e in update.entities if e.id == "body/left_object"]
    assert len(bars) > 5, "the declared object is not in the scene"
    cyl = bars[-1].cylinders[0]
    assert bars[-1].frame_id == "left_tcp" and bars[-1].frame_locked
    # the declaration carries f32 sizes
    assert abs(cyl.size.z - 0.3) < 1e-6 and abs(cyl.size.x - 0.02) < 1e-6, cyl.size


def test_a_refused_declaration_holds_until_a_valid_one(run):
    events = [e for e in run["topics"]["/cofree/event"] if e["kind"] == "objects_rejected"]
    assert len(events) == 1 and "bad_geometry" in events[0]["message"], events
    decisions = run["topics"]["/cofree/decision"]
    reasons = [d["decision"]["reason"] for d in decisions]
    first = reasons.index("invalid_input")
    assert reasons.count("invalid_input") >= 3
    # released by the next valid declaration
    assert any(
        r in ("low_risk", "risk_scaled")
        for r in reasons[first + reasons[first:].index("invalid_input") :][-20:]
    )
    st = run["stats"]["objects"]
    assert st["rejected"] == 1 and st["accepted"] >= 20, st


def test_replay_reproduces_the_decisions_with_objects(run):
    rep = replay(run["log_dir"], timeout=120)
    assert rep["cycles"] > 100 and rep["differences"] == [] and rep["unmatched"] == 0
