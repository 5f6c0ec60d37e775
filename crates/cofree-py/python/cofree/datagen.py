"""Synthetic pre-training data for the collision-risk estimator (the paper's Implementation
Notes recipe), from the scripted task families of `cofree.tasks`; the candidate chunks are
built by `cofree.chunkgen`.

Recipe
------
* A *trajectory* is one randomized scene of one task family and its nominal motion
  (`tasks.sample_scene` + `tasks.nominal_motion`); families are taken in turn.
* At every step ``t`` of a trajectory, candidate action chunks of
  ``horizon`` steps start from the nominal joint state ``q_t``, all built from the nominal
  Cartesian increments ``A = cartesian[t:t+H]`` (padded with "hold" rows at the end):

  - ``nominal``: ``A`` itself;
  - ``perturbed``: bounded perturbations representing proposal and tracking variation:
    smooth random jitter of translation (<= 1.5 cm over the horizon) and rotation
    (<= 0.05 rad), time scaling of each arm's stream by its own factor in [0.7, 1.3] (skew
    between the arms), and gripper noise (sigma 3 mm, occasional early/late jaw moves);
  - ``boundary``: boundary-seeking actions: a perturbed or nominal chunk plus a drift that
    pushes the closest bodies towards each other (along the closest-pair normal, or the
    tool-to-tool direction for a same-arm pair), sized from the current clearance
    (0.4x-2.5x of it over the horizon, 1-8 cm), on one arm or split over both.

* Chunks are labelled by `Robot.label(q_t, chunks, mode="cartesian")` (warm-started DLS IK
  under joint position and velocity limits, swept-motion contact, minimum distance, time to
  contact), in batches of up to 4096 chunks with the collision model (held objects) the
  scene has at step ``t`` (where a scripted grasp or release inside the window changes the
  model, the chunk is also labelled with the model at its end and keeps the labels of the
  model with the larger minimum distance). Chunks without a limit-feasible IK solution are infeasible and
  labelled ``collision = 1`` (never safe); they are kept and flagged by ``feasible = 0``.
* Near-miss oversampling: samples with ``|d_min| < 30 mm`` are kept preferentially so that
  they make up ``near_miss_fraction`` of the data set; the rest is subsampled at random
  (a running controller over trajectories keeps the share on target).
* Trajectory-level split: trajectories are assigned in blocks of ten, eight to ``train``,
  one to ``calib``, one to ``test`` (a seeded permutation per block), so all samples of a
  trajectory (all its adjacent, overlapping chunks) lie in one split.

Visual embedding ``z``
----------------------
There is no camera in this generator, so ``z`` is a documented synthetic scene code::

    z = tanh(W @ f(scene, t) + noise),   noise ~ N(0, 0.05^2) per entry,

with ``W`` a fixed Gaussian random projection (``Z_PROJECTION_SEED``, stored in the
manifest; entries N(0, 1.5^2 / F)) and ``f`` the scene features of
`tasks.object_features` (task one-hot; per object shape, size, holder and world pose at
step ``t``; the base calibration offsets). At run time ``z`` comes from the VLA backbone
instead; the code only stands in for "what the camera shows" with the same dimensionality.

Output
------
``out_dir/{train,calib,test}/<name>.npy`` (load with ``np.load(path, mmap_mode="r")``):
``q0`` (N, 14) f32, ``ee`` (N, 2, 7) f32 (tool position + quaternion xyzw), ``gripper``
(N, 2) f32, ``z`` (N, z_dim) f32, ``actions`` (N, H, 14) f32, ``collision`` / ``contact`` /
``feasible`` (N,) u8, ``d_min_mm`` (N,) f32, ``ttc_s`` (N,) f32, ``step_min_dist`` (N, H)
f32 (m), ``traj_id`` (N,) i32, ``task_id`` (N,) i8, ``t`` (N,) i16, plus
``out_dir/manifest.json`` (counts, class balance per split and task, seeds, settings, the
sha256 of every array file and ``manifest_sha256``, the sha256 of the sorted
``"<split>/<file> <sha256>"`` lines).

The output depends only on the arguments (not on the thread count): every trajectory draws
from its own generator seeded by ``(seed, traj_id)`` and the labeller's results do not
depend on its thread pool.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import logging
import math
import multiprocessing
import os
import socket
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from . import tasks as T
from ._native import Robot
from ._util import add_version, files_digest, sha256_file, write_json
from ._util import progress as _bar
from .chunkgen import boundary, perturb, push_directions, stream

__all__ = [
    "generate",
    "main",
    "GENERATOR_VERSION",
    "Z_PROJECTION_SEED",
    "NEAR_MISS_MM",
    "ARRAYS",
    "z_projection",
]

GENERATOR_VERSION = "1.0"
#: Seed of the fixed random projection of the synthetic visual code.
Z_PROJECTION_SEED = 0x5EED_C0DE
#: |d_min| below which a sample counts as a near miss (mm).
NEAR_MISS_MM = 30.0
#: Array files per split, with their dtypes.
ARRAYS = {
    "q0": np.float32,
    "ee": np.float32,
    "gripper": np.float32,
    "z": np.float32,
    "actions": np.float32,
    "collision": np.uint8,
    "contact": np.uint8,
    "feasible": np.uint8,
    "d_min_mm": np.float32,
    "ttc_s": np.float32,
    "step_min_dist": np.float32,
    "traj_id": np.int32,
    "task_id": np.int8,
    "t": np.int16,
}
SPLITS = ("train", "calib", "test")
_BATCH = 4096
_N_PERTURBED = 4
_N_BOUNDARY = 4
_STRIDE = 1


def z_projection(z_dim: int, features: int = T.SCENE_FEATURES, seed: int = Z_PROJECTION_SEED) -> np.ndarray:
    """The fixed projection W (z_dim, features) of the synthetic visual code."""
    g = np.random.default_rng(seed)
    return g.normal(0.0, 1.5 / math.sqrt(features), (z_dim, features))


def _split_of(seed: int, traj_id: int) -> int:
    block = traj_id // 10
    perm = np.random.default_rng([seed, block, 7]).permutation(10)
    pos = int(np.flatnonzero(perm == traj_id % 10)[0])
    return 0 if pos < 8 else (1 if pos == 8 else 2)


class _Balancer:
    """Keeps the cumulative near-miss share on target across trajectories."""

    def __init__(self, fraction: float):
        self.f = float(np.clip(fraction, 1e-3, 1.0 - 1e-3))
        self.near = 0
        self.far = 0

    def select(self, rng: np.random.Generator, near: np.ndarray) -> np.ndarray:
        n_idx = np.flatnonzero(near)
        f_idx = np.flatnonzero(~near)
        f = self.f
        want_far = int(round((self.near + len(n_idx)) * (1.0 - f) / f - self.far))
        keep_far = int(np.clip(want_far, 0, len(f_idx)))
        keep_near = len(n_idx)
        if keep_far == len(f_idx):
            want_near = int(round((self.far + keep_far) * f / (1.0 - f) - self.near))
            keep_near = int(np.clip(max(want_near, 0), 0, len(n_idx)))
        sel = np.concatenate(
            [
                rng.permutation(n_idx)[:keep_near] if keep_near < len(n_idx) else n_idx,
                rng.permutation(f_idx)[:keep_far] if keep_far < len(f_idx) else f_idx,
            ]
        )
        self.near += keep_near
        self.far += keep_far
        return np.sort(sel)


def _trajectory_samples(
    robot: Robot, task: str, seed: int, traj_id: int, horizon: int, dt: float, w: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """All labelled candidates of one trajectory (before near-miss selection)."""
    rng = np.random.default_rng([seed, traj_id])
    scene = T.sample_scene(task, rng, seed=traj_id)
    motion = T.nominal_motion(robot, scene, dt)
    q = motion.q
    cart = motion.cartesian
    steps = q.shape[0] - 1
    offset = traj_id % _STRIDE
    t0 = np.arange(offset, steps, _STRIDE)
    n_t = len(t0)
    h = horizon
    last_jaw = q[-1, 12:14]
    nom = stream(cart, last_jaw, t0, h)
    ext = stream(cart, last_jaw, t0, int(math.ceil(1.3 * h)) + 2)
    base_robot = T.offset_robot(robot, scene)
    groups = {
        int(a): T.robot_with(base_robot, motion.attachments[int(a)])
        for a in np.unique(motion.attach_index[t0])
    }
    tcp_t = base_robot.fk(q[t0])
    dist, dirs = push_directions(groups, q[t0], motion.attach_index[t0], tcp_t)
    # candidates: [nominal, perturbed x P, boundary x B] per start step
    rep_p = np.repeat(np.arange(n_t), _N_PERTURBED)
    pert = perturb(rng, nom[rep_p], ext[rep_p], h)
    rep_b = np.repeat(np.arange(n_t), _N_BOUNDARY)
    from_pert = rng.random(len(rep_b)) < 0.5
    bbase = nom[rep_b].copy()
    if from_pert.any():
        bbase[from_pert] = perturb(rng, nom[rep_b[from_pert]], ext[rep_b[from_pert]], h)
    bound = boundary(rng, bbase, dist[rep_b], dirs[rep_b], h)
    chunks = np.concatenate([nom, pert, bound])
    src = np.concatenate([np.arange(n_t), rep_p, rep_b])
    # label per collision model, in batches
    att = motion.attach_index[t0][src]
    n = chunks.shape[0]
    lab = {
        "collision": np.zeros(n, bool),
        "contact": np.zeros(n, bool),
        "feasible": np.zeros(n, bool),
        "d_min_mm": np.zeros(n),
        "ttc_s": np.zeros(n),
        "step_min_dist": np.zeros((n, h)),
    }
    q_src = q[t0][src]
    # the collision model in force at the end of the window (a scripted grasp or release
    # inside it changes the model): such chunks are labelled with both models and keep the
    # labels of the one with the larger minimum distance
    att_end = motion.attach_index[np.minimum(t0 + h, steps)][src]
    for a in np.unique(att_end):
        if int(a) not in groups:
            groups[int(a)] = T.robot_with(base_robot, motion.attachments[int(a)])

    def run(models: np.ndarray, rows: np.ndarray) -> dict[str, np.ndarray]:
        res = {k: np.zeros((len(rows),) + v.shape[1:], v.dtype) for k, v in lab.items()}
        for a in np.unique(models[rows]):
            sel = np.flatnonzero(models[rows] == a)
            for b0 in range(0, len(sel), _BATCH):
                s = sel[b0 : b0 + _BATCH]
                out = groups[int(a)].label(q_src[rows[s]], chunks[rows[s]], mode="cartesian", dt=dt)
                for k, v in res.items():
                    v[s] = out[k]
        return res

    everything = np.arange(n)
    first = run(att, everything)
    for k, v in lab.items():
        v[:] = first[k]
    changed = np.flatnonzero(att_end != att)
    if len(changed):
        second = run(att_end, changed)
        better = second["d_min_mm"] > lab["d_min_mm"][changed]
        for k, v in lab.items():
            v[changed[better]] = second[k][better]
    # synthetic visual code at t
    feats = T.object_features(scene, motion.object_poses[t0], motion.holders[t0])
    z = np.tanh(feats[src] @ w.T + rng.normal(0.0, 0.05, (n, w.shape[0])))
    ee = T.pose_to_pq(tcp_t)[src]
    arrays = {
        "q0": q_src,
        "ee": ee,
        "gripper": q_src[:, 12:14],
        "z": z,
        "actions": chunks,
        "collision": lab["collision"],
        "contact": lab["contact"],
        "feasible": lab["feasible"],
        "d_min_mm": lab["d_min_mm"],
        "ttc_s": lab["ttc_s"],
        "step_min_dist": lab["step_min_dist"],
        "traj_id": np.full(n, traj_id),
        "task_id": np.full(n, T.TASKS.index(task)),
        "t": t0[src],
    }
    info = {
        "task": task,
        "T": int(q.shape[0]),
        "feasible": bool(motion.feasible),
        "min_clearance_mm": float(motion.clearance.min() * 1000.0),
        "screened": bool(scene.params.get("screened", True)),
    }
    return arrays, info


def _balance(arr: dict[str, np.ndarray]) -> dict[str, float]:
    n = int(arr["collision"].shape[0])
    if n == 0:
        return {"samples": 0}
    near = np.abs(arr["d_min_mm"]) < NEAR_MISS_MM
    return {
        "samples": n,
        "collision_rate": float(arr["collision"].mean()),
        "contact_rate": float(arr["contact"].mean()),
        "infeasible_rate": float(1.0 - arr["feasible"].mean()),
        "near_miss_share": float(near.mean()),
        "safe_near_miss_share": float((near & (arr["collision"] == 0)).mean()),
    }


_log = logging.getLogger(__name__)
_WORKER_ROBOT: Robot | None = None


def _worker_samples(task: str, seed: int, traj_id: int, horizon: int, dt: float, z_dim: int):
    """One trajectory's samples in a worker process (its own robot and projection)."""
    global _WORKER_ROBOT
    if _WORKER_ROBOT is None:
        _WORKER_ROBOT = Robot.default()
    return _trajectory_samples(_WORKER_ROBOT, task, seed, traj_id, horizon, dt, z_projection(z_dim))


