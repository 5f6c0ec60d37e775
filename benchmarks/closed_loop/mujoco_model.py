"""The MuJoCo judge's model: settings, URDF parsing, the MJCF text of the dual PiPER on its
vendor meshes (`build_mjcf`), our collision primitives (`primitives_of`) and how far the
meshes stick out of them (`protrusion`)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import cofree

from .mujoco_mesh import MAX_PARTS, PART_SIZE, mesh_parts, read_stl

__all__ = [
    "MESH_DIRS",
    "RESOLUTION",
    "NEAR",
    "OBJECT_SHAPES",
    "ARMS",
    "mesh_dir",
    "build_mjcf",
    "link_of",
    "mujoco_version",
    "describe",
    "primitives_of",
    "protrusion",
]

REPO = Path(__file__).resolve().parents[2]
#: Where the vendor STL meshes are looked for, in order.
MESH_DIRS = (REPO / "urdf" / "meshes", Path("/work/shared/piper_meshes"))
#: Largest motion (m) of any point between two substeps of a swept check.
RESOLUTION = 1e-3
#: Distance (m) below which a swept check's minimum distance is exact (farther pairs are
#: computed only as often as needed to prove them apart).
NEAR = 0.002
#: MuJoCo primitives of the held objects (the shapes `cofree.Robot.attach` takes).
OBJECT_SHAPES = ("box", "sphere", "cylinder", "capsule")
#: The arms, in cofree's order.
ARMS = ("left", "right")
#: Mesh -> the link whose collision body stands for it in our model (`collision_fit.json`).
_MESH_OWNER = {"link6": "gripper_base"}
#: Distance cap (m) of `mujoco.mj_geomDistance` (a pair farther apart reads as this).
_DISTMAX = 0.25
#: Bound (m) on a finger's travel along its prismatic joint (0.035 m on the PiPER).
_TRAVEL = 0.05


def mujoco_version() -> str:
    """The MuJoCo version the judge runs on."""
    return str(mujoco.__version__)


def describe() -> dict[str, Any]:
    """The judge's settings, for a benchmark's metadata."""
    return {
        "engine": f"mujoco {mujoco_version()}",
        "meshes": str(mesh_dir()),
        "hull": "parts",
        "part_size_m": PART_SIZE,
        "max_parts": MAX_PARTS,
        "resolution_m": RESOLUTION,
        "near_m": NEAR,
    }


def mesh_dir() -> Path:
    """The first directory of `MESH_DIRS` that holds the vendor meshes."""
    for d in MESH_DIRS:
        if (d / "link1.STL").is_file():
            return d
    raise FileNotFoundError(f"no PiPER meshes in {', '.join(map(str, MESH_DIRS))}")


def link_of(body: str) -> str:
    """Our link (or object) name of a cofree body name: ``left_link2#1`` -> ``left_link2``."""
    return body.split("#", 1)[0]


# -- transforms -----------------------------------------------------------------------------


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed x, y, z axes) -> rotation matrix."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(el: ET.Element | None) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin>`` (identity when absent)."""
    t = np.eye(4)
    if el is None:
        return t
    t[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    t[:3, :3] = _rpy(*[float(v) for v in el.get("rpy", "0 0 0").split()])
    return t


def _quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z)."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, float).ravel())
    return q


def _fmt(v: Any) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


# -- the model ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    mimic: tuple[str, float, float] | None


def _parse_urdf(urdf: str) -> tuple[dict[str, list[tuple[str, np.ndarray]]], list[_Joint]]:
    """Per link its visual meshes (file stem, link -> mesh transform), and the joints."""
    root = ET.fromstring(urdf)
    meshes: dict[str, list[tuple[str, np.ndarray]]] = {}
    for link in root.findall("link"):
        out = []
        for vis in link.findall("visual"):
            m = vis.find("geometry/mesh")
            if m is not None:
                out.append((Path(m.get("filename", "")).stem, _origin(vis.find("origin"))))
        meshes[link.get("name", "")] = out
    joints = _parse_joints(root)
    return meshes, joints


def primitives_of(urdf: str | None = None) -> dict[str, list[tuple[str, tuple[float, ...], np.ndarray]]]:
    """Our collision model of the URDF (default: the shipped one): per link its
    ``<collision>`` primitives as (shape, size as `cofree.Robot.attach` takes it, 4x4 link ->
    shape transform), in the order cofree numbers them (``link``, ``link#1``, ...)."""
    root = ET.fromstring(urdf if urdf is not None else cofree.shipped_model_texts()[0])
    out: dict[str, list[tuple[str, tuple[float, ...], np.ndarray]]] = {}
    for link in root.findall("link"):
        prims = []
        for col in link.findall("collision"):
            geo = col.find("geometry")
            el = None if geo is None else next(iter(geo), None)
            if el is None:
                continue
            if el.tag == "box":
                size = tuple(float(v) for v in el.get("size", "0 0 0").split())
            elif el.tag == "sphere":
                size = (float(el.get("radius", "0")),)
            elif el.tag in ("cylinder", "capsule"):
                size = (float(el.get("radius", "0")), float(el.get("length", "0")))
            else:
                raise ValueError(f"link {link.get('name')}: collision {el.tag} is not a primitive")
            prims.append((el.tag, size, _origin(col.find("origin"))))
        if prims:
            out[link.get("name", "")] = prims
    return out


