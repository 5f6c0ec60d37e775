#!/usr/bin/env python3
"""Generate `piper_dual.urdf`: two AgileX PiPER arms with grippers, mounted like the
Cobot Magic follower arms.

Sources (see shared facts, PiPER section 9/10):
- joint origins: current AgileX description, *variant B* (matches firmware >= S-V1.6-3,
  SDK DH `dh_is_offset=1`): joint2 pitch -0.1359, joint3 yaw -1.7939;
- joint limits: SDK soft limits (`piper_param_manager.py`). The MoveIt/Isaac URDF gives
  J1 upper = 2.168, a typo for 2.618; we use +-2.618. J4 +-1.745 and J6 +-2.0944 follow the
  SDK/current URDF, not the legacy +-1.832 / +-3.14;
- joint velocity: 3.0 rad/s, the firmware's maximum joint speed setting (0x474 range 0-3 rad/s),
  not the URDF's 5 rad/s placeholder, which the arm cannot reach;
- fingers: joint7 prismatic 0..0.035 m (one finger), joint8 mirrors it (mimic, multiplier -1),
  so the jaw opening is 2 * joint7 and each gripper has one degree of freedom;
- visual geometry: AgileX's meshes (`urdf/meshes/*.STL`, each in its link frame);
- collision geometry: fitted to those meshes (see `fit_link`), then grown until every mesh
  triangle, not only every vertex, lies inside the primitives of its link. link6 (a 4 mm flange disc) is merged into gripper_base (same
  frame) and carries no collision geometry of its own;
- mounting: Cobot Magic follower bases at (0.23875, +-0.300, 0.775) in the footprint frame,
  facing +X, upright (rpy = 0).

Collision fit, per link (numpy only, deterministic): the mesh vertices are cut into NBINS
slabs along their principal axis; a dynamic programme over the slabs picks, for
1..MAX_PIECES pieces, the contiguous grouping whose quick closed-form primitives (capsules
and boxes along the piece's principal axes and the link axes) have the least total volume.
Each chosen piece is then fitted properly: the minimal enclosing capsule (Nelder-Mead over
its segment end points, radius = max vertex distance; a sphere when the segment is
shorter than SPHERE_BELOW) and the minimal oriented box (Nelder-Mead over its rotation),
keeping the box only when it is GENERAL_PENALTY times smaller (spheres and capsules take
the checker's cheap exact distance path). A piece of an AXIAL link that the link's joint
axis passes through is the smallest capsule on that axis instead. Cylinders are available
(COFREE_FIT_KINDS=capsule,cylinder,box) but off: the cross-check reference has no exact
cylinder-cylinder method. The number of pieces is the smallest whose union volume is
within MIN_GAIN of the smallest one found. Every final primitive is sized from *all* the
vertices of its piece (radius = max distance, box = extents), plus EPS, so the enclosure
holds by construction. Enclosing the vertices is not enough: long triangles between two
pieces (the joint-2 shaft across link1's fork, the joint-6 housing on link5) leave the union
of the pieces by up to 22 mm. `enclose_triangles` closes the fit: a triangle one primitive
holds at its three vertices is held whole (convexity); the others are split to 0.5 mm and
the primitive nearest to what is left out grows to hold it (a capsule's radius, a box's
faces). The script checks both on the printed values, samples every triangle once more
as an independent check, and writes the fit report `urdf/collision_fit.json` (mesh volume,
union volume on a 1 mm grid, excess, growth per primitive, protrusions).

Run `python3 urdf/gen_piper_dual.py` (needs numpy; 1-3 minutes on 2 cores) to
regenerate; the committed files are its output. The fit itself is in `fit_primitives.py`.
"""

import json
import math
from pathlib import Path

import numpy as np
from fit_primitives import (
    EPS,
    GENERAL_PENALTY,
    GRID,
    KINDS,
    LEAF,
    MAX_PIECES,
    MIN_GAIN,
    NBINS,
    bounds,
    choose,
    enclose_triangles,
    fit_link,
    mesh_points,
    mesh_triangles,
    perp_frame,
    signed_distance,
    surface_protrusion,
    union_volume,
)

