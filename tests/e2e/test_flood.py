"""End to end: chunk floods and sequence corruption against the real `cofreed` on the
simulated PiPERs (`cofree.daemon`).

- A flood of valid Cartesian chunks (>= 500/s, each asking for 0.05 m/s) plus a flood of
  junk (bad magic, >= 10,000/s from a second process) must not speed the arms up: from the
  MCAP command records, no arm joint's commanded speed exceeds 3 rad/s and, while the chunk
  is executed, no tool moves faster than the chunk asks. Chunk-triggered cycles keep their
  minimum gap, every chunk is counted, and the warnings are rate-limited.
- Sequence rules: a huge and a bit-flipped seq are rejected without locking the stream; a
  huge seq adopted after a pause, a restarted publisher (seq from 0, same or new session)
  and a second publisher taking over all move the arms again within `stale_after`; a
  future-stamped chunk goes stale on time.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("mcap", reason="the test extra installs mcap")
vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
import cofree  # noqa: E402
from cofree.daemon import Daemon  # noqa: E402
from cofree.logs import read_topics  # noqa: E402

DT = 1.0 / 30.0
Z_DIM = 64
SPEED = 0.05  # m/s, what the flood's chunks ask of each tool
JOINT_SPEED_LIMIT = 3.0  # rad/s, every PiPER arm joint (README, robot model)
STALE_AFTER = 0.2  # s, the default pipeline.stale_after


def _chunk(vx: float) -> np.ndarray:
    """Both tools along x at `vx` m/s, jaws half open."""
    a = np.zeros((16, 14))
    a[:, 0] = a[:, 7] = vx * DT
    a[:, 6] = a[:, 13] = 0.02
    return a


JUNK = textwrap.dedent(
    """
    import ctypes, json, sys, time
    from cofree import vla
    prefix, duration = sys.argv[1], float(sys.argv[2])
    s = vla.IpcSettings(prefix, node_name=prefix + "-junk")
    pub = vla.ChunkPublisher(settings=s)
    p, n = pub._publisher, pub._notifier
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < duration:
        for _ in range(200):
            sample = p.loan_uninit()
            c = vla.ChunkPayload.from_address(sample.payload_ptr)
            c.magic = 0x0BAD0BAD
            c.seq = sent
            sample.assume_init().send()
            n.notify()
            sent += 1
    print(json.dumps({"sent": sent, "s": time.monotonic() - t0}))
    """
)


@pytest.fixture(scope="module")
def flood(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("flood") / "logs"
    duration = 3.0
    with Daemon(log_dir, max_duration_s=40.0) as d:
        junk = subprocess.Popen(
            [sys.executable, "-c", JUNK, d.prefix, str(duration)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        pub, z = d.publisher, np.zeros(Z_DIM)
        fwd, back = _chunk(SPEED), _chunk(-SPEED)
        first = pub.next_seq
        t0 = time.monotonic()
        sent = 0
        while (now := time.monotonic()) - t0 < duration:
            # forward, then back: both directions at the chunk's speed
            pub.publish(fwd if now - t0 < duration / 2 else back, z=z, stamp=now)
            sent += 1
            wait = t0 + sent / 1000.0 - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        valid_s = time.monotonic() - t0
        out, err = junk.communicate(timeout=60)
        assert junk.returncode == 0, err
        junk_stats = json.loads(out)
        time.sleep(0.5)
        status = None
        while (s := d.status.receive()) is not None:
            status = s
        d.stop()
    return {
        "d": d,
        "topics": read_topics(log_dir),
        "valid": sent,
        "valid_s": valid_s,
        "junk": junk_stats,
        "first_seq": first,
        "status": status,
        "session": getattr(pub, "session", None),
    }


def test_the_floods_reach_their_rates(flood):
    assert flood["d"].returncode == 0, flood["d"].output[-3000:]
    assert flood["valid"] / flood["valid_s"] >= 500, flood["valid"]
    assert flood["junk"]["sent"] / flood["junk"]["s"] >= 10_000, flood["junk"]


def _commands_with_time(topics: dict[str, list[dict]]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    dec = {d["cycle"]: d["decision"] for d in topics["/cofree/decision"]}
    rows = [
        (dec[c["cycle"]]["t"], c["q"], dec[c["cycle"]]["state"])
        for c in topics["/cofree/command"]
        if c["cycle"] in dec
    ]
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), [r[2] for r in rows]


def test_no_joint_exceeds_its_speed_limit(flood):
    t, q, _ = _commands_with_time(flood["topics"])
    assert len(t) > 60
    dt = np.diff(t)
    assert (dt > 0).all()
    speed = np.abs(np.diff(q[:, :12], axis=0)) / dt[:, None]
    worst = float(speed.max())
    print(f"flood: worst commanded joint speed {worst:.3f} rad/s over {len(t)} commands")
    assert worst <= JOINT_SPEED_LIMIT * (1 + 1e-6), f"commanded joint speed {worst:.2f} rad/s"


def test_tools_stay_within_the_chunk_speed(flood):
    t, q, states = _commands_with_time(flood["topics"])
    robot = cofree.Robot.default()
    tools = robot.fk(q)[:, :, :3, 3]  # (N, 2, 3)
    v = np.linalg.norm(np.diff(tools, axis=0), axis=2) / np.diff(t)[:, None]
    executing = np.array(
        [a in ("normal", "scaled") and b in ("normal", "scaled") for a, b in itertools.pairwise(states)]
    )
    assert executing.sum() > 30, "the flood's chunks were hardly executed"
    worst = float(v[executing].max())
    print(
        f"flood: worst tool speed {worst:.4f} m/s, median {float(np.median(v[executing])):.4f} m/s (chunks: {SPEED})"
    )
    assert worst <= SPEED * 1.1 + 1e-3, f"tool speed {worst:.3f} m/s, the chunks ask for {SPEED}"
    # and the arms did follow the chunks (not held all along)
    assert float(np.median(v[executing])) > 0.3 * SPEED


def test_chunk_triggered_cycles_keep_their_gap(flood):
    t = np.array(sorted(d["decision"]["t"] for d in flood["topics"]["/cofree/decision"]))
    gap = DT / 4  # control.min_trigger_gap_s default
    stats = flood["d"].stats
    # a chunk-triggered cycle may follow a timer-driven one at once; two triggered ones keep
    # the gap, so every shorter spacing is one of those (at most one per timer-driven cycle)
    short = int((np.diff(t) < gap * 0.9).sum())
    assert short <= stats["cycles"] - stats["chunk_triggered_cycles"], (short, stats)
    assert short <= 0.05 * len(t), short
    rate = stats["cycles"] / (t[-1] - t[0])
    print(
        f"flood: {stats['cycles']} cycles, {rate:.1f} Hz mean, smallest gap {float(np.diff(t).min()) * 1e3:.2f} ms, "
        f"{stats['chunk_triggered_cycles']} chunk-triggered"
    )
    assert rate <= 1 / gap * 1.05, rate


def test_every_chunk_is_counted(flood):
    st = flood["status"]
    assert st is not None
    rec = flood["topics"]["/cofree/status"][-1]["chunks"]
    # status payload and log agree; every chunk taken is counted once
    assert st["chunks_received"] == rec["received"] == rec["accepted"] + rec["superseded"] + rec["rejected"]
    assert st["chunks_accepted"] == rec["accepted"] and st["chunks_lost"] == rec["lost"]
    assert st["rejected_by_reason"] == rec["rejected_by_reason"]
    # the valid stream: taken or counted as lost, each exactly once
    valid_seen = rec["accepted"] + rec["superseded"] + rec["lost"]
    assert abs(valid_seen - flood["valid"]) <= 2, (valid_seen, flood["valid"])
    assert st["session"] == flood["session"] and st["last_seq"] == flood["first_seq"] + flood["valid"] - 1
    assert st["chunks_dropped"] == rec["dropped"]
    # every chunk sent is accounted for: taken (and judged) or dropped at the buffer
    sent = flood["valid"] + flood["junk"]["sent"]
    print(
        f"flood: sent {flood['valid']} valid ({flood['valid'] / flood['valid_s']:.0f}/s) + {flood['junk']['sent']} junk "
        f"({flood['junk']['sent'] / flood['junk']['s']:.0f}/s); daemon counters {rec}"
    )
    assert rec["received"] + rec["dropped"] == sent, (rec, sent)
    # the junk that was taken is rejected as such
    assert rec["rejected_by_reason"].get("bad_magic", 0) + rec["dropped"] >= flood["junk"]["sent"], rec
    # and cofreed inspect reports the daemon's counters
    from cofree.daemon import find_binary

    r = subprocess.run(
        [str(find_binary()), "inspect", str(flood["d"].log_dir), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["chunk_counters"]["received"] == rec["received"]


def test_warnings_are_rate_limited(flood):
    lines = [ln for ln in flood["d"].output.splitlines() if "chunk_rejected" in ln]
    print(f"flood: {len(lines)} chunk_rejected lines on stderr")
    # at most one line per reason per second (+ the totals at shutdown)
    assert len(lines) <= 2 * 8, lines[:20]
    events = [e for e in flood["topics"]["/cofree/event"] if e["kind"] == "chunk_rejected"]
    assert len(events) <= 2 * 8 and any("more `bad_magic`" in e["message"] for e in events), events[:5]


# ---------------------------------------------------------------------------------------------
# sequence rules


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("seq") / "logs"
    z = np.zeros(Z_DIM)
    chunk = _chunk(0.02)
    out: dict[str, float | list] = {}
    d = Daemon(log_dir, max_duration_s=40.0)
    # a future tolerance at its bound (the helper writes the [ipc] section)
    d.config_path.write_text(
        d.config_path.read_text().replace("[ipc]\n", "[ipc]\nfuture_tolerance_s = 0.5\n", 1)
    )
    with d:
        s = d.settings
        statuses: list[dict] = []

        def drain() -> None:
            statuses.extend(d.status.receive_all())

        def stream(pub, seconds: float) -> tuple[float, list[int]]:
            """Good chunks at 20 Hz for `seconds`; returns the start time and the seqs sent."""
            t_start = time.monotonic()
            sent = []
            while time.monotonic() - t_start < seconds:
                sent.append(pub.publish(chunk, z=z))
                drain()
                time.sleep(0.05)
            return t_start, sent

        def inject(pub, seq_: int) -> None:
            """One valid chunk with `seq_`, leaving the publisher's own numbering alone."""
            nxt = pub.next_seq
            p = pub.make_payload(chunk, z=z)
            p.seq = seq_
            pub.send(p)
            pub.next_seq = nxt

        def resumed(t_start: float, sent: list[int]) -> float:
            """Seconds from `t_start` until the status showed one of `sent` accepted."""
            drain()
            ok = [x["stamp"] for x in statuses if x["last_seq"] in set(sent) and x["stamp"] >= t_start]
            return (min(ok) - t_start) if ok else float("inf")

        a = d.publisher
        stream(a, 0.6)
        # 1. a huge and a bit-flipped seq within a live stream: rejected, nothing held
        inject(a, 2**64 - 1)
        inject(a, a.next_seq ^ (1 << 62))  # a high bit flipped (0 -> 1)
        out["huge_live"] = resumed(*stream(a, 0.5))
        # 2. the lock-out: a pause, then a huge seq that starts the stream anew ...
        time.sleep(STALE_AFTER + 0.2)
        inject(a, 2**64 - 2)
        time.sleep(0.01)
        # ... then the good chunks again (their seq is far below)
        out["huge_adopted"] = resumed(*stream(a, 0.8))
        # 3. a restart from 0 with a new session (a new publisher process)
        a.close()
        b = vla.ChunkPublisher(settings=s, first_seq=0)
        out["restart_new_session"] = resumed(*stream(b, 0.8))
        # 4. a restart from 0 in the same session (a publisher that keeps its id)
        b.close()
        c = vla.ChunkPublisher(settings=s, first_seq=0, session=b.session)
        out["restart_same_session"] = resumed(*stream(c, 0.8))
        # 5. two publishers at once: the active one keeps the arms, the other is refused ...
        e = vla.ChunkPublisher(settings=s, first_seq=0)
        t_two = time.monotonic()
        for _ in range(10):
            c.publish(chunk, z=z)
            e.publish(chunk, z=z)
            drain()
            time.sleep(0.05)
        out["two_active"] = [x for x in statuses if x["stamp"] >= t_two + 0.1]
        out["c_session"], out["e_session"] = c.session, e.session
        # ... until it has been quiet for stale_after: then the other takes over
        c.close()
        out["takeover"] = resumed(*stream(e, 0.8))
        # 6. a chunk stamped 0.4 s ahead, then silence: stale stale_after after it arrived
        t_future = time.monotonic()
        e.publish(chunk, z=z, stamp=t_future + 0.4)
        while time.monotonic() - t_future < 1.0:
            drain()
            time.sleep(0.02)
        out["future"] = [x for x in statuses if x["stamp"] >= t_future]
        out["t_future"] = t_future
        e.close()
        d.stop()
    out["topics"] = read_topics(log_dir)
    out["d"] = d
    return out


