"""Type stubs of the native core. Units: m, rad, s (``d_min_mm`` in mm)."""

from os import PathLike
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str
#: A jaw closes when its target lies this far (m) below its opening (docs/contact.md).
CLOSING_M: float

def shipped_model_texts() -> tuple[str, str]:
    """The shipped dual-PiPER URDF and SRDF as text."""

def candidate_actions(
    robot: Robot,
    actions: ArrayLike,
    seq: int,
    k: int = 0,
    mode: str = "cartesian",
    horizon: int = 16,
    candidates: int = 16,
    jitter: dict[str, Any] | None = None,
) -> tuple[NDArray[np.float64], list[tuple[str, int | None]]]:
    """The candidates the control step builds from a chunk at step `k`: actions
    (n, horizon, width) and each one's source (kind, index)."""

class Robot:
    """Dual-arm robot model with collision checking."""

    def __init__(
        self,
        urdf: str | PathLike[str],
        srdf: str | PathLike[str] | None = None,
        left: tuple[str, str] | None = None,
        right: tuple[str, str] | None = None,
        margin: float = 0.0,
    ) -> None:
        """Load a URDF (+ SRDF). `left`/`right` = (base_link, tip_link); default from the
        SRDF's `left_arm`/`right_arm` chains. `margin` (m) inflates every body."""
    @staticmethod
    def default(margin: float = 0.0) -> Robot:
        """The shipped dual AgileX PiPER."""
    @property
    def dof(self) -> int:
        """Arm joints (left, right) then gripper joints."""
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower position limits (rad or m), shape (dof,)."""
    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper position limits (rad or m), shape (dof,)."""
    @property
    def velocity(self) -> NDArray[np.float64]:
        """Velocity limits (rad/s or m/s), shape (dof,)."""
    @property
    def margin(self) -> float:
        """Inflation margin (m)."""
    @property
    def body_names(self) -> list[str]: ...
    @property
    def pairs(self) -> list[tuple[str, str]]:
        """Enabled body pairs."""
    @property
    def link_names(self) -> list[str]: ...
    def chunk_width(self, mode: str) -> int:
        """Row width of a chunk in `mode` ("joint" or "cartesian")."""
    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """(dof,) or (N, dof) -> (N, 2, 4, 4) end-effector poses, left first (m)."""
    def link_poses(self, q: ArrayLike) -> NDArray[np.float64]:
        """(dof,) or (N, dof) -> (N, links, 4, 4) world poses of every link."""
    def min_distance(self, q: ArrayLike, threads: int | None = None) -> NDArray[np.float64]:
        """(dof,) or (N, dof) -> (N,) signed minimum distance (m); negative = penetration."""
    def clearance(self, q: ArrayLike) -> dict[str, Any]:
        """Closest pair: `distance` (N,) m, `pair` list of (body, body), `witness` (N, 2, 3) m,
        `normal` (N, 3)."""
    def attach(self, arm: str, shape: str, size: ArrayLike | str, pose: ArrayLike | None = None) -> None:
        """Attach a box/sphere/cylinder/capsule (size in m) or mesh (a path) to `arm`'s tool
        frame at the 4x4 `pose`."""
    def detach(self, arm: str) -> None: ...
    def set_base_offset(self, arm: str, pose: ArrayLike) -> None:
        """Mounting calibration offset (4x4) of `arm`'s base."""
    def label(
        self,
        q0: ArrayLike,
        chunks: ArrayLike,
        mode: str = "joint",
        dt: float = 1.0 / 30.0,
        threads: int | None = None,
        sweep_resolution: float = 2e-4,
        enforce_velocity: bool = True,
        contact: str | tuple[bool, bool] | None = None,
    ) -> dict[str, Any]:
        """Horizon labels: `collision`, `contact`, `feasible` (N,) bool; `d_min_mm` (N,) mm;
        `ttc_s` (N,) s (= H*dt without contact); `step_min_dist` (N, H) m; `joint_traj`
        (N, H, dof); `first_pair` list of (body, body) or None. `contact`: the allowed-contact
        model, "chunk" (default: from each chunk's jaw targets), "none", or (left, right)."""
    def copy(self) -> Robot: ...