HERE = Path(__file__).resolve().parent
PI_2 = 1.5708
PI = 3.1416

# (name, parent, child, xyz, rpy, axis, lower, upper)
ARM_JOINTS = [
    ("joint1", "base_link", "link1", (0, 0, 0.123), (0, 0, 0), (-2.618, 2.618)),
    ("joint2", "link1", "link2", (0, 0, 0), (PI_2, -0.1359, -PI), (0.0, 3.14)),
    ("joint3", "link2", "link3", (0.28503, 0, 0), (0, 0, -1.7939), (-2.967, 0.0)),
    ("joint4", "link3", "link4", (-0.021984, -0.25075, 0), (PI_2, 0, 0), (-1.745, 1.745)),
    ("joint5", "link4", "link5", (0, 0, 0), (-PI_2, 0, 0), (-1.22, 1.22)),
    ("joint6", "link5", "link6", (8.8259e-5, -0.091, 0), (PI_2, 0, 0), (-2.0944, 2.0944)),
]

# Links in URDF order. Value: the meshes whose vertices the link's collision geometry
# encloses (all in the link's frame), or [] for none. `visual` is the link's own mesh.
LINKS = {
    "base_link": ["base_link"],
    "link1": ["link1"],
    "link2": ["link2"],
    "link3": ["link3"],
    "link4": ["link4"],
    "link5": ["link5"],
    "link6": [],  # flange disc: enclosed by gripper_base's geometry (same frame)
    "gripper_base": ["gripper_base", "link6"],
    "link7": ["link7"],
    "link8": ["link8"],
    "tcp": [],
}
# Links whose joint housing (the piece the link's own joint axis passes through) is fitted as
# a capsule on that axis: link2's shoulder housing turns about joint2 right above base_link,
# 5 mm clear of it at every angle; a box there would dip its corners into the base at some
# joint angles (a false self-contact), a capsule on the axis keeps the clearance the same at
# every angle, as the real housing does.
AXIAL = {"link2"}
VISUAL = {name: name for name in LINKS if name != "tcp"}

MOUNTS = {"left": (0.23875, 0.300, 0.775), "right": (0.23875, -0.300, 0.775)}
TCP_Z = 0.1  # grasp frame: between the finger pads (pads span z = 0.059..0.136 in gripper_base)


# ------------------------------------------------------------------------------------------
# URDF
# ------------------------------------------------------------------------------------------


def rpy_of(rot):
    """URDF roll/pitch/yaw with rot = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    if abs(rot[2, 0]) < 1 - 1e-12:
        return (math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0]))
    return (0.0, pitch, math.atan2(-rot[0, 1], rot[1, 1]))


def z_onto(d):
    """A rotation whose Z axis is the unit vector d."""
    u, w = perp_frame(d)
    return np.stack([u, w, d], 1)


def collision_elements(pr):
    """(kind, dims, xyz, rpy) of a primitive, URDF conventions."""
    k = pr["kind"]
    if k == "sphere":
        return ("sphere", (pr["r"],), tuple(pr["c"]), (0.0, 0.0, 0.0))
    if k == "capsule":
        axis = pr["b"] - pr["a"]
        length = float(np.linalg.norm(axis))
        return ("capsule", (pr["r"], length), tuple(0.5 * (pr["a"] + pr["b"])), rpy_of(z_onto(axis / length)))
    if k == "cylinder":
        return ("cylinder", (pr["r"], pr["length"]), tuple(pr["c"]), rpy_of(z_onto(pr["d"])))
    rot = pr["R"] * np.sign(np.linalg.det(pr["R"]))  # proper rotation (flip all axes if needed)
    return ("box", tuple(pr["size"]), tuple(pr["c"]), rpy_of(rot))


def rotation_of(rpy):
    """Rotation matrix of URDF roll/pitch/yaw: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def from_element(kind, dims, xyz, rpy):
    """The primitive an emitted collision element describes (values as printed)."""
    dims = [float(fmt((v,))) for v in dims]
    c = np.array([float(fmt((v,))) for v in xyz])
    rot = rotation_of([float(fmt((v,))) for v in rpy])
    if kind == "sphere":
        return {"kind": "sphere", "c": c, "r": dims[0]}
    if kind == "capsule":
        half = 0.5 * dims[1] * rot[:, 2]
        return {"kind": "capsule", "a": c - half, "b": c + half, "r": dims[0]}
    if kind == "cylinder":
        return {"kind": "cylinder", "c": c, "d": rot[:, 2], "r": dims[0], "length": dims[1]}
    return {"kind": "box", "c": c, "R": rot, "size": np.array(dims)}


