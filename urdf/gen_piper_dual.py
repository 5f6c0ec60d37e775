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
- collision geometry: primitives sized from the mesh bounding boxes (section 9.5); link6 (a 4 mm
  flange disc) is merged into gripper_base and carries no collision geometry;
- mounting: Cobot Magic follower bases at (0.23875, +-0.300, 0.775) in the footprint frame,
  facing +X, upright (rpy = 0).

Run `python3 urdf/gen_piper_dual.py` to regenerate; the committed file is the output.
"""
from pathlib import Path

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

# Collision primitives per link: (kind, dims, xyz, rpy). URDF cylinders/capsules lie along
# their local Z; a capsule's `length` is the distance between its hemisphere centres.
COLLISION = {
    "base_link": [("box", (0.0985, 0.080, 0.086), (-0.009, 0, 0.043), (0, 0, 0))],
    "link1": [("sphere", (0.047,), (0, 0.002, -0.0065), (0, 0, 0))],
    # segment (0.0035,-0.0165,0) -> (0.2815,-0.0165,0), r 0.061
    "link2": [("capsule", (0.061, 0.278), (0.1425, -0.0165, 0), (0, PI_2, 0))],
    # segment (-0.013,-0.003,0) -> (-0.013,-0.182,0), r 0.044
    "link3": [("capsule", (0.044, 0.179), (-0.013, -0.0925, 0), (PI_2, 0, 0))],
    "link4": [("sphere", (0.042,), (-0.0015, 0.002, -0.004), (0, 0, 0))],
    # segment (0,-0.0635,-0.002) -> (0,-0.003,-0.002), r 0.040
    "link5": [("capsule", (0.040, 0.0605), (0, -0.03325, -0.002), (PI_2, 0, 0))],
    "link6": [],
    "gripper_base": [("box", (0.0705, 0.145, 0.063), (-0.005, 0, 0.0315), (0, 0, 0))],
    "link7": [("box", (0.056, 0.0765, 0.0265), (0, -0.038, 0.013), (0, 0, 0))],
    "link8": [("box", (0.056, 0.0765, 0.0265), (0, -0.038, 0.013), (0, 0, 0))],
    "tcp": [],
}

MOUNTS = {"left": (0.23875, 0.300, 0.775), "right": (0.23875, -0.300, 0.775)}
TCP_Z = 0.1  # grasp frame: between the finger pads (pads span z = 0.059..0.136 in gripper_base)


def fmt(v):
    return " ".join(f"{x:.10g}" for x in v)


def geometry(kind, dims):
    if kind == "box":
        return f'<box size="{fmt(dims)}"/>'
    if kind == "sphere":
        return f'<sphere radius="{dims[0]:.10g}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    if kind == "capsule":
        return f'<capsule radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    raise ValueError(kind)


def link(p, name):
    out = [f'  <link name="{p}_{name}">']
    for kind, dims, xyz, rpy in COLLISION[name]:
        out.append("    <collision>")
        out.append(f'      <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
        out.append(f"      <geometry>{geometry(kind, dims)}</geometry>")
        out.append("    </collision>")
    out.append("  </link>")
    return "\n".join(out)


def joint(p, name, kind, parent, child, xyz, rpy, axis=None, limit=None, mimic=None):
    out = [f'  <joint name="{p}_{name}" type="{kind}">']
    out.append(f'    <parent link="{parent}"/>')
    out.append(f'    <child link="{child}"/>')
    out.append(f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
    if axis is not None:
        out.append(f'    <axis xyz="{fmt(axis)}"/>')
    if limit is not None:
        lo, hi, vel, eff = limit
        out.append(f'    <limit lower="{lo:.10g}" upper="{hi:.10g}" velocity="{vel:.10g}" effort="{eff:.10g}"/>')
    if mimic is not None:
        out.append(f'    <mimic joint="{p}_{mimic[0]}" multiplier="{mimic[1]:.10g}" offset="0"/>')
    out.append("  </joint>")
    return "\n".join(out)


def arm(p):
    parts = [link(p, n) for n in COLLISION]
    parts.append(joint(p, "mount", "fixed", "world", f"{p}_base_link", MOUNTS[p], (0, 0, 0)))
    for name, parent, child, xyz, rpy, (lo, hi) in ARM_JOINTS:
        parts.append(joint(p, name, "revolute", f"{p}_{parent}", f"{p}_{child}", xyz, rpy,
                           (0, 0, 1), (lo, hi, 3.0, 100.0)))
    parts.append(joint(p, "joint6_to_gripper_base", "fixed", f"{p}_link6", f"{p}_gripper_base",
                       (0, 0, 0), (0, 0, 0)))
    parts.append(joint(p, "joint7", "prismatic", f"{p}_gripper_base", f"{p}_link7", (0, 0, 0.1358),
                       (PI_2, 0, 0), (0, 0, 1), (0.0, 0.035, 1.0, 10.0)))
    parts.append(joint(p, "joint8", "prismatic", f"{p}_gripper_base", f"{p}_link8", (0, 0, 0.1358),
                       (PI_2, 0, -PI), (0, 0, -1), (-0.035, 0.0, 1.0, 10.0), mimic=("joint7", -1.0)))
    parts.append(joint(p, "tcp_joint", "fixed", f"{p}_gripper_base", f"{p}_tcp", (0, 0, TCP_Z),
                       (0, 0, 0)))
    return parts


def main():
    body = ['<?xml version="1.0"?>',
            "<!-- Generated by urdf/gen_piper_dual.py; edit that script, not this file. -->",
            '<robot name="piper_dual">',
            '  <link name="world"/>']
    body += arm("left") + arm("right")
    body.append("</robot>")
    out = Path(__file__).with_name("piper_dual.urdf")
    out.write_text("\n".join(body) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
