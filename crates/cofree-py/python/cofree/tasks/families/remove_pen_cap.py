"""The ``remove_pen_cap`` task family: one arm holds a pen (pointing out of the gripper),
the other grips the cap and pulls it off along the pen axis: the cap slides within
millimetres of the pen."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..scene import ARMS, Scene, SceneObject, grasp_across, meeting_point, roles
from ..se3 import inv_pose, pose
from ..tracker import TrackedRun
from .base import Phase, place_frames, reach_and_grip


class RemovePenCap:
    """The ``remove_pen_cap`` family (see the module docstring)."""

    name = "remove_pen_cap"

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        params["meet"] = meeting_point(rng, dz=(0.02, 0.10)).tolist()
        rp = float(rng.uniform(0.004, 0.006))
        lp = float(rng.uniform(0.12, 0.15))
        rc = rp + float(rng.uniform(0.0015, 0.003))
        lc = float(rng.uniform(0.035, 0.05))
        params["grip_depth"] = float(rng.uniform(0.03, 0.045))
        params["cap_end"] = float(rng.uniform(0.003, 0.005))  # closed end of the cap beyond the tip
        params["clip_gap"] = float(rng.uniform(0.005, 0.008))
        params["pull_extra"] = float(rng.uniform(0.015, 0.03))
        params["align_tol"] = 0.003
        return [
            SceneObject("pen", "cylinder", (rp, lp), params["active"], grip=rp),
            SceneObject("cap", "cylinder", (rc, lc), params["active"], grip=rc, sheath_of="pen"),
        ]

    def place(self, scene: Scene) -> dict[str, Any]:
        p, rw, meet = place_frames(scene)
        key: dict[str, Any] = {}
        act, pas = roles(scene)
        pen, cap = scene.object("pen"), scene.object("cap")
        _, lp = pen.size
        _, lc = cap.size
        axis = rw[act][:, 2]
        pen_centre = lp / 2.0 - p["grip_depth"]
        pen.grasp = pose(None, [0.0, 0.0, pen_centre])
        cap_centre = pen_centre + lp / 2.0 + p["cap_end"] - lc / 2.0
        cap.grasp = pose(None, [0.0, 0.0, cap_centre])
        # the cap gripper holds the cap towards its closed end (fingers clear of the rim)
        grip_along = min(lc / 2.0 - 0.002, max(0.0, 0.028 - lc / 2.0 + 0.009))
        mid_off = cap_centre + grip_along
        holder = pose(rw[act], meet - axis * (pen_centre + lp / 2.0))
        cap_pt = holder[:3, 3] + axis * mid_off
        capper = grasp_across(rw[pas][:, 2], axis, cap_pt)
        pull = (lc - p["cap_end"]) + p["pull_extra"]
        key["hold"] = holder
        key["cap"] = capper
        key["cap_pre"] = pose(capper[:3, :3], cap_pt - capper[:3, 2] * 0.07)
        key["pulled"] = pose(capper[:3, :3], cap_pt + axis * pull)
        key["pull"] = pull
        key["parted"] = pose(
            capper[:3, :3], cap_pt + axis * (pull + 0.04) - capper[:3, 2] * 0.04 + [0.0, 0.0, 0.03]
        )
        key["hold_back"] = pose(holder[:3, :3], holder[:3, 3] - axis * 0.04)
        key["configs"] = [
            {act: holder, pas: key["cap_pre"]},
            {act: holder, pas: capper},
            {act: holder, pas: key["pulled"]},
        ]
        return key

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        key = scene.params["key"]
        act, pas = roles(scene)
        rc = scene.object("cap").grip
        return [
            *reach_and_grip(act, pas, key["hold"], key["cap_pre"], key["cap"], rc),
            Phase("pull", {pas: key["pulled"]}, min_s=1.0),
            Phase("part", {pas: key["parted"], act: key["hold_back"]}),
            Phase("retreat", home),
        ]

    def goal(self, scene: Scene) -> dict[str, Any]:
        p = scene.params
        return {
            "kind": "uncap",
            "pen": "pen",
            "cap": "cap",
            "to": p["passive"],
            "off_m": 0.01,
            "lateral_tol_m": p["align_tol"],
        }

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        poses = run.poses
        holders = run.holders
        events = run.events
        p = scene.params
        idx = {o.name: i for i, o in enumerate(scene.objects)}
        ip, ic = idx["pen"], idx["cap"]
        to = ARMS.index(p["passive"])
        takes = [e for e in events if e[1] == "take" and e[2] == "cap" and e[3] == p["passive"]]
        if not takes or holders[-1, ic] != to or holders[-1, ip] != 1 - to:
            return False
        pen, cap = scene.objects[ip], scene.objects[ic]
        rel = inv_pose(poses[:, ip]) @ poses[:, ic]
        rim = rel[:, :3, 3] - rel[:, :3, 2] * cap.half_length  # cap's open end in the pen frame
        lateral = np.hypot(rim[:, 0], rim[:, 1])
        t0 = takes[0][0]
        steps = np.arange(len(rim))
        off = np.flatnonzero((steps >= t0) & (rim[:, 2] > pen.half_length + 0.01))
        if len(off) == 0:
            return False
        engaged = (steps >= t0) & (steps < off[0]) & (rim[:, 2] < pen.half_length)
        # jammed / bent off axis while the cap is still on the pen
        return bool(not np.any(lateral[engaged] > p["align_tol"]))
