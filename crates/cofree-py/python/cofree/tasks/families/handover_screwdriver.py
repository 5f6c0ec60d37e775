"""The ``handover_screwdriver`` task family: one arm holds a screwdriver (capsule) by the
handle, shaft pointing out of the gripper towards the midline; the other arm grips the
shaft, the giver lets go and withdraws along the tool axis, the receiver carries the tool
away."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..scene import ARMS, JAW_OPEN, Scene, SceneObject, grasp_across, meeting_point, roles
from ..se3 import inv_pose, pose
from ..tracker import TrackedRun, point_in_shape
from .base import Phase, place_frames, reach_and_grip


class HandoverScrewdriver:
    """The ``handover_screwdriver`` family (see the module docstring)."""

    name = "handover_screwdriver"

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        params["meet"] = meeting_point(rng, dz=(0.02, 0.10)).tolist()
        r = float(rng.uniform(0.009, 0.013))
        length = float(rng.uniform(0.15, 0.20))
        params["grip_depth"] = float(rng.uniform(0.018, 0.028))  # handle end inside the jaw
        params["recv_from_tip"] = float(rng.uniform(0.03, 0.045))
        params["split_gap"] = 0.006
        return [SceneObject("screwdriver", "capsule", (r, length), params["active"], grip=r)]

    def place(self, scene: Scene) -> dict[str, Any]:
        p, rw, meet = place_frames(scene)
        key: dict[str, Any] = {}
        act, pas = roles(scene)
        sd = scene.object("screwdriver")
        r, length = sd.size
        # the giver's tool axis is the screwdriver axis; it points along the giver's approach
        ga = rw[act][:, 2]
        # tip distance from the giver's tool frame
        centre_off = length / 2.0 + r - p["grip_depth"]
        sd.grasp = pose(None, [0.0, 0.0, centre_off])
        tip_off = centre_off + length / 2.0 + r
        recv_off = tip_off - p["recv_from_tip"]
        mid = (0.0 + recv_off) / 2.0
        giver = pose(rw[act], meet - ga * mid)
        recv_pt = giver[:3, 3] + ga * recv_off
        recv = grasp_across(rw[pas][:, 2], ga, recv_pt)
        key["give"] = giver
        key["recv"] = recv
        key["recv_pre"] = pose(recv[:3, :3], recv_pt - recv[:3, 2] * 0.07)
        key["give_back"] = pose(giver[:3, :3], giver[:3, 3] - ga * 0.07)
        key["give_away"] = pose(giver[:3, :3], giver[:3, 3] - ga * 0.07 + [0.0, 0.0, 0.05])
        key["recv_away"] = pose(recv[:3, :3], recv_pt - recv[:3, 2] * 0.05 + [0.0, 0.0, -0.02])
        key["recv_grasp"] = inv_pose(recv) @ giver @ sd.grasp  # object in the receiver's frame
        key["configs"] = [{act: giver, pas: key["recv_pre"]}, {act: giver, pas: recv}]
        return key

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        key = scene.params["key"]
        act, pas = roles(scene)
        r = scene.object("screwdriver").grip
        return [
            *reach_and_grip(act, pas, key["give"], key["recv_pre"], key["recv"], r),
            Phase("release", {}, jaw={act: JAW_OPEN}, min_s=0.4),
            Phase("withdraw", {act: key["give_back"]}),
            Phase("part", {pas: key["recv_away"], act: key["give_away"]}),
            Phase("retreat", home),
        ]

    def goal(self, scene: Scene) -> dict[str, Any]:
        p = scene.params
        return {"kind": "handover", "object": "screwdriver", "to": p["passive"], "clear_m": 0.03}

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        poses = run.poses
        holders = run.holders
        events = run.events
        tcp = run.tcp
        p = scene.params
        idx = {o.name: i for i, o in enumerate(scene.objects)}
        i = idx["screwdriver"]
        to = ARMS.index(p["passive"])
        if not any(e[1] == "transfer" and e[3] == p["passive"] for e in events):
            return False
        if holders[-1, i] != to:
            return False
        giver = 1 - to
        o = scene.objects[i]
        local = inv_pose(poses[-1, i]) @ np.append(tcp[-1, giver, :3, 3], 1.0)
        return point_in_shape(o, local[:3]) > 0.03
