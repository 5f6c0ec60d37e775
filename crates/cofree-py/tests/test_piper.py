"""`cofree.piper` against the SDK byte vectors shared with the Rust codec's tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cofree import piper

VECTORS = json.loads(
    (Path(__file__).resolve().parents[3] / "tests" / "data" / "piper_vectors.json").read_text()
)
CTRL = {
    "standby": 0x00,
    "can": 0x01,
    "ethernet": 0x03,
    "wifi": 0x04,
    "offline_trajectory": 0x07,
    "teach": 0x02,
}
MOVE = {"p": 0x00, "j": 0x01, "l": 0x02, "c": 0x03, "mit": 0x04}
MIT = {"position_velocity": 0x00, "mit": 0xAD}
INSTALL = {"unchanged": 0x00, "upright": 0x01, "left": 0x02, "right": 0x03}
STOP = {"stop": 0x01, "resume": 0x02}


def _call(c: dict):
    f = c["fn"]
    if f == "joint_targets":
        return piper.encode_joint_targets(c["q_rad"])
    if f == "gripper" and not c["set_zero"] and c["status"] in ("enable", "disable"):
        return piper.encode_gripper(c["opening_m"], c["effort_nm"], enable=c["status"] == "enable")
    if f == "motion_ctrl2":
        return piper.encode_motion_ctrl2(
            CTRL[c["ctrl_mode"]],
            MOVE[c["move_mode"]],
            c["speed_pct"],
            mit=MIT[c["mit"]],
            install=INSTALL[c["install"]],
        )
    if f == "enable":
        return piper.encode_enable(c["motor"], c["enable"])
    if f == "emergency_stop":
        return piper.encode_emergency_stop(STOP[c["code"]])
    return None


def test_encoders_match_the_sdk_vectors():
    checked = 0
    for v in VECTORS["encode"]:
        if "error" in v:
            continue
        frames = _call(v["call"])
        if frames is None:
            continue
        by_id = dict(frames)
        cid = int(v["id"], 16)
        assert by_id[cid].hex() == v["data"], v["name"]
        checked += 1
    assert checked >= 15


def test_encoders_reject_what_the_sdk_rejects():
    checked = 0
    for v in VECTORS["encode"]:
        if "error" not in v:
            continue
        try:
            out = _call(v["call"])
        except (ValueError, KeyError):
            checked += 1
            continue
        assert out is None, f"{v['name']}: accepted"
    assert checked >= 3


def test_decode_matches_the_vectors():
    tol = VECTORS["tolerance"]
    for v in VECTORS["decode"]:
        if "error" in v["expect"]:
            with pytest.raises(ValueError):
                piper.decode(int(v["id"], 16), bytes.fromhex(v["data"]))
            continue
        got = piper.decode(int(v["id"], 16), bytes.fromhex(v["data"]))

        def same(a, b, path):
            if isinstance(b, dict):
                for k, bv in b.items():
                    same(a[k], bv, f"{path}.{k}")
            elif isinstance(b, list):
                assert len(a) == len(b), path
                for i, (x, y) in enumerate(zip(a, b)):
                    same(x, y, f"{path}[{i}]")
            elif isinstance(b, float):
                assert a == pytest.approx(b, abs=tol), path
            else:
                assert a == b, path

        same(got, v["expect"], v["name"])


def test_bad_frames_raise():
    with pytest.raises(ValueError):
        piper.decode(0x2A5, b"\x00" * 9)
    with pytest.raises(ValueError):
        piper.encode_motion_ctrl2(0x01, 0x09, 50)