def _parse_joints(root: ET.Element) -> list[_Joint]:
    joints = []
    for j in root.findall("joint"):
        ax = j.find("axis")
        mim = j.find("mimic")
        joints.append(
            _Joint(
                j.get("name", ""),
                j.get("type", "fixed"),
                j.find("parent").get("link", ""),  # type: ignore[union-attr]
                j.find("child").get("link", ""),  # type: ignore[union-attr]
                _origin(j.find("origin")),
                np.array([float(v) for v in (ax.get("xyz", "1 0 0") if ax is not None else "1 0 0").split()]),
                None
                if mim is None
                else (
                    mim.get("joint", ""),
                    float(mim.get("multiplier", "1")),
                    float(mim.get("offset", "0")),
                ),
            )
        )
    return joints


def _mj_size(shape: str, size: tuple[float, ...] | list[float]) -> tuple[list[float], float]:
    """MuJoCo's size triple of a primitive given as `cofree.Robot.attach` takes it (box full
    extents, sphere (r,), cylinder / capsule (r, length along z; a capsule's between its cap
    centres)), and its bounding radius."""
    v = [float(x) for x in size]
    if shape == "box":
        half = [v[0] / 2.0, v[1] / 2.0, v[2] / 2.0]
        return half, float(np.linalg.norm(half))
    if shape == "sphere":
        return [v[0], 0.0, 0.0], v[0]
    if shape == "cylinder":
        return [v[0], v[1] / 2.0, 0.0], math.hypot(v[0], v[1] / 2.0)
    if shape == "capsule":
        return [v[0], v[1] / 2.0, 0.0], v[0] + v[1] / 2.0
    raise ValueError(f"shape {shape!r} is not one of {OBJECT_SHAPES}")


