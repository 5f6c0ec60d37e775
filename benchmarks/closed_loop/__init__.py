"""Closed-loop simulation benchmark of CoFree (see ``benchmarks/closed_loop.md``)."""

from .profiles import IDEAL, PROFILE_NAMES, PROFILES, ErrorModel, Profile, profile_by_name
from .sim import DT, HORIZON, PERIOD_CYCLES, TAU, VARIANTS, SimConfig, make_scenario, run_episode, run_unit

__all__ = [
    "DT",
    "HORIZON",
    "IDEAL",
    "PERIOD_CYCLES",
    "PROFILES",
    "PROFILE_NAMES",
    "TAU",
    "VARIANTS",
    "ErrorModel",
    "Profile",
    "SimConfig",
    "make_scenario",
    "profile_by_name",
    "run_episode",
    "run_unit",
]
