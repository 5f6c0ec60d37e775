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
from mcap.exceptions import McapError


def read_file(path, out):
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                json.loads(message.data)  # every message is a JSON document
                out["counts"][channel.topic] = out["counts"].get(channel.topic, 0) + 1
                out["schemas"][channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
            for m in reader.iter_metadata():
                out["metadata"].add(m.name)
            for a in reader.iter_attachments():
                out["attachments"].add(a.name)
        except (McapError, EOFError, ValueError) as e:
            out["truncated"].append(f"{path.name}: {type(e).__name__}")


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: read_log.py DIR_OR_FILE")
    root = Path(sys.argv[1])
    files = sorted(root.glob("*.mcap")) if root.is_dir() else [root]
    out = {"files": len(files), "counts": {}, "schemas": {}, "metadata": set(), "attachments": set(), "truncated": []}
    for p in files:
        read_file(p, out)
    out["metadata"] = sorted(out["metadata"])
    out["attachments"] = sorted(out["attachments"])
    print(json.dumps(out, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