def fit_all():
    """Fitted collision elements per link and the fit report."""
    collision, report = {}, {}
    for name, meshes in LINKS.items():
        collision[name] = []
        if not meshes:
            continue
        pts, mesh_vol = mesh_points(meshes)
        prims, fitted, vols = choose(pts, fit_link(pts, axial=name in AXIAL))
        tri = mesh_triangles(meshes)
        prims, growth = enclose_triangles(tri, prims)
        elems = [collision_elements(pr) for pr in prims]
        # check the enclosure on the printed values: every vertex, and every triangle
        back = [from_element(*e) for e in elems]
        protrusion = float(np.min([signed_distance(pts, pr) for pr in back], axis=0).max())
        if protrusion > 0:
            raise SystemExit(f"{name}: a vertex is {protrusion * 1e3:.4f} mm outside the fitted primitives")
        if max(enclose_triangles(tri, back)[1]) > 0:
            raise SystemExit(f"{name}: a triangle leaves the printed primitives")
        surface = surface_protrusion(tri, back)
        union = union_volume(back, *bounds(back))
        collision[name] = elems
        report[name] = {
            "meshes": meshes,
            "vertices": len(pts),
            "primitives": [e[0] for e in elems],
            "mesh_volume_cm3": round(mesh_vol * 1e6, 2),
            "union_volume_cm3": round(union * 1e6, 2),
            "fitted_union_volume_cm3": round(fitted * 1e6, 2),
            "triangle_growth_mm": [round(g * 1e3, 2) for g in growth],
            "excess_volume_cm3": round((union - mesh_vol) * 1e6, 2),
            "union_volume_by_pieces_cm3": [round(v * 1e6, 2) for v in vols],
            "max_protrusion_mm": round(protrusion * 1e3, 4),
            "max_surface_protrusion_mm": round(surface * 1e3, 4),
        }
        print(
            f"{name:13s} {' + '.join(report[name]['primitives']):40s} mesh {mesh_vol * 1e6:7.1f} cm3  "
            f"union {union * 1e6:7.1f} cm3  (by pieces: {', '.join(f'{v * 1e6:.0f}' for v in vols)})",
            flush=True,
        )
    return collision, report


def fmt(v):
    """A URDF number list: the values of v, space-separated."""
    return " ".join(f"{x:.10g}" for x in v)


def geometry(kind, dims):
    """The URDF <geometry> content of a primitive."""
    if kind == "box":
        return f'<box size="{fmt(dims)}"/>'
    if kind == "sphere":
        return f'<sphere radius="{dims[0]:.10g}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    if kind == "capsule":
        return f'<capsule radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    raise ValueError(kind)