class Pipeline:
    """The daemon's control step with the geometric or the learned risk estimator."""

    def __init__(
        self,
        robot: Robot,
        config: dict[str, Any] | None = None,
        variant: str | None = None,
        model: str | None = None,
        runtime: str | None = None,
        model_thresholds: bool = True,
    ) -> None:
        """`config`: dict of PipelineConfig fields (defaults otherwise); `variant`: one of
        "vanilla", "gate_only", "gate_recovery", "gate_recovery_refinement",
        "full_no_hysteresis", "full". `model`: an ONNX estimator (e.g.
        models/risk_estimator.onnx) instead of the geometric risk; `runtime`: the ONNX
        Runtime library (default: ORT_DYLIB_PATH, else the installed onnxruntime package);
        `model_thresholds`: use the model's calibrated tau_up / tau_down unless `config`
        sets gate.default."""
    @property
    def config(self) -> dict[str, Any]: ...
    def step(
        self,
        t: float,
        q: ArrayLike,
        chunk: dict[str, Any] | None = None,
        hold: str | None = None,
        contact: tuple[bool, bool] | None = None,
        objects: tuple[Any, Any] | None = None,
        joined: bool = False,
    ) -> dict[str, Any]:
        """One cycle at time `t` (s) with measured joints `q` (dof,). `chunk`: a newly arrived
        chunk {seq, stamp (s), actions (H, W) or (beams, H, W), mode, dt (s), task_id, z}.
        `contact`: the intended contacts (left, right), None: from the chunk's jaws.
        `objects`: the objects held this cycle, (left, right), each None or (shape, size,
        pose) as `Robot.attach` takes them; None keeps the model's own. `joined`: the two are
        the two grasps of one object, or a cap on its pen (their pair is not checked).
        Returns {"command": (dof,) joint targets or None, "decision": the decision record}."""

class RiskModel:
    """The learned estimator as the daemon runs it (Rust, ort, one intra-op thread)."""

    def __init__(
        self,
        onnx_path: str,
        runtime: str | None = None,
        metadata: str | None = None,
        threads: int = 1,
        robot: Robot | None = None,
    ) -> None:
        """Loads and checks the model (hash against its metadata JSON, graph signature,
        self-test against the export-time outputs). Raises ValueError / FileNotFoundError."""
    @property
    def metadata(self) -> dict[str, Any]: ...
    @property
    def thresholds(self) -> tuple[float, float]:
        """(tau_up, tau_down) chosen on the calibration split."""
    def predict(
        self, q: ArrayLike, grippers: ArrayLike, z: ArrayLike, chunks: ArrayLike
    ) -> dict[str, NDArray[np.float64]]:
        """`q` (dof,) or (12,), `grippers` (2,) jaw joints (m), `z` (z_dim,), `chunks`
        (N, H, 14) or (H, 14) -> {"risk", "d_min_mm", "ttc_s"}: (N,) arrays."""

class _PiperModule:
    """``cofree._native.piper``: the PiPER CAN frame codec (``cofree-piper``)."""

    def encode_joint_targets(self, q_rad: list[float] | tuple[float, ...]) -> list[tuple[int, bytes]]: ...
    def encode_gripper(
        self, opening_m: float, effort_nm: float, enable: bool = True
    ) -> list[tuple[int, bytes]]: ...
    def encode_motion_ctrl2(
        self, ctrl_mode: int, move_mode: int, speed_pct: int, mit: int = 0, install: int = 0
    ) -> list[tuple[int, bytes]]: ...
    def encode_enable(self, motor: int, enable: bool) -> list[tuple[int, bytes]]: ...
    def encode_emergency_stop(self, code_: int) -> list[tuple[int, bytes]]: ...
    def decode(self, can_id: int, data: bytes) -> dict[str, Any]: ...

piper: _PiperModule

class _WireModule:
    """``cofree._native.wire``: the chunk and status wire format (``cofree-wire``) as data."""

    def constants(self) -> dict[str, Any]:
        """Wire constants by name (``CHUNK_MAGIC``, ``STATUS_VERSION``, ``FLAG_HOLD``, ...)."""
    def payload_layout(self, name: str) -> dict[str, Any]:
        """``"chunk"``, ``"status"`` or ``"objects"``: ``{type_name, size, align, fields: [{name, scalar, dims,
        offset}]}``."""
    def gate_states(self) -> list[str]: ...
    def reasons(self) -> list[str]: ...
    def rejections(self) -> list[str]: ...
    def latency_stats(self) -> list[str]: ...

wire: _WireModule
