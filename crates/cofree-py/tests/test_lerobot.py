"""`cofree.lerobot`: the ALOHA <-> CoFree layout mapping, windowing, the Cartesian conversion,
z, and a randomly initialised LeRobot ACT policy on CPU driving a real `cofreed` on the
simulated arms through the real iceoryx2 publisher.

The end-to-end tests are skipped without lerobot (``pip install 'cofree-py[lerobot]'``, or
``scripts/setup.sh --lerobot``), iceoryx2 or onnxruntime; they need the `cofreed` binary
(``$COFREE_BIN_DIR``, else this checkout's target/).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cofree import Robot
from cofree.lerobot import (
    ALOHA_NAMES,
    ALOHA_TO_COFREE,
    COFREE_TO_ALOHA,
    PIPER_GRIPPER_OPEN_M,
    ActionMap,
    aloha_to_cofree,
    cofree_to_aloha,
    estimator_z_mean,
    joint_to_cartesian,
    window,
)

REPO = Path(__file__).resolve().parents[3]
MODEL_JSON = REPO / "models" / "risk_estimator.json"
#: The simulated arms' start pose (left j1..6, right j1..6, jaws; cofree.vla_demo.APART).
START = np.array([-0.3, 1.2, -1.0, 0.0, 0.5, 0.0, 0.3, 1.2, -1.0, 0.0, -0.5, 0.0, 0.02, 0.02])
LEROBOT_REASON = "lerobot not installed: pip install 'cofree-py[lerobot]' (or scripts/setup.sh --lerobot)"


# --- layout, units, windowing (no lerobot needed) ----------------------------------------------


def test_permutation_names() -> None:
    ours = [
        *(f"left_joint{i}" for i in range(1, 7)),
        *(f"right_joint{i}" for i in range(1, 7)),
        "left_gripper",
        "right_gripper",
    ]
    assert [ALOHA_NAMES[i] for i in ALOHA_TO_COFREE] == ours
    assert [ours[i] for i in COFREE_TO_ALOHA] == list(ALOHA_NAMES)


def test_mapping_both_ways() -> None:
    # ALOHA row: left j1..6 = 1..6, left gripper 0.5, right j1..6 = 11..16, right gripper 1.0
    aloha = np.array([1, 2, 3, 4, 5, 6, 0.5, 11, 12, 13, 14, 15, 16, 1.0])
    ours = aloha_to_cofree(aloha)
    np.testing.assert_allclose(ours[:6], [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(ours[6:12], [11, 12, 13, 14, 15, 16])
    np.testing.assert_allclose(ours[12:], [0.5 * PIPER_GRIPPER_OPEN_M, PIPER_GRIPPER_OPEN_M])
    np.testing.assert_allclose(cofree_to_aloha(ours), aloha)
    # batched chunks, both ways, with a metre gripper (scale 1), signs and offsets
    amap = ActionMap(
        gripper_scale=1.0, joint_sign=(1, -1) * 6, joint_offset=tuple(np.linspace(-0.5, 0.5, 12))
    )
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (3, 50, 14))
    a[..., [6, 13]] = rng.uniform(0, PIPER_GRIPPER_OPEN_M, (3, 50, 2))
    back = cofree_to_aloha(aloha_to_cofree(a, amap), amap)
    np.testing.assert_allclose(back, a, atol=1e-12)
    q = aloha_to_cofree(a, amap)
    np.testing.assert_allclose(q[..., 1], -a[..., 1] + amap.joint_offset[1])
    np.testing.assert_allclose(q[..., 6], a[..., 7] + amap.joint_offset[6])  # right j1
    # the normalized gripper is clipped to the joint's range by default, not without
    g = aloha_to_cofree(np.r_[np.zeros(6), 1.2, np.zeros(6), -0.1])
    assert (g[12], g[13]) == (PIPER_GRIPPER_OPEN_M, 0.0)
    g = aloha_to_cofree(np.r_[np.zeros(6), 1.2, np.zeros(6), -0.1], ActionMap(clip_gripper=False))
    np.testing.assert_allclose(g[12:], [1.2 * PIPER_GRIPPER_OPEN_M, -0.1 * PIPER_GRIPPER_OPEN_M])
    with pytest.raises(ValueError, match="14 values"):
        aloha_to_cofree(np.zeros(16))
    with pytest.raises(ValueError, match="12 values"):
        ActionMap(joint_sign=(1.0,) * 6)


def test_window_50_to_16() -> None:
    chunk = np.arange(50 * 14, dtype=float).reshape(50, 14)
    w = window(chunk)
    assert w.shape == (16, 14)
    np.testing.assert_array_equal(w, chunk[:16])
    assert window(chunk[:5]).shape == (5, 14)  # a shorter chunk as it is
    assert window(chunk, 32).shape == (32, 14)
    for bad in (0, 33):
        with pytest.raises(ValueError, match="horizon"):
            window(chunk, bad)
    with pytest.raises(ValueError):
        window(np.zeros(14))


def test_joint_to_cartesian_follows_fk() -> None:
    robot = Robot.default()
    q0 = START
    delta = np.r_[0.1, -0.1, 0.05, 0.2, 0.1, -0.2, -0.1, 0.1, -0.05, 0.2, -0.1, 0.2, 0.0, 0.0]
    path = START + np.linspace(1 / 16, 1, 16)[:, None] * delta
    path[:, 12] = np.linspace(0.02, 0.03, 16)
    rows = joint_to_cartesian(q0, path, robot)
    assert rows.shape == (16, 14)
    tcp = robot.fk(np.vstack([q0, path]))
    for k in range(2):
        # the translations add up to the tool's displacement, the gripper is the jaw target
        np.testing.assert_allclose(
            rows[:, 7 * k : 7 * k + 3].sum(0), tcp[-1, k, :3, 3] - tcp[0, k, :3, 3], atol=1e-9
        )
        np.testing.assert_allclose(rows[:, 7 * k + 6], path[:, 12 + k])
    # holding still is a zero increment
    still = joint_to_cartesian(q0, np.tile(q0, (4, 1)), robot)
    np.testing.assert_allclose(still[:, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]], 0.0, atol=1e-12)


def test_estimator_z_mean() -> None:
    meta = json.loads(MODEL_JSON.read_text())
    z = estimator_z_mean(MODEL_JSON)
    assert z.shape == (meta["z_dim"],) and z.dtype == np.float32
    np.testing.assert_allclose(z, meta["standardization"]["obs_mean"][: meta["z_dim"]], rtol=1e-6)
    np.testing.assert_array_equal(estimator_z_mean(MODEL_JSON.with_suffix(".onnx")), z)


def test_import_needs_neither_torch_nor_lerobot() -> None:
    code = (
        "import sys, cofree, cofree.lerobot; "
        "print(sorted(m for m in ('torch', 'lerobot', 'torchvision') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr


def test_backbone_z() -> None:
    torch = pytest.importorskip("torch", reason="pip install torch")
    from cofree.lerobot import BackboneZ

    conv = torch.nn.Conv2d(3, 32, 3)
    torch.manual_seed(0)
    img = torch.rand(1, 3, 24, 32)
    bz = BackboneZ(conv, 8, seed=3)
    with torch.no_grad():
        conv(img)
        z1 = bz.take()
        conv(img)
        z2 = bz.take()
    assert z1.shape == (8,) and z1.dtype == np.float32 and np.abs(z1).max() < 1.0
    np.testing.assert_array_equal(z1, z2)  # fixed projection, same image -> same z
    with pytest.raises(RuntimeError, match="no forward"):
        bz.take()
    # with the estimator's z statistics: mean + std * u, within [-1, 1]
    bz2 = BackboneZ(conv, 8, seed=3, mean=np.full(8, 0.4), std=np.full(8, 0.1))
    with torch.no_grad():
        conv(img)
    z3 = bz2.take()
    assert np.abs(z3 - 0.4).max() < 0.6
    bz.close()
    bz2.close()
    bz._maps.clear()
    with torch.no_grad():
        conv(img)
    assert not bz._maps  # the hook is gone


# --- a random ACT policy driving cofreed ---------------------------------------------------------


@pytest.fixture(scope="module")
def act() -> Iterator[dict]:
    """A randomly initialised ACT (ResNet-18 backbone without pretrained weights, a small
    transformer), chunk 50, state (14) + one 96 x 128 camera, on CPU; nothing downloaded."""
    pytest.importorskip("lerobot", reason=LEROBOT_REASON)
    pytest.importorskip("iceoryx2", reason="pip install iceoryx2==0.10.0")
    pytest.importorskip("onnxruntime", reason="pip install onnxruntime (the daemon's estimator)")
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    # one intra-op thread: two spin-waiting threads on a 2-core machine shared with cofreed
    # (and a compiler) take ~1 s per chunk instead of ~30 ms
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = ACTConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            "observation.images.top": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 128)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(14,))},
        chunk_size=50,
        n_action_steps=50,
        pretrained_backbone_weights=None,
        device="cpu",
        dim_model=128,
        dim_feedforward=512,
        n_heads=4,
        n_encoder_layers=2,
        n_vae_encoder_layers=1,
    )
    yield {"cfg": cfg, "policy": ACTPolicy(cfg)}
    torch.set_num_threads(threads)


def _processors(cfg, q_aloha: np.ndarray):
    """LeRobot's own ACT processors with dataset statistics centred on the arms' pose: the
    random policy's un-normalized actions are then small motions around it."""
    import torch
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    q = torch.tensor(q_aloha, dtype=torch.float32)
    stats = {
        "observation.state": {"mean": q, "std": torch.full((14,), 0.1)},
        "observation.images.top": {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)},
        "action": {"mean": q, "std": torch.full((14,), 0.02)},
    }
    return make_act_pre_post_processors(cfg, dataset_stats=stats)


