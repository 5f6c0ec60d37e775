"""Run a LeRobot policy and publish its action chunks to ``cofreed``.

A LeRobot policy (ACT, Diffusion, SmolVLA, pi0, ...: anything with LeRobot's
``predict_action_chunk(batch)``) runs in the VLA process; :class:`LeRobotBridge` feeds it an
observation built from the daemon's status and publishes each chunk it predicts through
:class:`cofree.vla.ChunkPublisher`::

    from cofree.lerobot import LeRobotBridge
    bridge = LeRobotBridge(policy, images=camera, preprocessor=pre, postprocessor=post,
                           mode="joint", z_source="mean")
    bridge.run(duration=30.0)          # ~10 Hz: status -> policy -> chunk -> cofreed

Each :meth:`LeRobotBridge.step`:

1. reads the newest status (``q``: measured joints; both arms must have feedback);
2. builds the LeRobot observation: ``observation.state`` = ``q`` in ALOHA order (below),
   the images from the user's ``images`` callable (the daemon has no camera), ``task`` for
   language-conditioned policies; the ``preprocessor`` (LeRobot's policy processor
   pipeline: normalization, batching, device) if given, else the values are batched as
   they are;
3. ``policy.predict_action_chunk`` -> (S, A) actions, the ``postprocessor`` (un-normalization)
   if given;
4. maps the ALOHA layout to ours (:func:`aloha_to_cofree`) and windows the chunk to
   ``horizon`` steps (:func:`window`: a 50-step ACT chunk is published as its first 16 steps;
   the next step re-plans from the new status, so steps 16..49 are never used);
5. publishes absolute joints (``mode="joint"``) or, with ``mode="cartesian"``, the tool-frame
   increments of that joint path (:func:`joint_to_cartesian`, the package's forward
   kinematics), with the chunk's ``z`` (:class:`BackboneZ`, :func:`estimator_z_mean`).

Layouts: a LeRobot bimanual (ALOHA) action / state row is ``[left j1..j6, left gripper, right
j1..j6, right gripper]`` (2 x (6 + 1)); ours (``cofree.vla``) is ``[left j1..j6, right
j1..j6, left gripper, right gripper]``, the gripper as the PiPER gripper joint (one finger's
travel, 0 closed .. 0.035 m open). :class:`ActionMap` converts (gripper scale and offset,
optional per-joint signs and offsets for a policy trained with another zero or direction).

Nothing here imports ``torch`` or ``lerobot`` at import time; they are imported when a
policy is run (``pip install 'cofree-py[lerobot]'``). See docs/lerobot.md.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALOHA_NAMES",
    "ALOHA_TO_COFREE",
    "COFREE_TO_ALOHA",
    "PIPER_GRIPPER_OPEN_M",
    "ActionMap",
    "BackboneZ",
    "LeRobotBridge",
    "StepResult",
    "aloha_to_cofree",
    "cofree_to_aloha",
    "estimator_z_mean",
    "joint_to_cartesian",
    "require_lerobot",
    "window",
]

#: The extra that installs what this module runs with.
INSTALL_HINT = "pip install 'cofree-py[lerobot]'"

#: PiPER gripper joint (joint7, one finger's travel) fully open, m (URDF limit 0 .. 0.035).
PIPER_GRIPPER_OPEN_M = 0.035

#: The ALOHA / LeRobot bimanual row, 2 x (6 + 1).
ALOHA_NAMES: tuple[str, ...] = (
    *(f"left_joint{i}" for i in range(1, 7)),
    "left_gripper",
    *(f"right_joint{i}" for i in range(1, 7)),
    "right_gripper",
)

#: ``ours = aloha[ALOHA_TO_COFREE]``: our row (left j1..6, right j1..6, left, right gripper)
#: from an ALOHA row (left j1..6, left gripper, right j1..6, right gripper).
ALOHA_TO_COFREE = np.array([0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12, 6, 13])
#: ``aloha = ours[COFREE_TO_ALOHA]`` (the inverse permutation).
COFREE_TO_ALOHA = np.argsort(ALOHA_TO_COFREE)

#: Gripper entries of the ALOHA row.
_ALOHA_GRIPPERS = np.array([6, 13])


def require_lerobot() -> Any:
    """Imports and returns ``torch``; raises ImportError naming the extra when torch or
    lerobot is missing."""
    try:
        import lerobot  # noqa: F401
        import torch
    except ImportError as e:
        raise ImportError(f"cofree.lerobot needs lerobot and torch ({INSTALL_HINT}): {e}") from e
    return torch


@dataclass(frozen=True)
class ActionMap:
    """How a policy's ALOHA-ordered values relate to the PiPER's.

    ``gripper_scale`` / ``gripper_offset``: PiPER gripper joint (m) = ``gripper_offset +
    gripper_scale * policy gripper``. The default maps the usual normalized gripper (0
    closed, 1 open) onto the joint's 0 .. 0.035 m; a policy trained on PiPER data in metres
    takes ``gripper_scale=1.0``. ``joint_sign`` / ``joint_offset`` (12 values, ALOHA order of
    the arm joints: left j1..j6, right j1..j6): PiPER joint (rad) = ``joint_offset +
    joint_sign * policy joint``; identity by default (a policy trained on PiPER arms).
    ``clip_gripper``: clip the mapped gripper to the joint's range (a normalized gripper
    slightly outside 0..1 is common).
    """

    gripper_scale: float = PIPER_GRIPPER_OPEN_M
    gripper_offset: float = 0.0
    joint_sign: tuple[float, ...] = (1.0,) * 12
    joint_offset: tuple[float, ...] = (0.0,) * 12
    clip_gripper: bool = True

    def __post_init__(self) -> None:
        if len(self.joint_sign) != 12 or len(self.joint_offset) != 12:
            raise ValueError("joint_sign and joint_offset take 12 values (left j1..j6, right j1..j6)")
        if not (math.isfinite(self.gripper_scale) and self.gripper_scale != 0):
            raise ValueError("gripper_scale must be finite and non-zero")

    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-entry (scale, offset) of the ALOHA row: ours-units = offset + scale * aloha."""
        scale = np.ones(14)
        offset = np.zeros(14)
        arm = np.setdiff1d(np.arange(14), _ALOHA_GRIPPERS)
        scale[arm] = self.joint_sign
        offset[arm] = self.joint_offset
        scale[_ALOHA_GRIPPERS] = self.gripper_scale
        offset[_ALOHA_GRIPPERS] = self.gripper_offset
        return scale, offset


