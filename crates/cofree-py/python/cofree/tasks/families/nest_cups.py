"""The ``nest_cups`` task family: one arm holds the outer cup still, the other aligns the
inner cup a few millimetres above the outer cup's rim to within the radial play and
releases it into the outer cup."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..scene import (
    ARMS,
    Scene,
    SceneObject,
    cup_rim_grasp,
    make_cup,
    meeting_point,
    roles,
    side_grasp,
)
from ..se3 import inv_pose, pose
from ..tracker import TrackedRun
from .base import Phase, place_frames


class NestCups:
    """The ``nest_cups`` family (see the module docstring)."""

    name = "nest_cups"

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        first = ARMS.index(params["active"])
        params["meet"] = meeting_point(rng, dz=(-0.02, 0.05)).tolist()
        ro = float(rng.uniform(0.03, 0.034))
        wall = 0.003
        play = float(rng.uniform(0.003, 0.006))
        ri = ro - wall - play
        params["play"] = play
        params["hover"] = float(rng.uniform(0.006, 0.012))
        params["align_tol"] = play
        params["pitch"][1 - first] = float(rng.uniform(math.radians(20), math.radians(35)))
        params["yaw"][1 - first] = float(rng.uniform(math.radians(40), math.radians(70)))
        outer = make_cup(
            "cup_outer", rng, (ro, ro), (0.08, 0.10), params["passive"], wall=wall, side_grip=True
        )
        inner = make_cup("cup_inner", rng, (ri, ri), (0.07, 0.09), params["active"], wall=wall)
        return [inner, outer]

    def place(self, scene: Scene) -> dict[str, Any]:
        p, rw, meet = place_frames(scene)
        key: dict[str, Any] = {}
        act, pas = roles(scene)
        inner, outer = scene.object("cup_inner"), scene.object("cup_outer")
        ri, hi = inner.size
        ro, ho = outer.size
        outer.grasp = side_grasp(rw[pas], ro)
        cup_o = pose(None, meet - [0.0, 0.0, ho / 2.0])
        key["outer"] = cup_o @ inv_pose(outer.grasp)
        tool_i = pose(rw[act], np.zeros(3))
        _, inner.grasp = cup_rim_grasp(tool_i, ri, hi, inner.wall, 0.006)
        cup_i = pose(None, meet + [0.0, 0.0, p["hover"] + hi / 2.0])
        key["inner"] = cup_i @ inv_pose(inner.grasp)
        key["inner_above"] = pose(key["inner"][:3, :3], key["inner"][:3, 3] + [0.0, 0.0, 0.06])
        key["inner_lift"] = pose(key["inner"][:3, :3], key["inner"][:3, 3] + [0.0, 0.0, 0.08])
        key["configs"] = [{pas: key["outer"], act: key[n]} for n in ("inner_above", "inner", "inner_lift")]
        return key

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        key = scene.params["key"]
        act, pas = roles(scene)
        return [
            Phase("approach", {pas: key["outer"], act: key["inner_above"]}),
            Phase("align", {act: key["inner"]}, min_s=0.8),
            Phase("release", {}, jaw={act: 0.02}, min_s=0.4),
            Phase("lift", {act: key["inner_lift"]}),
            Phase("retreat", home),
        ]

    def goal(self, scene: Scene) -> dict[str, Any]:
        p = scene.params
        return {"kind": "nest", "object": "cup_inner", "into": "cup_outer", "lateral_tol_m": p["align_tol"]}

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        holders = run.holders
        events = run.events
        idx = {o.name: i for i, o in enumerate(scene.objects)}
        rel = [e for e in events if e[1] == "release" and e[2] == "cup_inner"]
        if not rel or rel[-1][4] != "cup_outer":
            return False
        ii, io = idx["cup_inner"], idx["cup_outer"]
        return bool(holders[-1, ii] == holders[-1, io])
