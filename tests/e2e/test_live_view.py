"""End to end: the live view. `cofreed` on the simulated arms with ``[log.live]`` on serves
the log's channels over the Foxglove WebSocket protocol; a client written from the protocol
(``foxglove.sdk.v1``: ``serverInfo``, ``advertise``, ``subscribe``, binary message data)
connects, subscribes and receives decisions and 3D scenes, rate-limited, while the arms are
controlled; a daemon without ``[log.live]`` serves nothing."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import time

import numpy as np
import pytest

websockets = pytest.importorskip("websockets", reason="the test extra installs websockets")
pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
from cofree.daemon import Daemon  # noqa: E402
from cofree.logs import protobuf_message_class  # noqa: E402

Z_DIM = 64


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _watch(port: int, topics: list[str], seconds: float) -> dict:
    """Connects, subscribes to `topics`, collects (log time, payload) per topic."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        info, channels = None, {}
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        subs: dict[int, str] = {}
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "serverInfo":
                    info = m
                elif m["op"] == "advertise":
                    new = []
                    for c in m["channels"]:
                        channels[c["topic"]] = c
                        if c["topic"] in topics:
                            sid = len(subs) + 1
                            subs[sid] = c["topic"]
                            new.append({"id": sid, "channelId": c["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            else:
                op, sid, t = struct.unpack_from("<BIQ", msg)
                assert op == 1  # message data
                got[subs[sid]].append((t, msg[13:]))
        return {"info": info, "channels": channels, "got": got}


def test_a_client_watches_the_gate_and_the_scene_live(tmp_path):
    port = _free_port()
    live = f"\n[log.live]\nenabled = true\nport = {port}\nmax_hz = 5.0\n"
    with Daemon(tmp_path / "logs", extra=live, max_duration_s=30.0) as d:
        still = np.zeros((16, 14))
        still[:, 6] = still[:, 13] = 0.03

        async def main() -> dict:
            async def publish() -> None:
                for _ in range(40):
                    d.publisher.publish(still, z=np.zeros(Z_DIM))
                    await asyncio.sleep(0.1)

            watch = asyncio.create_task(
                _watch(port, ["/cofree/decision", "/cofree/scene", "/cofree/status"], 3.5)
            )
            await publish()
            return await watch

        seen = asyncio.run(main())
        d.stop()
    assert d.returncode == 0, d.output
    assert "cofreed" in seen["info"]["name"]
    # every log topic is advertised with the log's own schema and encoding
    ch = seen["channels"]
    assert {"/cofree/decision", "/cofree/status", "/cofree/event", "/cofree/scene", "/cofree/log"} <= set(ch)
    assert (
        ch["/cofree/decision"]["encoding"] == "json"
        and ch["/cofree/decision"]["schemaEncoding"] == "jsonschema"
    )
    assert (
        ch["/cofree/scene"]["schemaName"] == "foxglove.SceneUpdate"
        and ch["/cofree/scene"]["encoding"] == "protobuf"
    )
    decisions = seen["got"]["/cofree/decision"]
    assert len(decisions) >= 5, len(decisions)
    rec = json.loads(decisions[-1][1])
    assert rec["decision"]["state"] in ("normal", "scaled") and rec["decision"]["chunk_seq"] is not None
    # rate-limited to max_hz = 5 (log time), from a 30 Hz loop
    gaps = np.diff([t for t, _ in decisions])
    assert gaps.min() >= 0.2e9 - 1e6, gaps.min()
    # the scene decodes with the schema the server advertised (base64 FileDescriptorSet)
    import base64

    class Schema:
        name = ch["/cofree/scene"]["schemaName"]
        encoding = "protobuf"
        data = base64.b64decode(ch["/cofree/scene"]["schema"])

    scenes = [protobuf_message_class(Schema).FromString(p) for _, p in seen["got"]["/cofree/scene"]]
    assert scenes and any(e.id == "body/left_link3" for e in scenes[-1].entities)
    # the daemon said where its live view is
    from cofree.logs import read_topics

    events = read_topics(tmp_path / "logs")["/cofree/event"]
    said = [e["message"] for e in events if e["kind"] == "live_view"]
    assert said == [f"live view on ws://127.0.0.1:{port} (Foxglove: Open connection)"], said


def test_no_live_view_unless_asked(tmp_path):
    port = _free_port()
    with Daemon(tmp_path / "logs", extra="", max_duration_s=10.0) as d:
        with pytest.raises(OSError):
            asyncio.run(_watch(port, [], 0.5))
        d.stop()
    assert d.returncode == 0, d.output
