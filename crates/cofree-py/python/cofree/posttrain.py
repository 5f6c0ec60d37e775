"""Closed-loop post-training of the risk estimator on logged `cofreed` rollouts (the paper's
second training stage), and the policy-side data it feeds.

Stages (each a subcommand of ``cofree-posttrain``; ``run`` does them all):

1. ``ingest``: logs into a `cofree.logs.RolloutBuffer` (deduplicated, numpy shards).
2. ``relabel``: every control cycle with a Cartesian chunk and a full horizon of feedback
   after it becomes one window: the observation of the measured state and, as the action
   stream, the measured motion over the next H cycles as Cartesian increments (``windows =
   "measured"``; ``"chosen"`` takes the chosen candidate's chunk instead). Labels: the
   measured joint trajectory replayed against the geometry (`Robot.label`, joint mode:
   clearance, contact, TTC) plus contact evidence from the feedback: the firmware's
   collision-protection flag, its status word, effort over a threshold, and tracking errors
   (command vs the feedback ``lag`` cycles later) over a threshold. ``evidence`` records
   which of them fired (bitmask, `EVIDENCE`). Windows are grouped into blocks of
   ``block_s`` seconds per rollout; blocks (never single windows) go to the train /
   calibration / test splits, and a window whose horizon reaches into a block of another
   split is dropped. The result is a `cofree-datagen`-format directory, so the training
   package's loaders, `calibrate` and `export_onnx` read it unchanged.
3. ``train``: post-training from the nominal checkpoint with the paper's schedule (at most
   30 epochs, batch 64, lr 1e-4, AdamW, the nominal's loss weights; the observation encoder
   frozen for the first 3 epochs; early stopping on the calibration loss), then temperature
   scaling and the operating points on the calibration split (`cofree.train.calibrate`),
   the ONNX export (`cofree.train.export`) and ``posttrain_report.json`` +
   ``posttrain_comparison.png``: nominal vs post-trained on the same test windows.
4. ``export-policy-data``: D_safe (cycles whose chosen chunk has risk <= tau_down under the
   post-trained model), risk weights ``w = exp(-kappa E)`` and safe-vs-unsafe preference
   pairs (chosen low-risk vs rejected high-risk candidates of one state), as parquet when
   pyarrow is installed, else ``.npz`` + a JSON column description.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .logs import SOURCE_KINDS, WIDTH, Rollout, RolloutBuffer, obs_rows

__all__ = [
    "EVIDENCE",
    "evidence_names",
    "RelabelConfig",
    "PostTrainConfig",
    "relabel_rollout",
    "build_dataset",
    "post_train",
    "compare_models",
    "export_policy_data",
    "main",
]

#: Contact evidence bits of the ``evidence`` column.
EVIDENCE = {
    "geometry": 1,  # the replayed measured trajectory touches (Robot.label, joint mode)
    "collision_flag": 2,  # the firmware's collision-protection flag (any arm)
    "status": 4,  # the firmware's status word reads "collision"
    "effort": 8,  # a joint effort over the threshold
    "tracking": 16,  # |command - feedback lag cycles later| over the threshold (arm joints)
}
DT_DEFAULT = 1.0 / 30.0


def _log(*a: Any) -> None:
    print(*a, file=sys.stderr)


def _bar(it, total: int | None, desc: str, enabled: bool):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


# --------------------------------------------------------------------------------------------
# relabelling


@dataclass
class RelabelConfig:
    """Settings of the relabelling (stored in the data set's manifest)."""

    horizon: int = 16
    dt: float = DT_DEFAULT
    #: ``measured`` (the measured motion as Cartesian increments) or ``chosen`` (the chosen
    #: candidate's logged chunk).
    windows: str = "measured"
    effort_threshold_nm: float = 5.0
    tracking_threshold_rad: float = 0.1
    tracking_lag: int = 3
    #: Feedback older than this does not count as a measurement (s).
    max_feedback_age_s: float = 0.05
    block_s: float = 2.0
    split_fractions: tuple[float, float, float] = (0.6, 0.2, 0.2)
    seed: int = 0
    sweep_resolution: float = 2e-4


def evidence_names(mask: int) -> list[str]:
    """The evidence kinds set in a bitmask of the ``evidence`` column."""
    return [k for k, b in EVIDENCE.items() if mask & b]


def relabel_rollout(r: Rollout, robot: Any, cfg: RelabelConfig) -> dict[str, np.ndarray]:
    """One window per eligible cycle of `r` with its labels (arrays, first axis = window):
    ``row`` (cycle row), ``cycle``, ``t``, ``obs``, ``q0``, ``ee``, ``gripper``, ``z``,
    ``actions`` (H, 14), ``contact``, ``collision`` (= contact), ``feasible``,
    ``d_min_mm``, ``ttc_s``, ``step_min_dist`` (H, m), ``evidence`` (bitmask),
    ``geo_contact``, ``sensor_ttc_s``, ``task_id``, ``chosen_actions``."""
    c = r.cycles
    h = cfg.horizon
    n = len(r)
    cyc = c["cycle"]
    fq = c["fb_q"]
    fresh = c["fb_present"].all(1) & (c["fb_age_s"].max(1) <= cfg.max_feedback_age_s) & np.isfinite(fq).all(1)
    chosen_act = np.full((n, h, WIDTH), np.nan, np.float32)
    k = r.candidates
    if len(k["row"]):
        ch = k["chosen"]
        chosen_act[k["row"][ch]] = k["actions"][ch]
    ok = []
    for i in range(n - h):
        if not (c["has_chunk"][i] and c["mode"][i] == 0 and c["n_candidates"][i] > 0):
            continue
        if cyc[i + h] - cyc[i] != h or not fresh[i : i + h + 1].all():
            continue
        if cfg.windows == "chosen" and not np.isfinite(chosen_act[i]).all():
            continue
        ok.append(i)
    idx = np.array(ok, np.int64)
    m = len(idx)
    out: dict[str, np.ndarray] = {
        "row": idx,
        "cycle": cyc[idx],
        "t": c["t"][idx],
        "task_id": c["task_id"][idx],
    }
    if m == 0:
        return out
    traj = fq[idx[:, None] + np.arange(h + 1)[None]]  # (m, H + 1, 14) measured joint states
    q0 = traj[:, 0]
    lab = robot.label(
        q0,
        traj[:, 1:],
        mode="joint",
        dt=cfg.dt,
        enforce_velocity=False,
        sweep_resolution=cfg.sweep_resolution,
    )
    geo_contact = np.asarray(lab["contact"], bool)
    d_min = np.asarray(lab["d_min_mm"], np.float64)
    ttc = np.asarray(lab["ttc_s"], np.float64)
    step_min = np.asarray(lab["step_min_dist"], np.float64)
    # sensor evidence on the cycles after the window's start (1..H)
    fut = idx[:, None] + np.arange(1, h + 1)[None]  # (m, H)
    flag = c["fb_collision"][fut].any(-1)
    status = (c["fb_status"][fut] == "collision").any(-1)
    effort = np.abs(c["fb_effort_nm"][fut]).max(axis=(-1, -2)) > cfg.effort_threshold_nm
    cmd = c["command"]
    lag = int(cfg.tracking_lag)
    src = np.clip(fut - lag, 0, n - 1)
    err = np.abs(cmd[src][..., :12] - fq[fut][..., :12])
    track = (np.nan_to_num(err, nan=0.0).max(-1) > cfg.tracking_threshold_rad) & (src >= idx[:, None])
    sensor = flag | status | effort | track  # (m, H)
    evidence = np.zeros(m, np.int64)
    evidence |= np.where(geo_contact, EVIDENCE["geometry"], 0)
    evidence |= np.where(flag.any(1), EVIDENCE["collision_flag"], 0)
    evidence |= np.where(status.any(1), EVIDENCE["status"], 0)
    evidence |= np.where(effort.any(1), EVIDENCE["effort"], 0)
    evidence |= np.where(track.any(1), EVIDENCE["tracking"], 0)
    first = np.where(sensor.any(1), sensor.argmax(1) + 1, h + 1)
    sensor_ttc = np.where(sensor.any(1), first * cfg.dt, h * cfg.dt)
    contact = geo_contact | sensor.any(1)
    ttc_out = np.where(contact, np.minimum(np.where(geo_contact, ttc, h * cfg.dt), sensor_ttc), h * cfg.dt)
    d_out = np.where(sensor.any(1), np.minimum(d_min, 0.0), d_min)
    after = np.arange(h)[None] >= (first - 1)[:, None]
    step_min = np.where(after & sensor.any(1)[:, None], np.minimum(step_min, 0.0), step_min)
    if cfg.windows == "measured":
        from .tasks import increments

        tcp = robot.fk(traj.reshape(-1, traj.shape[-1])).reshape(m, h + 1, 2, 4, 4)
        actions = np.stack([increments(tcp[w], traj[w][:, [12, 13]]) for w in range(m)])
        z = c["z"][idx]
        ee, obs = obs_rows(robot, q0, z)
    else:
        actions = chosen_act[idx]
        obs, ee = c["obs"][idx], c["ee"][idx]
        q0 = c["base"][idx]
    out.update(
        {
            "obs": obs.astype(np.float32),
            "q0": q0.astype(np.float32),
            "ee": ee.astype(np.float32),
            "gripper": q0[:, [12, 13]].astype(np.float32),
            "z": obs[:, : obs.shape[1] - 16].astype(np.float32),
            "actions": actions.astype(np.float32),
            "contact": contact.astype(np.float32),
            "collision": contact.astype(np.float32),
            "feasible": np.ones(m, np.float32),
            "d_min_mm": d_out.astype(np.float32),
            "ttc_s": ttc_out.astype(np.float32),
            "step_min_dist": step_min.astype(np.float32),
            "evidence": evidence,
            "geo_contact": geo_contact,
            "sensor_ttc_s": sensor_ttc.astype(np.float32),
            "chosen_actions": chosen_act[idx],
        }
    )
    return out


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
    from . import Robot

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
            "no window in the buffer: need cycles with Cartesian chunks and a full horizon of feedback"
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
    lines = "\n".join(f"{k} {v}" for k, v in sorted(hashes.items()))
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
        "manifest_sha256": hashlib.sha256(lines.encode()).hexdigest(),
    }
    with open(out / "manifest.json", "w") as f:
        json.dump(manifest, f, indent=2)
    s = manifest_splits
    log(
        f"relabelled {manifest['samples']} windows from {len(rollouts)} rollouts "
        f"(train {s['train']['samples']} / {s['train']['positives']} contacts, calib {s['calib']['samples']} / "
        f"{s['calib']['positives']}, test {s['test']['samples']} / {s['test']['positives']}); "
        f"{manifest['dropped_at_split_boundaries']} dropped at split boundaries"
    )
    return manifest


