"""Reading `cofreed` MCAP logs into aligned per-cycle arrays, and a DAgger-like on-disk
buffer of logged rollouts (`RolloutBuffer`).

A *rollout* is one daemon run: one ``.mcap`` file or a directory of rotated files (read in
name order; the last file may be unfinalized: it is read up to its last complete chunk).
`read_rollout` joins the topics by control cycle:

* ``/cofree/step_input``: time, joint state ``q`` (14: left j1..6, right j1..6, left jaw,
  right jaw), the chunk given to the step (beams x H x 14, its ``z``), the external hold;
* ``/cofree/decision``: gate state, reason, alpha, the chosen candidate, every candidate's
  risk / d_min / TTC / geometry, recovery details, the joint command;
* ``/cofree/command``: what was sent (and whether it held);
* ``/cofree/feedback``: per arm the measured joints, gripper, efforts, age, status word and
  the firmware's collision-protection flag.

From these it derives, per cycle: the tool poses of the state via `cofree.Robot.fk`, the
estimator's observation ``[z, ee_left (7), ee_right (7), jaw_left, jaw_right]`` (z of the
chunk in use), and the actions of every candidate whose source can be rebuilt (nominal and
beams from the chunk, jitter variants with the pipeline's seeded generator; refined
candidates are not logged and have NaN actions).

The per-cycle arrays are in `Rollout.cycles` (dict of numpy arrays, first axis = cycle
row), the flattened candidate table in `Rollout.candidates` (first axis = candidate row;
``row`` points at the cycle row).

The file level below this (which files a log has, their records, the metadata record, the
writer's health counters) is `cofree.logfiles`; its functions are importable from here too.

For the ``mcap`` package's own readers, `DecoderFactory` decodes the JSON channels (every
channel of a log) into dicts in ``iter_decoded_messages``; the JSON schema of each channel
is its Schema record (encoding ``"jsonschema"``, yielded with each message)::

    from mcap.reader import make_reader
    reader = make_reader(open("run.mcap", "rb"), decoder_factories=[DecoderFactory()])
    records = [(channel.topic, msg) for _, channel, _, msg in reader.iter_decoded_messages()]

``make_reader`` needs the file's footer; `open_reader` (a `LogReader`) reads a file cut short
by a crash as well, up to its last complete chunk, with the same reader interface::

    with open_reader("crashed.mcap") as reader:
        records = [msg for *_, msg in reader.iter_decoded_messages(log_time_order=False)]
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._util import progress as _bar
from ._util import read_json, write_json
from .logfiles import (
    STATS_METADATA,
    DecoderFactory,
    LogReader,
    content_hash,
    iter_records,
    log_files,
    open_reader,
    protobuf_message_class,
    read_log_health,
    read_metadata,
    read_topics,
)

__all__ = [
    "TOPICS",
    "Rollout",
    "RolloutBuffer",
    "log_files",
    "iter_records",
    "read_topics",
    "read_rollout",
    "content_hash",
    "cycle_candidates",
    "candidate_actions",
    "obs_rows",
    "read_metadata",
    "read_log_health",
    "STATS_METADATA",
    "SOURCE_KINDS",
    "DecoderFactory",
    "protobuf_message_class",
    "LogReader",
    "open_reader",
]

#: The topics `read_rollout` uses (the others are counted only).
TOPICS = (
    "/cofree/step_input",
    "/cofree/decision",
    "/cofree/command",
    "/cofree/feedback",
    "/cofree/event",
    "/cofree/chunk",
    "/cofree/status",
)
#: Candidate source kinds, as coded in ``candidates["source_kind"]``.
SOURCE_KINDS = ("nominal", "beam", "jitter", "refined")
#: Width of a joint / Cartesian action row, joint-vector size.
WIDTH = 14
#: Joint-vector slots of the jaw joints (gripper opening / 2, m).
JAWS = (12, 13)
#: Defaults of the pipeline's jitter (``[pipeline.jitter]``), used when a log's config
#: does not set them.
JITTER_DEFAULTS = {"position": 0.002, "rotation": 0.01, "joint": 0.05, "seed": 0x00C0FFEE}
#: Default of ``pipeline.candidates``, ``pipeline.horizon`` and ``pipeline.limits.tracking_window``.
PIPELINE_DEFAULTS = {"candidates": 16, "horizon": 16, "tracking_window": 0.15}


def _pipeline_settings(meta: dict[str, str]) -> dict[str, Any]:
    """Jitter, candidate count, horizon and tracking window of the logged daemon's config."""
    out: dict[str, Any] = {**PIPELINE_DEFAULTS, "jitter": dict(JITTER_DEFAULTS)}
    text = meta.get("config_toml")
    if not text:
        return out
    try:
        import tomllib

        cfg = tomllib.loads(text)
    except Exception:  # noqa: BLE001 - a config the reader cannot parse keeps the defaults
        return out
    p = cfg.get("pipeline", {}) or {}
    out["candidates"] = int(p.get("candidates", out["candidates"]))
    out["horizon"] = int(p.get("horizon", out["horizon"]))
    out["tracking_window"] = float((p.get("limits", {}) or {}).get("tracking_window", out["tracking_window"]))
    out["jitter"].update({k: v for k, v in (p.get("jitter", {}) or {}).items() if k in JITTER_DEFAULTS})
    return out


