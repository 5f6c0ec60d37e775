"""End to end: with `robot.mesh_dir` set, every log file starts with the arms' visual meshes
as one `foxglove.SceneUpdate` on `/cofree/scene` (entities `visual/<link>`, the URDF's STL
files byte for byte, locked to the link frames), so Foxglove's 3D panel shows the real arm
from the log alone; files rotated mid-run carry them too."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="the test extra installs mcap")
pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
pytest.importorskip("google.protobuf", reason="the test extra installs protobuf")
from google.protobuf import unknown_fields  # noqa: E402

from cofree import logs  # noqa: E402
from cofree.daemon import Daemon  # noqa: E402

URDF = Path(__file__).resolve().parents[2] / "urdf"


def test_every_file_starts_with_the_visual_meshes(tmp_path):
    log_dir = tmp_path / "logs"
    # the first line goes into [log] (sim_config appends `extra` there): a file a second
    extra = f'max_file_s = 1.0\n\n[robot]\nmesh_dir = "{URDF}"\n'
    with Daemon(log_dir, extra=extra, max_duration_s=20.0) as d:
        time.sleep(2.6)
        d.stop()
    assert d.returncode == 0, d.output
    files = sorted(log_dir.glob("*.mcap"))
    assert len(files) >= 2, files
    # what the URDF names: link -> mesh file
    text = (URDF / "piper_dual.urdf").read_text()
    want = {
        m.group(1): m.group(2)
        for m in re.finditer(r'<link name="([^"]+)">\s*<visual>.*?<mesh filename="([^"]+)"', text, re.S)
    }
    assert len(want) == 20, want
    for f in files:
        with open(f, "rb") as fh:
            reader = mcap_reader.make_reader(fh, decoder_factories=[logs.DecoderFactory()])
            scenes = [
                (m.log_time, msg)
                for _s, c, m, msg in reader.iter_decoded_messages(
                    topics=["/cofree/scene"], log_time_order=False
                )
            ]
        visual = [(t, u) for t, u in scenes if any(e.id.startswith("visual/") for e in u.entities)]
        assert len(visual) == 1, (f, len(visual))
        t_visual, u = visual[0]
        assert scenes[0][1] is u, f"{f}: the meshes are not the file's first scene"
        assert len(unknown_fields.UnknownFieldSet(u)) == 0
        got = {e.frame_id: e for e in u.entities}
        assert set(got) == set(want), set(got) ^ set(want)
        for link, e in got.items():
            assert e.id == f"visual/{link}" and e.frame_locked and not e.HasField("lifetime")
            (model,) = e.models
            assert model.media_type == "model/stl" and model.url == ""
            assert model.data == (URDF / want[link]).read_bytes(), link
            assert model.override_color and 0 < model.color.a < 1
        # the other scenes (the collision model, every log.scene_hz) come after it: it is
        # stamped with the file's opening (the first file) or the last message before it
        assert len(scenes) > 1 and all(t >= t_visual for t, _ in scenes[1:]), f
