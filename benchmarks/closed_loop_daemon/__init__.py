"""The closed-loop benchmark's trials through the deployed path (`cofreed`, iceoryx2, the
simulated PiPER CAN firmware); see ``benchmarks/closed_loop_daemon.py``."""

from .check import FIELDS, cofreed_replay, read_log, rerun_log
from .config import pipeline_toml, sim_toml
from .episode import decision_summary, run_daemon_episode

__all__ = [
    "FIELDS",
    "cofreed_replay",
    "decision_summary",
    "pipeline_toml",
    "read_log",
    "rerun_log",
    "run_daemon_episode",
    "sim_toml",
]