def _reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raises `RuntimeError` unless a TCP connection to `address` (``host:port``, an optional
    ``ray://`` or ``ray:`` prefix) opens within `timeout_s`."""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise RuntimeError(f"Ray address {address!r}: expected host:port, auto or local")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise RuntimeError(f"no Ray cluster at {address!r}: {e}") from e


class _RayPool:
    """Trajectories as Ray tasks (one CPU and one labeller thread each) on the cluster at
    `address` (``host:port`` of its head, ``auto`` for the one ``ray start`` made on this
    machine, ``local`` for a new instance in this process with `workers` CPUs). The workers
    import `cofree` themselves: every node needs the same cofree-py installed."""

    def __init__(self, address: str, workers: int | None):
        try:
            import ray
        except ImportError as e:
            raise RuntimeError(
                "--ray needs Ray on this machine and every node: pip install 'cofree-py[ray]'"
            ) from e
        self.ray = ray
        kwargs: dict[str, Any] = {
            "address": address,
            "runtime_env": {"env_vars": {"RAYON_NUM_THREADS": "1"}},
            "log_to_driver": False,
            "logging_level": logging.WARNING,
        }
        if address == "local":  # a new instance: its size and no dashboard are ours to choose
            kwargs.update(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False)
        elif address != "auto":
            _reachable(address)  # ray.init retries an unreachable head for minutes
        try:
            ray.init(**kwargs)
        except ConnectionError as e:
            raise RuntimeError(f"no Ray cluster at {address!r}: {e}") from e
        cpus = int(ray.cluster_resources().get("CPU", 1))
        #: trajectories in flight: two per CPU (or per worker asked for) keep every CPU busy
        self.slots = max(1, min(workers, cpus) if workers else cpus)
        _log.info("trajectories as Ray tasks on %s: %d CPUs, %d at once", address, cpus, self.slots)
        self.task = ray.remote(num_cpus=1, max_retries=3)(_worker_samples)

    def submit(self, *args):
        return self.task.remote(*args)

    def result(self, ref):
        return self.ray.get(ref)

    def close(self, pending) -> None:
        for ref in pending:
            self.ray.cancel(ref)
        self.ray.shutdown()


class _ProcessPool:
    """Trajectories in `workers` local processes (spawned, one labeller thread each)."""

    def __init__(self, workers: int):
        self.slots = workers
        ctx = multiprocessing.get_context("spawn")
        old = os.environ.get("RAYON_NUM_THREADS")
        os.environ["RAYON_NUM_THREADS"] = "1"
        try:
            self.pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx)
        finally:
            if old is None:
                os.environ.pop("RAYON_NUM_THREADS", None)
            else:
                os.environ["RAYON_NUM_THREADS"] = old

    def submit(self, *args):
        return self.pool.submit(_worker_samples, *args)

    def result(self, future):
        return future.result()

    def close(self, pending) -> None:
        for f in pending:
            f.cancel()
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Trajectories:
    """Yields `(arrays, info)` per trajectory id in order: in this process, or from a pool
    computing ahead (`workers` local processes, or Ray tasks on the cluster at
    `ray_address`). Each trajectory depends only on (seed, traj_id), so the output does not
    depend on where or in how many processes the trajectories are computed."""

    def __init__(
        self,
        robot: Robot,
        task_list: tuple[str, ...],
        seed: int,
        horizon: int,
        dt: float,
        w: np.ndarray,
        z_dim: int,
        workers: int | None,
        ray_address: str | None = None,
    ) -> None:
        self.args = (robot, task_list, seed, horizon, dt, w, z_dim)
        self.pending: dict[int, Any] = {}
        self.pool: _RayPool | _ProcessPool | None = None
        if ray_address is not None:
            self.pool = _RayPool(ray_address, workers)
        elif workers is not None and workers > 1:
            self.pool = _ProcessPool(workers)

    def get(self, traj_id: int):
        robot, task_list, seed, horizon, dt, w, z_dim = self.args
        if self.pool is None:
            task = task_list[traj_id % len(task_list)]
            return _trajectory_samples(robot, task, seed, traj_id, horizon, dt, w)
        for k in range(traj_id, traj_id + 2 * self.pool.slots):
            if k not in self.pending:
                task = task_list[k % len(task_list)]
                self.pending[k] = self.pool.submit(task, seed, k, horizon, dt, z_dim)
        return self.pool.result(self.pending.pop(traj_id))

    def close(self):
        if self.pool is not None:
            self.pool.close(list(self.pending.values()))
            self.pending.clear()


