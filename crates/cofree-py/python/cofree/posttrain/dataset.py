"""The post-training data set: every rollout of a `cofree.logs.RolloutBuffer` relabelled
(`relabel.relabel_rollout`), grouped into blocks of ``block_s`` seconds, the blocks assigned
to the train / calibration / test splits, written in the `cofree-datagen` format."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .._util import eprint as _log
from .._util import files_digest, write_json
from .._util import progress as _bar
from ..logs import RolloutBuffer
from .relabel import EVIDENCE, RelabelConfig, relabel_rollout

__all__ = ["SPLITS", "build_dataset"]


def _hash01(*parts: Any) -> float:
    h = hashlib.sha256("/".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(h[:8], "little") / float(1 << 64)


def _assign_blocks(
    keys: list[tuple[str, int]], fractions: tuple[float, float, float], seed: int
) -> dict[tuple[str, int], int]:
    """Blocks -> split (0 train, 1 calib, 2 test): blocks in seeded hash order, cut by the
    fractions; with >= 3 blocks each split gets at least one."""
    order = sorted(keys, key=lambda k: _hash01(seed, *k))
    nb = len(order)
    f = np.asarray(fractions, np.float64)
    f = f / f.sum()
    n_cal = int(round(f[1] * nb))
    n_test = int(round(f[2] * nb))
    if nb >= 3:
        n_cal, n_test = max(1, n_cal), max(1, n_test)
        n_cal = min(n_cal, nb - 2)
        n_test = min(n_test, nb - 1 - n_cal)
    out = {}
    for i, k in enumerate(order):
        out[k] = 1 if i < n_cal else 2 if i < n_cal + n_test else 0
    return out


SPLITS = ("train", "calib", "test")
#: Arrays written per split (the `cofree-datagen` names the training loaders read, plus the
#: post-training extras).
_DS_KEYS = (
    "z",
    "ee",
    "gripper",
    "q0",
    "actions",
    "collision",
    "contact",
    "feasible",
    "d_min_mm",
    "ttc_s",
    "step_min_dist",
    "task_id",
    "traj_id",
    "evidence",
    "cycle",
    "t",
    "rollout",
    "chosen_actions",
)


def build_dataset(
    buffer: RolloutBuffer,
    out: str | Path,
    cfg: RelabelConfig | None = None,
    robot: Any = None,
    progress: bool = True,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """Relabels every rollout of `buffer` into a `cofree-datagen`-format directory `out`
    (``manifest.json`` + ``train/``, ``calib/``, ``test/`` of ``.npy`` arrays). Returns the
    manifest."""
    from .. import Robot

    cfg = cfg or RelabelConfig()
    robot = robot or Robot.default()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    parts: list[dict[str, np.ndarray]] = []
    rollouts = []
    for ri, e in enumerate(_bar(buffer.entries, len(buffer), "relabel", progress)):
        r = buffer.load(e["rollout_id"])
        w = relabel_rollout(r, robot, cfg)
        m = len(w["row"])
        rollouts.append({"rollout_id": e["rollout_id"], "windows": m, "source": e["source"]})
        if m == 0:
            continue
        block = np.floor((w["t"] - r.cycles["t"][0]) / cfg.block_s).astype(np.int64)
        end_block = np.floor((w["t"] + cfg.horizon * cfg.dt - r.cycles["t"][0]) / cfg.block_s).astype(
            np.int64
        )
        w["rollout"] = np.full(m, ri, np.int64)
        w["block"] = block
        w["end_block"] = end_block
        w["rollout_id"] = np.array([e["rollout_id"]] * m)
        parts.append(w)
    if not parts:
        raise ValueError(
            "no window in the buffer: need cycles with a chunk and a full horizon of fresh feedback"
            " (with --windows chosen: Cartesian chunks)"
        )
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    keys = sorted({(str(a), int(b)) for a, b in zip(cat["rollout_id"], cat["block"])})
    assign = _assign_blocks(keys, cfg.split_fractions, cfg.seed)
    split = np.array([assign[(str(a), int(b))] for a, b in zip(cat["rollout_id"], cat["block"])])
    split_end = np.array(
        [assign.get((str(a), int(b)), -1) for a, b in zip(cat["rollout_id"], cat["end_block"])]
    )
    keep = (split_end == split) | (split_end == -1)
    block_ids = {k: i for i, k in enumerate(keys)}
    cat["traj_id"] = np.array(
        [block_ids[(str(a), int(b))] for a, b in zip(cat["rollout_id"], cat["block"])], np.int64
    )
    manifest_splits = {}
    hashes = {}
    for si, name in enumerate(SPLITS):
        sel = keep & (split == si)
        d = out / name
        d.mkdir(exist_ok=True)
        for k in _DS_KEYS:
            a = cat[k][sel]
            if k == "task_id":
                a = a.astype(np.int64)
            np.save(d / f"{k}.npy", a)
            hashes[f"{name}/{k}.npy"] = hashlib.sha256(a.tobytes()).hexdigest()
        y = cat["contact"][sel] > 0.5
        ev = cat["evidence"][sel]
        manifest_splits[name] = {
            "samples": int(sel.sum()),
            "positives": int(y.sum()),
            "blocks": int(len({int(b) for b in cat["traj_id"][sel]})),
            "evidence_counts": {k: int(((ev & b) > 0).sum()) for k, b in EVIDENCE.items()},
        }
    z_dim = int(cat["z"].shape[1])
    manifest = {
        "generator": "cofree.posttrain",
        "samples": int(keep.sum()),
        "dropped_at_split_boundaries": int((~keep).sum()),
        "horizon": cfg.horizon,
        "dt": cfg.dt,
        "z_dim": z_dim,
        "relabel": {**asdict(cfg), "split_fractions": list(cfg.split_fractions)},
        "evidence_bits": EVIDENCE,
        "rollouts": rollouts,
        "splits": manifest_splits,
        "files": hashes,
        "manifest_sha256": files_digest(hashes),
    }
    write_json(out / "manifest.json", manifest)
    s = manifest_splits
    log(
        f"relabelled {manifest['samples']} windows from {len(rollouts)} rollouts "
        f"(train {s['train']['samples']} / {s['train']['positives']} contacts, calib {s['calib']['samples']} / "
        f"{s['calib']['positives']}, test {s['test']['samples']} / {s['test']['positives']}); "
        f"{manifest['dropped_at_split_boundaries']} dropped at split boundaries"
    )
    return manifest
