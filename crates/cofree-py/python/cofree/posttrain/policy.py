"""Policy-side data from the logged rollouts, scored with the post-trained estimator: D_safe,
risk weights ``w = exp(-kappa E)`` and safe-vs-unsafe preference pairs, as parquet when
pyarrow is installed, else ``.npz`` (stage 4 of `cofree.posttrain`). Needs PyTorch."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .._util import eprint as _log
from .._util import progress as _bar
from .._util import read_json, write_json
from ..logs import SOURCE_KINDS, WIDTH, RolloutBuffer
from .relabel import RelabelConfig, relabel_rollout

__all__ = ["POLICY_COLUMNS", "export_policy_data"]


def _scorer(run: str | Path):
    """risk(obs, actions) -> calibrated risk with a post-trained (or nominal) run directory,
    and its tau_down / tau_up."""
    from ..train.calibrate import _prob
    from ..train.train import load_checkpoint, predict

    run = Path(run)
    model, _ = load_checkpoint(run / "best.pt" if run.is_dir() else run)
    cal = read_json((run if run.is_dir() else run.parent) / "calibration.json")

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
                # the row width from the shape (`-1` cannot be inferred for zero rows)
                flat = v.reshape(len(v), int(np.prod(v.shape[1:])))
                arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])
            else:
                arrays[k] = pa.array(v.tolist() if v.dtype.kind in "U" else v)
        p = path_stem.with_suffix(".parquet")
        pq.write_table(pa.table(arrays), p)
        return p.name
    p = path_stem.with_suffix(".npz")
    named: dict[str, Any] = {k: np.asarray(v) for k, v in cols.items()}
    np.savez_compressed(p, **named)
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
    from .. import Robot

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
    write_json(out / "meta.json", meta)
    write_json(out / "columns.json", POLICY_COLUMNS)
    log(
        f"policy data: {meta['steps']} steps, {meta['d_safe']} in D_safe (risk <= {tau_down:.4g}), "
        f"{n_pref} preference pairs -> {out} ({fmt})"
    )
    return meta
