"""The five task families, one module each, behind the `TaskFamily` protocol."""

from __future__ import annotations

from ..scene import TASKS
from .base import Phase, TaskFamily
from .cups_into_bowl import CupsIntoBowl
from .handover_screwdriver import HandoverScrewdriver
from .nest_cups import NestCups
from .pour_beans import PourBeans
from .remove_pen_cap import RemovePenCap

__all__ = ["FAMILIES", "Phase", "TaskFamily", "family"]

#: The task families by name, in `TASKS` order.
FAMILIES: dict[str, TaskFamily] = {
    f.name: f for f in (PourBeans(), HandoverScrewdriver(), CupsIntoBowl(), RemovePenCap(), NestCups())
}
if tuple(FAMILIES) != TASKS:
    raise ImportError(f"task families {tuple(FAMILIES)} do not match TASKS {TASKS}")


def family(task: str) -> TaskFamily:
    """The family of `task` (one of `TASKS`)."""
    try:
        return FAMILIES[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}") from None
