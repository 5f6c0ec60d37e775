#!/usr/bin/env python3
"""Reads a cofreed MCAP log (one file or a directory of rotated files) with the Python
`mcap` package and prints, as JSON, per-topic message counts, schema names and encodings,
metadata names and attachment names; decodes every message as JSON on the way.

    pip install mcap
    python crates/cofree-daemon/tests/read_log.py DIR_OR_FILE

Unfinalized files (no summary, e.g. after a crash) are read up to their last complete
record and listed under "truncated".
"""

import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"


def count(out, schema, channel, message):
    json.loads(message.data)  # every message is a JSON document
    out["counts"][channel.topic] = out["counts"].get(channel.topic, 0) + 1
    out["schemas"][channel.topic] = [schema.name, schema.encoding, channel.message_encoding]


def read_finalized(f, out):
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        count(out, schema, channel, message)
    for m in reader.iter_metadata():
        out["metadata"].add(m.name)
    for a in reader.iter_attachments():
        out["attachments"].add(a.name)


def read_unfinalized(f, out):
    """Streams the records of a file without footer up to its last complete one."""
    schemas, channels = {}, {}
    try:
        for r in StreamReader(f, skip_magic=False).records:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message):
                c = channels[r.channel_id]
                count(out, schemas[c.schema_id], c, r)
            elif isinstance(r, Metadata):
                out["metadata"].add(r.name)
            elif isinstance(r, Attachment):
                out["attachments"].add(r.name)
            elif isinstance(r, DataEnd):
                break
    except Exception as e:  # noqa: BLE001 - the cut: a partial record
        return type(e).__name__
    return "no footer"


def read_file(path, out):
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - len(MAGIC)))
        finalized = size >= 2 * len(MAGIC) and f.read() == MAGIC
        f.seek(0)
        if finalized:
            read_finalized(f, out)
        else:
            out["truncated"].append(f"{path.name}: {read_unfinalized(f, out)}")


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: read_log.py DIR_OR_FILE")
    root = Path(sys.argv[1])
    files = sorted(root.glob("*.mcap")) if root.is_dir() else [root]
    out = {
        "files": len(files),
        "counts": {},
        "schemas": {},
        "metadata": set(),
        "attachments": set(),
        "truncated": [],
    }
    for p in files:
        read_file(p, out)
    out["metadata"] = sorted(out["metadata"])
    out["attachments"] = sorted(out["attachments"])
    print(json.dumps(out, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
