"""The VLA side of the `cofreed` IPC: publish action chunks, read the daemon's status.

The policy process publishes short-horizon action chunks (~10 Hz) over iceoryx2 shared
memory; `cofreed` validates them and runs its 30 Hz control loop; it publishes a status every
cycle. Its structures, constants and code tables come from the Rust wire format
(``crates/cofree-wire``, through the native module), so the iceoryx2 type names, sizes and
alignments are the daemon's by construction (checked at import); it uses the ``iceoryx2`` PyPI
package (0.10.0)::

    from cofree.vla import ChunkPublisher, StatusSubscriber
    pub = ChunkPublisher()                      # "cofree/chunks" + "cofree/chunks/notify"
    status = StatusSubscriber()                 # "cofree/status" + "cofree/status/notify"
    seq = pub.publish(actions, mode="joint", dt=1 / 30, z=embedding)   # actions: (H, 14) or (B, H, 14)
    s = status.wait(0.1)                        # dict or None

The iceoryx2 plumbing (`IpcSettings`, opening the services) is in `cofree.ipc`.

Stamps are ``time.monotonic()`` (CLOCK_MONOTONIC, the daemon's clock) of the time at which
step 0 applies (a stamp ahead of the daemon's clock, within its ``future_tolerance_s``, is
taken as the time of arrival). Each :class:`ChunkPublisher` draws a random non-zero
``session`` id; sequence numbers count up by one within a session (by default from
``time.monotonic_ns()`` at creation). The daemon's sequence rules (``cofree-wire`` crate docs,
README "Chunk protocol"): it follows one stream (session + last accepted seq); a chunk of
another session is refused (``foreign_session``) until the stream has been quiet for
``stale_after``, then it takes over; within the stream seq must increase
(``replayed_seq``) by at most ``max_seq_jump`` (``seq_jump``, not adopted); once the last
accepted chunk is older than ``stale_after`` any valid chunk re-baselines the stream. So a
restarted publisher moves the arms again within ``stale_after``.

``CofreeActionChunk`` (:class:`ChunkPayload`, 23608 bytes, alignment 8)

======  =====  ==========  ===============  =================================================
offset  size   field       type             meaning
======  =====  ==========  ===============  =================================================
0       4      magic       u32              ``CHUNK_MAGIC`` (b"CFCH" little-endian)
4       4      version     u32              ``PROTOCOL_VERSION`` (1)
8       8      seq         u64              sequence number, +1 per chunk within a session
16      8      stamp       f64              s, CLOCK_MONOTONIC, when step 0 applies
24      4      task_id     u32              task id
28      4      mode        u32              0 = Cartesian increments, 1 = absolute joints
32      4      horizon     u32              steps per beam, 1..32
36      4      beams       u32              1..4, beam 0 nominal
40      4      dt          f32              s between steps, (0, 1]
44      4      width       u32              14
48      7168   actions     f32[4][32][14]   [beam][step][value]; beams x horizon rows read
7216    4      z_dim       u32              length of z (must match the risk model's)
7220    4      session     u32              publisher session id (random, non-zero; 0 none)
7224    16384  z           f32[4096]        visual embedding; z_dim values read
======  =====  ==========  ===============  =================================================

A Cartesian row is, per arm (left first), ``dx dy dz`` (m, world), ``rx ry rz`` (rotation
vector, rad, world), ``gripper`` (m); a joint row the 14-joint vector (left j1..j6, right
j1..j6, left gripper, right gripper).

``CofreeStatus`` (:class:`StatusPayload`, 440 bytes, alignment 8)

======  ====  ===============  =========  =================================================
offset  size  field            type       meaning
======  ====  ===============  =========  =================================================
0       4     magic            u32        ``STATUS_MAGIC`` (b"CFST" little-endian)
4       4     version          u32        ``STATUS_VERSION`` (4)
8       8     cycle            u64        control cycle
16      8     stamp            f64        s, CLOCK_MONOTONIC, when the cycle started
24      4     state            u32        index in ``GATE_STATES``
28      4     reason           u32        index in ``REASONS``
32      4     risk             f32        risk of the chosen candidate
36      4     clearance_m      f32        signed clearance (m), NaN unknown
40      4     alpha            f32        velocity scale
44      4     flags            u32        bit 0 hold, bit 1 fault, bit 2 shadow, bit 3 feedback lost
48      8     last_seq         u64        last accepted chunk (2**64 - 1: none yet)
56      8     chunks_rejected  u64        chunks rejected so far
64      8     overruns         u64        overrun control cycles so far
72      8     chunks_skipped   u64        valid chunks superseded before use
80      4     last_rejection   u32        1 + index in ``REJECTIONS`` of the newest, 0 none
84      4     session          u32        session id of the stream (last accepted chunk's)
88      112   q                f64[14]    measured joints the cycle's step used: left j1..j6,
                                          right j1..j6 (rad), left, right gripper joint (m)
200     16    feedback_stamp   f64[2]     s, CLOCK_MONOTONIC, per arm: when that feedback
                                          was received (``stamp - feedback_age_s``)
216     16    feedback_age_s   f64[2]     s, per arm: its age when the cycle sampled it
232     8     chunks_received  u64        chunks taken so far (accepted + skipped + rejected)
240     8     chunks_accepted  u64        chunks handed to the control step so far
248     8     chunks_lost      u64        gaps in the stream's seq (lost before validation)
256     128   rejected_by_     u64[16]    rejections so far per index in ``REJECTIONS``
              reason
384     8     chunks_dropped   u64        chunks notified but never taken (overwritten in
                                          the daemon's subscriber buffer)
392     16    step_time_ms     f32[4]     step compute time so far (ms): p50, p99, p99.9,
                                          max; NaN before the first (refreshed ~1/s)
408     16    publish_to_can_  f32[4]     chunk publish stamp to the last CAN frame of its
              ms                          first command (ms), same statistics
424     16    period_error_ms  f32[4]     start lateness of timer-driven cycles (ms), same
======  ====  ===============  =========  =================================================

``CofreeHeldObjects`` (:class:`ObjectsPayload`, 112 bytes, alignment 8), on
``cofree/objects``: what each gripper holds (:class:`ObjectsPublisher`)

======  ====  ========  ==========  ======================================================
offset  size  field     type        meaning
======  ====  ========  ==========  ======================================================
0       4     magic     u32         ``OBJECTS_MAGIC`` (b"CFOB" little-endian)
4       4     version   u32         ``OBJECTS_VERSION`` (1)
8       8     seq       u64         sequence number, increasing within a session
16      8     stamp     f64         s, CLOCK_MONOTONIC, the time it describes
24      4     session   u32         publisher session id (random, non-zero; 0 none)
28      4     flags     u32         bit 0 ``OBJECTS_FLAG_JOINED``: the two objects are the
                                    two grasps of one object, or a cap still on its pen
                                    (their pair is not checked)
32      8     kind      u32[2]      per arm (left, right): ``OBJECT_KINDS`` code, 0 nothing
40      24    size      f32[2][3]   box (x, y, z) full extents; sphere (r); cylinder,
                                    capsule (r, length), m
64      48    pose      f32[2][6]   pose in the tool frame: x y z (m), rotation vector (rad)
======  ====  ========  ==========  ======================================================

``q`` is the joint vector of :class:`cofree.Robot` (``Robot.fk(q)`` gives the measured tool
poses; a gripper joint is half the jaw opening). An arm that has sent no feedback yet has NaN
in its seven entries and its stamp, and an infinite age; an arm whose feedback is lost
(older than the daemon's ``driver.feedback_timeout_s``) keeps its last values with their
true age and sets the feedback-lost flag (the daemon then holds).
"""