def aloha_to_cofree(actions: Any, amap: ActionMap | None = None) -> np.ndarray:
    """(..., 14) ALOHA-ordered policy values -> (..., 14) our joint rows (rad, gripper joint
    m), float64."""
    a = np.asarray(actions, dtype=np.float64)
    if a.shape[-1:] != (14,):
        raise ValueError(f"expected ALOHA rows of 14 values (2 x (6 + 1)), got shape {a.shape}")
    amap = amap or ActionMap()
    scale, offset = amap._affine()
    out = (offset + scale * a)[..., ALOHA_TO_COFREE]
    if amap.clip_gripper:
        out[..., 12:14] = np.clip(out[..., 12:14], 0.0, PIPER_GRIPPER_OPEN_M)
    return out


def cofree_to_aloha(q: Any, amap: ActionMap | None = None) -> np.ndarray:
    """(..., 14) our joint vector (status ``q``) -> (..., 14) ALOHA-ordered policy values (the
    inverse of :func:`aloha_to_cofree`, without clipping), float64."""
    v = np.asarray(q, dtype=np.float64)
    if v.shape[-1:] != (14,):
        raise ValueError(f"expected joint vectors of 14 values, got shape {v.shape}")
    scale, offset = (amap or ActionMap())._affine()
    return (v[..., COFREE_TO_ALOHA] - offset) / scale


