"""End to end: `cofreed` maps the model's joints to the motors by name.

- A URDF generated from urdf/piper_dual.urdf with its `<joint>` elements in another order
  (reversed: the right arm's first, each arm's tip first) drives the simulated arms: every
  arm follows the commanded entries of its own `<side>_joint1..6` and only the arm that the
  chunk moves moves.
- A model that is not two PiPER arms (independent finger joints: 16 degrees of freedom) is
  refused before any motor is enabled, by `run` and by `check-config`, naming the joints.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="the test extra installs mcap")
vla = pytest.importorskip("cofree.vla", reason="the test extra installs iceoryx2")
import cofree  # noqa: E402
from cofree.daemon import Daemon, find_binary, repo_root, sim_config  # noqa: E402
from cofree.logs import read_topics  # noqa: E402

DT = 1.0 / 30.0
Z_DIM = 64
JOINT = re.compile(r"\s*<joint\b.*?</joint>\n?", re.DOTALL)


def _model_dir(tmp: Path, text: str) -> tuple[Path, Path]:
    """`text` as a URDF in `tmp` (with the shipped SRDF and links to what the URDF refers
    to, such as meshes)."""
    src = repo_root() / "urdf"
    for p in src.iterdir():
        if p.is_dir() and not (tmp / p.name).exists():
            (tmp / p.name).symlink_to(p)
    urdf = tmp / "piper_dual.urdf"
    urdf.write_text(text)
    srdf = tmp / "piper_dual.srdf"
    srdf.write_text((src / "piper_dual.srdf").read_text())
    return urdf, srdf


def permuted_urdf() -> str:
    text = (repo_root() / "urdf" / "piper_dual.urdf").read_text()
    joints = JOINT.findall(text)
    assert len(joints) >= 20
    rest = JOINT.sub("\n", text)
    body, close = rest.rsplit("</robot>", 1)
    return body + "".join(f"\n{j.strip()}\n" for j in reversed(joints)) + "</robot>" + close


def _chunk(vx_left: float, vx_right: float) -> np.ndarray:
    a = np.zeros((16, 14))
    a[:, 0], a[:, 7] = vx_left * DT, vx_right * DT
    a[:, 6] = a[:, 13] = 0.02
    return a


def test_permuted_urdf_commands_reach_the_right_motors(tmp_path):
    text = permuted_urdf()
    assert text.index('name="right_joint1"') < text.index('name="left_joint1"')
    assert text.index('name="left_joint6"') < text.index('name="left_joint1"')
    urdf, srdf = _model_dir(tmp_path, text)
    robot = cofree.Robot(urdf, srdf)
    names = robot.joint_names
    log_dir = tmp_path / "logs"
    extra = f'[robot]\nurdf = "{urdf}"\nsrdf = "{srdf}"\n'
    with Daemon(log_dir, extra=extra, max_duration_s=60.0) as d:
        z = np.zeros(Z_DIM)
        seqs: dict[str, set[int]] = {}
        for phase, (vl, vr) in (("left", (0.03, 0.0)), ("right", (0.0, -0.03))):
            t0 = time.monotonic()
            seqs[phase] = set()
            while time.monotonic() - t0 < 2.0:
                seqs[phase].add(d.publisher.publish(_chunk(vl, vr), z=z, stamp=time.monotonic()))
                time.sleep(0.05)
        d.stop()
    assert d.returncode == 0, d.output
    topics = read_topics(log_dir)
    cmds = {c["cycle"]: np.array(c["q"]) for c in topics["/cofree/command"]}
    fb = topics["/cofree/feedback"]
    assert len(cmds) > 60
    for side in ("left", "right"):
        idx = [names.index(f"{side}_joint{k}") for k in range(1, 7)]
        q = {r["cycle"]: np.array(r["q"]) for r in fb if r["arm"] == side}
        # the arm follows its own entries of the command (first-order lag, ~50 ms)
        errs = [np.max(np.abs(q[c] - cmds[c - 5][idx])) for c in q if c - 5 in cmds]
        assert len(errs) > 50 and np.median(errs) < 0.02, (side, np.median(errs))
        # and each arm moved (the chunk moves each in turn)
        qs = np.array(list(q.values()))
        assert np.max(np.ptp(qs, axis=0)) > 0.02, side
    # while only the left tool moved, the right arm stood still (and the other way round)
    decisions = topics["/cofree/decision"]
    for side, phase in (("right", "left"), ("left", "right")):
        cycles = [d["cycle"] for d in decisions if d["decision"]["chunk_seq"] in seqs[phase]]
        still_in = set(cycles[15:])  # after the switch: tracking lag and deceleration
        q = np.array([r["q"] for r in fb if r["arm"] == side and r["cycle"] in still_in])
        assert len(q) > 10 and np.max(np.ptp(q, axis=0)) < 1e-3, (side, np.ptp(q, axis=0))


def _no_mimic_urdf() -> str:
    text = (repo_root() / "urdf" / "piper_dual.urdf").read_text()
    out = re.sub(r"\s*<mimic joint=\"(left|right)_joint7\"[^>]*/>", "", text)
    assert out != text
    return out


def test_a_model_that_is_not_two_piper_arms_is_refused(tmp_path):
    urdf, srdf = _model_dir(tmp_path, _no_mimic_urdf())
    log_dir = tmp_path / "logs"
    extra = f'[robot]\nurdf = "{urdf}"\nsrdf = "{srdf}"\n'
    with (
        pytest.raises(RuntimeError) as e,
        Daemon(log_dir, extra=extra, max_duration_s=20.0, start_timeout=60.0),
    ):
        pass
    msg = str(e.value)
    assert "16 degrees of freedom" in msg and "left_joint8" in msg and "right_joint8" in msg, msg
    assert "exited with 2" in msg, msg
    # nothing was enabled: no log with an `enabled` event
    for f in sorted(log_dir.glob("*.mcap")) if log_dir.exists() else []:
        with open(f, "rb") as fh:
            try:
                kinds = [
                    json.loads(m.data)["kind"]
                    for _s, c, m in mcap_reader.make_reader(fh).iter_messages()
                    if c.topic == "/cofree/event"
                ]
            except Exception:  # noqa: BLE001 - an unfinished file has nothing enabled either
                kinds = []
        assert "enabled" not in kinds, kinds
    # check-config refuses it too
    cfg = tmp_path / "cofreed.toml"
    cfg.write_text(sim_config("cofree-layout-check", log_dir, extra=extra))
    r = subprocess.run(
        [str(find_binary()), "check-config", str(cfg)],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and "left_joint8" in r.stderr, r.stdout + r.stderr
