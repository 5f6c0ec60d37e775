"""End to end: the real `cofreed` binary on the simulated PiPERs, a Python VLA stand-in
publishing over iceoryx2 (`cofree.vla`), the MCAP log read back with the Python `mcap`
package, `cofreed replay` and `cofreed inspect`.

One daemon run follows a scripted timeline (seconds after the daemon is ready):

    0.0 - 2.0   safe chunks: both tools move forward (+x)     -> commands reach the arms
    2.0 - 2.6   malformed chunks: NaN, replayed seq, wrong z  -> rejected, counted, arms hold
    2.6 - 6.6   converging chunks: the tools head into each other -> blocked, recovered
    6.6 - 8.2   silence                                        -> stale stream: hold
    8.4 - 8.9   the left arm's firmware goes silent (sim fault) -> feedback lost: hold + fault
    ~9.5        SIGTERM                                        -> finalized log
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="the test extra installs mcap")
vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
from cofreed_cli import cofreed, replay  # noqa: E402

import cofree  # noqa: E402
from cofree.daemon import Daemon  # noqa: E402

DT = 1.0 / 30.0
Z_DIM = 64


def _chunk(vx_left: float, vy_left: float, vx_right: float, vy_right: float, jaw: float = 0.02) -> np.ndarray:
    a = np.zeros((16, 14))
    a[:, 0], a[:, 1] = vx_left * DT, vy_left * DT
    a[:, 7], a[:, 8] = vx_right * DT, vy_right * DT
    a[:, 6] = a[:, 13] = jaw
    return a


def _read(log_dir: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    files = sorted(log_dir.glob("*.mcap"))
    assert files, f"no log in {log_dir}"
    for f in files:
        with open(f, "rb") as fh:
            r = mcap_reader.make_reader(fh)
            for _schema, channel, message in r.iter_messages():
                if channel.message_encoding == "json":  # the Foxglove view is protobuf
                    out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("cofreed") / "logs"
    faults = """
