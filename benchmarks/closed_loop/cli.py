"""Command-line helpers the benchmark scripts share (`closed_loop.py`,
`closed_loop_daemon.py`, `closed_loop_finetune.py`)."""

from __future__ import annotations

import os
from pathlib import Path

from cofree._util import sha256_file as _sha256_file

__all__ = ["TASKS", "init_worker", "parse_list", "sha256_file"]

#: The benchmarks' task order (the rows of their tables).
TASKS = ("pour_beans", "remove_pen_cap", "handover_screwdriver", "cups_into_bowl", "nest_cups")


def parse_list(arg: str | None, allowed: tuple[str, ...], what: str) -> list[str]:
    """The comma-separated values of option ``--what`` (None: all of `allowed`); exits with
    a message on a value not in `allowed` or an empty list."""
    if arg is None:
        return list(allowed)
    items = [a.strip() for a in arg.split(",") if a.strip()]
    bad = [a for a in items if a not in allowed]
    if bad or not items:
        raise SystemExit(f"--{what}: unknown {bad or 'empty list'}; choose from {','.join(allowed)}")
    return items


def sha256_file(path: Path) -> str | None:
    """SHA-256 (hex) of the file at `path` (`cofree._util.sha256_file`), or None when it
    cannot be read."""
    try:
        return _sha256_file(path)
    except OSError:
        return None


def init_worker() -> None:
    """Initializer of a benchmark worker process: one labeller thread per process."""
    os.environ["RAYON_NUM_THREADS"] = "1"