def generate(
    out_dir: str | os.PathLike[str],
    samples: int = 200_000,
    seed: int = 0,
    horizon: int = 16,
    dt: float = 1.0 / 30.0,
    z_dim: int = 64,
    tasks: Iterable[str] = T.TASKS,
    near_miss_fraction: float = 0.35,
    progress: bool = True,
    workers: int | None = None,
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Generates `samples` labelled chunks into `out_dir` (see the module docstring) and
    returns the manifest (also written to ``out_dir/manifest.json``). `workers` processes
    (default: the number of cores) compute trajectories in parallel; with `ray_address`
    they are Ray tasks on that cluster instead (`workers`: at most that many at once;
    default: all its CPUs), see ``_RayPool``. The result is the same, byte for byte, for
    any number of workers, local or on Ray."""
    task_list = tuple(tasks)
    for t in task_list:
        if t not in T.TASKS:
            raise ValueError(f"unknown task {t!r}; expected some of {T.TASKS}")
    if not task_list:
        raise ValueError("tasks: give at least one task")
    if samples <= 0 or horizon <= 0 or z_dim <= 0:
        raise ValueError("samples, horizon and z_dim must be positive")
    out = Path(out_dir)
    t_start = time.perf_counter()
    robot = Robot.default()
    w = z_projection(z_dim)
    balancer = _Balancer(near_miss_fraction)
    parts: list[list[dict[str, np.ndarray]]] = [[], [], []]
    traj_split: dict[int, int] = {}
    infos = []
    total = 0
    traj_id = 0
    bar = _bar(None, samples, "cofree-datagen", progress, unit="sample", leave=True, dynamic_ncols=False)
    if workers is not None and workers <= 0:
        raise ValueError("workers must be positive")
    n_workers = workers if workers is not None or ray_address is not None else os.cpu_count() or 1
    source = _Trajectories(robot, task_list, seed, horizon, dt, w, z_dim, n_workers, ray_address)
    try:
        while total < samples:
            arrays, info = source.get(traj_id)
            rng = np.random.default_rng([seed, traj_id, 1])
            near = np.abs(arrays["d_min_mm"]) < NEAR_MISS_MM
            sel = balancer.select(rng, near)
            if total + len(sel) > samples:
                sel = sel[: samples - total]
            if len(sel):
                split = _split_of(seed, traj_id)
                traj_split[traj_id] = split
                parts[split].append({k: v[sel] for k, v in arrays.items()})
                total += len(sel)
                if bar is not None:
                    bar.update(len(sel))
            info["kept"] = int(len(sel))
            info["candidates"] = int(near.shape[0])
            infos.append(info)
            traj_id += 1
    finally:
        source.close()
        if bar is not None:
            bar.close()
    out.mkdir(parents=True, exist_ok=True)
    hashes: dict[str, str] = {}
    manifest_splits: dict[str, Any] = {}
    for si, name in enumerate(SPLITS):
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        cat = {}
        for k, dtype in ARRAYS.items():
            if parts[si]:
                a = np.concatenate([p[k] for p in parts[si]]).astype(dtype)
            else:
                shape = {
                    "q0": (0, 14),
                    "ee": (0, 2, 7),
                    "gripper": (0, 2),
                    "z": (0, z_dim),
                    "actions": (0, horizon, 14),
                    "step_min_dist": (0, horizon),
                }.get(k, (0,))
                a = np.zeros(shape, dtype)
            cat[k] = a
            path = d / f"{k}.npy"
            np.save(path, np.ascontiguousarray(a))
            hashes[f"{name}/{k}.npy"] = sha256_file(path)
        per_task = {}
        for ti, tname in enumerate(T.TASKS):
            m = cat["task_id"] == ti
            if m.any():
                per_task[tname] = _balance({k: v[m] for k, v in cat.items()})
        manifest_splits[name] = {
            "samples": int(cat["q0"].shape[0]),
            "trajectories": sorted(int(t) for t, s in traj_split.items() if s == si),
            "balance": _balance(cat),
            "per_task": per_task,
        }
    closest: dict[str, float] = {}
    for info in infos:
        closest[info["task"]] = min(closest.get(info["task"], math.inf), info["min_clearance_mm"])
    manifest = {
        "generator": "cofree.datagen",
        "generator_version": GENERATOR_VERSION,
        "samples": int(total),
        "seed": int(seed),
        "horizon": int(horizon),
        "dt": float(dt),
        "z_dim": int(z_dim),
        "z_projection_seed": int(Z_PROJECTION_SEED),
        "z_noise_sigma": 0.05,
        "scene_features": int(T.SCENE_FEATURES),
        "tasks": list(task_list),
        "near_miss_mm": NEAR_MISS_MM,
        "near_miss_fraction_target": float(near_miss_fraction),
        "candidates_per_step": {"nominal": 1, "perturbed": _N_PERTURBED, "boundary": _N_BOUNDARY},
        "step_stride": _STRIDE,
        "trajectories": len(infos),
        "nominal": {
            "feasible_rate": float(np.mean([i["feasible"] for i in infos])) if infos else 0.0,
            "closest_approach_mm": closest,
        },
        "splits": manifest_splits,
        "balance": (
            _balance(
                {
                    k: np.concatenate([p[k] for s in parts for p in s])
                    for k in ("collision", "contact", "feasible", "d_min_mm")
                }
            )
            if total
            else {}
        ),
        "files": hashes,
        "manifest_sha256": files_digest(hashes),
        "elapsed_s": round(time.perf_counter() - t_start, 2),
    }
    write_json(out / "manifest.json", manifest, sort_keys=True)
    return manifest


def main(argv: list[str] | None = None) -> int:
    """``cofree-datagen --out DIR [--samples N] [--seed S] [--horizon H] [--z-dim D]
    [--tasks a,b] [--near-miss F] [--workers W] [--ray ADDRESS] [--no-progress]``."""
    ap = argparse.ArgumentParser(
        prog="cofree-datagen", description="Generate CoFree collision-risk pre-training data."
    )
    add_version(ap)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--horizon", type=int, default=16)
    ap.add_argument("--z-dim", type=int, default=64)
    ap.add_argument("--tasks", default=",".join(T.TASKS), help="comma-separated task families")
    ap.add_argument("--near-miss", type=float, default=0.35, help="target near-miss share")
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: cores; with --ray: the cluster's CPUs)",
    )
    ap.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="compute the trajectories as Ray tasks on the cluster at ADDRESS (host:port of its head; "
        "auto: the one `ray start` made here; local: a new instance with --workers CPUs); "
        "every node needs cofree-py installed; the output is the same as a local run's",
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    tasks = tuple(t.strip() for t in args.tasks.split(",") if t.strip())
    try:
        m = generate(
            args.out,
            samples=args.samples,
            seed=args.seed,
            horizon=args.horizon,
            z_dim=args.z_dim,
            tasks=tasks,
            near_miss_fraction=args.near_miss,
            progress=not args.no_progress,
            workers=args.workers,
            ray_address=args.ray,
        )
    except (ValueError, RuntimeError) as e:
        print(f"cofree-datagen: {e}", file=sys.stderr)
        return 2
    b = m["balance"]
    s = m["splits"]
    print(
        f"{m['samples']} samples from {m['trajectories']} trajectories "
        f"(train {s['train']['samples']}, calib {s['calib']['samples']}, test {s['test']['samples']}); "
        f"collision {b['collision_rate']:.3f}, infeasible {b['infeasible_rate']:.3f}, "
        f"near-miss {b['near_miss_share']:.3f}; {m['elapsed_s']:.1f} s"
    )
    print(Path(args.out) / "manifest.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
