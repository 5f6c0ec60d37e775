"""`cofree.logs.DecoderFactory` and `cofree.logs.open_reader`: the `mcap` package's readers on
the committed `cofreed` log (tests/data/replay/demo.mcap), every decoded message checked
against the JSON schema of its channel, and copies of the log cut short as a crash leaves
them."""

import io
import json
from collections import Counter
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.exceptions import InvalidMagic
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from cofree import logs

LOG = Path(__file__).resolve().parents[3] / "tests" / "data" / "replay" / "demo.mcap"


def key(topic, msg):
    """A comparable form of one decoded message (NaN-safe: compared as JSON text)."""
    return topic, json.dumps(msg, sort_keys=True)


def decoded(reader, **kw):
    return [key(channel.topic, msg) for _, channel, _, msg in reader.iter_decoded_messages(**kw)]


@pytest.fixture(scope="module")
def full():
    """The log's messages in file order, as ``make_reader`` decodes them with our factory."""
    with LOG.open("rb") as f:
        out = decoded(make_reader(f, decoder_factories=[logs.DecoderFactory()]), log_time_order=False)
    assert out
    return out


@pytest.fixture(scope="module")
def chunk_ends():
    """(end offset, message count) of every chunk of the log, from its summary's chunk index."""
    out = []
    with LOG.open("rb") as f:
        summary = make_reader(f).get_summary()
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 1 + 8)  # past the record's opcode and length
            records = breakup_chunk(Chunk.read(ReadDataStream(f)))
            out.append(
                (ci.chunk_start_offset + ci.chunk_length, sum(isinstance(r, Message) for r in records))
            )
    # every message is in a chunk, so the chunks tell what a cut file has
    assert sum(n for _, n in out) == summary.statistics.message_count
    return sorted(out)


def complete_messages(chunk_ends, size):
    """How many messages the chunks wholly within the first `size` bytes hold."""
    return sum(n for end, n in chunk_ends if end <= size)


def cut_copy(tmp_path, size):
    p = tmp_path / f"cut_{size}.mcap"
    p.write_bytes(LOG.read_bytes()[:size])
    return p


