"""The ``pour_beans`` task family: one gripper holds the pouring cup, the other the
receiving cup; the receiving cup is held still at the meeting point and the pouring cup
is tilted about its spout over the receiving cup's mouth (spout 1-3 cm above its rim),
held, and set upright again."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..scene import ARMS, Scene, SceneObject, make_cup, meeting_point, roles, side_grasp
from ..se3 import inv_pose, pose, rot, unit
from ..tracker import TrackedRun
from .base import Phase, place_frames


def _tilt(poses: np.ndarray) -> np.ndarray:
    """Angles (rad) between the objects' local +z and the world's +z."""
    return np.arccos(np.clip(poses[..., 2, 2], -1.0, 1.0))


class PourBeans:
    """The ``pour_beans`` family (see the module docstring)."""

    name = "pour_beans"

    def draw(self, rng: np.random.Generator, params: dict[str, Any]) -> list[SceneObject]:
        first = ARMS.index(params["active"])
        params["meet"] = meeting_point(rng, dz=(0.03, 0.12)).tolist()  # the spout
        params["pitch"][first] = float(rng.uniform(math.radians(10), math.radians(25)))
        params["yaw"][first] = float(rng.uniform(math.radians(60), math.radians(85)))
        params["yaw"][1 - first] = float(rng.uniform(math.radians(60), math.radians(85)))
        params["pitch"][1 - first] = float(rng.uniform(math.radians(20), math.radians(35)))
        params["tilt"] = float(rng.uniform(math.radians(50), math.radians(65)))
        params["tilt_min"] = math.radians(40)
        params["spout_in"] = float(rng.uniform(0.1, 0.35))  # spout inside the mouth, fraction of r
        params["spout_gap"] = float(rng.uniform(0.02, 0.035))  # spout above the receiving rim
        params["dip"] = float(rng.uniform(0.025, 0.04))  # the tilt happens this much higher
        params["side_gap"] = float(rng.uniform(0.015, 0.03))
        params["hold_s"] = float(rng.uniform(0.5, 1.0))
        return [
            make_cup("cup_pour", rng, (0.025, 0.033), (0.07, 0.10), params["active"], side_grip=True),
            make_cup("cup_recv", rng, (0.03, 0.034), (0.08, 0.11), params["passive"], side_grip=True),
        ]

    def place(self, scene: Scene) -> dict[str, Any]:
        p, rw, meet = place_frames(scene)
        key: dict[str, Any] = {}
        act, pas = roles(scene)
        a_obj, b_obj = scene.object("cup_pour"), scene.object("cup_recv")
        ra, ha = a_obj.size
        rb, hb = b_obj.size
        # pouring cup: side grasp (the cup between the pads, upright at the work pitch);
        # the pour pitches the tool further down about its jaw axis, tipping the mouth
        # forward along the approach
        a_obj.grasp = side_grasp(rw[act], ra)
        y_w = rw[act][:, 1]
        w = rot(y_w, p["tilt"])
        if (w[:, 2] @ rw[act][:, 2]) < 0.0:
            w = rot(y_w, -p["tilt"])
        r_pour = w @ rw[act]
        d_h = unit([w[0, 2], w[1, 2], 0.0])
        c = w[:, 2]
        down = unit(np.array([0.0, 0.0, -1.0]) - c * (-c[2]))  # along the rim plane, down
        g = a_obj.grasp
        spout_pour_local = (g @ np.append([0.0, 0.0, ha / 2.0], 1.0))[:3] + (r_pour.T @ down) * ra
        tool_pour = pose(r_pour, meet - r_pour @ spout_pour_local)
        # receiving cup: its mouth under the spout, rim `spout_gap` below
        centre_b = meet + d_h * (p["spout_in"] * rb)
        cup_b = pose(None, [centre_b[0], centre_b[1], meet[2] - p["spout_gap"] - hb / 2.0])
        # both grip from their own sides (large yaw): the hands stay on the outer sides
        b_obj.grasp = side_grasp(rw[pas], rb)
        key["recv"] = cup_b @ inv_pose(b_obj.grasp)
        # pre-pour: upright beside the receiving cup, spout towards it
        spout_pre = meet - d_h * (rb * (1.0 + p["spout_in"]) + p["side_gap"]) + [0.0, 0.0, p["dip"]]
        spout_up_local = (g @ np.append([0.0, 0.0, ha / 2.0], 1.0))[:3] + (rw[act].T @ d_h) * ra
        pre = pose(rw[act], spout_pre - rw[act] @ spout_up_local)
        lift = np.array([0.0, 0.0, p["dip"]])
        key["pour"] = tool_pour
        key["tilted"] = pose(tool_pour[:3, :3], tool_pour[:3, 3] + lift)
        key["pre"] = pre
        key["above"] = pose(pre[:3, :3], pre[:3, 3] + [0.0, 0.0, 0.03])
        key["spout_pre"] = spout_pre
        key["spout_tilted"] = meet + lift
        key["configs"] = [
            {pas: key["recv"], act: key["above"]},
            {pas: key["recv"], act: key["pre"]},
            {pas: key["recv"], act: key["tilted"]},
            {pas: key["recv"], act: key["pour"]},
        ]
        return key

    def phases(self, scene: Scene, home: dict[int, np.ndarray]) -> list[Phase]:
        p = scene.params
        key = p["key"]
        act, pas = roles(scene)
        return [
            Phase("approach", {pas: key["recv"], act: key["above"]}),
            Phase("align", {act: key["pre"]}),
            Phase("tilt", {act: key["tilted"]}, pivot={act: (key["spout_pre"], key["spout_tilted"])}),
            Phase("pour", {act: key["pour"]}),
            Phase("hold", {}, hold_s=p["hold_s"]),
            Phase("raise", {act: key["tilted"]}),
            Phase("untilt", {act: key["pre"]}, pivot={act: (key["spout_tilted"], key["spout_pre"])}),
            Phase("lift", {act: key["above"]}),
            Phase("retreat", home),
        ]

    def goal(self, scene: Scene) -> dict[str, Any]:
        p = scene.params
        return {
            "kind": "pour",
            "pour_cup": "cup_pour",
            "recv_cup": "cup_recv",
            "tilt_min_rad": p["tilt_min"],
            "spout_radius_margin_m": 0.005,
            "spout_height_m": (0.0, 0.06),
            "recv_tilt_max_rad": math.radians(15),
            "final_tilt_max_rad": math.radians(25),
        }

    def success(self, scene: Scene, run: TrackedRun) -> bool:
        poses = run.poses
        events = run.events
        idx = {o.name: i for i, o in enumerate(scene.objects)}
        g = self.goal(scene)
        ia, ib = idx["cup_pour"], idx["cup_recv"]
        a_obj, b_obj = scene.objects[ia], scene.objects[ib]
        if any(e[1] in ("release", "transfer", "take") for e in events):
            return False
        pa, pb = poses[:, ia], poses[:, ib]
        ta, tb = _tilt(pa), _tilt(pb)
        ra, ha = a_obj.size
        rb, hb = b_obj.size
        # lowest point of the pouring cup's rim
        top = pa[:, :3, 3] + pa[:, :3, 2] * (ha / 2.0)
        down = np.array([0.0, 0.0, -1.0])
        d = down[None] - pa[:, :3, 2] * (pa[:, :3, 2] @ down)[:, None]
        n = np.linalg.norm(d, axis=1, keepdims=True)
        spout = top + np.where(n > 1e-6, d / np.maximum(n, 1e-9), 0.0) * ra
        rim_b = pb[:, :3, 3] + pb[:, :3, 2] * (hb / 2.0)
        lateral = np.linalg.norm((spout - rim_b)[:, :2], axis=1)
        height = spout[:, 2] - rim_b[:, 2]
        lo, hi = g["spout_height_m"]
        pour = (
            (ta >= g["tilt_min_rad"])
            & (lateral <= rb - b_obj.wall - g["spout_radius_margin_m"])
            & (height >= lo)
            & (height <= hi)
            & (tb <= g["recv_tilt_max_rad"])
        )
        if not pour.any():
            return False
        after = int(np.flatnonzero(pour)[0])
        return bool(ta[-1] <= g["final_tilt_max_rad"] and after < len(ta) - 1)
