"""Closed-loop training data for the estimator: the candidates that `cofree.Pipeline` scored
in simulated rollouts, labelled on the true robot.

This is the paper's closed-loop fine-tuning data, collected in the benchmark's simulator on
scenes that the benchmark never evaluates (a separate seed). At every control cycle that
has a Cartesian chunk, each candidate the pipeline evaluated (nominal and jitter variants;
refined candidates are not rebuildable and are skipped) becomes one sample:

* observation: the pipeline's reference state (the previous command when it is within
  `limits.tracking_window` of the measured state, as the pipeline uses) and the chunk's z;
* actions: the candidate's Cartesian rows, rebuilt with `cofree.logs.candidate_actions`;
* labels: `Robot.label` of those actions from the reference state on the *true* robot
  (base offsets and the real objects of that cycle), i.e. what the candidate would do on
  the simulated hardware.

Far-from-contact samples are subsampled so that near misses (|d_min| < 30 mm) and contacts
make up at least `near_miss_fraction` of the kept ones. The output is a
`cofree-datagen`-format directory, split 8/1/1 by (task, trial), that
`cofree.posttrain.post_train` reads unchanged.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import cofree
from cofree import logs as L
from cofree import tasks as T

from . import sim as S
from .profiles import PROFILES

__all__ = ["CollectConfig", "Recorder", "collect_unit", "write_dataset", "SPLITS"]

#: Split names, as `cofree-datagen` writes them.
SPLITS = ("train", "calib", "test")
#: Sample arrays of the data set (the `cofree-datagen` layout).
KEYS = (
    "q0",
    "ee",
    "gripper",
    "z",
    "actions",
    "collision",
    "contact",
    "feasible",
    "d_min_mm",
    "ttc_s",
    "step_min_dist",
    "traj_id",
    "task_id",
    "t",
)
#: Extra arrays: the risk the pipeline's estimator gave the candidate in the rollout.
EXTRA = ("logged_risk",)
#: |d_min| below this (mm) is a near miss.
NEAR_MISS_MM = 30.0


@dataclass
class CollectConfig:
    """What one collection run samples."""

    #: Scene seed (the benchmark evaluates seed 0; keep this different).
    seed: int = 1000
    #: Pipeline variants whose rollouts are recorded (the states the gated system visits,
    #: and those the ungated policy visits).
    variants: tuple[str, ...] = ("vanilla", "full")
    #: Keep every near-miss / contact sample and this share of the others.
    far_keep: float = 0.15
    #: Record every n-th control cycle.
    cycle_stride: int = 1


class Recorder:
    """`run_episode`'s recorder: labels the evaluated candidates of every cycle on the true
    robot and keeps the samples (see the module docstring)."""

    def __init__(
        self,
        pipe_cfg: dict[str, Any],
        traj_id: int,
        task_id: int,
        rng: np.random.Generator,
        cc: CollectConfig,
    ):
        self.jitter = dict(pipe_cfg["jitter"])
        self.window = float(pipe_cfg["limits"]["tracking_window"])
        self.h = int(pipe_cfg["horizon"])
        self.traj_id = traj_id
        self.task_id = task_id
        self.rng = rng
        self.cc = cc
        self.chunks: dict[int, dict[str, Any]] = {}
        self.last_cmd: np.ndarray | None = None
        self.rows: dict[str, list[np.ndarray]] = {k: [] for k in KEYS + EXTRA}
        self.cycle = 0

    def __call__(
        self, t: float, q: np.ndarray, arrived: dict[str, Any] | None, out: dict[str, Any], world: S.TrueWorld
    ) -> None:
        if arrived is not None:
            self.chunks[int(arrived["seq"])] = arrived
            for s in [s for s in self.chunks if s < int(arrived["seq"]) - 4]:
                del self.chunks[s]
        base = q.copy()
        if self.last_cmd is not None and np.all(np.abs(self.last_cmd - q) <= self.window):
            base = self.last_cmd.copy()
        if out["command"] is not None:
            self.last_cmd = np.asarray(out["command"], float)
        self.cycle += 1
        d = out["decision"]
        if (self.cycle - 1) % self.cc.cycle_stride or not d.get("candidates") or d.get("chunk_seq") is None:
            return
        ch = self.chunks.get(int(d["chunk_seq"]))
        if ch is None or ch["mode"] != "cartesian":
            return
        beams = np.asarray(ch["actions"], float).reshape(-1, S.HORIZON, L.WIDTH)
        k = int(d["chunk_step"])
        acts = []
        logged = []
        for c in d["candidates"]:
            src = c["source"]
            if src["kind"] == "refined":
                continue
            acts.append(
                L.candidate_actions(
                    beams, k, self.h, src["kind"], src.get("index"), int(ch["seq"]), self.jitter
                )
            )
            logged.append(float(c["risk"]))
        if not acts:
            return
        a = np.stack(acts)
        base = np.clip(base, world.robot.lower, world.robot.upper)
        lab = world.robot.label(base, a, mode="cartesian", dt=S.DT, threads=1)
        lab = self._grasp_relabel(world, base, a, lab)
        contact = np.asarray(lab["contact"], bool)
        near = contact | (np.abs(np.asarray(lab["d_min_mm"])) < NEAR_MISS_MM)
        keep = near | (self.rng.random(len(a)) < self.cc.far_keep)
        if not keep.any():
            return
        n = int(keep.sum())
        ee, _ = L.obs_rows(nominal_robot(), base[None], np.asarray(ch["z"])[None])
        r = self.rows
        r["q0"].append(np.repeat(base[None].astype(np.float32), n, 0))
        r["ee"].append(np.repeat(ee.astype(np.float32), n, 0))
        r["gripper"].append(np.repeat(base[None, list(L.JAWS)].astype(np.float32), n, 0))
        r["z"].append(np.repeat(np.asarray(ch["z"], np.float32)[None], n, 0))
        r["actions"].append(a[keep].astype(np.float32))
        for key in ("collision", "contact", "feasible"):
            r[key].append(np.asarray(lab[key], np.uint8)[keep])
        r["d_min_mm"].append(np.asarray(lab["d_min_mm"], np.float32)[keep])
        r["ttc_s"].append(np.asarray(lab["ttc_s"], np.float32)[keep])
        r["step_min_dist"].append(np.asarray(lab["step_min_dist"], np.float32)[keep])
        r["traj_id"].append(np.full(n, self.traj_id, np.int32))
        r["task_id"].append(np.full(n, self.task_id, np.int8))
        r["t"].append(np.full(n, int(round(t / S.DT)), np.int16))
        r["logged_risk"].append(np.asarray(logged, np.float32)[keep])

    def _grasp_relabel(
        self, world: S.TrueWorld, base: np.ndarray, a: np.ndarray, lab: dict[str, Any]
    ) -> dict[str, Any]:
        """Where a grasp or release happens inside the horizon (the tracker, followed along
        the nominal candidate's joint trajectory, ends with other attachments), candidates in
        contact are also labelled with the end model, and each keeps the labels of the model
        with the larger minimum distance (the rule of `cofree.datagen`, and of the world's
        own contact check)."""
        contact = np.asarray(lab["contact"], bool)
        if not contact.any():
            return lab
        tr = world.tracker.copy()
        for qs in np.asarray(lab["joint_traj"][0], float):
            tr.update(qs, world.robot.fk(qs)[0])
        att = tr.attachments()
        if T.attachment_key(att, S.KEY_DECIMALS) == world.key:
            return lab
        other = world.robot.copy()
        T.apply_attachments(other, att)
        idx = np.where(contact)[0]
        second = other.label(base, a[idx], mode="cartesian", dt=S.DT, threads=1)
        better = np.asarray(second["d_min_mm"]) > np.asarray(lab["d_min_mm"])[idx]
        out = {
            k: np.array(lab[k])
            for k in ("collision", "contact", "feasible", "d_min_mm", "ttc_s", "step_min_dist")
        }
        for k, v in out.items():
            v[idx[better]] = np.asarray(second[k])[better]
        return out

    def arrays(self) -> dict[str, np.ndarray] | None:
        """The kept samples, concatenated (None when there are none)."""
        if not self.rows["q0"]:
            return None
        return {k: np.concatenate(v) for k, v in self.rows.items()}


_NOMINAL: list[cofree.Robot] = []


def nominal_robot() -> cofree.Robot:
    """The nominal robot (no offsets): the pipeline computes its observation with it."""
    if not _NOMINAL:
        _NOMINAL.append(cofree.Robot.default())
    return _NOMINAL[0]


def collect_unit(task: str, trial: int, cfg: S.SimConfig, cc: CollectConfig) -> dict[str, Any]:
    """Samples of every profile x `cc.variants` rollout of one (task, trial) scene."""
    robot = nominal_robot()
    w = S.DG.z_projection(64)
    scn = S.make_scenario(robot, task, trial, cfg.seed, cfg)
    ti = S.task_index(task)
    parts = []
    episodes = []
    pipe_cfg = cofree.Pipeline(S.pipeline_robot(scn, cfg), config=cfg.pipeline_config, variant="full").config
    for pi, prof in enumerate(PROFILES):
        for vi, v in enumerate(cc.variants):
            rng = np.random.default_rng([cc.seed, ti, trial, pi, vi])
            rec = Recorder(pipe_cfg, traj_id=trial, task_id=ti, rng=rng, cc=cc)
            ep = S.run_episode(scn, prof, pi, v, cfg, robot, w, recorder=rec)
            episodes.append(
                {k: ep[k] for k in ("task", "trial", "profile", "variant", "collision", "success")}
            )
            a = rec.arrays()
            if a is not None:
                parts.append(a)
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in KEYS + EXTRA} if parts else None
    return {"task": task, "trial": trial, "arrays": arrays, "episodes": episodes}


def _split_of(task: str, trial: int, seed: int) -> int:
    """8/1/1 by (task, trial): blocks of ten trials, a seeded permutation per block."""
    block = trial // 10
    perm = np.random.default_rng([seed, 7, S.task_index(task), block]).permutation(10)
    pos = int(np.where(perm == trial % 10)[0][0])
    return 0 if pos < 8 else (1 if pos == 8 else 2)


def write_dataset(
    units: list[dict[str, Any]], out: str | Path, cc: CollectConfig, meta: dict[str, Any]
) -> dict[str, Any]:
    """Writes the units' samples as a `cofree-datagen`-format directory. Returns the manifest."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    units = sorted(units, key=lambda u: (S.task_index(u["task"]), u["trial"]))
    by_split: list[list[dict[str, np.ndarray]]] = [[], [], []]
    for u in units:
        if u["arrays"] is not None:
            a = dict(u["arrays"])
            # unique trajectory ids across tasks
            a["traj_id"] = (a["traj_id"].astype(np.int32) + 1000 * S.task_index(u["task"])).astype(np.int32)
            by_split[_split_of(u["task"], u["trial"], cc.seed)].append(a)
    hashes = {}
    splits = {}
    for si, name in enumerate(SPLITS):
        d = out / name
        d.mkdir(exist_ok=True)
        parts = by_split[si]
        for k in KEYS + EXTRA:
            a = np.concatenate([p[k] for p in parts]) if parts else np.zeros((0,))
            if k == "task_id":
                a = a.astype(np.int64)
            np.save(d / f"{k}.npy", a)
            hashes[f"{name}/{k}.npy"] = hashlib.sha256(a.tobytes()).hexdigest()
        # evidence bits as `cofree.posttrain` writes them: geometry (1) for a contact
        ev = (np.concatenate([p["contact"] for p in parts]) if parts else np.zeros(0)).astype(np.int64)
        np.save(d / "evidence.npy", ev)
        hashes[f"{name}/evidence.npy"] = hashlib.sha256(ev.tobytes()).hexdigest()
        y = np.concatenate([p["contact"] for p in parts]) if parts else np.zeros(0)
        dm = np.concatenate([p["d_min_mm"] for p in parts]) if parts else np.zeros(0)
        splits[name] = {
            "samples": int(len(y)),
            "positives": int(y.sum()),
            "near_miss": int((np.abs(dm) < NEAR_MISS_MM).sum()),
            "trajectories": int(sum(1 for _ in parts)),
        }
    lines = "\n".join(f"{k} {v}" for k, v in sorted(hashes.items()))
    manifest = {
        "generator": "benchmarks/closed_loop/collect.py",
        "samples": int(sum(s["samples"] for s in splits.values())),
        "horizon": S.HORIZON,
        "dt": S.DT,
        "z_dim": 64,
        "collect": {
            "seed": cc.seed,
            "variants": list(cc.variants),
            "far_keep": cc.far_keep,
            "cycle_stride": cc.cycle_stride,
        },
        **meta,
        "splits": splits,
        "files": hashes,
        "manifest_sha256": hashlib.sha256(lines.encode()).hexdigest(),
    }
    with open(out / "manifest.json", "w") as f:
        json.dump(manifest, f, indent=2)
    return manifest