def test_every_message_validates_against_its_channel_schema():
    jsonschema = pytest.importorskip("jsonschema")
    validators = {}
    failures = []
    topics = set()
    n = 0
    with LOG.open("rb") as f:
        reader = make_reader(f, decoder_factories=[logs.DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            assert isinstance(msg, dict)
            if schema.id not in validators:
                doc = json.loads(schema.data)
                cls = jsonschema.validators.validator_for(doc)
                cls.check_schema(doc)
                validators[schema.id] = cls(doc)
            failures += [
                f"{channel.topic} seq {message.sequence} at {list(e.absolute_path)}: {e.message}"
                for e in validators[schema.id].iter_errors(msg)
            ]
            topics.add(channel.topic)
            n += 1
    assert not failures, f"{len(failures)} schema violations, first: {failures[:5]}"
    stats = summary.statistics
    assert n == stats.message_count > 0
    # every channel that has messages was checked
    assert topics == {c.topic for c in summary.channels.values() if stats.channel_message_counts.get(c.id)}


def test_the_schemas_reject_a_message_without_a_required_field():
    """Validation above means something: each channel's schema rejects one of its own
    messages once a required field is dropped."""
    jsonschema = pytest.importorskip("jsonschema")
    first = {}
    with LOG.open("rb") as f:
        for schema, _, _, msg in make_reader(
            f, decoder_factories=[logs.DecoderFactory()]
        ).iter_decoded_messages(log_time_order=False):
            first.setdefault(schema.id, (schema, msg))
    assert first
    for schema, msg in first.values():
        doc = json.loads(schema.data)
        validator = jsonschema.validators.validator_for(doc)(doc)
        assert validator.is_valid(msg), schema.name
        required = doc.get("required") or []
        assert required, f"{schema.name} requires no field"
        broken = {k: v for k, v in msg.items() if k != required[0]}
        assert not validator.is_valid(broken), f"{schema.name} accepts a message without {required[0]}"


def test_make_reader_decodes_what_iter_records_reads(full):
    records = [key(topic, msg) for topic, msg in logs.iter_records([LOG])]
    assert len(full) == len(records) > 0
    assert full == records
    # in log-time order (the reader's default) the same messages, reordered
    with LOG.open("rb") as f:
        by_time = decoded(make_reader(f, decoder_factories=[logs.DecoderFactory()]))
    assert Counter(by_time) == Counter(records)


def test_open_reader_reads_a_finalized_file_whole(full):
    with logs.open_reader(LOG) as reader:
        assert decoded(reader, log_time_order=False) == full
        assert reader.error is None
        # a seekable source serves further queries
        times = [m.log_time for _, _, m in reader.iter_messages()]
        assert times == sorted(times) and len(times) == len(full)
        summary = reader.get_summary()
        assert summary.statistics is not None and summary.statistics.message_count == len(full)
        assert any(m.name == "cofree" for m in reader.iter_metadata())


def test_the_factory_decodes_json_and_the_protobuf_schemas_it_is_given():
    factory = logs.DecoderFactory()
    assert factory.decoder_for("json", None)(b'{"a": [1, null]}') == {"a": [1, None]}
    # protobuf needs its schema (a FileDescriptorSet); other encodings are not ours
    assert factory.decoder_for("protobuf", None) is None
    assert factory.decoder_for("cdr", None) is None
    pb = pytest.importorskip("google.protobuf.descriptor_pb2")
    ts = pytest.importorskip("google.protobuf.timestamp_pb2")
    fds = pb.FileDescriptorSet()
    ts.DESCRIPTOR.CopyToProto(fds.file.add())

    class Schema:
        name = "google.protobuf.Timestamp"
        encoding = "protobuf"
        data = fds.SerializeToString()

    decode = factory.decoder_for("protobuf", Schema)
    msg = decode(ts.Timestamp(seconds=7, nanos=9).SerializeToString())
    assert (msg.seconds, msg.nanos) == (7, 9)


@pytest.mark.parametrize("cut", [0.3, 0.7, -3], ids=["30%", "70%", "minus 3 bytes"])
def test_a_cut_file_reads_a_prefix_of_the_log(tmp_path, full, chunk_ends, cut):
    size = LOG.stat().st_size
    n = int(size * cut) if isinstance(cut, float) else size + cut
    path = cut_copy(tmp_path, n)
    with logs.open_reader(path) as reader:
        got = decoded(reader, log_time_order=False)
        assert reader.error is not None  # it has no footer
        # default (log-time) order: the same messages, sorted by log time
        times = [m.log_time for _, _, m in reader.iter_messages()]
        by_time = decoded(reader)
    assert got, "nothing read before the cut"
    assert got == full[: len(got)]
    assert len(got) == complete_messages(chunk_ends, n)
    if n < chunk_ends[-1][0]:
        assert len(got) < len(full)
    assert times == sorted(times)
    assert Counter(by_time) == Counter(got)


def test_a_cut_file_reads_up_to_its_last_complete_chunk(tmp_path, full, chunk_ends):
    for end, _ in chunk_ends:
        for size in (end - 1, end):
            with logs.open_reader(cut_copy(tmp_path, size)) as reader:
                got = decoded(reader, log_time_order=False)
            assert len(got) == complete_messages(chunk_ends, size), size
            assert got == full[: len(got)], size


class Pipe(io.RawIOBase):
    """A non-seekable byte source."""

    def __init__(self, data):
        self._data = io.BytesIO(data)

    def readable(self):
        return True

    def readinto(self, b):
        return self._data.readinto(b)


def test_a_cut_stream_reads_once(full, chunk_ends):
    n = int(LOG.stat().st_size * 0.5)
    reader = logs.open_reader(io.BufferedReader(Pipe(LOG.read_bytes()[:n])))
    got = decoded(reader, log_time_order=False)
    assert got and got == full[: len(got)]
    assert len(got) == complete_messages(chunk_ends, n)
    with pytest.raises(RuntimeError):
        list(reader.iter_messages())


def test_open_reader_tells_a_cut_file_from_another_format(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with logs.open_reader(empty) as reader:
        assert list(reader.iter_decoded_messages()) == []
        assert reader.error is not None
    other = tmp_path / "other.mcap"
    other.write_bytes(b'{"not": "an mcap file"}')
    with pytest.raises(InvalidMagic):
        logs.open_reader(other)