def window(chunk: Any, horizon: int = 16) -> np.ndarray:
    """The first ``horizon`` steps of an (S, 14) chunk (all of a shorter one). The daemon
    evaluates ``horizon`` steps (the risk model's, 16) and takes at most 32; the rest of a
    longer chunk is dropped: the next publish re-plans from the new observation (receding
    horizon), as LeRobot does with ``n_action_steps`` < ``chunk_size``."""
    from .vla import MAX_HORIZON

    a = np.asarray(chunk)
    if a.ndim != 2 or a.shape[0] < 1:
        raise ValueError(f"expected an (S, 14) chunk with S >= 1, got shape {a.shape}")
    if not 1 <= horizon <= MAX_HORIZON:
        raise ValueError(f"horizon {horizon} outside 1..{MAX_HORIZON}")
    return a[:horizon]


def joint_to_cartesian(q0: Any, chunk: Any, robot: Any = None) -> np.ndarray:
    """Cartesian rows (H, 14) (per arm, left first: dx dy dz (m, world), rx ry rz (rotation
    vector, rad, world), gripper (m)) moving the tools along the absolute joint chunk (H, 14,
    our layout) from the measured joints ``q0`` (14): step k's increment goes from the tool
    poses of step k - 1 (``q0`` for k = 0) to those of step k (``cofree.Robot.fk``);
    ``robot`` defaults to the shipped dual PiPER."""
    from . import Robot
    from .tasks.ik import increments

    robot = robot or Robot.default()
    q = np.vstack([np.asarray(q0, np.float64)[None], np.asarray(chunk, np.float64)])
    if q.shape[1] != 14:
        raise ValueError(f"expected 14 joints per row, got {q.shape[1]}")
    tcp = np.asarray(robot.fk(q))
    return increments(tcp, q[:, 12:14])