def _camera():
    rng = np.random.default_rng(0)
    return lambda _status: {"observation.images.top": rng.integers(0, 256, (96, 128, 3), dtype=np.uint8)}


SHAPE_OR_Z = {"bad_mode", "bad_width", "bad_horizon", "bad_beams", "bad_dt", "bad_z_dim", "non_finite"}


def _check_stream(s: dict, published: int, res: list) -> None:
    """Every published chunk reached the daemon; some were accepted; none was rejected for
    its shape, its z or its values. A chunk whose inference took longer than the daemon's
    ``stale_after`` (0.2 s; a loaded machine) may be rejected as ``stale``: that is timing,
    reported, not failed."""
    latency = [round(r.inference_s, 3) for r in res]
    assert s["chunks_received"] == published, (s, latency)
    assert s["chunks_accepted"] > 0, (s, latency)
    assert not SHAPE_OR_Z & set(s["rejected_by_reason"]), s["rejected_by_reason"]
    assert set(s["rejected_by_reason"]) <= {"stale"}, s["rejected_by_reason"]
    assert s["chunks_accepted"] + s["chunks_skipped"] + s["chunks_rejected"] == s["chunks_received"], s
    print(
        f"published {published}: accepted {s['chunks_accepted']}, skipped {s['chunks_skipped']}, "
        f"rejected {s['rejected_by_reason'] or 0}; inference {min(latency)}..{max(latency)} s"
    )