@functools.cache
def _default_robot() -> Any:
    from . import Robot

    return Robot.default()


def cycle_candidates(
    beams: np.ndarray,
    k: int,
    horizon: int,
    candidates: int,
    seq: int,
    jitter: dict[str, Any],
    mode: str = "cartesian",
    robot: Any = None,
) -> tuple[np.ndarray, list[tuple[str, int | None]]]:
    """The candidates the pipeline built from the chunk ``beams`` (B, H, 14) at chunk step
    `k`: actions (n, horizon, 14) and sources ``(kind, index)`` in the order the decision
    lists them (`cofree.candidate_actions`, the control step's own construction). `robot`
    gives the chunk layout (default: the shipped model, loaded once)."""
    from . import _native

    return _native.candidate_actions(
        robot if robot is not None else _default_robot(),
        np.asarray(beams, np.float64),
        int(seq),
        k=int(k),
        mode=mode,
        horizon=int(horizon),
        candidates=int(candidates),
        jitter={k_: v for k_, v in jitter.items() if k_ in JITTER_DEFAULTS},
    )


def candidate_actions(
    beams: np.ndarray,
    k: int,
    horizon: int,
    kind: str,
    index: int | None,
    seq: int,
    jitter: dict[str, Any],
    mode: str = "cartesian",
) -> np.ndarray:
    """The action rows (horizon, 14) of the candidate with source (`kind`, `index`) of the
    chunk ``beams`` (B, H, 14) at chunk step `k` (see `cycle_candidates`). NaN for sources
    that cannot be rebuilt (refined)."""
    if kind == "refined":
        return np.full((horizon, WIDTH), np.nan)
    b = int(np.asarray(beams).shape[0])
    n = b + int(index or 0) + 1 if kind == "jitter" else b
    acts, sources = cycle_candidates(beams, k, horizon, n, seq, jitter, mode)
    key = (kind, None if kind == "nominal" else int(index or 0))
    if key not in sources:
        return np.full((horizon, WIDTH), np.nan)
    return acts[sources.index(key)]


