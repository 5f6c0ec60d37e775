"""The MCAP files of a `cofreed` log, below the per-cycle alignment of `cofree.logs`: which
files a log has (one file or a directory of rotated files), their content hash, their JSON
records in log order (an unfinalized file up to its last complete chunk), the ``cofree``
metadata record and the writer's health counters. Needs the ``mcap`` package (the ``logs``
extra) for reading.

A log also carries the Foxglove 3D view (``/cofree/scene``, ``/cofree/transforms``,
``/cofree/log``: the well-known ``foxglove.*`` schemas, protobuf-encoded); `iter_records`
yields the JSON records only.

For the ``mcap`` package's own reader interface: `DecoderFactory` decodes the JSON channels
(and, with the ``protobuf`` package, the Foxglove ones) in ``iter_decoded_messages``, and
`open_reader` gives a reader (`LogReader`) that also reads a file cut short by a crash, up to
its last complete chunk."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from ._util import sha256_files

_McapDecoderFactory: type
_McapReader: type
try:
    from mcap.decoder import DecoderFactory as _McapDecoderFactory
    from mcap.reader import McapReader as _McapReader
except ImportError:  # without the `logs` extra the module still imports; reading needs mcap
    _McapDecoderFactory = _McapReader = object

__all__ = [
    "log_files",
    "content_hash",
    "iter_records",
    "read_topics",
    "read_metadata",
    "read_log_health",
    "STATS_METADATA",
    "DecoderFactory",
    "protobuf_message_class",
    "LogReader",
    "open_reader",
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
    order (the JSON channels only: the Foxglove view's protobuf channels are skipped). Reads
    with the streaming reader so that an unfinalized (truncated) file yields its complete
    chunks; the error that ended a file early goes to `errors`."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    for f in files:
        channels: dict[int, str] = {}
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Channel):
                        if rec.message_encoding == JSON_ENCODING:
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


#: The ``message_encoding`` of every `cofreed` channel.
JSON_ENCODING = "json"


#: The ``message_encoding`` of the Foxglove view's channels (``foxglove.SceneUpdate``, ...).
PROTOBUF_ENCODING = "protobuf"


def protobuf_message_class(schema: Any) -> Any:
    """The message class of a ``protobuf`` schema record (its data: a serialized
    ``FileDescriptorSet``, as the Foxglove schemas are published), built with the
    ``protobuf`` package; `ImportError` without it, `KeyError` when the set lacks the
    schema's message type."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = list(descriptor_pb2.FileDescriptorSet.FromString(schema.data).file)
    pool = descriptor_pool.DescriptorPool()
    # dependencies first, whatever order the set lists them in
    added: set[str] = set()
    while files:
        ready = [f for f in files if all(d in added for d in f.dependency)]
        if not ready:
            raise KeyError(f"{schema.name}: unresolved imports {[f.name for f in files]}")
        for f in ready:
            pool.Add(f)
            added.add(f.name)
            files.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


