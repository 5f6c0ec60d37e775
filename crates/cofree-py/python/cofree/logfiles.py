"""The MCAP files of a `cofreed` log, below the per-cycle alignment of `cofree.logs`: which
files a log has (one file or a directory of rotated files), their content hash, their JSON
records in log order (an unfinalized file up to its last complete chunk), the ``cofree``
metadata record and the writer's health counters. Needs the ``mcap`` package (the ``logs``
extra) for reading."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ._util import sha256_files

__all__ = [
    "log_files",
    "content_hash",
    "iter_records",
    "read_topics",
    "read_metadata",
    "read_log_health",
    "STATS_METADATA",
]


def log_files(path: str | Path) -> list[Path]:
    """The ``.mcap`` files of a log: the file itself, or a directory's files in name order
    (rotated files are named by their start time)."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise FileNotFoundError(f"{p}: no .mcap files")
        return files
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log")
    return [p]


#: SHA-256 over the files' bytes, in order (a log's content hash).
content_hash = sha256_files


def iter_records(
    files: Iterable[Path], errors: list[str] | None = None
) -> Iterator[tuple[str, dict[str, Any]]]:
    """(topic, decoded JSON message) of every message of `files`, in file order, then log
    order. Reads with the streaming reader so that an unfinalized (truncated) file yields
    its complete chunks; the error that ended a file early goes to `errors`."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    for f in files:
        channels: dict[int, str] = {}
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Channel):
                        channels[rec.id] = rec.topic
                    elif isinstance(rec, Message):
                        topic = channels.get(rec.channel_id)
                        if topic is not None:
                            yield topic, json.loads(rec.data)
            except Exception as e:  # noqa: BLE001 - a truncated file ends in any decoding error
                if errors is not None:
                    errors.append(f"{f.name}: {type(e).__name__}: {e}")


def read_topics(path: str | Path, errors: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Every decoded JSON message of the log at `path` (one file or a directory of rotated
    files), grouped by topic, each topic's messages in the order they were written. Reads
    unfinalized files up to their last complete chunk (see [`iter_records`]); the error
    that ended a file early goes to `errors`."""
    out: dict[str, list[dict[str, Any]]] = {}
    for topic, rec in iter_records(log_files(path), errors):
        out.setdefault(topic, []).append(rec)
    return out


def read_metadata(files: list[Path]) -> dict[str, str]:
    """The ``cofree`` metadata record (config TOML, model hash, thresholds) of the first file
    that has one (the streaming reader: an unfinalized file works too)."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    for f in files:
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Metadata) and rec.name == "cofree":
                        return dict(rec.metadata)
            except Exception:  # noqa: BLE001 - truncated
                pass
    return {}


#: The MCAP magic a finalized file ends with.
_MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Name of the writer's loss-counter metadata record (``logging::STATS_METADATA``).
STATS_METADATA = "cofree.log"


def read_log_health(files: list[Path]) -> dict[str, Any]:
    """How complete a log is: ``truncated`` (names of the files without their footer: a
    crash, SIGKILL or power loss; they are read up to their last complete chunk) and the
    writer's loss counters from its ``cofree.log`` metadata records (the largest of each
    daemon run, summed over runs): ``dropped``, ``dropped_queue``, ``dropped_write``,
    ``degraded_episodes``, ``degraded_s``, ``runs`` (how many runs wrote counters) and
    ``errors`` (the decoding error that ended each cut file)."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    truncated: list[str] = []
    errors: list[str] = []
    runs: dict[str, dict[str, str]] = {}

    def key(m: dict[str, str]) -> tuple[float, float]:
        return float(m.get("dropped", 0) or 0), float(m.get("degraded_s", 0) or 0)

    for f in files:
        data = Path(f).read_bytes()
        if len(data) < 2 * len(_MCAP_MAGIC) or not data.endswith(_MCAP_MAGIC):
            truncated.append(Path(f).name)
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Metadata) and rec.name == STATS_METADATA:
                        m = dict(rec.metadata)
                        run = m.get("run_id", "")
                        if run not in runs or key(m) >= key(runs[run]):
                            runs[run] = m
            except Exception as e:  # noqa: BLE001 - truncated: the records before the cut count
                errors.append(f"{Path(f).name}: {type(e).__name__}: {e}")
    out: dict[str, Any] = {"truncated": truncated, "runs": len(runs), "errors": errors}
    for k in ("dropped", "dropped_queue", "dropped_write", "degraded_episodes"):
        out[k] = sum(int(m.get(k, 0) or 0) for m in runs.values())
    out["degraded_s"] = sum(float(m.get("degraded_s", 0) or 0) for m in runs.values())
    return out
