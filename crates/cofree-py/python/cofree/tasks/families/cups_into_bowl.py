"""The ``cups_into_bowl`` task family: both arms carry a cup (tube) to a bowl (rack) at the
centre, lower the cups into it side by side and release them: the two hands converge over
the bowl."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..scene import SIDE, Scene, SceneObject, cup_rim_grasp, make_cup, meeting_point
from ..se3 import inv_pose, pose
from ..tracker import TrackedRun
from .base import Phase, place_frames


class CupsIntoBowl:
    """The ``cups_into_bowl`` family (see the module docstring)."""

    name = "cups_into_bowl"

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        params["meet"] = meeting_point(rng, dz=(-0.05, 0.02)).tolist()
        bowl_r = float(rng.uniform(0.10, 0.13))
        bowl_h = float(rng.uniform(0.04, 0.06))
        params["spacing"] = float(rng.uniform(0.35, 0.55))  # cup centre offset, fraction of bowl r
        params["arrangement"] = float(rng.uniform(math.radians(-25), math.radians(25)))
        params["hover"] = float(rng.uniform(0.04, 0.06))
        return [
            make_cup("cup_left", rng, (0.022, 0.03), (0.08, 0.11), "left"),
            make_cup("cup_right", rng, (0.022, 0.03), (0.08, 0.11), "right"),
            SceneObject("bowl", "cylinder", (bowl_r, bowl_h), None, container=True, wall=0.004),
        ]

    def place(self, scene: Scene) -> dict[str, Any]:
        p, rw, meet = place_frames(scene)
        key: dict[str, Any] = {}
        bowl = scene.object("bowl")
        br, bh = bowl.size
        bowl.world_pose = pose(None, meet - [0.0, 0.0, bh / 2.0])
        phi = p["arrangement"]
        d = np.array([math.sin(phi), math.cos(phi), 0.0]) * p["spacing"] * (br - bowl.wall)
        for i, name in enumerate(("cup_left", "cup_right")):
            cup = scene.object(name)
            rc, hc = cup.size
            tool = pose(rw[i], np.zeros(3))
            _, cup.grasp = cup_rim_grasp(tool, rc, hc, cup.wall, 0.006)
            centre = meet + SIDE[i] * d
            bottom_z = meet[2] - bh + bowl.wall + 0.003
            placed = pose(None, [centre[0], centre[1], bottom_z + hc / 2.0])
            key[f"place_{i}"] = placed @ inv_pose(cup.grasp)
            above = pose(None, placed[:3, 3] + [0.0, 0.0, bh + p["hover"]])
            key[f"above_{i}"] = above @ inv_pose(cup.grasp)
            key[f"lift_{i}"] = pose(key[f"place_{i}"][:3, :3], key[f"place_{i}"][:3, 3] + [0.0, 0.0, 0.07])
        key["configs"] = [{i: key[f"{n}_{i}"] for i in range(2)} for n in ("above", "place", "lift")]
        return key

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        key = scene.params["key"]
        return [
            Phase("approach", {0: key["above_0"], 1: key["above_1"]}),
            Phase("lower", {0: key["place_0"], 1: key["place_1"]}),
            Phase("release", {}, jaw={0: 0.02, 1: 0.02}, min_s=0.4),
            Phase("lift", {0: key["lift_0"], 1: key["lift_1"]}),
            Phase("retreat", home),
        ]

    def goal(self, scene: Scene) -> dict[str, Any]:
        return {"kind": "place", "objects": ["cup_left", "cup_right"], "into": "bowl"}

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        holders = run.holders
        events = run.events
        idx = {o.name: i for i, o in enumerate(scene.objects)}
        ok = set()
        for e in events:
            if e[1] == "release" and e[4] == "bowl":
                ok.add(e[2])
            elif e[2] in ok and e[1] in ("pick",):
                ok.discard(e[2])
        return ok == {"cup_left", "cup_right"} and all(holders[-1, idx[c]] == -1 for c in ok)