def _load_meta(estimator: str | Path | Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The risk model's metadata (``risk_estimator.json``): a mapping as is, a path read, None:
    the checkout's ``models/risk_estimator.json`` if there is one."""
    if isinstance(estimator, Mapping):
        return dict(estimator)
    if estimator is None:
        from .daemon import repo_root

        p = repo_root() / "models" / "risk_estimator.json"
        return json.loads(p.read_text()) if p.exists() else None
    p = Path(estimator)
    if p.suffix == ".onnx":
        p = p.with_suffix(".json")
    return json.loads(p.read_text())


def estimator_z_mean(estimator: str | Path | Mapping[str, Any] | None = None) -> np.ndarray:
    """The risk model's training mean of z (its standardization's ``obs_mean[:z_dim]``): the
    value its z-dropout substituted for z in training, so the model's "no visual
    information" input. ``estimator``: its metadata JSON (or the .onnx beside it), or the
    mapping; None: this checkout's ``models/risk_estimator.json``."""
    meta = _load_meta(estimator)
    if meta is None:
        raise FileNotFoundError("no risk model metadata: pass estimator= (risk_estimator.json)")
    zd = int(meta["z_dim"])
    return np.asarray(meta["standardization"]["obs_mean"][:zd], dtype=np.float32)


class BackboneZ:
    """z from a policy's vision backbone: a forward hook on ``module`` records its feature
    maps (B, C, h, w) (one per camera) in each forward; :meth:`take` average-pools them over
    space and cameras to (C,), scales the vector to unit RMS, projects it with a fixed
    Gaussian matrix W (z_dim, C) / sqrt(C) drawn from ``seed``, and squashes it: ``tanh(u)``,
    or with ``mean``/``std`` (the estimator's z statistics) ``clip(mean + std * u, -1, 1)``,
    so that z has the scale the estimator was trained on. The content is not what the
    estimator learned (it was trained on the data generator's synthetic scene code): this is
    the wiring, not a trained mapping (docs/lerobot.md).

    ``module``: the backbone (``policy.model.backbone`` for ACT, whose output is a dict with
    ``feature_map``); ``key``: the entry of a dict output to use.
    """

    def __init__(
        self,
        module: Any,
        z_dim: int,
        *,
        seed: int = 0,
        key: str = "feature_map",
        mean: Any = None,
        std: Any = None,
    ) -> None:
        if z_dim < 1:
            raise ValueError("z_dim must be positive (no z: z_source='none')")
        self.z_dim = int(z_dim)
        self.seed = int(seed)
        self.key = key
        self.mean = None if mean is None else np.asarray(mean, np.float64).reshape(-1)
        self.std = None if std is None else np.asarray(std, np.float64).reshape(-1)
        for name, v in (("mean", self.mean), ("std", self.std)):
            if v is not None and v.size != self.z_dim:
                raise ValueError(f"{name} has {v.size} values, z_dim is {self.z_dim}")
        self._w: np.ndarray | None = None
        self._maps: list[np.ndarray] = []
        self._handle = module.register_forward_hook(self._hook)

    def _hook(self, _module: Any, _inputs: Any, output: Any) -> None:
        out = output[self.key] if isinstance(output, Mapping) else output
        f = out.detach().float().cpu().numpy()
        if f.ndim == 4:
            f = f.mean(axis=(2, 3))
        self._maps.append(f.reshape(f.shape[0], -1)[0])

    def projection(self, features: int) -> np.ndarray:
        """W (z_dim, features), fixed by ``seed``."""
        if self._w is None or self._w.shape[1] != features:
            g = np.random.default_rng(self.seed)
            self._w = g.normal(0.0, 1.0 / math.sqrt(features), (self.z_dim, features))
        return self._w

    def take(self) -> np.ndarray:
        """z (z_dim,) float32 from the feature maps recorded since the last call."""
        if not self._maps:
            raise RuntimeError("the backbone ran no forward pass since the last z (no image input?)")
        f = np.mean(self._maps, axis=0).astype(np.float64)
        self._maps.clear()
        f = f / (math.sqrt(float(np.mean(f * f))) + 1e-8)
        u = self.projection(f.size) @ f
        if self.mean is not None and self.std is not None:
            z = np.clip(self.mean + self.std * u, -1.0, 1.0)
        else:
            z = np.tanh(u)
        return z.astype(np.float32)

    def close(self) -> None:
        """Removes the hook."""
        self._handle.remove()


@dataclass
class StepResult:
    """What one :meth:`LeRobotBridge.step` did."""

    seq: int
    """Sequence number of the published chunk."""
    stamp: float
    """Its stamp (``time.monotonic()``: of the status read, or of publishing; ``stamp=``)."""
    predicted: int
    """Steps the policy predicted (before windowing)."""
    joints: np.ndarray
    """(H, 14) absolute joint chunk, our layout (after mapping and windowing)."""
    published: np.ndarray
    """(H, 14) rows as published (``joints``, or its Cartesian increments)."""
    z: np.ndarray | None
    """The chunk's z (None: no z)."""
    inference_s: float
    """Seconds from the observation to the prediction's end (pre- and post-processing in)."""
    status: dict[str, Any] = field(repr=False)
    """The status the observation came from."""


def _image_tensor(torch: Any, v: Any) -> Any:
    """A camera image as a (C, H, W) float tensor in [0, 1]: a torch tensor as is, a uint8
    (H, W, C) array scaled, a float (C, H, W) or (H, W, C) array taken as [0, 1]."""
    if isinstance(v, torch.Tensor):
        return v.float()
    a = np.asarray(v)
    if a.ndim != 3:
        raise ValueError(f"an image is (H, W, C) or (C, H, W), got shape {a.shape}")
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    if a.shape[-1] in (1, 3, 4) and a.shape[0] not in (1, 3, 4):
        a = np.moveaxis(a, -1, 0)
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


class LeRobotBridge:
    """Runs a LeRobot policy on observations from the daemon's status and publishes its
    chunks (module docstring; docs/lerobot.md).

    ``policy``: a LeRobot ``PreTrainedPolicy`` (``predict_action_chunk``, ``config``).
    ``publisher`` / ``status``: a :class:`cofree.vla.ChunkPublisher` /
    :class:`cofree.vla.StatusSubscriber` (default: new ones on ``settings``, the default
    service names without it). ``mode``: ``"joint"`` (absolute joints) or ``"cartesian"``
    (tool increments, :func:`joint_to_cartesian`; the policy's actions are absolute joints in
    both). ``horizon``: steps published per chunk (16, the risk model's). ``dt``: seconds
    between the policy's action steps (its dataset's fps; 1/30 for 30 fps). ``rate_hz``: chunks
    per second in :meth:`run`.

    ``images``: ``images(status) -> {feature key: image}`` for the policy's image features
    (``(H, W, C)`` uint8 or ``(C, H, W)`` float in [0, 1], or a tensor); required when the
    policy has image inputs. ``task``: the instruction for language-conditioned policies
    (``batch["task"]``). ``preprocessor`` / ``postprocessor``: LeRobot's policy processor
    pipelines (``make_pre_post_processors``: normalization with the dataset's statistics,
    batching, device; and un-normalization); without them the observation is batched as is
    and the actions taken as they come. ``action_map``: :class:`ActionMap`.

    ``z_source``: what goes in the chunk's ``z``; it must match the daemon's risk model
    (``z_dim``; the daemon rejects any other length as ``bad_z_dim``):

    * ``"none"``: no z (``z_dim`` 0): for a daemon whose estimator takes no z (the geometric
      estimator; a learned model with ``z_dim`` 0 if one is trained);
    * ``"mean"`` (default): the risk model's training mean of z (:func:`estimator_z_mean`):
      "no visual information" as the shipped model's z-dropout saw it in training;
    * ``"backbone"``: the policy's vision backbone features projected to ``z_dim``
      (:class:`BackboneZ` on ``policy.model.backbone``, ACT's ResNet; scaled to the
      estimator's z statistics when its metadata is known); for a risk model trained on
      :class:`BackboneZ` outputs, pass that ``BackboneZ`` (same seed) instead;
    * a :class:`BackboneZ`, an array (a constant z), or a callable ``f(batch, policy) -> z``
      called after each prediction.

    ``stamp``: the chunk's stamp (when its step 0 applies): ``"observation"`` (default) the
    time the status was read, so the daemon plays the chunk in step with the observation it
    came from and skips the steps that inference latency used up (a chunk older than the
    daemon's ``pipeline.stale_after``, 0.2 s, when it arrives is rejected as ``stale``);
    ``"publish"`` the time of publishing (step 0 runs on arrival, late by the latency, as
    LeRobot's own robot loop does).

    ``estimator``: the daemon's risk model metadata (``risk_estimator.json``, its path or the
    .onnx beside it), for ``z_dim`` and the z statistics; default: this checkout's
    ``models/risk_estimator.json``. ``z_dim`` overrides it.
    """

    def __init__(
        self,
        policy: Any,
        publisher: Any = None,
        status: Any = None,
        *,
        mode: str = "joint",
        horizon: int = 16,
        dt: float = 1.0 / 30.0,
        rate_hz: float = 10.0,
        images: Callable[[dict[str, Any]], Mapping[str, Any]] | None = None,
        task: str | None = None,
        preprocessor: Callable[[Any], Any] | None = None,
        postprocessor: Callable[[Any], Any] | None = None,
        action_map: ActionMap | None = None,
        z_source: Any = "mean",
        z_dim: int | None = None,
        estimator: str | Path | Mapping[str, Any] | None = None,
        task_id: int = 0,
        stamp: str = "observation",
        device: str | None = None,
        robot: Any = None,
        settings: Any = None,
    ) -> None:
        from . import vla

        self.torch = require_lerobot()
        if mode not in vla.MODES:
            raise ValueError(f"mode {mode!r} is not one of {sorted(vla.MODES)}")
        self.policy = policy
        self.mode = mode
        if not 1 <= int(horizon) <= vla.MAX_HORIZON:
            raise ValueError(f"horizon {horizon} outside 1..{vla.MAX_HORIZON}")
        self.horizon = int(horizon)
        if not (math.isfinite(dt) and 0 < dt <= 1):
            raise ValueError(f"dt {dt} outside (0, 1] s")
        if not rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        self.dt = float(dt)
        self.rate_hz = float(rate_hz)
        self.images = images
        self.task = task
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.action_map = action_map or ActionMap()
        self.task_id = int(task_id)
        if stamp not in ("observation", "publish"):
            raise ValueError(f"stamp {stamp!r} is not 'observation' or 'publish'")
        self.stamp = stamp
        cfg = getattr(policy, "config", None)
        self.device = device or str(getattr(cfg, "device", None) or "cpu")
        self.image_keys: list[str] = list(getattr(cfg, "image_features", None) or {})
        if self.image_keys and images is None:
            raise ValueError(f"the policy takes images {self.image_keys}: pass images=callable(status)")
        action = (getattr(cfg, "output_features", None) or {}).get("action")
        if action is not None and tuple(action.shape) != (14,):
            raise ValueError(f"the policy's action is {tuple(action.shape)}, expected (14,) (2 x (6 + 1))")
        self.robot = robot
        if mode == "cartesian" and robot is None:
            from . import Robot

            self.robot = Robot.default()
        self._own: list[Any] = []
        if publisher is None:
            publisher = vla.ChunkPublisher(settings=settings) if settings else vla.ChunkPublisher()
            self._own.append(publisher)
        if status is None:
            status = vla.StatusSubscriber(settings=settings) if settings else vla.StatusSubscriber()
            self._own.append(status)
        self.publisher = publisher
        self.status = status
        self.z_dim, self._z = self._z_source(z_source, z_dim, estimator)

    def _z_source(self, src: Any, z_dim: int | None, estimator: Any) -> tuple[int, Any]:
        """(z_dim, source) with source None, a constant array, a BackboneZ or a callable."""
        need_meta = isinstance(src, str) and src in ("mean", "backbone")
        meta = _load_meta(estimator) if need_meta or (z_dim is None and estimator is not None) else None
        if z_dim is None and meta is not None:
            z_dim = int(meta["z_dim"])
        if isinstance(src, str):
            if src == "none":
                return 0, None
            if z_dim is None:
                raise ValueError(f"z_source={src!r} needs z_dim= or estimator= (risk_estimator.json)")
            if src == "mean":
                if meta is None:
                    raise ValueError("z_source='mean' needs the risk model metadata (estimator=)")
                z = estimator_z_mean(meta)
                if z.size != z_dim:
                    raise ValueError(f"the estimator's z has {z.size} values, z_dim is {z_dim}")
                return z_dim, z
            if src == "backbone":
                model = getattr(self.policy, "model", None)
                module = getattr(model, "backbone", None)
                if module is None or not self.image_keys:
                    raise ValueError(
                        "z_source='backbone' needs a policy with images and policy.model.backbone (ACT); "
                        "pass z_source=BackboneZ(module, z_dim) for another backbone"
                    )
                mean = std = None
                if meta is not None and int(meta["z_dim"]) == z_dim:
                    st = meta["standardization"]
                    mean, std = st["obs_mean"][:z_dim], st["obs_std"][:z_dim]
                return z_dim, BackboneZ(module, z_dim, mean=mean, std=std)
            raise ValueError(
                f"z_source {src!r}: 'none', 'mean', 'backbone', a BackboneZ, an array or a callable"
            )
        if isinstance(src, BackboneZ):
            return src.z_dim, src
        if callable(src):
            if z_dim is None:
                raise ValueError("a z_source callable needs z_dim= (or estimator=)")
            return int(z_dim), src
        z = np.asarray(src, np.float32).reshape(-1)
        return z.size, (z if z.size else None)

    # --- one step -------------------------------------------------------------------------

    def observation(self, status: dict[str, Any]) -> dict[str, Any]:
        """The LeRobot observation (unbatched tensors) of a status: ``observation.state`` (14,)
        in ALOHA order, the images, ``task``."""
        torch = self.torch
        q = np.asarray(status["q"], np.float64)
        if q.shape != (14,) or not np.isfinite(q).all():
            raise ValueError("the status has no joint feedback for both arms yet")
        obs: dict[str, Any] = {
            "observation.state": torch.from_numpy(cofree_to_aloha(q, self.action_map).astype(np.float32))
        }
        if self.image_keys:
            assert self.images is not None
            got = self.images(status)
            missing = [k for k in self.image_keys if k not in got]
            if missing:
                raise KeyError(f"images() returned no {missing}")
            for k in self.image_keys:
                obs[k] = _image_tensor(torch, got[k])
        if self.task is not None:
            obs["task"] = self.task
        return obs

    def _batch(self, obs: dict[str, Any]) -> dict[str, Any]:
        if self.preprocessor is not None:
            return dict(self.preprocessor(obs))
        out: dict[str, Any] = {}
        for k, v in obs.items():
            if isinstance(v, self.torch.Tensor):
                out[k] = v.unsqueeze(0).to(self.device)
            else:
                out[k] = [v] if k == "task" else v
        return out

    def predict(self, status: dict[str, Any]) -> tuple[np.ndarray, Any, np.ndarray | None]:
        """(chunk (S, 14) ALOHA order, float64, the batch, z) for a status."""
        batch = self._batch(self.observation(status))
        with self.torch.no_grad():
            actions = self.policy.predict_action_chunk(batch)
            if self.postprocessor is not None:
                actions = self.postprocessor(actions)
        a = actions.detach().float().cpu().numpy() if hasattr(actions, "detach") else np.asarray(actions)
        if a.ndim == 3:
            a = a[0]
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 14:
            raise ValueError(f"the policy predicted {a.shape}, expected (S, 14)")
        src = self._z
        if src is None:
            z = None
        elif isinstance(src, BackboneZ):
            z = src.take()
        elif callable(src):
            z = np.asarray(src(batch, self.policy), np.float32).reshape(-1)
        else:
            z = src
        if z is not None and z.size != self.z_dim:
            raise ValueError(f"z has {z.size} values, z_dim is {self.z_dim}")
        return a.astype(np.float64), batch, z

    def step(self, timeout: float = 0.2) -> StepResult | None:
        """One status -> policy -> chunk -> publish; None when no status (with feedback of both
        arms) arrived within ``timeout`` s."""
        s = self.status.wait(timeout)
        if s is None or not np.isfinite(np.asarray(s["q"], np.float64)).all():
            return None
        t_obs = time.monotonic()
        aloha, _batch, z = self.predict(s)
        joints = window(aloha_to_cofree(aloha, self.action_map), self.horizon)
        rows = joint_to_cartesian(s["q"], joints, self.robot) if self.mode == "cartesian" else joints
        t_pub = time.monotonic()
        inference = t_pub - t_obs
        stamp = t_obs if self.stamp == "observation" else t_pub
        seq = self.publisher.publish(rows, mode=self.mode, dt=self.dt, z=z, stamp=stamp, task_id=self.task_id)
        return StepResult(
            seq=int(seq),
            stamp=stamp,
            predicted=int(aloha.shape[0]),
            joints=joints,
            published=np.asarray(rows),
            z=z,
            inference_s=inference,
            status=s,
        )

    def warm_up(self, timeout: float = 2.0) -> bool:
        """One prediction that is not published (the first forward pass of a torch model is
        several times slower than the next); False when no status came within ``timeout``."""
        s = self.status.wait(timeout)
        if s is None or not np.isfinite(np.asarray(s["q"], np.float64)).all():
            return False
        self.predict(s)
        return True

    def run(
        self,
        duration: float,
        on_step: Callable[[StepResult], None] | None = None,
        reset: bool = True,
        warm_up: bool = True,
    ) -> list[StepResult]:
        """Steps at ``rate_hz`` for ``duration`` s (``policy.reset()`` first when ``reset``, one
        unpublished prediction when ``warm_up``); the results of the steps that published."""
        if reset and hasattr(self.policy, "reset"):
            self.policy.reset()
        if warm_up:
            self.warm_up()
        period = 1.0 / self.rate_hz
        out: list[StepResult] = []
        end = time.monotonic() + duration
        next_t = time.monotonic()
        while time.monotonic() < end:
            r = self.step(timeout=min(0.2, max(0.0, end - time.monotonic())))
            if r is not None:
                out.append(r)
                if on_step is not None:
                    on_step(r)
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, max(0.0, end - time.monotonic())))
            else:
                next_t = time.monotonic()
        return out

    def close(self) -> None:
        """Removes the backbone hook and closes the ports this bridge opened."""
        if isinstance(self._z, BackboneZ):
            self._z.close()
        for port in self._own:
            port.close()
        self._own.clear()

    def __enter__(self) -> LeRobotBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
