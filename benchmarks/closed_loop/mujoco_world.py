"""A contact judge from an engine outside this project: MuJoCo (PyPI ``mujoco``) on the
vendor meshes.

`MujocoJudge` builds an MJCF model from the shipped dual-PiPER URDF
(`cofree.shipped_model_texts`, the text `cofree.Robot.default` loads): one body per URDF
link, nested as the joints are (joint origins and axes as written; the gripper's second
finger joint follows its ``<mimic>``), each link's AgileX STL mesh (``urdf/meshes/``, the
same files as ``/work/shared/piper_meshes/``) as its collision geom, and the scene's base
calibration offsets folded into the two mount bodies. The objects the arms hold are MuJoCo
primitives (box, sphere, cylinder, capsule) on one mocap body per arm, posed every
substep from the holder's tool frame as MuJoCo's own kinematics places it.

What MuJoCo collides is the **convex hull** of a mesh: it has no non-convex mesh
collision, and its narrow phase (GJK / EPA, `mj_geomDistance`) runs on the hull. One hull
per vendor mesh (``hull="mesh"``) fills every concave region (the inner corner of the
L-shaped upper arm link2, the gaps between separate shells) and sticks out of the mesh by
up to 43 mm; the judge therefore (default ``hull="parts"``) collides a convex decomposition
of every mesh, computed here (`mesh_parts`: each connected shell cut into compact clusters
of about 2 cm by k-means on its triangles, at most 48 per shell) and handed to MuJoCo as
one mesh geom per cluster, whose hulls MuJoCo builds; the whole-mesh hull stays in the model
as their bounding volume (a pair's parts are computed only where its whole hulls come
near). The union of the part hulls encloses the mesh and leaves it by well under a
millimetre on most links (`protrusion`). The mesh vertices all lie inside our primitives
(that is what ``urdf/collision_fit.json`` checks), but some triangles do not: on link1 (the
fork) and link5 (the wrist) long triangles between primitives stick out of every primitive
of the arm by 21 and 13 mm, so there a contact counts for MuJoCo and not for us.

Judged pairs are the ones our world check counts: `cofree.Robot.pairs` of the world robot
with its current attachments (arm-arm, arm-object and object-object pairs; the SRDF's
disabled pairs and each arm's own hand against its held object left out), mapped from body
names (``left_link2#1``) to links (``left_link2``). The flange disc ``link6`` has no body of
its own in our model (``gripper_base``'s primitives enclose it; ``collision_fit.json``), so
its mesh is judged as part of ``gripper_base``. The allowed-contact rule
(``docs/contact.md``) drops the pairs of a closing gripper's finger links (the links a
prismatic gripper joint moves: link7, link8) with the object the other arm holds.

A swept check (`MujocoJudge.check`) interpolates the joints linearly from `q_prev` to
`q_next` in substeps short enough that no point of an arm or of a held object moves more
than `resolution` (1 mm) between two of them (a bound from the joint deltas and each link's
reach: the path from the joint to the link frame plus the geom's offset and bounding
sphere), and takes the signed distance (`mujoco.mj_geomDistance`, negative in penetration)
of a judged pair at a substep unless a lower bound on it (its last distance minus how far
both geoms may have moved since, or the gap between their bounding spheres) proves it
farther than `near` (2 mm) and than the closest pair so far. The verdict is therefore that
of checking every pair at every substep, and so is the minimum distance where it is below
`near`. Contact: some judged pair at distance <= 0 at some substep (both ends included).

Modules: `mujoco_mesh` (STL reading and the convex decomposition), `mujoco_model` (the
URDF, the MJCF model and the comparison with our primitives) and `mujoco_judge`
(`MujocoJudge`, the swept check); this module re-exports their public names.
"""

from __future__ import annotations

from .mujoco_judge import MujocoJudge, SweptVerdict
from .mujoco_mesh import MAX_PARTS, PART_SIZE, mesh_components, mesh_parts, read_stl  # noqa: F401
from .mujoco_model import (  # noqa: F401
    ARMS,
    MESH_DIRS,
    NEAR,
    OBJECT_SHAPES,
    REPO,
    RESOLUTION,
    build_mjcf,
    describe,
    link_of,
    mesh_dir,
    mujoco_version,
    primitives_of,
    protrusion,
)

__all__ = [
    "MESH_DIRS",
    "RESOLUTION",
    "NEAR",
    "OBJECT_SHAPES",
    "SweptVerdict",
    "MujocoJudge",
    "mesh_dir",
    "build_mjcf",
    "link_of",
    "mujoco_version",
    "describe",
    "read_stl",
    "mesh_parts",
    "primitives_of",
    "protrusion",
    "mesh_components",
]