from __future__ import annotations

import ctypes
import math
import secrets
import time
from collections.abc import Callable, Iterator
from typing import Any, TypedDict, TypeVar, Unpack

import numpy as np

from ._native import wire as _wire
from .ipc import IpcSettings, event_service, import_iceoryx2, open_node, pubsub_service
from .tasks.se3 import log_so3

__all__ = [
    "ACTION_WIDTH",
    "CHUNK_MAGIC",
    "GATE_STATES",
    "MAX_BEAMS",
    "MAX_HORIZON",
    "MAX_Z_DIM",
    "PROTOCOL_VERSION",
    "REASONS",
    "REJECTIONS",
    "REJECTION_SLOTS",
    "STATUS_DOF",
    "STATUS_MAGIC",
    "STATUS_VERSION",
    "ChunkOptions",
    "ChunkPayload",
    "ChunkPublisher",
    "IpcSettings",
    "StatusPayload",
    "StatusSubscriber",
    "status_to_dict",
    "LATENCY_STATS",
    "OBJECTS_MAGIC",
    "OBJECTS_VERSION",
    "OBJECTS_FLAG_JOINED",
    "OBJECT_KINDS",
    "ObjectsPayload",
    "ObjectsPublisher",
]

_C = _wire.constants()

CHUNK_MAGIC: int = _C["CHUNK_MAGIC"]
"""``ChunkPayload.magic``."""
STATUS_MAGIC: int = _C["STATUS_MAGIC"]
"""``StatusPayload.magic``."""
PROTOCOL_VERSION: int = _C["PROTOCOL_VERSION"]
"""Version of the chunk payload (``ChunkPayload.version``)."""
STATUS_VERSION: int = _C["STATUS_VERSION"]
"""Version of the status payload (``StatusPayload.version``; 2 added ``q``,
``feedback_stamp`` and ``feedback_age_s``; 3 the chunk counters and ``session``)."""
REJECTION_SLOTS: int = _C["REJECTION_SLOTS"]
"""Entries of ``StatusPayload.rejected_by_reason``."""
STATUS_DOF: int = _C["STATUS_DOF"]
"""Entries of ``StatusPayload.q``."""
MAX_BEAMS: int = _C["MAX_BEAMS"]
"""Most beams per chunk (nominal + alternatives)."""
MAX_HORIZON: int = _C["MAX_HORIZON"]
"""Most steps per beam."""
ACTION_WIDTH: int = _C["ACTION_WIDTH"]
"""Values per step."""
MAX_Z_DIM: int = _C["MAX_Z_DIM"]
"""Largest embedding."""
NO_SEQ: int = _C["NO_SEQ"]
"""``StatusPayload.last_seq`` when no chunk is in use."""
MODES: dict[str, int] = {"cartesian": _C["MODE_CARTESIAN"], "joint": _C["MODE_JOINT"]}
"""``ChunkPayload.mode`` codes."""

