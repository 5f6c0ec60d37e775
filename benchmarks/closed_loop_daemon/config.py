"""The `cofreed` configuration of a deployed-path trial: the simulated arms' power-up state
and the control step's `PipelineConfig`, as TOML sections appended to the config that
`cofree.daemon.Daemon` writes."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["pipeline_toml", "sim_toml", "toml_value"]


def toml_value(v: Any) -> str:
    """One TOML value: bools, ints, floats (shortest round-trip form, so the daemon parses
    the same f64), strings and lists of those."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(ch in r for ch in ".en") else r + ".0"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}: {v!r}")


def _table(name: str, d: dict[str, Any], out: list[str]) -> None:
    """`[name]` with the scalar keys of `d`, then its sub-tables (None values are left out:
    TOML has no null, and an absent key keeps the serde default, which is None)."""
    out.append(f"[{name}]")
    subs = []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            subs.append((k, v))
        else:
            out.append(f"{k} = {toml_value(v)}")
    out.append("")
    for k, v in subs:
        _table(f"{name}.{k}", v, out)


def pipeline_toml(config: dict[str, Any]) -> str:
    """`[pipeline]` (and its sub-tables) holding `config`, a full `PipelineConfig` as
    `cofree.Pipeline(...).config` returns it."""
    out: list[str] = []
    _table("pipeline", config, out)
    return "\n".join(out) + "\n"


def sim_toml(q0: np.ndarray) -> str:
    """`[sim.left]` / `[sim.right]`: both simulated arms power up at the joint vector `q0`
    (robot order: left j1..6, right j1..6 (rad), left / right gripper joint (m); the firmware's
    gripper opening is twice the joint)."""
    q0 = np.asarray(q0, float)
    out = []
    for k, arm in enumerate(("left", "right")):
        joints = [float(v) for v in q0[6 * k : 6 * k + 6]]
        out += [
            f"[sim.{arm}]",
            f"initial_q_rad = {toml_value(joints)}",
            f"initial_gripper_m = {toml_value(float(2.0 * q0[12 + k]))}",
            "",
        ]
    return "\n".join(out) + "\n"