def build_mjcf(
    urdf: str | None = None, meshes: Path | None = None, primitives: bool = False, parts: bool = True
) -> str:
    """The MJCF text of the judge's model from `urdf` (default: the shipped dual PiPER) with
    the STL meshes of `meshes` (default `mesh_dir()`): a body per link nested along the
    joints (hinge / slide / fixed), a mesh geom per visual mesh (named ``<link>/<mesh>``),
    and a mocap body ``<arm>_object`` per arm with one geom of every `OBJECT_SHAPES`
    (``<arm>_object/<shape>``; sizes are set at run time). `primitives` adds our collision
    primitives (`primitives_of`) as geoms ``prim:<cofree body name>`` in group 1, for
    comparisons. `parts` adds the `mesh_parts` decomposition of every mesh as geoms
    ``<link>/<mesh>:<k>`` in group 2 (the whole-mesh geom stays, as their bounding volume).
    Collisions are off in the physics options; the judge only calls
    `mujoco.mj_geomDistance`."""
    urdf = urdf if urdf is not None else cofree.shipped_model_texts()[0]
    mdir = Path(meshes) if meshes is not None else mesh_dir()
    link_meshes, joints = _parse_urdf(urdf)
    prims = primitives_of(urdf) if primitives else {}
    children: dict[str, list[_Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    stems = sorted({s for ms in link_meshes.values() for s, _ in ms})
    split = {s: mesh_parts(read_stl(mdir / f"{s}.STL")) for s in stems} if parts else {}
    lines = [
        '<mujoco model="piper_dual_judge">',
        f'  <compiler angle="radian" meshdir="{mdir}" inertiafromgeom="false" autolimits="true"/>',
        '  <option><flag contact="disable" gravity="disable" constraint="disable"/></option>',
        "  <asset>",
        *[f'    <mesh name="{s}" file="{s}.STL" inertia="shell"/>' for s in stems],
        *[
            f'    <mesh name="{s}:{k}" vertex="{_fmt(v)}" inertia="shell"/>'
            for s in stems
            for k, v in enumerate(split.get(s, []))
        ],
        "  </asset>",
        "  <worldbody>",
    ]

    def body(j: _Joint, depth: int) -> None:
        ind = "  " * depth
        pos, quat = j.origin[:3, 3], _quat(j.origin[:3, :3])
        lines.append(f'{ind}<body name="{j.child}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
        lines.append(f'{ind}  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>')
        if j.kind in ("revolute", "continuous", "prismatic"):
            kind = "slide" if j.kind == "prismatic" else "hinge"
            ax = j.axis / np.linalg.norm(j.axis)
            lines.append(f'{ind}  <joint name="{j.name}" type="{kind}" axis="{_fmt(ax)}" limited="false"/>')
        for stem, tf in link_meshes.get(j.child, []):
            lines.append(
                f'{ind}  <geom name="{j.child}/{stem}" type="mesh" mesh="{stem}" '
                f'pos="{_fmt(tf[:3, 3])}" quat="{_fmt(_quat(tf[:3, :3]))}" contype="1" conaffinity="1"/>'
            )
            for k in range(len(split.get(stem, []))):
                lines.append(
                    f'{ind}  <geom name="{j.child}/{stem}:{k}" type="mesh" mesh="{stem}:{k}" '
                    f'pos="{_fmt(tf[:3, 3])}" quat="{_fmt(_quat(tf[:3, :3]))}" group="2" '
                    'contype="1" conaffinity="1"/>'
                )
        for k, (shape, size, tf) in enumerate(prims.get(j.child, [])):
            name = j.child if k == 0 else f"{j.child}#{k}"
            lines.append(
                f'{ind}  <geom name="prim:{name}" type="{shape}" size="{_fmt(_mj_size(shape, size)[0])}" '
                f'pos="{_fmt(tf[:3, 3])}" quat="{_fmt(_quat(tf[:3, :3]))}" group="1" '
                'contype="1" conaffinity="1"/>'
            )
        for c in children.get(j.child, []):
            body(c, depth + 1)
        lines.append(f"{ind}</body>")

    for j in children.get("world", []):
        body(j, 2)
    for arm in ARMS:
        lines.append(f'    <body name="{arm}_object" mocap="true">')
        for shape in OBJECT_SHAPES:
            size = "0.01 0.01 0.01" if shape == "box" else "0.01 0.01"
            lines.append(
                f'      <geom name="{arm}_object/{shape}" type="{shape}" size="{size}" '
                'contype="1" conaffinity="1"/>'
            )
        lines.append("    </body>")
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines)


def _sdf(shape: str, size: tuple[float, ...], tf: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance (m) of points `p` (n, 3) to a primitive (as `primitives_of` gives it)."""
    x = (p - tf[:3, 3]) @ tf[:3, :3]
    if shape == "box":
        q = np.abs(x) - np.asarray(size) / 2.0
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(1), 0.0)
    if shape == "sphere":
        return np.linalg.norm(x, axis=1) - size[0]
    if shape == "capsule":
        z = np.clip(x[:, 2], -size[1] / 2.0, size[1] / 2.0)
        return np.linalg.norm(x - np.stack([0.0 * z, 0.0 * z, z], 1), axis=1) - size[0]
    dr = np.hypot(x[:, 0], x[:, 1]) - size[0]
    dz = np.abs(x[:, 2]) - size[1] / 2.0
    return np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)) + np.minimum(np.maximum(dr, dz), 0.0)


def protrusion(hull: str = "parts", samples: int = 8, seed: int = 0) -> dict[str, dict[str, Any]]:
    """How far (m) the vendor meshes, and the hulls the judge collides, stick out of our
    collision primitives, per link of one arm that has both (the largest signed distance
    from the union of the link's primitives): ``vertices`` (the mesh vertices, what
    ``urdf/collision_fit.json`` checks), ``surface`` (`samples` random points on every
    triangle: the mesh itself) with ``surface_point`` where it is largest (link frame), and
    ``hull`` (random points of the convex hulls the judge uses, `hull` "parts" or "mesh";
    a lower bound of the true maximum)."""
    rng = np.random.default_rng(seed)
    mdir = mesh_dir()
    prims = primitives_of()
    owner: dict[str, list[str]] = {}
    for link, meshes in _parse_urdf(cofree.shipped_model_texts()[0])[0].items():
        if link.startswith("left_"):
            for stem, _ in meshes:
                owner.setdefault(_MESH_OWNER.get(stem, stem), []).append(stem)
    out: dict[str, dict[str, Any]] = {}
    for link, stems in owner.items():
        ps = prims.get(f"left_{link}")
        if not ps:
            continue
        tri = np.concatenate([read_stl(mdir / f"{s}.STL") for s in stems])

        def dist(p: np.ndarray, ps: list = ps) -> np.ndarray:
            return np.min([_sdf(sh, sz, tf, p) for sh, sz, tf in ps], axis=0)

        surf = np.einsum("tsk,tkd->tsd", rng.dirichlet(np.ones(3), (len(tri), samples)), tri).reshape(-1, 3)
        ds = dist(surf)
        groups = mesh_parts(tri) if hull == "parts" else [tri.reshape(-1, 3)]
        worst = -math.inf
        for v in groups:
            n = max(64, 8 * len(v))
            w = rng.dirichlet(np.full(3, 0.3), n)
            pts = (v[rng.integers(0, len(v), (n, 3))] * w[:, :, None]).sum(1)
            worst = max(worst, float(dist(pts).max()))
        out[link] = {
            "vertices": float(dist(tri.reshape(-1, 3)).max()),
            "surface": float(ds.max()),
            "surface_point": surf[int(np.argmax(ds))],
            "hull": worst,
        }
    return out


@lru_cache(maxsize=4)
def _compiled(meshes: str | None, primitives: bool, parts: bool) -> tuple[mujoco.MjModel, tuple[_Joint, ...]]:
    """The compiled model of the shipped URDF (once per process: the hulls take a while)."""
    urdf = cofree.shipped_model_texts()[0]
    mdir = None if meshes is None else Path(meshes)
    model = mujoco.MjModel.from_xml_string(build_mjcf(urdf, mdir, primitives, parts))
    return model, tuple(_parse_joints(ET.fromstring(urdf)))