GATE_STATES: list[str] = _wire.gate_states()
"""Gate state names by status code (``cofree_core::gate::GateState``)."""
REASONS: list[str] = _wire.reasons()
"""Decision reason names by status code (``cofree_core::gate::Reason``)."""
REJECTIONS: list[str] = _wire.rejections()
"""Chunk rejection codes; ``StatusPayload.last_rejection`` is 1 + the index (0: none)."""
LATENCY_STATS: list[str] = _wire.latency_stats()
"""The statistics of each latency array of the status (``step_time_ms``, ...), in order."""

FLAG_HOLD: int = _C["FLAG_HOLD"]
"""Status flag: the arms hold position."""
FLAG_FAULT: int = _C["FLAG_FAULT"]
"""Status flag: a fault."""
FLAG_SHADOW: int = _C["FLAG_SHADOW"]
"""Status flag: shadow mode."""
FLAG_FEEDBACK_LOST: int = _C["FLAG_FEEDBACK_LOST"]
"""Status flag: an arm's joint feedback is lost or missing (its ``q`` entries are the last
received values, or NaN before the first)."""
FLAG_LOG_DEGRADED: int = _C["FLAG_LOG_DEGRADED"]
"""Status flag: the MCAP log cannot be written (full or failing disk); control goes on."""

OBJECTS_MAGIC: int = _C["OBJECTS_MAGIC"]
"""``ObjectsPayload.magic``."""
OBJECTS_VERSION: int = _C["OBJECTS_VERSION"]
"""Version of the held-object declaration (``ObjectsPayload.version``)."""
OBJECTS_FLAG_JOINED: int = _C["OBJECTS_FLAG_JOINED"]
"""``ObjectsPayload.flags``: the two held objects are the two grasps of one object (or a cap
still on the pen the other gripper holds)."""
OBJECT_KINDS: dict[str, int] = {
    "box": _C["OBJECT_BOX"],
    "sphere": _C["OBJECT_SPHERE"],
    "cylinder": _C["OBJECT_CYLINDER"],
    "capsule": _C["OBJECT_CAPSULE"],
}
"""``ObjectsPayload.kind`` codes (0: the gripper holds nothing)."""
MAX_OBJECT_EXTENT_M: float = _C["MAX_OBJECT_EXTENT_M"]
"""Largest held-object dimension and tool-frame offset (m)."""