def obs_rows(robot: Any, q: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool poses ``ee`` (N, 2, 7) (position + quaternion xyzw) of joint states `q` (N, 14)
    and the estimator observation (N, z_dim + 16) ``[z, ee_left, ee_right, jaws]``."""
    from .tasks import pose_to_pq

    q = np.asarray(q, np.float64)
    ee = pose_to_pq(robot.fk(q)) if len(q) else np.zeros((0, 2, 7))
    obs = np.concatenate(
        [
            np.asarray(z, np.float32),
            ee.reshape(len(q), 14).astype(np.float32),
            q[:, list(JAWS)].astype(np.float32),
        ],
        axis=1,
    )
    return ee, obs


@dataclass
class Rollout:
    """One logged daemon run, aligned by control cycle."""

    source: str
    files: list[str]
    content_sha256: str
    #: Identity of the daemon run independent of how many of its rotated files are present.
    run_key: str
    metadata: dict[str, str]
    settings: dict[str, Any]
    cycles: dict[str, np.ndarray]
    candidates: dict[str, np.ndarray]
    events: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    read_errors: list[str] = field(default_factory=list)
    #: `read_log_health` of the files: truncated files and the writer's loss counters.
    health: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.cycles["cycle"].shape[0])

    @property
    def rollout_id(self) -> str:
        return self.run_key[:16]


def _feedback_arrays(fb: dict[int, dict[str, dict[str, Any]]], cycles: np.ndarray) -> dict[str, np.ndarray]:
    n = len(cycles)
    q = np.full((n, 14), np.nan)
    eff = np.zeros((n, 2, 6))
    age = np.full((n, 2), np.inf)
    coll = np.zeros((n, 2), bool)
    status = np.full((n, 2), "", dtype="<U24")
    have = np.zeros((n, 2), bool)
    for i, c in enumerate(cycles):
        arms = fb.get(int(c), {})
        for a, name in enumerate(("left", "right")):
            r = arms.get(name)
            if r is None:
                continue
            have[i, a] = True
            q[i, 6 * a : 6 * a + 6] = r["q"]
            q[i, JAWS[a]] = 0.5 * float(r["gripper_m"])
            e = r.get("effort_nm") or []
            eff[i, a, : len(e)] = e[:6]
            age[i, a] = float(r.get("age_s", np.inf))
            coll[i, a] = bool(r.get("collision", False))
            st = r.get("status")
            if isinstance(st, dict):
                status[i, a] = str(st.get("status", ""))[:24]
    return {
        "fb_q": q,
        "fb_effort_nm": eff,
        "fb_age_s": age,
        "fb_collision": coll,
        "fb_status": status,
        "fb_present": have,
    }


def read_rollout(path: str | Path, robot: Any = None, progress: bool = False) -> Rollout:
    """Reads one log (file or directory of rotated files) into a `Rollout`.

    Per-cycle arrays (``cycles``; N = cycles that have a step input and a decision):
    ``cycle``, ``t``, ``q`` (14), ``base`` (the estimator's reference: the previous command
    when it is within the tracking window of ``q``, else ``q``), ``ee`` (2, 7) and ``obs``
    (z_dim + 16) of ``base``, ``z``, ``has_chunk``, ``chunk_seq``, ``chunk_step``, ``task_id``,
    ``mode`` (0 Cartesian, 1 joint, -1 none), ``state``, ``reason`` (strings), ``alpha``,
    ``risk``, ``clearance_m``, ``chosen`` (-1: none), ``n_candidates``, ``recovering``,
    ``recovery_error``, ``command`` (14, NaN when none), ``command_hold``, the feedback of the
    cycle (``fb_q`` (14), ``fb_effort_nm`` (2, 6), ``fb_age_s`` (2), ``fb_collision`` (2),
    ``fb_status`` (2), ``fb_present`` (2)) and ``beams`` (B_max, H, 14; NaN past the chunk's
    beams; the chunk in use, carried over cycles that reuse it).

    Candidate table (``candidates``; one row per evaluated candidate): ``row`` (cycle row),
    ``index``, ``source_kind`` (index into `SOURCE_KINDS`), ``source_index`` (-1: none),
    ``risk``, ``d_min_mm``, ``ttc_s``, ``geo_d_min_mm``, ``feasible``, ``contact``,
    ``chosen``, ``actions`` (H, 14; NaN when not rebuildable)."""
    from . import Robot

    files = log_files(path)
    robot = robot or Robot.default()
    errors: list[str] = []
    meta = read_metadata(files)
    settings = _pipeline_settings(meta)
    horizon = int(settings["horizon"])
    steps: dict[int, dict[str, Any]] = {}
    decs: dict[int, dict[str, Any]] = {}
    cmds: dict[int, dict[str, Any]] = {}
    fb: dict[int, dict[str, dict[str, Any]]] = {}
    events: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    first_step: str | None = None
    it = iter_records(files, errors)
    it = _bar(it, None, f"read {Path(path).name}", progress, unit="msg", dynamic_ncols=False)
    for topic, m in it:
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/cofree/step_input":
            steps[int(m["cycle"])] = m["input"]
            if first_step is None:
                first_step = json.dumps(m, sort_keys=True)
        elif topic == "/cofree/decision":
            decs[int(m["cycle"])] = m
        elif topic == "/cofree/command":
            cmds[int(m["cycle"])] = m
        elif topic == "/cofree/feedback":
            fb.setdefault(int(m["cycle"]), {})[str(m["arm"])] = m
        elif topic == "/cofree/event":
            events.append(m)
    run_key = hashlib.sha256((json.dumps(meta, sort_keys=True) + (first_step or "")).encode()).hexdigest()
    cyc = np.array(sorted(set(steps) & set(decs)), np.int64)
    n = len(cyc)

    # z dimension and beam count over the run
    z_dim = 0
    b_max = 1
    for c in cyc:
        ch = steps[int(c)].get("chunk")
        if ch:
            z_dim = max(z_dim, len(ch.get("z", [])))
            b_max = max(b_max, int(ch.get("beams", 1)))
    # a file cut before its first complete chunk (SIGKILL, power loss) has no cycle
    q = np.array([steps[int(c)]["q"] for c in cyc], np.float64).reshape(n, -1) if n else np.zeros((0, WIDTH))
    t = np.array([steps[int(c)]["t"] for c in cyc], np.float64)
    z = np.zeros((n, z_dim), np.float32)
    has_chunk = np.zeros(n, bool)
    beams_arr = np.full((n, b_max, horizon, WIDTH), np.nan, np.float32)
    seq = np.full(n, -1, np.int64)
    mode = np.full(n, -1, np.int64)
    base = q.copy()
    command = np.full((n, q.shape[1] if n else 14), np.nan)
    hold = np.zeros(n, bool)
    cur: dict[str, Any] | None = None
    cur_beams: np.ndarray | None = None
    last_cmd: np.ndarray | None = None
    tw = float(settings["tracking_window"])
    for i, c in enumerate(cyc):
        s = steps[int(c)]
        d = decs[int(c)]
        ch = s.get("chunk")
        if ch is not None and d["decision"].get("rejected_chunk") is None:
            cur = ch
            hc, bc = int(ch["horizon"]), int(ch["beams"])
            a = np.asarray(ch["actions"], np.float64).reshape(bc, hc, -1)
            cur_beams = a
        elif d["decision"].get("rejected_chunk") is not None:
            cur, cur_beams = None, None
        # (cur and cur_beams are set and cleared together)
        if cur is not None and cur_beams is not None and d["decision"].get("chunk_seq") == cur["seq"]:
            has_chunk[i] = True
            zz = np.asarray(cur.get("z", []), np.float32)
            z[i, : len(zz)] = zz[:z_dim]
            seq[i] = int(cur["seq"])
            mode[i] = 0 if cur.get("mode", "cartesian") == "cartesian" else 1
            hb = min(cur_beams.shape[1], horizon)
            if cur_beams.shape[2] == WIDTH:
                beams_arr[i, : cur_beams.shape[0], :hb] = cur_beams[:, :hb]
        if last_cmd is not None and np.all(np.abs(last_cmd - q[i]) <= tw):
            base[i] = last_cmd
        cm = d.get("command")
        if cm is not None:
            command[i] = cm
            last_cmd = np.asarray(cm, np.float64)
        if int(c) in cmds:
            hold[i] = bool(cmds[int(c)].get("hold", False))
    ee, obs = obs_rows(robot, base, z) if n else (np.zeros((0, 2, 7)), np.zeros((0, z_dim + 16), np.float32))
    dd = [decs[int(c)]["decision"] for c in cyc]
    cycles: dict[str, np.ndarray] = {
        "cycle": cyc,
        "t": t,
        "q": q,
        "base": base,
        "ee": ee,
        "obs": obs,
        "z": z,
        "has_chunk": has_chunk,
        "chunk_seq": seq,
        "chunk_step": np.array([int(x.get("chunk_step", 0)) for x in dd], np.int64),
        "task_id": np.array([int(x.get("task_id", 0)) for x in dd], np.int64),
        "mode": mode,
        "state": np.array([str(x.get("state", "")) for x in dd], dtype="<U24"),
        "reason": np.array([str(x.get("reason", "")) for x in dd], dtype="<U32"),
        "alpha": np.array([float(x.get("alpha", 0.0)) for x in dd]),
        "risk": np.array([float(x.get("risk", 1.0)) for x in dd]),
        "clearance_m": np.array([float(x.get("clearance_m", np.nan)) for x in dd]),
        "chosen": np.array([-1 if x.get("chosen") is None else int(x["chosen"]) for x in dd], np.int64),
        "n_candidates": np.array([len(x.get("candidates") or []) for x in dd], np.int64),
        "recovering": np.array([x.get("recovery") is not None for x in dd], bool),
        "recovery_error": np.array([bool((x.get("recovery") or {}).get("error")) for x in dd], bool),
        "command": command,
        "command_hold": hold,
        "beams": beams_arr,
    }
    cycles.update(_feedback_arrays(fb, cyc))

    # candidate table
    rows, idx, kinds, sidx, crisk, cd, ct, cg, cf, cc, cch, acts = ([] for _ in range(12))
    for i, x in enumerate(dd):
        cands = x.get("candidates") or []
        if not cands:
            continue
        built: tuple[np.ndarray, list[tuple[str, int | None]]] | None = None
        if mode[i] == 0 and not np.isnan(beams_arr[i, 0, 0, 0]):
            nb = int(np.sum(~np.isnan(beams_arr[i, :, 0, 0])))
            hb = int(np.sum(~np.isnan(beams_arr[i, 0, :, 0])))
            built = cycle_candidates(
                beams_arr[i, :nb, :hb].astype(np.float64),
                int(cycles["chunk_step"][i]),
                horizon,
                len(cands),
                int(seq[i]),
                settings["jitter"],
                robot=robot,
            )
        for j, cand in enumerate(cands):
            src = cand.get("source") or {}
            kind = str(src.get("kind", "nominal"))
            si = src.get("index")
            rows.append(i)
            idx.append(j)
            kinds.append(SOURCE_KINDS.index(kind) if kind in SOURCE_KINDS else 3)
            sidx.append(-1 if si is None else int(si))
            crisk.append(float(cand["risk"]))
            cd.append(float(cand["d_min_mm"]))
            ct.append(float(cand["ttc_s"]))
            cg.append(float(cand["geo_d_min_mm"]))
            cf.append(bool(cand["feasible"]))
            cc.append(bool(cand["contact"]))
            cch.append(x.get("chosen") == j)
            key = (kind, None if kind == "nominal" else (None if si is None else int(si)))
            if built is not None and key in built[1]:
                acts.append(built[0][built[1].index(key)])
            else:
                acts.append(np.full((horizon, WIDTH), np.nan))
    candidates = {
        "row": np.array(rows, np.int64),
        "index": np.array(idx, np.int64),
        "source_kind": np.array(kinds, np.int64),
        "source_index": np.array(sidx, np.int64),
        "risk": np.array(crisk),
        "d_min_mm": np.array(cd),
        "ttc_s": np.array(ct),
        "geo_d_min_mm": np.array(cg),
        "feasible": np.array(cf, bool),
        "contact": np.array(cc, bool),
        "chosen": np.array(cch, bool),
        "actions": np.array(acts, np.float32).reshape(-1, horizon, WIDTH),
    }
    return Rollout(
        source=str(path),
        files=[str(f) for f in files],
        content_sha256=content_hash(files),
        run_key=run_key,
        metadata=meta,
        settings=settings,
        cycles=cycles,
        candidates=candidates,
        events=events,
        counts=counts,
        read_errors=errors,
        health=read_log_health(files),
    )


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    named: dict[str, Any] = dict(arrays)  # (typed so that no name can be taken for allow_pickle)
    np.savez_compressed(tmp, **named)
    os.replace(tmp, path)


class RolloutBuffer:
    """DAgger-like aggregate of logged rollouts on disk: ``DIR/manifest.json`` plus one
    ``DIR/shards/<rollout_id>.npz`` per rollout (the `Rollout` arrays: ``c/<name>`` per-cycle,
    ``k/<name>`` candidates; no pickles).

    Duplicates: a rollout is keyed by its daemon run (`Rollout.run_key`: the config metadata
    and the first step input) and covers a set of cycles. Adding a log with the same file
    content hash as an entry does nothing; adding the same run again with more cycles (a
    later rotated file, a finalized file that was read unfinalized before) replaces the
    entry; a run whose cycles are all covered already is skipped."""

    VERSION = 1

    def __init__(self, root: str | Path):
        self.root = Path(root)
        (self.root / "shards").mkdir(parents=True, exist_ok=True)
        self.manifest_path = self.root / "manifest.json"
        if self.manifest_path.exists():
            self.manifest = read_json(self.manifest_path)
        else:
            self.manifest = {"version": self.VERSION, "rollouts": []}

    def __len__(self) -> int:
        return len(self.manifest["rollouts"])

    @property
    def entries(self) -> list[dict[str, Any]]:
        return list(self.manifest["rollouts"])

    def _write_manifest(self) -> None:
        tmp = self.manifest_path.with_suffix(".json.tmp")
        write_json(tmp, self.manifest)
        os.replace(tmp, self.manifest_path)

    def add(self, log_path: str | Path, robot: Any = None, progress: bool = False) -> dict[str, Any]:
        """Ingests one log (file or directory). Returns ``{"action": "added" | "replaced" |
        "skipped", "rollout_id", "cycles", "why"}``."""
        files = log_files(log_path)
        h = content_hash(files)
        for e in self.manifest["rollouts"]:
            if e["content_sha256"] == h:
                return {
                    "action": "skipped",
                    "rollout_id": e["rollout_id"],
                    "cycles": e["cycles"],
                    "why": "same content",
                }
        r = read_rollout(log_path, robot, progress)
        cyc = r.cycles["cycle"]
        action = "added"
        for e in list(self.manifest["rollouts"]):
            if e["run_key"] != r.run_key:
                continue
            if len(cyc) <= e["cycles"] and (
                len(cyc) == 0 or (cyc[0] >= e["first_cycle"] and cyc[-1] <= e["last_cycle"])
            ):
                return {
                    "action": "skipped",
                    "rollout_id": e["rollout_id"],
                    "cycles": e["cycles"],
                    "why": "cycles already covered",
                }
            self.manifest["rollouts"].remove(e)
            (self.root / e["shard"]).unlink(missing_ok=True)
            action = "replaced"
        shard = f"shards/{r.rollout_id}.npz"
        arrays = {f"c/{k}": v for k, v in r.cycles.items()}
        arrays.update({f"k/{k}": v for k, v in r.candidates.items()})
        _save_npz(self.root / shard, arrays)
        entry = {
            "rollout_id": r.rollout_id,
            "run_key": r.run_key,
            "content_sha256": h,
            "source": str(log_path),
            "files": [Path(f).name for f in r.files],
            "shard": shard,
            "cycles": int(len(cyc)),
            "first_cycle": int(cyc[0]) if len(cyc) else -1,
            "last_cycle": int(cyc[-1]) if len(cyc) else -1,
            "candidates": int(len(r.candidates["row"])),
            "settings": r.settings,
            "model_sha256": r.metadata.get("model_sha256"),
            "tau_up": r.metadata.get("tau_up"),
            "tau_down": r.metadata.get("tau_down"),
            "counts": r.counts,
            "events": [e for e in r.events if e.get("level") != "info"],
            "read_errors": r.read_errors,
        }
        self.manifest["rollouts"].append(entry)
        self._write_manifest()
        return {"action": action, "rollout_id": r.rollout_id, "cycles": entry["cycles"], "why": ""}

    def load(self, rollout_id: str) -> Rollout:
        """A stored rollout back as a `Rollout` (``files`` and ``metadata`` from the manifest)."""
        e = next((e for e in self.manifest["rollouts"] if e["rollout_id"] == rollout_id), None)
        if e is None:
            raise KeyError(rollout_id)
        with np.load(self.root / e["shard"], allow_pickle=False) as z:
            cycles = {k[2:]: z[k] for k in z.files if k.startswith("c/")}
            cands = {k[2:]: z[k] for k in z.files if k.startswith("k/")}
        meta = {
            k: v
            for k, v in (
                ("model_sha256", e.get("model_sha256")),
                ("tau_up", e.get("tau_up")),
                ("tau_down", e.get("tau_down")),
            )
            if v is not None
        }
        return Rollout(
            source=e["source"],
            files=e["files"],
            content_sha256=e["content_sha256"],
            run_key=e["run_key"],
            metadata=meta,
            settings=e["settings"],
            cycles=cycles,
            candidates=cands,
            events=e["events"],
            counts=e["counts"],
            read_errors=e["read_errors"],
        )

    def __iter__(self) -> Iterator[Rollout]:
        for e in self.entries:
            yield self.load(e["rollout_id"])
