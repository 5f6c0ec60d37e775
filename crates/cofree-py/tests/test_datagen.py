"""Synthetic data generator: layout, dtypes, splits, determinism, labels."""

import json

import numpy as np
import pytest

from cofree import datagen, tasks

N = 3000


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    m = datagen.generate(out, samples=N, seed=3, progress=False)
    return out, m


def load(out, split):
    return {k: np.load(out / split / f"{k}.npy", mmap_mode="r") for k in datagen.ARRAYS}


def test_shapes_and_dtypes(dataset):
    out, m = dataset
    total = 0
    for split in datagen.SPLITS:
        a = load(out, split)
        n = a["q0"].shape[0]
        total += n
        assert m["splits"][split]["samples"] == n
        want = {
            "q0": (n, 14),
            "ee": (n, 2, 7),
            "gripper": (n, 2),
            "z": (n, 64),
            "actions": (n, 16, 14),
            "collision": (n,),
            "contact": (n,),
            "feasible": (n,),
            "d_min_mm": (n,),
            "ttc_s": (n,),
            "step_min_dist": (n, 16),
            "traj_id": (n,),
            "task_id": (n,),
            "t": (n,),
        }
        for k, shape in want.items():
            assert a[k].shape == shape, k
            assert a[k].dtype == datagen.ARRAYS[k], k
        assert isinstance(a["q0"], np.memmap)
        if n:
            assert np.isfinite(a["actions"]).all() and np.isfinite(a["z"]).all()
            assert np.abs(a["z"]).max() <= 1.0
            q = np.linalg.norm(a["ee"][..., 3:], axis=-1)
            np.testing.assert_allclose(q, 1.0, atol=1e-5)
            np.testing.assert_array_equal(a["gripper"], a["q0"][:, 12:14])
    assert total == N == m["samples"]


def test_splits_are_disjoint_by_trajectory(dataset):
    out, m = dataset
    ids = [set(np.unique(load(out, s)["traj_id"]).tolist()) for s in datagen.SPLITS]
    assert not (ids[0] & ids[1]) and not (ids[0] & ids[2]) and not (ids[1] & ids[2])
    for s, got in zip(datagen.SPLITS, ids):
        assert sorted(got) == m["splits"][s]["trajectories"]


def test_infeasible_is_never_safe(dataset):
    out, _ = dataset
    for s in datagen.SPLITS:
        a = load(out, s)
        assert np.all(a["collision"][a["feasible"] == 0] == 1)
        assert np.all(a["collision"][a["contact"] == 1] == 1)


def test_near_miss_share_and_manifest(dataset):
    out, m = dataset
    with open(out / "manifest.json") as f:
        disk = json.load(f)
    assert disk["manifest_sha256"] == m["manifest_sha256"]
    assert abs(m["balance"]["near_miss_share"] - 0.35) < 0.05
    assert 0.05 < m["balance"]["collision_rate"] < 0.8
    assert m["z_projection_seed"] == datagen.Z_PROJECTION_SEED
    assert m["horizon"] == 16 and m["z_dim"] == 64
    assert len(m["files"]) == len(datagen.SPLITS) * len(datagen.ARRAYS)


def test_deterministic(dataset, tmp_path):
    _, m = dataset
    again = datagen.generate(tmp_path / "again", samples=N, seed=3, progress=False)
    assert again["files"] == m["files"]
    assert again["manifest_sha256"] == m["manifest_sha256"]


def test_cli(tmp_path, capsys):
    rc = datagen.main(
        ["--out", str(tmp_path / "cli"), "--samples", "300", "--tasks", "nest_cups", "--no-progress"]
    )
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].endswith("manifest.json")
    a = np.load(tmp_path / "cli" / "train" / "task_id.npy")
    assert set(np.unique(a).tolist()) <= {tasks.TASKS.index("nest_cups")}
    assert datagen.main(["--out", str(tmp_path / "bad"), "--tasks", "juggling", "--no-progress"]) == 2


def test_worker_processes_give_the_same_dataset(tmp_path):
    one = datagen.generate(tmp_path / "w1", samples=1500, seed=3, progress=False, workers=1)
    two = datagen.generate(tmp_path / "w2", samples=1500, seed=3, progress=False, workers=2)
    assert one["manifest_sha256"] == two["manifest_sha256"]