def _counters(d) -> dict:
    """The daemon's newest status, a few cycles after the last publish (so that it counts)."""
    time.sleep(0.2)
    s = d.status.wait(1.0)
    assert s is not None
    return s


def test_act_drives_cofreed(act) -> None:
    """Joint mode with z from ACT's backbone, then Cartesian mode with the estimator's mean z,
    on the shipped ONNX estimator (z_dim 64); then z absent against it: rejected."""
    from cofree.daemon import Daemon
    from cofree.lerobot import LeRobotBridge

    cfg, policy = act["cfg"], act["policy"]
    with tempfile.TemporaryDirectory() as logs, Daemon(log_dir=logs, max_duration_s=60) as d:
        s0 = _counters(d)
        pre, post = _processors(cfg, cofree_to_aloha(s0["q"]))
        common = {"images": _camera(), "preprocessor": pre, "postprocessor": post, "estimator": MODEL_JSON}
        with LeRobotBridge(policy, d.publisher, d.status, mode="joint", z_source="backbone", **common) as br:
            assert br.z_dim == 64
            res = br.run(3.0)
        assert len(res) >= 5, len(res)  # ~10 Hz, fewer on a loaded machine
        assert all(r.predicted == 50 and r.published.shape == (16, 14) for r in res)
        assert all(r.z is not None and r.z.shape == (64,) for r in res)
        assert not np.allclose(res[0].z, res[-1].z)  # the images change, so does z
        s = _counters(d)
        _check_stream(s, len(res), res)
        assert not s["fault"], s
        # the arms followed the policy's (small, random) motions
        assert np.abs(s["q"] - s0["q"]).max() > 1e-4

        with LeRobotBridge(
            policy, d.publisher, d.status, mode="cartesian", z_source="mean", stamp="publish", **common
        ) as br:
            res = br.run(2.0)
        assert len(res) >= 2, len(res)
        np.testing.assert_array_equal(res[0].z, estimator_z_mean(MODEL_JSON))
        assert all(np.abs(r.published[:, [0, 1, 2, 7, 8, 9]]).max() < 0.05 for r in res)  # increments (m)
        s2 = _counters(d)
        _check_stream(s2, s["chunks_received"] + len(res), res)
        assert s2["chunks_accepted"] > s["chunks_accepted"], s2

        # no z against a model with z_dim 64: the daemon refuses the chunks (bad_z_dim)
        with LeRobotBridge(policy, d.publisher, d.status, z_source="none", **common) as br:
            assert br.z_dim == 0
            res = br.run(0.5)
        assert res
        s3 = _counters(d)
        assert s3["rejected_by_reason"].get("bad_z_dim", 0) >= 1, s3
        assert s3["chunks_accepted"] == s2["chunks_accepted"]


def test_act_without_z_geometric_estimator(act) -> None:
    """z absent (z_dim 0) with the geometric estimator, which takes any z: accepted."""
    from cofree.daemon import Daemon
    from cofree.lerobot import LeRobotBridge

    cfg, policy = act["cfg"], act["policy"]
    with tempfile.TemporaryDirectory() as logs:
        d = Daemon(log_dir=logs, max_duration_s=60)
        text = d.config_path.read_text()
        assert 'kind = "onnx"' in text
        d.config_path.write_text(text.replace('kind = "onnx"', 'kind = "geometric"'))
        with d:
            s0 = _counters(d)
            pre, post = _processors(cfg, cofree_to_aloha(s0["q"]))
            with LeRobotBridge(
                policy,
                d.publisher,
                d.status,
                images=_camera(),
                preprocessor=pre,
                postprocessor=post,
                z_source="none",
                stamp="publish",
            ) as br:
                res = br.run(2.0)
            assert len(res) >= 2 and all(r.z is None for r in res)
            s = _counters(d)
            _check_stream(s, len(res), res)