# --------------------------------------------------------------------------------------------
# post-training


@dataclass
class PostTrainConfig:
    """The paper's hardware-adaptation schedule (defaults) and the run's paths."""

    data: str = ""
    nominal: str = ""
    out: str = ""
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_steps: int = 20
    grad_clip: float = 1.0
    #: Epochs with the observation encoder frozen (Transformer: the observation MLP and
    #: token embeddings; MLP: the first layer's weights on the observation inputs).
    freeze_epochs: int = 3
    patience: int = 5
    seed: int = 0
    threads: int | None = None
    progress: bool = True
    device: str = "cpu"


def _frozen_tensors(model) -> list[tuple[Any, Any]]:
    """(parameter, index or None) of the observation encoder."""
    if model.cfg.arch == "transformer":
        return [(p, None) for p in list(model.obs_proj.parameters()) + [model.obs_embed]]
    first = model.mlp[0]
    return [(first.weight, (slice(None), slice(0, model.cfg.obs_dim)))]


def post_train(pc: PostTrainConfig, log: Callable[..., None] = _log) -> dict[str, Any]:
    """Fine-tunes the nominal checkpoint (``pc.nominal``: a run directory or ``.pt``) on the
    relabelled data set ``pc.data`` into ``pc.out`` (``best.pt``, ``last.pt``,
    ``config.json``, ``history.json``). The nominal's standardization statistics, loss
    weights and z regularization are kept."""
    import torch

    from .train.data import load_split, read_manifest
    from .train.train import TrainConfig, _save, evaluate, load_checkpoint, loss_terms

    out = Path(pc.out)
    out.mkdir(parents=True, exist_ok=True)
    if pc.threads:
        torch.set_num_threads(int(pc.threads))
    dev = torch.device(pc.device)
    model, ck = load_checkpoint(pc.nominal, dev)
    ntc = TrainConfig.from_dict(ck.get("train_config", {}))
    tc = TrainConfig.from_dict(
        {
            **asdict(ntc),
            "data": pc.data,
            "out": str(out),
            "epochs": pc.epochs,
            "batch_size": pc.batch_size,
            "lr": pc.lr,
            "weight_decay": pc.weight_decay,
            "warmup_steps": pc.warmup_steps,
            "patience": pc.patience,
            "seed": pc.seed,
            "progress": pc.progress,
            "device": pc.device,
            "curriculum_epochs": 0.0,
        }
    )
    manifest = read_manifest(pc.data)
    if int(manifest["horizon"]) != model.cfg.horizon or int(manifest["z_dim"]) != model.cfg.z_dim:
        raise ValueError(
            f"data set H={manifest['horizon']}, z_dim={manifest['z_dim']} differ from the nominal model's "
            f"H={model.cfg.horizon}, z_dim={model.cfg.z_dim}"
        )
    tr = load_split(pc.data, "train", target=tc.target)
    ca = load_split(pc.data, "calib", target=tc.target)
    js = model.cfg.joint_state
    T_tr, T_ca = tr.tensors(dev, js), ca.tensors(dev, js)
    model.z_noise, model.z_dropout = float(tc.z_noise), float(tc.z_dropout)
    opt = torch.optim.AdamW(model.parameters(), lr=pc.lr, weight_decay=pc.weight_decay)
    n = len(tr)
    spe = max(1, math.ceil(n / pc.batch_size))
    total = spe * pc.epochs
    frozen = _frozen_tensors(model)
    history: list[dict[str, Any]] = []
    ev0 = evaluate(model, T_ca, tc)
    best = {"loss": ev0["loss"], "epoch": -1}
    bad = 0
    step = 0
    state0 = {
        "model_config": model.cfg.to_dict(),
        "train_config": asdict(tc),
        "model": model.state_dict(),
        "epoch": -1,
        "step": 0,
        "best": best,
        "history": [],
        "manifest_sha256": manifest.get("manifest_sha256"),
        "nominal": str(pc.nominal),
    }
    _save(out / "best.pt", state0)
    config = {
        "model_config": model.cfg.to_dict(),
        "train_config": asdict(tc),
        "posttrain_config": asdict(pc),
        "nominal": {
            "path": str(pc.nominal),
            "epoch": ck.get("epoch"),
            "manifest_sha256": ck.get("manifest_sha256"),
        },
        "dataset": {
            "path": str(pc.data),
            "manifest_sha256": manifest.get("manifest_sha256"),
            "samples": manifest.get("samples"),
            "train_samples_used": n,
            "calib_samples_used": len(ca),
            "horizon": manifest["horizon"],
            "dt": manifest["dt"],
        },
        "device": str(dev),
        "torch": torch.__version__,
    }
    with open(out / "config.json", "w") as f:
        json.dump(config, f, indent=2)
    log(
        f"post-training {model.cfg.arch} from {pc.nominal}: train {n}, calib {len(ca)} windows, {spe} steps/epoch; "
        f"calib loss before {ev0['loss']:.4f}"
    )
    t0 = time.perf_counter()
    for epoch in range(pc.epochs):
        if bad >= pc.patience:
            break
        te = time.perf_counter()
        g = torch.Generator().manual_seed(pc.seed * 1_000_003 + epoch)
        torch.manual_seed(pc.seed * 7919 + epoch)
        order = torch.randperm(n, generator=g).to(dev)
        freeze = epoch < pc.freeze_epochs
        saved = (
            [(p, i, (p.detach()[i] if i is not None else p.detach()).clone()) for p, i in frozen]
            if freeze
            else []
        )
        model.train()
        sums = {"loss": 0.0, "bce": 0.0, "mse_d": 0.0, "l1_ttc": 0.0}
        for s in _bar(
            range(spe),
            spe,
            f"epoch {epoch + 1}/{pc.epochs}{' (encoder frozen)' if freeze else ''}",
            pc.progress,
        ):
            b = {k: v[order[s * pc.batch_size : (s + 1) * pc.batch_size]] for k, v in T_tr.items()}
            lr = pc.lr * min(1.0, (step + 1) / max(1, pc.warmup_steps))
            lr *= 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, step / max(1, total))))
            for grp in opt.param_groups:
                grp["lr"] = lr
            o = model(b["obs"], b["actions"])
            terms = loss_terms(model, o, b["y"], torch.clamp(b["d_min_mm"], min=0.0), b["ttc_s"], tc)
            opt.zero_grad(set_to_none=True)
            terms["loss"].backward()
            if pc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), pc.grad_clip)
            opt.step()
            with torch.no_grad():  # exact freeze (AdamW's decay and momentum would move them)
                for p, i, v in saved:
                    if i is None:
                        p.copy_(v)
                    else:
                        p[i] = v
            step += 1
            for k in sums:
                sums[k] += terms[k].item()
        ev = evaluate(model, T_ca, tc)
        improved = ev["loss"] < best["loss"]
        rec = {
            "epoch": epoch,
            "encoder_frozen": freeze,
            "lr": lr,
            "train": {k: v / spe for k, v in sums.items()},
            "calib": ev,
            "seconds": round(time.perf_counter() - te, 2),
        }
        history.append(rec)
        if improved:
            best, bad = {"loss": ev["loss"], "epoch": epoch}, 0
        elif not freeze:
            bad += 1
        state = {
            **state0,
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "epoch": epoch,
            "step": step,
            "best": best,
            "history": history,
        }
        if improved:
            _save(out / "best.pt", state)
        _save(out / "last.pt", state)
        with open(out / "history.json", "w") as f:
            json.dump(history, f, indent=2)
        log(
            f"epoch {epoch + 1}/{pc.epochs}{' [frozen]' if freeze else ''}: train {rec['train']['loss']:.4f} | "
            f"calib {ev['loss']:.4f} auroc {ev['auroc']:.4f}{' *' if improved else ''}"
        )
    summary = {
        "best_epoch": best["epoch"],
        "best_calib_loss": best["loss"],
        "calib_loss_nominal": ev0["loss"],
        "epochs_run": len(history),
        "train_seconds": round(time.perf_counter() - t0, 2),
        "train_windows": n,
    }
    with open(out / "train_summary.json", "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def _read_json(p: Path) -> dict[str, Any]:
    with open(p) as f:
        return json.load(f)


def _nominal_dir(nominal: str | Path) -> Path:
    p = Path(nominal)
    return p if p.is_dir() else p.parent


def calibrate_posttrained(
    run: str | Path, nominal: str | Path, log: Callable[..., None] = _log
) -> dict[str, Any]:
    """Temperature scaling and operating points on the calibration split with the nominal's
    method and FNR targets (`cofree.train.calibrate.calibrate`). When the calibration split
    has no contact the thresholds cannot be chosen: T is fitted, tau_up / tau_down stay the
    nominal's (``thresholds_from = "nominal"``)."""
    from .train import metrics as M
    from .train.calibrate import calibrate, fit_temperature
    from .train.data import load_split
    from .train.train import load_checkpoint, predict

    run = Path(run)
    ncal = _read_json(_nominal_dir(nominal) / "calibration.json")
    kw = {
        "target_fnr_up": ncal.get("target_fnr_up", 0.01),
        "target_fnr_down": ncal.get("target_fnr_down", 0.001),
        "method": ncal.get("method", "temperature"),
        "fnr_confidence": ncal.get("fnr_confidence", 0.95),
    }
    cfg = _read_json(run / "config.json")
    target = cfg["train_config"].get("target", "collision")
    cal = load_split(cfg["dataset"]["path"], "calib", target=target)
    if (cal.y > 0.5).sum() > 0 and (cal.y < 0.5).sum() > 0:
        rep = calibrate(run, log=log, **kw)
        c = rep["calibration"]
        c["thresholds_from"] = "calibration_split"
    else:
        model, _ = load_checkpoint(run / "best.pt")
        pc = predict(model, cal.model_obs(model.cfg.joint_state), cal.actions)
        t, b = (
            fit_temperature(pc["logit"], cal.y > 0.5, kw["method"])
            if len(cal)
            else (ncal["temperature"], ncal.get("bias", 0.0))
        )
        c = {
            **kw,
            "temperature": t,
            "bias": b,
            "tau_up": ncal["tau_up"],
            "tau_down": ncal["tau_down"],
            "calib_samples": len(cal),
            "calib_positives": int((cal.y > 0.5).sum()),
            "thresholds_from": "nominal",
        }
        log(
            "the calibration split has no contact (or no safe window): thresholds kept from the nominal model"
        )
    with open(run / "calibration.json", "w") as f:
        json.dump(M.json_safe(c), f, indent=2)
    return c


def compare_models(
    data: str | Path,
    nominal: str | Path,
    run: str | Path,
    out: str | Path | None = None,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """Nominal (its own calibration), nominal re-calibrated on the logged calibration split,
    and the post-trained model on the same logged test windows: `evaluate_split` metrics
    (AUROC, AUPRC, ECE, Brier, FNR/FPR at each model's thresholds, d_min / TTC MAE) and the
    contact rate per evidence kind; writes ``posttrain_report.json`` and
    ``posttrain_comparison.png`` into `out` (default `run`)."""
    from .train import metrics as M
    from .train.calibrate import _prob, evaluate_split, fit_temperature
    from .train.data import load_split
    from .train.train import load_checkpoint, predict

    run = Path(run)
    out = Path(out) if out is not None else run
    cfg = _read_json(run / "config.json")
    target = cfg["train_config"].get("target", "collision")
    test = load_split(data, "test", target=target)
    cal = load_split(data, "calib", target=target)
    ncal = _read_json(_nominal_dir(nominal) / "calibration.json")
    pcal = _read_json(run / "calibration.json")
    nm, _ = load_checkpoint(nominal)
    pm, _ = load_checkpoint(run / "best.pt")
    js = nm.cfg.joint_state
    pn_t, pp_t = predict(nm, test.model_obs(js), test.actions), predict(pm, test.model_obs(js), test.actions)
    pn_c = predict(nm, cal.model_obs(js), cal.actions)
    yc = cal.y > 0.5
    if yc.any() and (~yc).any():
        t_re, b_re = fit_temperature(pn_c["logit"], yc, ncal.get("method", "temperature"))
    else:
        t_re, b_re = ncal["temperature"], ncal.get("bias", 0.0)
    models = {
        "nominal": (pn_t, ncal["temperature"], ncal.get("bias", 0.0), ncal["tau_up"], ncal["tau_down"]),
        "nominal_recalibrated": (pn_t, t_re, b_re, ncal["tau_up"], ncal["tau_down"]),
        "posttrained": (pp_t, pcal["temperature"], pcal.get("bias", 0.0), pcal["tau_up"], pcal["tau_down"]),
    }
    ev = np.load(Path(data) / "test" / "evidence.npy")
    res: dict[str, Any] = {
        "test_windows": len(test),
        "test_contacts": int((test.y > 0.5).sum()),
        "evidence_counts": {k: int(((ev & b) > 0).sum()) for k, b in EVIDENCE.items()},
        "models": {},
        "note": "logged test windows of the post-training data set",
    }
    probs = {}
    for name, (pr, t, b, tu, td) in models.items():
        if len(test) == 0:
            break
        r = evaluate_split(test, pr, t, b, tu, td)
        r.pop("per_task", None)
        r["temperature"], r["bias"], r["tau_up"], r["tau_down"] = t, b, tu, td
        p = _prob(pr["logit"], t, b)
        r["mean_risk_contact"] = float(p[test.y > 0.5].mean()) if (test.y > 0.5).any() else float("nan")
        r["mean_risk_safe"] = float(p[test.y < 0.5].mean()) if (test.y < 0.5).any() else float("nan")
        r["recall_by_evidence_at_tau_up"] = {
            k: float(np.mean(p[(ev & bit) > 0] > tu)) if ((ev & bit) > 0).any() else None
            for k, bit in EVIDENCE.items()
        }
        res["models"][name] = r
        probs[name] = p
    res = M.json_safe(res)
    with open(out / "posttrain_report.json", "w") as f:
        json.dump(res, f, indent=2)
    if probs:
        _comparison_plot(out / "posttrain_comparison.png", test.y > 0.5, probs, models)
        res["plot"] = "posttrain_comparison.png"
    for name, r in res["models"].items():
        log(
            f"{name:>22}: AUROC {r['auroc']}, ECE {r['ece']:.4f}, Brier {r['brier']:.4f}, "
            f"FNR@tau_up {r['at_tau_up']['fnr']}, FPR@tau_up {r['at_tau_up']['fpr']}, d_min MAE {r['d_min_mae_mm']:.1f} mm"
        )
    return res


def _comparison_plot(
    path: Path, y: np.ndarray, probs: dict[str, np.ndarray], models: dict[str, tuple]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .train import metrics as M

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), dpi=110)
    ax = axes[0]
    for name, p in probs.items():
        if y.any() and (~y).any():
            fpr, tpr, _ = M.roc_curve(y, p)
            ax.plot(fpr, tpr, lw=1.5, label=f"{name} (AUROC {M.auroc(y, p):.3f})")
    ax.plot([0, 1], [0, 1], ":", color="0.6")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title("ROC, logged test windows")
    if len(ax.lines) > 1:
        ax.legend(fontsize=7, loc="lower right")
    ax = axes[1]
    for name, p in probs.items():
        r = M.reliability(y, p, 10)
        e = np.asarray(r["edges"])
        ax.plot(
            0.5 * (e[1:] + e[:-1]),
            np.asarray(r["observed"], float),
            "o-",
            ms=3,
            label=f"{name} (ECE {M.ece(y, p, 10):.3f})",
        )
    ax.plot([0, 1], [0, 1], ":", color="0.6")
    ax.set_xlabel("predicted risk")
    ax.set_ylabel("observed contact rate")
    ax.set_title("Reliability")
    ax.legend(fontsize=7, loc="upper left")
    ax = axes[2]
    for name, p in probs.items():
        ax.plot(p, lw=1, label=name)
        ax.axhline(models[name][3], ls="--", lw=0.7, color=ax.lines[-1].get_color())
    ax.fill_between(
        np.arange(len(y)), 0, 1, where=y, color="C3", alpha=0.15, label="contact label", step="mid"
    )
    ax.set_xlabel("test window")
    ax.set_ylabel("calibrated risk")
    ax.set_title("Risk per window (dashed: tau_up)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def train_calibrate_export(
    pc: PostTrainConfig,
    onnx_out: str | Path | None = None,
    latency: bool = True,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """`post_train`, `calibrate_posttrained`, the ONNX export (``OUT/estimator.onnx`` +
    ``.json``) and `compare_models`."""
    from .train.export import export_onnx

    summary = post_train(pc, log)
    cal = calibrate_posttrained(pc.out, pc.nominal, log)
    onnx_out = Path(onnx_out) if onnx_out is not None else Path(pc.out) / "estimator.onnx"
    meta = export_onnx(pc.out, onnx_out, latency=latency, parity_samples=512, log=log)
    cmp = compare_models(pc.data, pc.nominal, pc.out, log=log)
    return {
        "train": summary,
        "calibration": cal,
        "onnx": str(onnx_out),
        "model_sha256": meta.get("model_sha256"),
        "comparison": cmp,
    }


# --------------------------------------------------------------------------------------------
# policy-side data


def _scorer(run: str | Path):
    """risk(obs, actions) -> calibrated risk with a post-trained (or nominal) run directory,
    and its tau_down / tau_up."""
    from .train.calibrate import _prob
    from .train.train import load_checkpoint, predict

    run = Path(run)
    model, _ = load_checkpoint(run / "best.pt" if run.is_dir() else run)
    cal = _read_json((run if run.is_dir() else run.parent) / "calibration.json")

    def score(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        if len(obs) == 0:
            return np.zeros(0)
        return _prob(predict(model, obs, actions)["logit"], cal["temperature"], cal.get("bias", 0.0))

    return score, float(cal["tau_down"]), float(cal["tau_up"])


#: Column documentation of the exported policy tables (also written to ``columns.json``).
POLICY_COLUMNS = {
    "steps": {
        "episode": "int64: rollout number in the buffer (0-based, manifest order)",
        "rollout_id": "str: the buffer's rollout id",
        "step": "int64: cycle row within the episode",
        "cycle": "int64: the daemon's control cycle",
        "t": "float64: cycle time (s, CLOCK_MONOTONIC)",
        "observation.ref": "str: '<rollout_id>:<cycle>' (the buffer shard row)",
        "observation.state": "float32 (80): estimator observation [z (64), ee_left (7), ee_right (7), jaws (2)]",
        "observation.q": "float32 (14): measured joints (rad; jaws m)",
        "observation.z": "float32 (z_dim): the chunk's visual embedding",
        "action": "float32 (H*14, row-major H x 14): the chosen candidate's Cartesian chunk",
        "action_executed": "float32 (H*14): the measured motion over the next H cycles as Cartesian increments "
        "(recovery-corrected; NaN without a full horizon of feedback)",
        "source": "str: the chosen candidate's source (nominal, beam, jitter, refined)",
        "gate_state": "str: gate state after the cycle",
        "recovering": "bool: the cycle's command came from the recovery",
        "logged_risk": "float64: the risk the daemon logged for the chosen candidate",
        "risk": "float64: E_phi(s, action) under the scoring model (calibrated)",
        "weight": "float64: exp(-kappa * risk)",
        "safe": "bool: risk <= tau_down (the row is in D_safe)",
    },
    "preferences": {
        "episode": "int64",
        "rollout_id": "str",
        "step": "int64",
        "cycle": "int64",
        "observation.state": "float32 (80)",
        "chosen": "float32 (H*14): the chosen (low-risk) candidate's chunk",
        "rejected": "float32 (H*14): the highest-risk rejected candidate of the same state",
        "chosen_risk": "float64: logged risk of the chosen",
        "rejected_risk": "float64: logged risk of the rejected",
        "chosen_source": "str",
        "rejected_source": "str",
        "rejected_contact": "bool: the rejected candidate's waypoints touch (geometry)",
    },
}


def _write_table(path_stem: Path, cols: dict[str, np.ndarray], fmt: str) -> str:
    """Writes one table: parquet (fixed-size list columns for vectors) or ``.npz``."""
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        arrays = {}
        for k, col in cols.items():
            v = np.asarray(col)
            if v.ndim > 1:
                flat = v.reshape(len(v), -1)
                arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])
            else:
                arrays[k] = pa.array(v.tolist() if v.dtype.kind in "U" else v)
        p = path_stem.with_suffix(".parquet")
        pq.write_table(pa.table(arrays), p)
        return p.name
    p = path_stem.with_suffix(".npz")
    np.savez_compressed(p, **{k: np.asarray(v) for k, v in cols.items()})
    return p.name


def export_policy_data(
    buffer: RolloutBuffer,
    run: str | Path,
    out: str | Path,
    kappa: float = 5.0,
    fmt: str = "auto",
    relabel: RelabelConfig | None = None,
    robot: Any = None,
    progress: bool = True,
    log: Callable[..., None] = _log,
) -> dict[str, Any]:
    """D_safe, risk weights and preference pairs from every rollout of `buffer`, scored with
    the estimator of `run` (post-trained run directory; its calibration's tau_down). Writes
    ``steps`` (every cycle with a chosen, rebuildable candidate; ``safe`` marks D_safe),
    ``d_safe`` (the safe rows), ``preferences``, and ``meta.json`` / ``columns.json``."""
    from . import Robot

    if fmt == "auto":
        try:
            import pyarrow  # noqa: F401

            fmt = "parquet"
        except ImportError:
            fmt = "npz"
    robot = robot or Robot.default()
    relabel = relabel or RelabelConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    score, tau_down, tau_up = _scorer(run)
    h = relabel.horizon
    steps: dict[str, list[np.ndarray]] = {}
    prefs: dict[str, list[np.ndarray]] = {}

    def put(d: dict[str, list], k: str, v: Any) -> None:
        d.setdefault(k, []).append(np.asarray(v))

    mrc = RelabelConfig(**{**asdict(relabel), "windows": "measured"})
    for ep, e in enumerate(_bar(buffer.entries, len(buffer), "policy data", progress)):
        r = buffer.load(e["rollout_id"])
        c, k = r.cycles, r.candidates
        if len(k["row"]) == 0:
            continue
        sel = k["chosen"] & np.isfinite(k["actions"]).all((1, 2))
        rows = k["row"][sel]
        acts = k["actions"][sel]
        if len(rows) == 0:
            continue
        risk = score(c["obs"][rows], acts)
        w = relabel_rollout(r, robot, mrc)
        executed = np.full((len(c["cycle"]), h, WIDTH), np.nan, np.float32)
        if len(w["row"]):
            executed[w["row"]] = w["actions"]
        put(steps, "episode", np.full(len(rows), ep, np.int64))
        put(steps, "rollout_id", np.array([e["rollout_id"]] * len(rows)))
        put(steps, "step", rows)
        put(steps, "cycle", c["cycle"][rows])
        put(steps, "t", c["t"][rows])
        put(steps, "observation.ref", np.array([f"{e['rollout_id']}:{int(x)}" for x in c["cycle"][rows]]))
        put(steps, "observation.state", c["obs"][rows].astype(np.float32))
        put(steps, "observation.q", c["q"][rows].astype(np.float32))
        put(steps, "observation.z", c["z"][rows].astype(np.float32))
        put(steps, "action", acts.reshape(len(rows), -1).astype(np.float32))
        put(steps, "action_executed", executed[rows].reshape(len(rows), -1))
        put(steps, "source", np.array([SOURCE_KINDS[int(s)] for s in k["source_kind"][sel]]))
        put(steps, "gate_state", c["state"][rows])
        put(steps, "recovering", c["recovering"][rows])
        put(steps, "logged_risk", k["risk"][sel])
        put(steps, "risk", risk)
        put(steps, "weight", np.exp(-kappa * risk))
        put(steps, "safe", risk <= tau_down)
        # preference pairs: chosen low-risk vs the riskiest rejected candidate of the same state
        tu = float(e.get("tau_up") or tau_up)
        td = float(e.get("tau_down") or tau_down)
        for i in np.unique(k["row"]):
            m = np.flatnonzero((k["row"] == i) & np.isfinite(k["actions"]).all((1, 2)))
            ch = m[k["chosen"][m]]
            rej = m[~k["chosen"][m]]
            if len(ch) == 0 or len(rej) == 0:
                continue
            ch = int(ch[0])
            j = int(rej[np.argmax(k["risk"][rej])])
            if not (k["risk"][ch] <= td and k["risk"][j] > tu):
                continue
            put(prefs, "episode", [ep])
            put(prefs, "rollout_id", [e["rollout_id"]])
            put(prefs, "step", [i])
            put(prefs, "cycle", [c["cycle"][i]])
            put(prefs, "observation.state", c["obs"][i][None].astype(np.float32))
            put(prefs, "chosen", k["actions"][ch].reshape(1, -1))
            put(prefs, "rejected", k["actions"][j].reshape(1, -1))
            put(prefs, "chosen_risk", [k["risk"][ch]])
            put(prefs, "rejected_risk", [k["risk"][j]])
            put(prefs, "chosen_source", [SOURCE_KINDS[int(k["source_kind"][ch])]])
            put(prefs, "rejected_source", [SOURCE_KINDS[int(k["source_kind"][j])]])
            put(prefs, "rejected_contact", [bool(k["contact"][j])])
    if not steps:
        raise ValueError("no cycle with a chosen, rebuildable candidate in the buffer")
    S = {kk: np.concatenate(v) for kk, v in steps.items()}
    files = {"steps": _write_table(out / "steps", S, fmt)}
    safe = S["safe"]
    files["d_safe"] = _write_table(out / "d_safe", {kk: v[safe] for kk, v in S.items()}, fmt)
    n_pref = 0
    if prefs:
        P = {kk: np.concatenate(v) for kk, v in prefs.items()}
        n_pref = len(P["episode"])
        files["preferences"] = _write_table(out / "preferences", P, fmt)
    meta = {
        "format": fmt,
        "files": files,
        "kappa": kappa,
        "tau_down": tau_down,
        "tau_up": tau_up,
        "horizon": h,
        "action_shape": [h, WIDTH],
        "scoring_run": str(run),
        "steps": int(len(safe)),
        "d_safe": int(safe.sum()),
        "preference_pairs": n_pref,
        "episodes": len(buffer),
        "weight_mean": float(S["weight"].mean()),
        "weight_min": float(S["weight"].min()),
    }
    with open(out / "meta.json", "w") as f:
        json.dump(meta, f, indent=2)
    with open(out / "columns.json", "w") as f:
        json.dump(POLICY_COLUMNS, f, indent=2)
    log(
        f"policy data: {meta['steps']} steps, {meta['d_safe']} in D_safe (risk <= {tau_down:.4g}), "
        f"{n_pref} preference pairs -> {out} ({fmt})"
    )
    return meta


# --------------------------------------------------------------------------------------------
# CLI


def _relabel_args(p: argparse.ArgumentParser) -> None:
    d = RelabelConfig()
    p.add_argument("--windows", choices=("measured", "chosen"), default=d.windows)
    p.add_argument("--effort-threshold", type=float, default=d.effort_threshold_nm, help="N m")
    p.add_argument("--tracking-threshold", type=float, default=d.tracking_threshold_rad, help="rad")
    p.add_argument("--tracking-lag", type=int, default=d.tracking_lag, help="cycles")
    p.add_argument("--block-s", type=float, default=d.block_s, help="seconds per split block")
    p.add_argument("--split", default="0.6,0.2,0.2", help="train,calib,test fractions of the blocks")
    p.add_argument("--split-seed", type=int, default=d.seed)


def _relabel_config(a: argparse.Namespace) -> RelabelConfig:
    fr = tuple(float(x) for x in a.split.split(","))
    if len(fr) != 3:
        raise SystemExit("--split needs three fractions")
    return RelabelConfig(
        windows=a.windows,
        effort_threshold_nm=a.effort_threshold,
        tracking_threshold_rad=a.tracking_threshold,
        tracking_lag=a.tracking_lag,
        block_s=a.block_s,
        split_fractions=fr,
        seed=a.split_seed,
    )  # type: ignore[arg-type]


def _train_args(p: argparse.ArgumentParser) -> None:
    d = PostTrainConfig()
    p.add_argument("--nominal", required=True, help="nominal run directory (best.pt + calibration.json)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--freeze-epochs", type=int, default=d.freeze_epochs)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--device", default=d.device)
    p.add_argument("--no-latency", action="store_true", help="skip the export's latency benchmark")


def _post_config(a: argparse.Namespace, data: str, out: str) -> PostTrainConfig:
    if a.epochs > 30:
        _log("note: the paper's schedule uses at most 30 epochs")
    return PostTrainConfig(
        data=data,
        nominal=a.nominal,
        out=out,
        epochs=a.epochs,
        batch_size=a.batch_size,
        lr=a.lr,
        freeze_epochs=a.freeze_epochs,
        patience=a.patience,
        seed=a.seed,
        threads=a.threads,
        progress=not a.quiet,
        device=a.device,
    )


def _ingest(buf: RolloutBuffer, logs: list[str], quiet: bool) -> None:
    for p in logs:
        r = buf.add(p, progress=not quiet)
        _log(
            f"{p}: {r['action']} {r['rollout_id']} ({r['cycles']} cycles){' - ' + r['why'] if r['why'] else ''}"
        )


def main(argv: list[str] | None = None) -> int:
    """``cofree-posttrain {ingest,relabel,train,export-policy-data,run}``."""
    ap = argparse.ArgumentParser(prog="cofree-posttrain", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("ingest", help="add cofreed logs (files or directories) to a rollout buffer")
    p.add_argument("--buffer", required=True)
    p.add_argument("logs", nargs="+")
    p = sub.add_parser("relabel", help="relabel the buffer's rollouts into a post-training data set")
    p.add_argument("--buffer", required=True)
    p.add_argument("--out", default=None, help="data set directory (default BUFFER/dataset)")
    _relabel_args(p)
    p = sub.add_parser("train", help="post-train from the nominal checkpoint, calibrate, export, compare")
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    _train_args(p)
    p = sub.add_parser("export-policy-data", help="D_safe, risk weights and preference pairs")
    p.add_argument("--buffer", required=True)
    p.add_argument("--run", required=True, help="scoring run (post-trained) directory")
    p.add_argument("--out", required=True)
    p.add_argument("--kappa", type=float, default=5.0)
    p.add_argument("--format", choices=("auto", "parquet", "npz"), default="auto")
    p = sub.add_parser("run", help="ingest + relabel + train + export-policy-data")
    p.add_argument("--buffer", required=True)
    p.add_argument(
        "--out", required=True, help="run directory (data set in OUT/dataset, policy data in OUT/policy)"
    )
    p.add_argument("--kappa", type=float, default=5.0)
    p.add_argument("logs", nargs="*")
    _relabel_args(p)
    _train_args(p)
    a = ap.parse_args(argv)
    if a.cmd == "ingest":
        _ingest(RolloutBuffer(a.buffer), a.logs, a.quiet)
    elif a.cmd == "relabel":
        build_dataset(
            RolloutBuffer(a.buffer),
            a.out or Path(a.buffer) / "dataset",
            _relabel_config(a),
            progress=not a.quiet,
        )
    elif a.cmd == "train":
        r = train_calibrate_export(_post_config(a, a.data, a.out), latency=not a.no_latency)
        print(json.dumps({k: r[k] for k in ("train", "onnx", "model_sha256")}, indent=2))
    elif a.cmd == "export-policy-data":
        print(
            json.dumps(
                export_policy_data(
                    RolloutBuffer(a.buffer), a.run, a.out, a.kappa, a.format, progress=not a.quiet
                ),
                indent=2,
            )
        )
    elif a.cmd == "run":
        buf = RolloutBuffer(a.buffer)
        _ingest(buf, a.logs, a.quiet)
        out = Path(a.out)
        rc = _relabel_config(a)
        build_dataset(buf, out / "dataset", rc, progress=not a.quiet)
        r = train_calibrate_export(
            _post_config(a, str(out / "dataset"), str(out / "model")), latency=not a.no_latency
        )
        export_policy_data(buf, out / "model", out / "policy", a.kappa, relabel=rc, progress=not a.quiet)
        print(json.dumps({k: r[k] for k in ("train", "onnx", "model_sha256")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