[[sim.faults]]
at_s = 9.4
duration_s = 0.5
arm = "left"
faults = { silent = true }
"""
    statuses: list[dict] = []
    with Daemon(log_dir, extra=faults, max_duration_s=30.0) as d:
        pub, sub = d.publisher, d.status
        z = np.zeros(Z_DIM)
        t0 = time.monotonic()
        marks = {}

        def until(t_end: float, make) -> None:
            while (now := time.monotonic()) - t0 < t_end:
                c = make(now - t0)
                if c is not None:
                    pub.publish(c, z=z, stamp=now)
                while (s := sub.receive()) is not None:
                    statuses.append(s)
                time.sleep(0.1)

        until(2.0, lambda t: _chunk(0.03, 0.0, 0.03, 0.0))
        marks["malformed"] = time.monotonic() - t0
        # the last accepted sequence number again, while the stream is live (a stream older
        # than stale_after would take any sequence number: the publisher restarted)
        seq_ok = pub.publish(_chunk(0.0, 0.0, 0.0, 0.0), z=z)
        pub.publish(_chunk(0, 0, 0, 0), z=z, seq=seq_ok)
        time.sleep(0.15)
        bad = _chunk(0.0, 0.0, 0.0, 0.0)
        bad[3, 2] = np.nan
        seq_nan = pub.publish(bad, z=z, check=False)
        time.sleep(0.15)
        seq_z = pub.publish(_chunk(0, 0, 0, 0), z=np.zeros(Z_DIM + 3))  # wrong embedding size
        time.sleep(0.3)
        marks["converge"] = time.monotonic() - t0
        until(5.8, lambda t: _chunk(0.0, -0.12, 0.0, 0.12))
        # then a plan to stay put: whether the gate resumes while the policy keeps pushing the
        # arms together depends on where the recovery has them when each chunk lands (4 to 69
        # cycles in 9 runs, once longer than the window); a safe plan must be taken up in it
        marks["settle"] = time.monotonic() - t0
        until(6.6, lambda t: _chunk(0.0, 0.0, 0.0, 0.0))
        marks["silence"] = time.monotonic() - t0
        until(8.2, lambda t: None)
        time.sleep(2.0)  # the sim fault at 9.4 s after the arms started
        while (s := sub.receive()) is not None:
            statuses.append(s)
        d.stop()
    return {
        "proc": d,
        "out": d.output,
        "log_dir": log_dir,
        "topics": _read(log_dir),
        "statuses": statuses,
        "stats": d.stats,
        "marks": marks,
        "seq_nan": seq_nan,
        "seq_z": seq_z,
    }


def test_clean_shutdown_and_finalized_log(run):
    assert run["proc"].returncode == 0, run["out"]
    for f in sorted(run["log_dir"].glob("*.mcap")):
        with open(f, "rb") as fh:
            summary = mcap_reader.make_reader(fh).get_summary()
        assert summary is not None and summary.statistics is not None, f"{f}: not finalized"
    events = [e["kind"] for e in run["topics"]["/cofree/event"]]
    assert "enabled" in events and "shutdown" in events, events


def test_every_file_carries_the_config_and_the_robot_model(run):
    urdf = Path(__file__).resolve().parents[2] / "urdf"
    for f in sorted(run["log_dir"].glob("*.mcap")):
        with open(f, "rb") as fh:
            got = {a.name: (a.media_type, a.data) for a in mcap_reader.make_reader(fh).iter_attachments()}
        assert set(got) == {"cofreed.toml", "piper_dual.urdf", "piper_dual.srdf"}, (f, set(got))
        assert got["piper_dual.urdf"] == ("application/xml", (urdf / "piper_dual.urdf").read_bytes())
        assert got["piper_dual.srdf"] == ("application/xml", (urdf / "piper_dual.srdf").read_bytes())
        assert b'filename="meshes/' in got["piper_dual.urdf"][1]  # the visual meshes, in urdf/meshes/


FOXGLOVE = {
    "/cofree/scene": "foxglove.SceneUpdate",
    "/cofree/transforms": "foxglove.FrameTransforms",
    "/cofree/log": "foxglove.Log",
}


def test_the_log_opens_as_a_foxglove_3d_scene(run):
    """Every message of the log validates against its channel's schema: the JSON records
    against their JSON schemas, the Foxglove view against the published foxglove.* protobuf
    schemas it names (decoded with them, nothing left over); and the view shows the run."""
    jsonschema = pytest.importorskip("jsonschema")
    pytest.importorskip("google.protobuf")
    from google.protobuf import unknown_fields

    from cofree import logs

    validators: dict[int, object] = {}
    by_topic: dict[str, list] = {}
    stamps: dict[str, list[int]] = {}
    for f in sorted(run["log_dir"].glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = mcap_reader.make_reader(fh, decoder_factories=[logs.DecoderFactory()])
            for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.message_encoding == "json":
                    if schema.id not in validators:
                        doc = json.loads(schema.data)
                        validators[schema.id] = jsonschema.validators.validator_for(doc)(doc)
                    validators[schema.id].validate(msg)
                else:
                    assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                    assert schema.name == FOXGLOVE[channel.topic], (channel.topic, schema.name)
                    assert len(unknown_fields.UnknownFieldSet(msg)) == 0, channel.topic
                by_topic.setdefault(channel.topic, []).append(msg)
                stamps.setdefault(channel.topic, []).append(message.log_time)
    assert set(FOXGLOVE) <= set(by_topic), by_topic.keys()

    # the link frames: every URDF link below `world`, one tree
    urdf = Path(__file__).resolve().parents[2] / "urdf" / "piper_dual.urdf"
    links = set(re.findall(r'<link name="([^"]+)"', urdf.read_text()))
    tf = by_topic["/cofree/transforms"]
    children = {t.child_frame_id for t in tf[-1].transforms}
    parents = {t.parent_frame_id for t in tf[-1].transforms}
    assert children == links - {"world"} and parents <= links, children ^ (links - {"world"})
    # about 10 scenes a second (log.scene_hz) of a 30 Hz loop
    cycles = len(run["topics"]["/cofree/decision"])
    scenes = by_topic["/cofree/scene"]
    assert len(scenes) == len(tf) and cycles / 4.5 < len(scenes) < cycles / 2.0, (cycles, len(scenes))
    # the collision bodies in their link frames, every one in every update, coloured by clearance
    ids = [{e.id for e in u.entities} for u in scenes]
    bodies = {i for i in ids[0] if i.startswith("body/")}
    assert {"body/left_link3", "body/right_gripper_base"} <= bodies, bodies
    assert all(bodies <= i for i in ids)
    frames = {e.frame_id for u in scenes for e in u.entities}
    assert frames <= links, frames - links

    def clearance_mm(update) -> float | None:
        vals = [
            float(kv.value)
            for e in update.entities
            if e.id.startswith("body/")
            for kv in e.metadata
            if kv.key == "clearance_mm" and kv.value != "unchecked"
        ]
        return min(vals) if vals else None

    # the nearest body's clearance is the cycle's measured clearance (the scene carries the
    # cycle's log time), and every body is coloured by its own: red at contact, yellow at
    # 25 mm, green from 50 mm
    decided = dict(zip(stamps["/cofree/decision"], by_topic["/cofree/decision"], strict=True))
    matched = 0
    for t, u in zip(stamps["/cofree/scene"], scenes, strict=True):
        c = decided[t]["decision"]["clearance_m"]
        if c is not None and (mm := clearance_mm(u)) is not None:
            assert abs(mm - 1e3 * c) <= 0.051, (mm, c)
            matched += 1
        for e in u.entities:
            d = {kv.key: kv.value for kv in e.metadata}.get("clearance_mm")
            if d is None or d == "unchecked":
                continue
            frac = min(max(float(d) / 50.0, 0.0), 1.0)
            for prim in [*e.cubes, *e.spheres, *e.cylinders]:
                assert abs(prim.color.g - min(1.0, 2 * frac)) < 0.01, (e.id, d, prim.color)
                assert abs(prim.color.r - min(1.0, 2 - 2 * frac)) < 0.01, (e.id, d, prim.color)
    assert matched > 0.9 * len(scenes)
    lows = [mm for u in scenes if (mm := clearance_mm(u)) is not None]
    assert min(lows) < lows[0] - 20.0, (lows[0], min(lows))  # the converging chunks
    closest = [e for u in scenes for e in u.entities if e.id == "closest"]
    assert len(closest) == len(scenes) and len(closest[0].lines[0].points) == 2
    assert "mm" in closest[0].texts[0].text
    # the chosen plan's tool paths while chunks are executed, removed while holding
    plans = [e for u in scenes for e in u.entities if e.id.startswith("plan/")]
    assert plans and all(len(e.lines[0].points) == 17 for e in plans), {len(e.lines[0].points) for e in plans}
    assert any(d.id == "plan/left" for u in scenes for d in u.deletions)
    # every event as a foxglove.Log, its level mapped
    events = run["topics"]["/cofree/event"]
    log = by_topic["/cofree/log"]
    assert len(log) == len(events)
    level = {"info": 2, "warn": 3, "error": 4}
    for e, m in zip(events, log, strict=True):
        assert m.message == f"{e['kind']}: {e['message']}" and m.level == level[e["level"]]


def test_commands_reach_the_simulated_arms(run):
    fb = [r for r in run["topics"]["/cofree/feedback"] if r["arm"] == "left"]
    q = np.array([r["q"] for r in fb])
    cmds = run["topics"]["/cofree/command"]
    assert len(cmds) > 100
    # the arms moved, and the feedback follows the commands (first-order lag, ~50 ms)
    assert np.max(np.abs(q - q[0])) > 0.02
    by_cycle = {c["cycle"]: np.array(c["q"][:6]) for c in cmds}
    errs = [
        np.max(np.abs(np.array(r["q"]) - by_cycle[r["cycle"] - 5])) for r in fb if r["cycle"] - 5 in by_cycle
    ]
    assert np.median(errs) < 0.05


def test_malformed_chunks_are_rejected_and_counted(run):
    chunks = run["topics"]["/cofree/chunk"]
    rejected = [c for c in chunks if not c["accepted"]]
    reasons = " ".join(c["reason"] for c in rejected)
    assert len(rejected) >= 3, rejected
    assert "non_finite" in reasons or "nan" in reasons.lower(), reasons
    assert "z_dim" in reasons, reasons
    assert any(c["seq"] == run["seq_nan"] for c in rejected)
    decisions = run["topics"]["/cofree/decision"]
    assert any(d["decision"]["reason"] == "chunk_rejected" for d in decisions)
    assert max(s["chunks_rejected"] for s in run["statuses"]) >= 3


def test_unsafe_chunks_are_blocked_and_recovered_without_contact(run):
    decisions = run["topics"]["/cofree/decision"]
    states = [d["decision"]["state"] for d in decisions]
    assert "recovering" in states or "braking" in states or "hold" in states
    # a block starts braking along the path (or deflects at once on a geometric veto)
    first_block = next(
        i
        for i, d in enumerate(decisions)
        if d["decision"]["reason"] in ("braking", "risk_above_block", "geometry_floor", "infeasible")
    )
    assert any(d["decision"]["reason"] in ("resumed", "low_risk") for d in decisions[first_block:])
    robot = cofree.Robot.default()
    fb = run["topics"]["/cofree/feedback"]
    by_cycle: dict[int, dict] = {}
    for r in fb:
        by_cycle.setdefault(r["cycle"], {})[r["arm"]] = r
    qs = [
        np.concatenate(
            [c["left"]["q"], c["right"]["q"], [c["left"]["gripper_m"] / 2, c["right"]["gripper_m"] / 2]]
        )
        for c in by_cycle.values()
        if len(c) == 2 and c["left"]["age_s"] < 0.05 and c["right"]["age_s"] < 0.05
    ]
    d = robot.min_distance(np.array(qs))
    assert d.min() > 0.0, f"the arms touched: min distance {d.min() * 1000:.1f} mm"


def test_stale_stream_and_lost_feedback_hold(run):
    decisions = run["topics"]["/cofree/decision"]
    reasons = [d["decision"]["reason"] for d in decisions]
    assert "stale_chunk" in reasons or "chunk_exhausted" in reasons
    assert "feedback_lost" in reasons
    assert any(d["decision"]["state"] == "fault" for d in decisions)
    # while holding on a stale stream the command stays put
    cmds = {c["cycle"]: np.array(c["q"]) for c in run["topics"]["/cofree/command"]}
    stale = [d["cycle"] for d in decisions if d["decision"]["reason"] == "stale_chunk"]
    held = [cmds[c] for c in stale if c in cmds]
    assert len(held) > 5 and np.max(np.abs(np.diff(np.array(held), axis=0))) < 1e-9
    events = [e["kind"] for e in run["topics"]["/cofree/event"]]
    assert "feedback_lost" in events and "feedback_back" in events


def test_replay_reproduces_every_decision(run):
    rep = replay(run["log_dir"], timeout=120)
    assert rep["cycles"] > 200 and rep["differences"] == [] and rep["unmatched"] == 0


def test_inspect_summarizes_the_run(run):
    r = cofreed("inspect", str(run["log_dir"]), "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["cycles"] == len(run["topics"]["/cofree/decision"])
    assert s["chunks_rejected"] >= 3 if "chunks_rejected" in s else True
    text = cofreed("inspect", str(run["log_dir"])).stdout
    assert "blocks" in text and "latency" in text


def test_timing(run):
    st = run["stats"]
    assert st["cycles"] > 250 and st["command_errors"] == 0
    assert st["rss_peak_mb"] < 150


def test_replay_times_the_isolated_step_beside_the_logged_one(run):
    rep = replay(run["log_dir"], timeout=120)
    iso, logged = rep["step_time"], rep["logged_step_time"]
    assert iso["n"] == rep["cycles"] and logged["n"] == rep["cycles"]
    for s in (iso, logged):
        assert 0 < s["p50_ms"] <= s["p99_ms"] <= s["p999_ms"] <= s["max_ms"] < 1000


def test_status_carries_the_latency_percentiles(run):
    last = run["statuses"][-1]["latency_ms"]
    assert set(last) == {"step_time", "publish_to_can", "period_error"}
    for name, s in last.items():
        assert list(s) == ["p50", "p99", "p99.9", "max"], name
        assert 0 < s["p50"] <= s["p99"] <= s["p99.9"] <= s["max"] < 1000, (name, s)