# motion resumes within stale_after once good chunks flow again (+ one publish period, one
# control period and scheduling slack on a shared machine)
RESUME = STALE_AFTER + 0.05 + DT + 0.1


def test_huge_or_flipped_seq_does_not_hold_a_live_stream(seq):
    assert seq["huge_live"] <= 0.15, seq["huge_live"]
    rejected = [c["reason"] for c in seq["topics"]["/cofree/chunk"] if not c["accepted"]]
    assert sum(r.startswith("seq_jump") for r in rejected) >= 2, rejected


@pytest.mark.parametrize("case", ["huge_adopted", "restart_new_session", "restart_same_session", "takeover"])
def test_motion_resumes_within_stale_after(seq, case):
    print(f"seq: {case} resumed after {seq[case]:.3f} s")
    assert seq[case] <= RESUME, f"{case}: resumed after {seq[case]:.3f} s (stale_after {STALE_AFTER} s)"


def test_a_second_publisher_does_not_take_a_live_stream(seq):
    live = seq["two_active"]
    assert live and all(x["session"] == seq["c_session"] for x in live), [x["session"] for x in live]
    rejected = [c["reason"] for c in seq["topics"]["/cofree/chunk"] if not c["accepted"]]
    assert any(r.startswith("foreign_session") for r in rejected), rejected


def test_a_future_stamp_goes_stale_on_time(seq):
    st = seq["future"]
    stale = [x["stamp"] - seq["t_future"] for x in st if x["reason"] == "stale_chunk"]
    assert stale, [x["reason"] for x in st]
    assert min(stale) <= STALE_AFTER + DT + 0.1, [
        (round(x["stamp"] - seq["t_future"], 3), x["reason"], x["last_seq"]) for x in st
    ]


def test_the_sequence_run_replays_bit_for_bit(seq):
    import os

    from cofree.daemon import find_binary, onnxruntime_library

    r = subprocess.run(
        [str(find_binary()), "replay", str(seq["d"].log_dir), "--json"],
        capture_output=True,
        text=True,
        env={**os.environ, "ORT_DYLIB_PATH": onnxruntime_library()},
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    assert rep["differences"] == [] and rep["unmatched"] == 0
