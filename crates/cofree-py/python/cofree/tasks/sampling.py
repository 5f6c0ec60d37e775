"""Randomized scenes: one draw of a task family, screened with the shipped robot model."""

from __future__ import annotations

import numpy as np

from .._native import Robot
from .families import family
from .ik import solve_pose, solve_work_pose
from .scene import ARMS, TASKS, Scene, base_offsets, common_params, initial_jaw
from .tracker import apply_scene


def _draw_scene(task: str, rng: np.random.Generator, seed: int = -1) -> Scene:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
    params = common_params(rng)
    params["task"] = task
    first = int(rng.integers(2))  # the arm with the "active" role
    params["active"] = ARMS[first]
    params["passive"] = ARMS[1 - first]
    objs = family(task).draw(rng, params)
    offsets = base_offsets(rng)
    scene = Scene(task=task, seed=int(seed), objects=objs, base_offsets=offsets, params=params)
    scene.params["key"] = family(task).place(scene)
    return scene


def sample_scene(task: str, rng: np.random.Generator, seed: int = -1, attempts: int = 40) -> Scene:
    """Randomizes object sizes and poses, which gripper holds what, the meeting point, the
    approach angles and the base calibration offsets of one instance of `task`. Draws are
    screened with the shipped robot model: every key configuration of the task (both tool
    poses at once) must have an IK solution with the held objects clear of each other and of
    the arms (> 4 mm); the first draw that passes is returned (the last one otherwise, with
    `params["screened"] = False`)."""
    robot = _screen_robot()
    scene = None
    for attempt in range(attempts):
        scene = _draw_scene(task, rng, seed)
        scene.params["attempts"] = attempt + 1
        if _screen(robot, scene):
            scene.params["screened"] = True
            return scene
    assert scene is not None
    scene.params["screened"] = False
    return scene


_SCREEN_ROBOT: Robot | None = None


def _screen_robot() -> Robot:
    global _SCREEN_ROBOT
    if _SCREEN_ROBOT is None:
        _SCREEN_ROBOT = Robot.default()
    return _SCREEN_ROBOT


def _screen(robot: Robot, scene: Scene, clear: float = 0.004) -> bool:
    configs = scene.params["key"].get("configs", [])
    if not configs:
        return True
    r = apply_scene(robot, scene)
    jaw = initial_jaw(scene)
    qs: list[np.ndarray] = []
    for cfg in configs:
        tg = np.stack([cfg[0], cfg[1]])
        ok = False
        if qs:
            q, ok = solve_pose(r, qs[-1], tg, iters=3)
        if not ok:
            q, ok = solve_work_pose(r, tg, jaw, seeds=10, iters=3)
        if not ok:
            return False
        qs.append(q)
    d = r.min_distance(np.array(qs), threads=1)
    return bool(np.all(d > clear))