_T = TypeVar("_T")

_CTYPES = {"u32": ctypes.c_uint32, "u64": ctypes.c_uint64, "f32": ctypes.c_float, "f64": ctypes.c_double}


def _fields(payload: str) -> list[tuple[str, Any]]:
    """``ctypes`` fields of a payload from the native layout table (the Rust struct's)."""
    out = []
    for f in _wire.payload_layout(payload)["fields"]:
        t: Any = _CTYPES[f["scalar"]]
        for d in reversed(f["dims"]):
            t = t * d
        out.append((f["name"], t))
    return out


def _check(cls: Any, payload: str) -> None:
    """The structure is the Rust one: size, alignment and every offset (else the services
    cannot match)."""
    lay = _wire.payload_layout(payload)
    if (ctypes.sizeof(cls), ctypes.alignment(cls)) != (lay["size"], lay["align"]):
        raise ImportError(f"{cls.__name__}: ctypes layout differs from the Rust payload")
    for f in lay["fields"]:
        if getattr(cls, f["name"]).offset != f["offset"]:
            raise ImportError(f"{cls.__name__}.{f['name']}: offset differs from the Rust payload")


class ChunkPayload(ctypes.Structure):
    """``CofreeActionChunk``: one action chunk (layout: the module docstring)."""

    _fields_ = _fields("chunk")

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name (the Rust ``#[type_name]``)."""
        return _wire.payload_layout("chunk")["type_name"]


class StatusPayload(ctypes.Structure):
    """``CofreeStatus``: the daemon's status (layout: the module docstring)."""

    _fields_ = _fields("status")

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name (the Rust ``#[type_name]``)."""
        return _wire.payload_layout("status")["type_name"]


class ObjectsPayload(ctypes.Structure):
    """``CofreeHeldObjects``: a held-object declaration (layout: the module docstring)."""

    _fields_ = _fields("objects")

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name (the Rust ``#[type_name]``)."""
        return _wire.payload_layout("objects")["type_name"]


_check(ChunkPayload, "chunk")
_check(StatusPayload, "status")
_check(ObjectsPayload, "objects")


def _fill(
    p: ChunkPayload,
    actions: Any,
    *,
    seq: int,
    stamp: float,
    session: int = 0,
    task_id: int,
    mode: str,
    dt: float,
    z: Any,
    beams: Any,
    check: bool,
) -> None:
    """Validates the arguments and writes every field of `p` (unused rows are zeroed)."""
    a = np.asarray(actions, dtype=np.float32)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[2] != ACTION_WIDTH:
        raise ValueError(
            f"actions must be (H, {ACTION_WIDTH}) or (B, H, {ACTION_WIDTH}), got {np.shape(actions)}"
        )
    if beams is not None:
        b = np.asarray(beams, dtype=np.float32)
        if b.ndim == 2:
            b = b[None]
        if b.ndim != 3 or b.shape[1:] != a.shape[1:]:
            raise ValueError(
                f"beams must be (K, {a.shape[1]}, {ACTION_WIDTH}) like the nominal actions, got {np.shape(beams)}"
            )
        a = np.concatenate([a, b])
    n_beams, horizon = a.shape[0], a.shape[1]
    if not 1 <= n_beams <= MAX_BEAMS:
        raise ValueError(f"{n_beams} beams outside 1..{MAX_BEAMS}")
    if not 1 <= horizon <= MAX_HORIZON:
        raise ValueError(f"horizon {horizon} outside 1..{MAX_HORIZON}")
    zz = np.zeros(0, np.float32) if z is None else np.asarray(z, dtype=np.float32).reshape(-1)
    if zz.size > MAX_Z_DIM:
        raise ValueError(f"z has {zz.size} values, at most {MAX_Z_DIM}")
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not one of {sorted(MODES)}")
    if check:
        if not np.isfinite(a).all():
            raise ValueError("actions contain non-finite values")
        if not np.isfinite(zz).all():
            raise ValueError("z contains non-finite values")
        if not (math.isfinite(dt) and 0 < dt <= 1):
            raise ValueError(f"dt {dt} outside (0, 1] s")
        if not math.isfinite(stamp):
            raise ValueError(f"stamp {stamp} not finite")
    ctypes.memset(ctypes.addressof(p), 0, ctypes.sizeof(ChunkPayload))
    p.magic = CHUNK_MAGIC
    p.version = PROTOCOL_VERSION
    p.seq = seq
    p.stamp = stamp
    p.task_id = task_id
    p.mode = MODES[mode]
    p.horizon = horizon
    p.beams = n_beams
    p.dt = dt
    p.width = ACTION_WIDTH
    np.ctypeslib.as_array(p.actions)[:n_beams, :horizon, :] = a
    p.z_dim = zz.size
    p.session = session
    np.ctypeslib.as_array(p.z)[: zz.size] = zz


class ChunkOptions(TypedDict, total=False):
    """The keyword arguments of :meth:`ChunkPublisher.publish` and
    :meth:`ChunkPublisher.make_payload` (defaults in brackets)."""

    #: The chunk's sequence number [the publisher's next one].
    seq: int | None
    #: ``time.monotonic()`` at which step 0 applies [now].
    stamp: float | None
    #: The task id [0].
    task_id: int
    #: ``"cartesian"`` (end-effector increments) or ``"joint"`` (absolute joints) [cartesian].
    mode: str
    #: Seconds between steps [1/30].
    dt: float
    #: The visual embedding (1-D, <= 4096 values; the daemon checks its size against the risk
    #: model's) [none].
    z: Any
    #: Optional (K, H, 14) alternatives appended after ``actions`` (B + K <= 4) [none].
    beams: Any
    #: Raise ``ValueError`` on non-finite values here instead of letting the daemon reject the
    #: chunk (tests turn it off) [True].
    check: bool


def _session(session: int | None) -> int:
    """A publisher's session id: `session`, or a random non-zero 32-bit number."""
    if session is None:
        session = secrets.randbelow(2**32 - 1) + 1
    if not 0 <= int(session) < 2**32:
        raise ValueError(f"session {session} outside 0..2**32-1")
    return int(session)


class _Publisher:
    """What both publishers share: the session id, the iceoryx2 node, a publish-subscribe
    service of `payload` and its publisher, and the sequence numbers."""

    def __init__(
        self,
        settings: IpcSettings,
        service: str,
        payload: type,
        history: int,
        buffer: int,
        first_seq: int | None,
        session: int | None,
    ) -> None:
        self.session = _session(session)
        """The session id written into every message."""
        self.settings = settings
        self._iox = import_iceoryx2()
        self._node = open_node(self._iox, settings.node_name)
        self._service = pubsub_service(self._iox, self._node, service, payload, history, buffer, settings)
        self._publisher = self._service.publisher_builder().create()
        self.next_seq = time.monotonic_ns() if first_seq is None else int(first_seq)
        """Sequence number of the next message sent without ``seq``."""

    def _take_seq(self, seq: int | None) -> int:
        if seq is None:
            seq = self.next_seq
        seq = int(seq)
        self.next_seq = max(self.next_seq, seq + 1)
        return seq


class ChunkPublisher(_Publisher):
    """Publishes action chunks to ``cofreed`` (and notifies its event service after each).

    ``service`` names the chunk service; the event service is ``{service}/notify`` unless
    ``settings`` says otherwise. The first sequence number is ``time.monotonic_ns()`` at
    creation unless ``first_seq`` is given. ``session``: the publisher session id written
    into every chunk (default: a random non-zero 32-bit number; 0 is the session-less
    behaviour of older publishers).
    """

    def __init__(
        self,
        service: str = "cofree/chunks",
        *,
        event: str | None = None,
        settings: IpcSettings | None = None,
        first_seq: int | None = None,
        session: int | None = None,
    ) -> None:
        s = settings or IpcSettings(chunk_service=service, chunk_event=event or f"{service}/notify")
        super().__init__(
            s, s.chunk_service, ChunkPayload, s.chunk_history, s.subscriber_buffer, first_seq, session
        )
        self._events = event_service(self._iox, self._node, s.chunk_event, s)
        self._notifier = self._events.notifier_builder().create()

    def _chunk_args(
        self, *, seq=None, stamp=None, task_id=0, mode="cartesian", dt=1 / 30, z=None, beams=None, check=True
    ) -> dict[str, Any]:
        """The arguments of `_fill` for the next chunk (the defaults of `ChunkOptions`); takes
        its sequence number."""
        return {
            "seq": self._take_seq(seq),
            "stamp": time.monotonic() if stamp is None else float(stamp),
            "session": self.session,
            "task_id": task_id,
            "mode": mode,
            "dt": float(dt),
            "z": z,
            "beams": beams,
            "check": check,
        }

    def make_payload(self, actions: Any, **options: Unpack[ChunkOptions]) -> ChunkPayload:
        """A filled :class:`ChunkPayload` (arguments as :meth:`publish`) to inspect, alter
        and :meth:`send`; takes a sequence number like :meth:`publish`."""
        p = ChunkPayload()
        _fill(p, actions, **self._chunk_args(**options))
        return p

    def send(self, payload: ChunkPayload) -> int:
        """Sends a copy of ``payload`` as it is (no checks) and notifies; returns the number
        of subscribers reached."""
        n = self._publisher.send_copy(payload)
        self._notifier.notify()
        return int(n)

    def publish(self, actions: Any, **options: Unpack[ChunkOptions]) -> int:
        """Publishes one chunk, written straight into shared memory; returns its sequence number.

        ``actions``: (H, 14) nominal beam or (B, H, 14) all beams (beam 0 nominal), H <= 32.
        ``options``: see :class:`ChunkOptions`.
        """
        args = self._chunk_args(**options)
        sample = self._publisher.loan_uninit()
        try:
            _fill(ChunkPayload.from_address(sample.payload_ptr), actions, **args)
        except BaseException:
            sample.delete()
            raise
        sample.assume_init().send()
        self._notifier.notify()
        return args["seq"]

    def close(self) -> None:
        """Releases the ports (also done when garbage collected)."""
        _release(self, ("_notifier", "_publisher"))

    def __enter__(self) -> ChunkPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: What a gripper holds: None, or (shape, size, pose) as ``cofree.Robot.attach`` takes them
#: (``pose``: 4x4 transform in the tool frame, or None for the identity).
HeldObject = tuple[str, Any, Any] | tuple[str, Any] | None

#: Declarations a newly connected subscriber gets (the daemon's ``OBJECTS_HISTORY``).
OBJECTS_HISTORY = 1
#: Declarations a subscriber buffers (the daemon's ``OBJECTS_BUFFER``).
OBJECTS_BUFFER = 4


def _fill_object(p: ObjectsPayload, k: int, held: HeldObject) -> None:
    if held is None:
        return
    shape, size = held[0], np.atleast_1d(np.asarray(held[1], float))
    pose = np.eye(4) if len(held) < 3 or held[2] is None else np.asarray(held[2], float)
    if shape not in OBJECT_KINDS:
        raise ValueError(f"shape {shape!r} is not one of {sorted(OBJECT_KINDS)}")
    need = {"box": 3, "sphere": 1, "cylinder": 2, "capsule": 2}[shape]
    if size.shape != (need,):
        raise ValueError(f"a {shape} takes {need} size values, got {size.shape}")
    if not (np.isfinite(size).all() and (size > 0).all() and (size <= MAX_OBJECT_EXTENT_M).all()):
        raise ValueError(f"size {size.tolist()} outside (0, {MAX_OBJECT_EXTENT_M}] m")
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError("pose: expected a finite 4x4 transform")
    r = pose[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise ValueError("pose: the 3x3 block is not a rotation matrix")
    if np.abs(pose[:3, 3]).max() > MAX_OBJECT_EXTENT_M:
        raise ValueError(f"pose: offset {pose[:3, 3].tolist()} beyond {MAX_OBJECT_EXTENT_M} m")
    p.kind[k] = OBJECT_KINDS[shape]
    for j, v in enumerate(size):
        p.size[k][j] = float(v)
    for j, v in enumerate(np.concatenate([pose[:3, 3], log_so3(r)])):
        p.pose[k][j] = float(v)


class ObjectsPublisher(_Publisher):
    """Declares to ``cofreed`` what each gripper holds (``cofree/objects``): the objects its
    collision model attaches to the tool frames, for the geometric checks, the swept-motion
    check and the recovery barriers. A declaration stays in force until the next one; send
    it again with every chunk (a daemon that starts later learns it from the next send). A
    declaration the daemon refuses holds the arms until a valid one arrives.

    ``service`` names the objects service (default ``{prefix}/objects`` of ``settings``).
    ``session``: as :class:`ChunkPublisher` (random non-zero by default)::

        objects = ObjectsPublisher()
        objects.publish(left=("cylinder", (0.03, 0.12), pose_in_tool), right=None)
    """

    def __init__(
        self,
        service: str | None = None,
        *,
        settings: IpcSettings | None = None,
        first_seq: int | None = None,
        session: int | None = None,
    ) -> None:
        s = settings or IpcSettings()
        self.service = service or s.objects_service
        """The objects service's name."""
        super().__init__(s, self.service, ObjectsPayload, OBJECTS_HISTORY, OBJECTS_BUFFER, first_seq, session)

    def make_payload(
        self,
        left: HeldObject = None,
        right: HeldObject = None,
        *,
        joined: bool = False,
        seq: int | None = None,
        stamp: float | None = None,
    ) -> ObjectsPayload:
        """A filled :class:`ObjectsPayload` (arguments as :meth:`publish`) to inspect, alter
        and :meth:`send`; takes a sequence number."""
        if joined and (left is None or right is None):
            raise ValueError("joined needs an object in both grippers")
        p = ObjectsPayload()
        for k, held in enumerate((left, right)):
            _fill_object(p, k, held)
        p.magic = OBJECTS_MAGIC
        p.version = OBJECTS_VERSION
        p.seq = self._take_seq(seq)
        p.stamp = time.monotonic() if stamp is None else float(stamp)
        p.session = self.session
        p.flags = OBJECTS_FLAG_JOINED if joined else 0
        return p

    def send(self, payload: ObjectsPayload) -> int:
        """Sends a copy of ``payload`` as it is (no checks); returns the subscribers reached."""
        return int(self._publisher.send_copy(payload))

    def publish(
        self,
        left: HeldObject = None,
        right: HeldObject = None,
        *,
        joined: bool = False,
        seq: int | None = None,
        stamp: float | None = None,
    ) -> int:
        """Declares what the left and right gripper hold (None: nothing; else ``(shape,
        size, pose)`` as ``cofree.Robot.attach`` takes them, the pose in the tool frame).
        ``joined``: the two are the two grasps of one object (a tool in mid hand-over) or a
        cap still on the pen the other gripper holds, so the daemon does not check them
        against each other. Returns the sequence number."""
        p = self.make_payload(left, right, joined=joined, seq=seq, stamp=stamp)
        self.send(p)
        return int(p.seq)

    def close(self) -> None:
        """Releases the port (also done when garbage collected)."""
        _release(self, ("_publisher",))

    def __enter__(self) -> ObjectsPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def status_to_dict(s: StatusPayload) -> dict[str, Any]:
    """A status as a plain dict (names for the codes, ``None`` for "no chunk"; ``q`` a (14,)
    float64 array, NaN for an arm without feedback yet; ``feedback_stamp`` and
    ``feedback_age_s`` (left, right) tuples; ``latency_ms`` the daemon's latency percentiles
    so far, e.g. ``latency_ms["step_time"]["p99"]``, NaN before the first measurement)."""
    return {
        "cycle": int(s.cycle),
        "stamp": float(s.stamp),
        "state": GATE_STATES[s.state] if s.state < len(GATE_STATES) else f"unknown({s.state})",
        "state_code": int(s.state),
        "reason": REASONS[s.reason] if s.reason < len(REASONS) else f"unknown({s.reason})",
        "reason_code": int(s.reason),
        "risk": float(s.risk),
        "clearance_m": float(s.clearance_m),
        "alpha": float(s.alpha),
        "flags": int(s.flags),
        "hold": bool(s.flags & FLAG_HOLD),
        "fault": bool(s.flags & FLAG_FAULT),
        "shadow": bool(s.flags & FLAG_SHADOW),
        "feedback_lost": bool(s.flags & FLAG_FEEDBACK_LOST),
        "log_degraded": bool(s.flags & FLAG_LOG_DEGRADED),
        "last_seq": None if s.last_seq == NO_SEQ else int(s.last_seq),
        "session": int(s.session),
        "chunks_received": int(s.chunks_received),
        "chunks_accepted": int(s.chunks_accepted),
        "chunks_lost": int(s.chunks_lost),
        "chunks_dropped": int(s.chunks_dropped),
        "latency_ms": {
            name: dict(zip(LATENCY_STATS, (float(v) for v in getattr(s, f"{name}_ms"))))
            for name in ("step_time", "publish_to_can", "period_error")
        },
        "rejected_by_reason": {
            REJECTIONS[i]: int(n) for i, n in enumerate(s.rejected_by_reason[: len(REJECTIONS)]) if n
        },
        "chunks_rejected": int(s.chunks_rejected),
        "overruns": int(s.overruns),
        "chunks_skipped": int(s.chunks_skipped),
        "last_rejection": (
            REJECTIONS[s.last_rejection - 1] if 1 <= s.last_rejection <= len(REJECTIONS) else None
        ),
        "q": np.array(s.q[:], dtype=np.float64),
        "feedback_stamp": (float(s.feedback_stamp[0]), float(s.feedback_stamp[1])),
        "feedback_age_s": (float(s.feedback_age_s[0]), float(s.feedback_age_s[1])),
        "magic_ok": s.magic == STATUS_MAGIC and s.version == STATUS_VERSION,
    }


def _release(owner: Any, ports: tuple[str, ...]) -> None:
    """Deletes the iceoryx2 ports named `ports` of `owner` (once; later calls do nothing)."""
    for port in ports:
        obj = owner.__dict__.pop(port, None)
        if obj is not None:
            obj.delete()


class StatusSubscriber:
    """Reads the daemon's status (published every control cycle)."""

    def __init__(
        self, service: str = "cofree/status", *, event: str | None = None, settings: IpcSettings | None = None
    ) -> None:
        iox = import_iceoryx2()
        self._iox = iox
        s = settings or IpcSettings(status_service=service, status_event=event or f"{service}/notify")
        self.settings = s
        self._node = open_node(iox, s.node_name)
        self._service = pubsub_service(
            iox, self._node, s.status_service, StatusPayload, s.status_history, s.status_buffer, s
        )
        self._subscriber = self._service.subscriber_builder().buffer_size(s.status_buffer).create()
        self._events = event_service(iox, self._node, s.status_event, s)
        self._listener = self._events.listener_builder().create()

    def _drain(self) -> Iterator[StatusPayload]:
        """Every buffered status as a copy of the struct, oldest first, without blocking."""
        self._listener.try_wait()
        while True:
            sample = self._subscriber.receive()
            if sample is None:
                return
            s = StatusPayload.from_buffer_copy(sample.payload().contents)
            sample.delete()
            yield s

    def _wait(self, poll: Callable[[], _T], timeout: float) -> _T:
        """Calls `poll` until it returns something truthy or ``timeout`` (s) passes; its last
        result."""
        deadline = time.monotonic() + timeout
        while True:
            got = poll()
            if got:
                return got
            left = deadline - time.monotonic()
            if left <= 0:
                return got
            self._listener.timed_wait(self._iox.Duration.from_secs_f64(left))

    def receive_raw(self) -> StatusPayload | None:
        """The newest buffered status as a copy of the struct, without blocking."""
        newest = None
        for s in self._drain():
            newest = s
        return newest

    def receive(self) -> dict[str, Any] | None:
        """The newest buffered status (:func:`status_to_dict`), without blocking."""
        s = self.receive_raw()
        return None if s is None else status_to_dict(s)

    def receive_all(self) -> list[dict[str, Any]]:
        """Every buffered status, oldest first (:func:`status_to_dict`), without blocking. The
        subscriber buffers ``status_buffer`` statuses; a reader that falls further behind
        sees gaps in ``cycle``."""
        return [status_to_dict(s) for s in self._drain()]

    def wait_all(self, timeout: float) -> list[dict[str, Any]]:
        """Blocks until a status arrives or ``timeout`` (s) passes; every buffered status,
        oldest first (empty on timeout)."""
        return self._wait(self.receive_all, timeout)

    def wait(self, timeout: float) -> dict[str, Any] | None:
        """Blocks until a status arrives or ``timeout`` (s) passes; the newest or ``None``."""
        return self._wait(self.receive, timeout)

    def close(self) -> None:
        """Releases the ports (also done when garbage collected)."""
        _release(self, ("_listener", "_subscriber"))

    def __enter__(self) -> StatusSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