class DecoderFactory(_McapDecoderFactory):
    """Decoder factory (`mcap.decoder.DecoderFactory`) for a log's channels: pass it in
    ``decoder_factories`` of ``mcap.reader.make_reader`` or `open_reader`, and
    ``iter_decoded_messages`` yields each JSON message decoded as `iter_records` decodes it
    (a JSON object as a dict), and each message of the Foxglove view (protobuf) as a message
    of its schema's class, when the ``protobuf`` package is installed (else those channels
    are left to the reader's other factories, e.g. ``mcap-protobuf-support``'s)."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
        """`json.loads` for a channel whose message encoding is ``"json"`` (whatever its schema,
        or none); the schema's message class's ``FromString`` for a ``"protobuf"`` channel with
        a protobuf schema; else None (not ours to decode)."""
        if message_encoding == JSON_ENCODING:
            return json.loads
        if message_encoding == PROTOBUF_ENCODING and schema is not None and schema.encoding == "protobuf":
            try:
                return protobuf_message_class(schema).FromString
            except ImportError:
                return None
        return None


def _time_range(
    start_time: int | None,
    end_time: int | None,
    starting_at: int | None,
    starting_after: int | None,
    ending_at: int | None,
    ending_before: int | None,
) -> tuple[int | None, int | None]:
    """The half-open log-time range ``[start, end)`` (ns) of `McapReader.iter_messages`'s
    bounds: at most one lower and one upper bound; ``start_time`` / ``end_time`` are the
    older names of ``starting_at`` / ``ending_before``."""
    lower = [b is not None for b in (start_time, starting_at, starting_after)]
    upper = [b is not None for b in (end_time, ending_at, ending_before)]
    if sum(lower) > 1 or sum(upper) > 1:
        raise ValueError("at most one lower and one upper log-time bound")
    start = starting_at if starting_at is not None else start_time
    if starting_after is not None:
        start = starting_after + 1
    end = ending_before if ending_before is not None else end_time
    if ending_at is not None:
        end = ending_at + 1
    if start is not None and end is not None and start > end:
        raise ValueError("end time cannot come before start time")
    return start, end


class LogReader(_McapReader):
    """An ``mcap.reader.McapReader`` over one MCAP file of a log that also reads a file cut
    short by a crash (SIGKILL, power loss: no summary, no footer), where ``make_reader``'s
    reader fails for want of the footer. Every query reads the file front to back (as
    `iter_records` does) and ends, without raising, at the first record that cannot be read,
    so a cut file yields every message of its complete chunks, in file order; why the latest
    query ended before the footer is in `error`.

    `source` is a path (opened here and closed by `close`, or at the end of a ``with`` block)
    or a binary stream (left open); a seekable one serves any number of queries, a
    non-seekable one (a pipe) a single one. `decoder_factories` default to a `DecoderFactory`.
    With `validate_crcs`, a chunk whose CRC does not match raises
    ``mcap.stream_reader.CRCValidationError`` (corruption, which a cut never causes). Bytes
    at the start that are not the MCAP magic (or a cut part of it) raise
    ``mcap.exceptions.InvalidMagic``."""

    def __init__(
        self,
        source: str | Path | IO[bytes],
        decoder_factories: Iterable[Any] | None = None,
        *,
        validate_crcs: bool = False,
    ):
        from mcap.exceptions import InvalidMagic

        super().__init__(
            decoder_factories=(DecoderFactory(),) if decoder_factories is None else decoder_factories
        )
        self._owned = isinstance(source, str | Path)
        stream: IO[bytes] = open(source, "rb") if isinstance(source, str | Path) else source  # noqa: SIM115 - closed by close()
        self._stream = stream
        self._validate_crcs = validate_crcs
        self._start: int | None = stream.tell() if stream.seekable() else None
        self._spent = False
        #: Why the latest query ended before the file's footer (``"EndOfFile"`` and the like for
        #: a cut file); None when it read through the footer, and before the first query.
        self.error: str | None = None
        if self._start is not None:
            head = stream.read(len(_MCAP_MAGIC))
            stream.seek(self._start)
            if not _MCAP_MAGIC.startswith(head):
                self.close()
                raise InvalidMagic(tuple(head))

    def close(self) -> None:
        """Closes the file if this reader opened it (a stream passed in stays open)."""
        if self._owned:
            self._stream.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _records(self) -> Iterator[Any]:
        """The records of one pass over the file (chunks broken up into their records), up to
        the footer or the first record that cannot be read."""
        from mcap.exceptions import InvalidMagic
        from mcap.stream_reader import CRCValidationError, StreamReader

        if self._start is None:
            if self._spent:
                raise RuntimeError("cannot use more than one query against a non-seekable stream")
            self._spent = True
        else:
            self._stream.seek(self._start)
        self.error = None
        first = True
        reader = StreamReader(
            self._stream, skip_magic=False, emit_chunks=False, validate_crcs=self._validate_crcs
        )
        try:
            for rec in reader.records:
                first = False
                yield rec
        # a cut file ends in whichever decoding error its last bytes give
        except Exception as e:
            if isinstance(e, CRCValidationError) or (first and isinstance(e, InvalidMagic)):
                raise
            self.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__

    def _messages(
        self, topics: set[str] | None, start: int | None, end: int | None
    ) -> Iterator[tuple[Any, Any, Any]]:
        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Schema

        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                if rec.schema_id != 0 and rec.schema_id not in schemas:
                    raise McapError(f"no schema record found with id {rec.schema_id}")
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                channel = channels.get(rec.channel_id)
                if channel is None:
                    raise McapError(f"no channel record found with id {rec.channel_id}")
                if topics is not None and channel.topic not in topics:
                    continue
                if (start is not None and rec.log_time < start) or (end is not None and rec.log_time >= end):
                    continue
                yield (schemas[channel.schema_id] if channel.schema_id != 0 else None), channel, rec

    def iter_messages(
        self,
        topics: Iterable[str] | str | None = None,
        start_time: int | None = None,
        end_time: int | None = None,
        log_time_order: bool = True,
        reverse: bool = False,
        *,
        starting_at: int | None = None,
        starting_after: int | None = None,
        ending_at: int | None = None,
        ending_before: int | None = None,
    ) -> Iterator[tuple[Any, Any, Any]]:
        """(schema, channel, message) of the messages read (see ``McapReader.iter_messages``
        for the arguments). In log-time order (`reverse`: descending) the messages are sorted
        once all are read; with ``log_time_order=False`` they come in file order as they are
        read (a cut file's are then a prefix of what the whole file gives)."""
        start, end = _time_range(start_time, end_time, starting_at, starting_after, ending_at, ending_before)
        if reverse and not log_time_order:
            raise ValueError("reverse is only valid with log_time_order=True")
        wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        messages = self._messages(wanted, start, end)
        if log_time_order:
            yield from sorted(messages, key=lambda m: m[2].log_time, reverse=reverse)
        else:
            yield from messages

    def get_header(self) -> Any:
        """The file's Header record (``McapError`` when the file has none)."""
        from mcap.exceptions import McapError
        from mcap.records import Header

        for rec in self._records():
            if isinstance(rec, Header):
                return rec
            raise McapError(f"expected header at beginning of MCAP file, found {type(rec)}")
        raise McapError(f"no header record ({self.error})")

    def get_summary(self) -> Any:
        """An ``mcap.summary.Summary`` of the records read: the schemas and channels, and, from
        a finalized file's summary section, the statistics and indexes (a cut file has neither,
        but its schemas and channels before the cut)."""
        from mcap.records import AttachmentIndex, Channel, ChunkIndex, MetadataIndex, Schema, Statistics
        from mcap.summary import Summary

        summary = Summary()
        for rec in self._records():
            if isinstance(rec, Schema):
                summary.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                summary.channels[rec.id] = rec
            elif isinstance(rec, Statistics):
                summary.statistics = rec
            elif isinstance(rec, ChunkIndex):
                summary.chunk_indexes.append(rec)
            elif isinstance(rec, AttachmentIndex):
                summary.attachment_indexes.append(rec)
            elif isinstance(rec, MetadataIndex):
                summary.metadata_indexes.append(rec)
        return summary

    def iter_attachments(self) -> Iterator[Any]:
        """The Attachment records read."""
        from mcap.records import Attachment

        return (r for r in self._records() if isinstance(r, Attachment))

    def iter_metadata(self) -> Iterator[Any]:
        """The Metadata records read (the ``cofree`` config record, the writer's counters)."""
        from mcap.records import Metadata

        return (r for r in self._records() if isinstance(r, Metadata))


def open_reader(
    source: str | Path | IO[bytes],
    decoder_factories: Iterable[Any] | None = None,
    *,
    validate_crcs: bool = False,
) -> LogReader:
    """A `LogReader` of one MCAP file (a path or a binary stream), finalized or cut short by
    a crash, decoding the JSON channels (`DecoderFactory`) unless other `decoder_factories`
    are given. Use it in a ``with`` block to close a file it opened; for a directory of
    rotated files, open each of `log_files`::

        with open_reader("crashed.mcap") as reader:
            for schema, channel, message, record in reader.iter_decoded_messages(log_time_order=False):
                ...
    """
    return LogReader(source, decoder_factories, validate_crcs=validate_crcs)
