"""The MuJoCo contact judge (`MujocoJudge`) and its swept verdict (`SweptVerdict`); see
`closed_loop.mujoco_world`."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import cofree

from .mujoco_model import (
    _DISTMAX,
    _MESH_OWNER,
    _TRAVEL,
    ARMS,
    NEAR,
    OBJECT_SHAPES,
    RESOLUTION,
    _compiled,
    _Joint,
    _mj_size,
    _quat,
    link_of,
)

__all__ = ["SweptVerdict", "MujocoJudge"]


@dataclass
class SweptVerdict:
    """The judge's verdict on one swept motion."""

    #: Some judged pair at distance <= 0 at some substep.
    contact: bool
    #: The first contacting pair (our link / object names), or None.
    pair: tuple[str, str] | None
    #: Smallest signed distance (m) of the judged pairs over the substeps where it is below
    #: the judge's `near` (at the first contact, its distance); else the smallest distance
    #: computed, an upper bound >= `near`.
    min_dist: float
    #: The closest pair (at `min_dist`), or None without judged pairs.
    closest: tuple[str, str] | None
    #: Substep intervals the motion was cut into.
    substeps: int
    #: Geom distances computed (`mj_geomDistance` calls).
    evaluations: int


class MujocoJudge:
    """MuJoCo's contact verdict on the dual PiPER's vendor meshes and the held objects (see
    the module docstring).

    `base_offsets`: per arm the mounting calibration offset (4x4; the base link sits at
    ``nominal mount @ offset``, as `cofree.Robot.set_base_offset` defines it); `meshes`: the
    STL directory (default `mesh_dir()`); `resolution`: the largest motion (m) of any point
    between substeps; `hull`: what MuJoCo collides, "parts" (default: the convex hulls of
    the `mesh_parts` decomposition of every mesh; the whole-mesh hull is their bounding
    volume) or "mesh" (one convex hull per vendor mesh); `primitives`: also load our
    collision primitives, so that `distances(..., geoms="primitives")` measures our model
    with MuJoCo (comparisons); `near`: the distance (m) below which a check's minimum is
    exact."""

    def __init__(
        self,
        base_offsets: dict[str, np.ndarray] | None = None,
        meshes: Path | str | None = None,
        resolution: float = RESOLUTION,
        hull: str = "parts",
        primitives: bool = False,
        near: float = NEAR,
    ):
        if hull not in ("parts", "mesh"):
            raise ValueError(f"hull: expected parts or mesh, got {hull!r}")
        self.hull = hull
        template, joints = _compiled(
            None if meshes is None else str(meshes), bool(primitives), hull == "parts"
        )
        self.model = copy.deepcopy(template)
        self.data = mujoco.MjData(self.model)
        self.resolution = float(resolution)
        self.near = float(near)
        m = self.model
        self._joints = {j.name: j for j in joints}
        names = cofree.Robot.default().joint_names
        self.joint_names = list(names)
        dof_of = {n: i for i, n in enumerate(names)}
        # qpos address, driving dof, multiplier, offset of every MuJoCo joint
        qadr, qdof, qmul, qoff = [], [], [], []
        for jid in range(m.njnt):
            jn = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid)
            j = self._joints[jn]
            src, mul, off = j.mimic if j.mimic is not None else (jn, 1.0, 0.0)
            if src not in dof_of:
                raise ValueError(f"MuJoCo joint {jn}: no cofree degree of freedom {src}")
            qadr.append(int(m.jnt_qposadr[jid]))
            qdof.append(dof_of[src])
            qmul.append(mul)
            qoff.append(off)
        self._qadr, self._qdof = np.array(qadr), np.array(qdof)
        self._qmul, self._qoff = np.array(qmul), np.array(qoff)
        self.body_id = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(m.nbody)}
        self.body_id["world"] = 0
        # nominal mounts, then the offsets
        self._mount = {}
        for arm in ARMS:
            b = self.body_id[f"{arm}_base_link"]
            t = np.eye(4)
            t[:3, 3] = m.body_pos[b]
            rm = np.zeros(9)
            mujoco.mju_quat2Mat(rm, m.body_quat[b])
            t[:3, :3] = rm.reshape(3, 3)
            self._mount[arm] = t
        self.base_offsets = {arm: np.eye(4) for arm in ARMS}
        for arm, off in (base_offsets or {}).items():
            self.set_base_offset(arm, off)
        # whole-mesh geoms by our link name, their parts, our primitives, the object geoms
        self.link_geoms: dict[str, list[int]] = {}
        self.prim_geoms: dict[str, list[int]] = {}
        self.parts: dict[int, np.ndarray] = {}
        self._obj_geom: dict[str, dict[str, int]] = {arm: {} for arm in ARMS}
        part_of: dict[str, list[int]] = {}
        for g in range(m.ngeom):
            gn = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if gn.startswith("prim:"):
                self.prim_geoms.setdefault(link_of(gn[len("prim:") :]), []).append(g)
                continue
            owner, stem = gn.split("/", 1)
            if owner.endswith("_object"):
                self._obj_geom[owner[: -len("_object")]][stem] = g
                continue
            if ":" in stem:
                part_of.setdefault(f"{owner}/{stem.split(':', 1)[0]}", []).append(g)
                continue
            arm = owner.split("_", 1)[0]
            key = f"{arm}_{_MESH_OWNER[stem]}" if stem in _MESH_OWNER else owner
            self.link_geoms.setdefault(key, []).append(g)
        for whole, gs in part_of.items():
            self.parts[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, whole)] = np.array(gs, int)
        self._obj_body = {arm: self.body_id[f"{arm}_object"] for arm in ARMS}
        self._tcp_body = {arm: self.body_id[f"{arm}_tcp"] for arm in ARMS}
        # finger links: the links a prismatic joint moves
        self.finger_links = {
            arm: {j.child for j in joints if j.kind == "prismatic" and j.child.startswith(f"{arm}_")}
            for arm in ARMS
        }
        self._reach_tables(joints)
        self.attachments: dict[str, Any] = dict.fromkeys(ARMS)
        self._obj_active: dict[str, int | None] = dict.fromkeys(ARMS)
        self.pairs: list[tuple[str, str]] = []
        empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
        self._tables = {"mesh": empty, "primitives": empty}
        self._masks: dict[tuple, np.ndarray] = {}
        self._evals = 0

    # -- configuration ----------------------------------------------------------------------

    def set_base_offset(self, arm: str, offset: np.ndarray) -> None:
        """Sets `arm`'s mounting calibration offset (4x4): its base at ``mount @ offset``."""
        t = self._mount[arm] @ np.asarray(offset, float)
        b = self.body_id[f"{arm}_base_link"]
        self.model.body_pos[b] = t[:3, 3]
        self.model.body_quat[b] = _quat(t[:3, :3])
        self.base_offsets[arm] = np.asarray(offset, float).copy()

    def set_attachments(self, att: dict[str, Any], pairs: list[tuple[str, str]]) -> None:
        """Sets the held objects `att` (per arm (shape, size as `cofree.Robot.attach` takes it,
        4x4 pose in the tool frame) or None, as `cofree.tasks.ObjectTracker.attachments`
        gives them) and the judged body pairs `pairs` (`cofree.Robot.pairs` of the robot that
        carries them)."""
        m = self.model
        for arm in ARMS:
            a = att.get(arm)
            self.attachments[arm] = None if a is None else (a[0], tuple(a[1]), np.asarray(a[2], float))
            if a is None:
                self._obj_active[arm] = None
                continue
            shape = a[0]
            if shape not in OBJECT_SHAPES:
                raise ValueError(f"{arm} object: shape {shape!r} is not one of {OBJECT_SHAPES}")
            g = self._obj_geom[arm][shape]
            size, rb = _mj_size(shape, a[1])
            m.geom_size[g] = size
            m.geom_rbound[g] = rb
            m.geom_aabb[g] = [0.0, 0.0, 0.0, *(size if shape == "box" else [rb, rb, rb])]
            self._obj_active[arm] = g
        links = set()
        for a, b in pairs:
            la, lb = link_of(a), link_of(b)
            links.add((la, lb) if la < lb else (lb, la))
        self.pairs = sorted(links)
        self._tables = {}
        for which, geoms in (("mesh", self.link_geoms), ("primitives", self.prim_geoms)):
            g1, g2, pid = [], [], []
            for i, (a, b) in enumerate(self.pairs):
                for ga in self._geoms(a, geoms):
                    for gb in self._geoms(b, geoms):
                        g1.append(ga)
                        g2.append(gb)
                        pid.append(i)
            self._tables[which] = (np.array(g1, int), np.array(g2, int), np.array(pid, int))
        self._masks = {}

    def _geoms(self, name: str, links: dict[str, list[int]]) -> list[int]:
        if name.endswith("_object"):
            g = self._obj_active[name[: -len("_object")]]
            return [] if g is None else [g]
        return links.get(name, [])

    # -- kinematics -------------------------------------------------------------------------

    def _reach_tables(self, joints: tuple[_Joint, ...]) -> None:
        """Per geom, the cofree dofs that move it and a bound (m per rad or m per m) on how far
        each moves any point of the geom: the joint-to-link-frame path length plus the
        geom's offset and bounding sphere (for the objects: plus the attachment's, at run
        time)."""
        m = self.model
        by_child = {j.child: j for j in joints}
        dof_of = {n: i for i, n in enumerate(self.joint_names)}
        ndof = len(self.joint_names)

        def chain(link: str) -> list[tuple[int, float, bool]]:
            """(dof, path length from that joint to `link`'s frame, prismatic) along the path
            from `link` to the root."""
            out: list[tuple[int, float, bool]] = []
            path = 0.0
            cur = link
            while cur in by_child:
                j = by_child[cur]
                if j.kind in ("revolute", "continuous", "prismatic"):
                    src = j.mimic[0] if j.mimic is not None else j.name
                    out.append((dof_of[src], path, j.kind == "prismatic"))
                    if j.kind == "prismatic":
                        path += _TRAVEL
                path += float(np.linalg.norm(j.origin[:3, 3]))
                cur = j.parent
            return out

        # per geom and dof: (m of motion per unit of the dof) = path + geom radius, or 1 for
        # a prismatic dof (times |multiplier|, 1 on the PiPER)
        self._reach = np.zeros((m.ngeom, ndof))
        self._obj_path: dict[str, list[tuple[int, float, bool]]] = {}
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
            if name.endswith("_object"):
                continue
            r = float(np.linalg.norm(m.geom_pos[g])) + float(m.geom_rbound[g])
            for dof, path, slide in chain(name):
                self._reach[g, dof] = max(self._reach[g, dof], 1.0 if slide else path + r)
        for arm in ARMS:
            self._obj_path[arm] = chain(f"{arm}_tcp")

    def _object_reach(self) -> np.ndarray:
        """`_reach` with the rows of the held objects' geoms filled in."""
        reach = self._reach.copy()
        for arm in ARMS:
            g = self._obj_active[arm]
            a = self.attachments[arm]
            if g is None or a is None:
                continue
            r = float(np.linalg.norm(a[2][:3, 3])) + float(self.model.geom_rbound[g])
            for dof, path, slide in self._obj_path[arm]:
                reach[g, dof] = max(reach[g, dof], 1.0 if slide else path + r)
        return reach

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's qpos of cofree's joint vector `q` (dof,) (the mimic joint from its source)."""
        qp = np.zeros(self.model.nq)
        qp[self._qadr] = self._qmul * np.asarray(q, float)[self._qdof] + self._qoff
        return qp

    def _pose(self, q: np.ndarray) -> None:
        """Kinematics at `q`, with the held objects posed in their holders' tool frames."""
        m, d = self.model, self.data
        d.qpos[:] = self.qpos(q)
        mujoco.mj_kinematics(m, d)
        moved = False
        for arm in ARMS:
            a = self.attachments[arm]
            if a is None:
                continue
            b = self._tcp_body[arm]
            t = np.eye(4)
            t[:3, :3] = d.xmat[b].reshape(3, 3)
            t[:3, 3] = d.xpos[b]
            w = t @ a[2]
            mid = int(m.body_mocapid[self._obj_body[arm]])
            d.mocap_pos[mid] = w[:3, 3]
            d.mocap_quat[mid] = _quat(w[:3, :3])
            moved = True
        if moved:
            mujoco.mj_kinematics(m, d)

    def frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World poses (4x4) of every URDF link (and ``world``) at `q` (dof,), by link name."""
        self._pose(q)
        out = {}
        for name, b in self.body_id.items():
            if name.endswith("_object"):
                continue
            t = np.eye(4)
            t[:3, :3] = self.data.xmat[b].reshape(3, 3)
            t[:3, 3] = self.data.xpos[b]
            out[name] = t
        return out

    # -- distances --------------------------------------------------------------------------

    def _judged(self, closing: tuple[bool, bool], which: str = "mesh") -> np.ndarray:
        """Mask of the geom pairs of table `which` judged under the allowed-contact rule
        `closing`."""
        key = (bool(closing[0]), bool(closing[1]), which)
        if key not in self._masks:
            pid = self._tables[which][2]
            keep = np.ones(len(pid), bool)
            for k, arm in enumerate(ARMS):
                if not key[k]:
                    continue
                other = f"{ARMS[1 - k]}_object"
                for i, (a, b) in enumerate(self.pairs):
                    fa, fb = a in self.finger_links[arm], b in self.finger_links[arm]
                    if (fa and b == other) or (fb and a == other):
                        keep[pid == i] = False
            self._masks[key] = keep
        return self._masks[key]

    def _refined(self, ga: int, gb: int, whole: float, below: float) -> float:
        """The distance of geoms `ga` and `gb` on their parts (`hull="parts"`), given their
        whole-hull distance `whole` (a lower bound): exact where it is below `below`, else a
        lower bound >= `below` (part pairs whose bounding spheres lie that far apart are not
        computed)."""
        pa, pb = self.parts.get(ga), self.parts.get(gb)
        if pa is None and pb is None:
            return whole
        pa = np.array([ga]) if pa is None else pa
        pb = np.array([gb]) if pb is None else pb
        m, d = self.model, self.data
        gap = (
            np.linalg.norm(d.geom_xpos[pa][:, None] - d.geom_xpos[pb][None], axis=2)
            - m.geom_rbound[pa][:, None]
            - m.geom_rbound[pb][None]
        ).ravel()
        best = rest = math.inf
        for idx in np.argsort(gap):
            if gap[idx] >= min(best, below):
                rest = float(gap[idx])  # a lower bound of every part pair not computed
                break
            i, j = divmod(int(idx), len(pb))
            dist = float(mujoco.mj_geomDistance(m, d, int(pa[i]), int(pb[j]), _DISTMAX, None))
            self._evals += 1
            best = min(best, dist)
            if best <= 0.0:
                break
        return max(min(best, rest), whole)

    def _distance(self, ga: int, gb: int, below: float) -> float:
        """Signed distance of geoms `ga`, `gb` in the judge's geometry (capped at 0.25 m;
        parts refined only where the whole hulls are closer than `below`)."""
        dist = float(mujoco.mj_geomDistance(self.model, self.data, ga, gb, _DISTMAX, None))
        self._evals += 1
        if self.hull == "parts" and dist < below:
            dist = self._refined(ga, gb, dist, below)
        return dist

    def distances(
        self, q: np.ndarray, closing: tuple[bool, bool] = (False, False), geoms: str = "judge"
    ) -> dict[tuple[str, str], float]:
        """Signed distance (m) of every judged pair at configuration `q` (dof,): the minimum
        over its geom pairs, capped at 0.25 m. `geoms`: "judge" (the judge's geometry, see
        `hull`), "hull" (the whole-mesh hulls) or "primitives" (our collision model; needs
        ``primitives=True``)."""
        if geoms == "primitives" and not self.prim_geoms:
            raise ValueError("distances(geoms='primitives') needs MujocoJudge(primitives=True)")
        if geoms not in ("judge", "hull", "primitives"):
            raise ValueError(f"geoms: expected judge, hull or primitives, got {geoms!r}")
        self._pose(q)
        table = "primitives" if geoms == "primitives" else "mesh"
        g1, g2, pid = self._tables[table]
        keep = self._judged(closing, table)
        out: dict[tuple[str, str], float] = {}
        for a, b, i in zip(g1[keep], g2[keep], pid[keep]):
            if geoms == "judge":
                dist = self._distance(int(a), int(b), _DISTMAX)
            else:
                dist = float(mujoco.mj_geomDistance(self.model, self.data, int(a), int(b), _DISTMAX, None))
            out[self.pairs[i]] = min(out.get(self.pairs[i], math.inf), dist)
        return out

    def substeps(self, q_prev: np.ndarray, q_next: np.ndarray) -> int:
        """Substep intervals for the straight joint motion `q_prev` -> `q_next` such that no
        point of an arm or held object moves more than `resolution` within one."""
        dq = np.abs(np.asarray(q_next, float) - np.asarray(q_prev, float))
        disp = self._object_reach() @ dq
        return max(1, math.ceil(float(disp.max()) / self.resolution))

    def check(
        self,
        q_prev: np.ndarray,
        q_next: np.ndarray,
        closing: tuple[bool, bool] = (False, False),
    ) -> SweptVerdict:
        """The swept verdict on the straight joint motion `q_prev` -> `q_next` (dof,) under the
        allowed-contact rule `closing` (per arm: its gripper closes, so its finger links may
        touch the other arm's object): contact when some judged pair's signed distance is
        <= 0 at some substep (both ends included)."""
        q0 = np.asarray(q_prev, float)
        q1 = np.asarray(q_next, float)
        g1, g2, pid = self._tables["mesh"]
        keep = self._judged(closing)
        g1, g2, pid = g1[keep], g2[keep], pid[keep]
        self._evals = 0
        if len(pid) == 0:
            return SweptVerdict(False, None, math.inf, None, 0, 0)
        m, d = self.model, self.data
        reach = self._object_reach()
        dq = np.abs(q1 - q0)
        n = max(1, math.ceil(float((reach @ dq).max()) / self.resolution))
        # how far the two geoms of each pair may move towards each other per substep
        move = reach @ (dq / n)
        step = move[g1] + move[g2]
        rsum = m.geom_rbound[g1] + m.geom_rbound[g2]
        lb = np.full(len(pid), -math.inf)
        best, best_i = math.inf, -1
        for k in range(n + 1):
            self._pose(q0 + (k / n) * (q1 - q0))
            lb -= step
            np.maximum(lb, np.linalg.norm(d.geom_xpos[g1] - d.geom_xpos[g2], axis=1) - rsum, out=lb)
            todo = np.flatnonzero(lb < min(best, self.near))
            for i in todo[np.argsort(lb[todo])]:
                if lb[i] >= min(best, self.near):
                    continue
                dist = self._distance(int(g1[i]), int(g2[i]), min(best, self.near))
                lb[i] = dist
                if dist < best:
                    best, best_i = dist, int(i)
                if dist <= 0.0:
                    pair = self.pairs[pid[i]]
                    return SweptVerdict(True, pair, dist, pair, n, self._evals)
        closest = self.pairs[pid[best_i]] if best_i >= 0 else None
        return SweptVerdict(False, None, best, closest, n, self._evals)