def link(p, name, collision):
    """The URDF <link> of arm p's link `name`, with its visual mesh and collision primitives."""
    out = [f'  <link name="{p}_{name}">']
    if name in VISUAL:
        out.append("    <visual>")
        out.append('      <origin xyz="0 0 0" rpy="0 0 0"/>')
        out.append(f'      <geometry><mesh filename="meshes/{VISUAL[name]}.STL"/></geometry>')
        out.append("    </visual>")
    for kind, dims, xyz, rpy in collision[name]:
        out.append("    <collision>")
        out.append(f'      <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
        out.append(f"      <geometry>{geometry(kind, dims)}</geometry>")
        out.append("    </collision>")
    out.append("  </link>")
    return "\n".join(out)


def joint(p, name, kind, parent, child, xyz, rpy, axis=None, limit=None, mimic=None):
    """The URDF <joint> of arm p."""
    out = [f'  <joint name="{p}_{name}" type="{kind}">']
    out.append(f'    <parent link="{parent}"/>')
    out.append(f'    <child link="{child}"/>')
    out.append(f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
    if axis is not None:
        out.append(f'    <axis xyz="{fmt(axis)}"/>')
    if limit is not None:
        lo, hi, vel, eff = limit
        out.append(
            f'    <limit lower="{lo:.10g}" upper="{hi:.10g}" velocity="{vel:.10g}" effort="{eff:.10g}"/>'
        )
    if mimic is not None:
        out.append(f'    <mimic joint="{p}_{mimic[0]}" multiplier="{mimic[1]:.10g}" offset="0"/>')
    out.append("  </joint>")
    return "\n".join(out)


def arm(p, collision):
    """The URDF links and joints of arm p (left or right)."""
    parts = [link(p, n, collision) for n in LINKS]
    parts.append(joint(p, "mount", "fixed", "world", f"{p}_base_link", MOUNTS[p], (0, 0, 0)))
    for name, parent, child, xyz, rpy, (lo, hi) in ARM_JOINTS:
        parts.append(
            joint(
                p,
                name,
                "revolute",
                f"{p}_{parent}",
                f"{p}_{child}",
                xyz,
                rpy,
                (0, 0, 1),
                (lo, hi, 3.0, 100.0),
            )
        )
    parts.append(
        joint(p, "joint6_to_gripper_base", "fixed", f"{p}_link6", f"{p}_gripper_base", (0, 0, 0), (0, 0, 0))
    )
    parts.append(
        joint(
            p,
            "joint7",
            "prismatic",
            f"{p}_gripper_base",
            f"{p}_link7",
            (0, 0, 0.1358),
            (PI_2, 0, 0),
            (0, 0, 1),
            (0.0, 0.035, 1.0, 10.0),
        )
    )
    parts.append(
        joint(
            p,
            "joint8",
            "prismatic",
            f"{p}_gripper_base",
            f"{p}_link8",
            (0, 0, 0.1358),
            (PI_2, 0, -PI),
            (0, 0, -1),
            (-0.035, 0.0, 1.0, 10.0),
            mimic=("joint7", -1.0),
        )
    )
    parts.append(joint(p, "tcp_joint", "fixed", f"{p}_gripper_base", f"{p}_tcp", (0, 0, TCP_Z), (0, 0, 0)))
    return parts


def main():
    """Fits the collision geometry, writes piper_dual.urdf and collision_fit.json."""
    collision, report = fit_all()
    body = [
        '<?xml version="1.0"?>',
        "<!-- Generated by urdf/gen_piper_dual.py; edit that script, not this file. -->",
        "<!-- Visual meshes: urdf/meshes/ (AgileX, BSD; see urdf/meshes/README.md). -->",
        '<robot name="piper_dual">',
        '  <link name="world"/>',
    ]
    body += arm("left", collision) + arm("right", collision)
    body.append("</robot>")
    out = HERE / "piper_dual.urdf"
    out.write_text("\n".join(body) + "\n")
    print(f"wrote {out}")
    settings = {
        "max_pieces": MAX_PIECES,
        "min_gain": MIN_GAIN,
        "general_penalty": GENERAL_PENALTY,
        "eps_m": EPS,
        "slabs": NBINS,
        "grid_m": GRID,
        "kinds": list(KINDS),
        "triangle_leaf_m": LEAF,
    }
    rep = HERE / "collision_fit.json"
    rep.write_text(
        json.dumps({"generator": "urdf/gen_piper_dual.py", "settings": settings, "links": report}, indent=1)
        + "\n"
    )
    print(f"wrote {rep}")


if __name__ == "__main__":
    main()
