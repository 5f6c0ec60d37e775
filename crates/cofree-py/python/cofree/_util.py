"""Small helpers the package's pipelines share: stderr logging, progress bars, JSON files and
SHA-256 digests (no dependency beyond the standard library; tqdm is imported only when a bar
is shown)."""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["eprint", "progress", "read_json", "write_json", "sha256_files", "sha256_file", "files_digest"]


def eprint(*a: Any) -> None:
    """`print` to stderr (the default ``log`` of the pipelines)."""
    print(*a, file=sys.stderr)


def progress(it: Any, total: int | None, desc: str, enabled: bool, **kw: Any) -> Any:
    """`it` wrapped in a tqdm bar on stderr (not kept after it ends; `kw` overrides tqdm's
    settings) when `enabled`, else `it` itself. With ``it=None``: a manual bar, or None."""
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(
        it, total=total, desc=desc, **{"file": sys.stderr, "leave": False, "dynamic_ncols": True, **kw}
    )


def add_version(ap: Any) -> None:
    """Adds ``--version`` (the package version) to the argparse parser `ap`."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("cofree-py")
    except PackageNotFoundError:
        v = "unknown"
    ap.add_argument("--version", action="version", version=f"%(prog)s {v}")


def read_json(path: str | Path) -> Any:
    with open(path) as f:
        return json.load(f)


def write_json(path: str | Path, obj: Any, **kw: Any) -> None:
    """`obj` as JSON into `path`, indented by 2 (`kw` goes to `json.dump`)."""
    with open(path, "w") as f:
        json.dump(obj, f, **{"indent": 2, **kw})


def sha256_files(files: Iterable[str | Path]) -> str:
    """SHA-256 (hex) over the files' bytes, in order."""
    h = hashlib.sha256()
    for p in files:
        with open(p, "rb") as f:
            for blk in iter(lambda: f.read(1 << 20), b""):
                h.update(blk)
    return h.hexdigest()


def sha256_file(path: str | Path) -> str:
    """SHA-256 (hex) of one file's bytes."""
    return sha256_files([path])


def files_digest(hashes: dict[str, str]) -> str:
    """A data set's ``manifest_sha256``: the SHA-256 of the sorted ``"<file> <sha256>"`` lines
    of its files."""
    lines = "\n".join(f"{k} {v}" for k, v in sorted(hashes.items()))
    return hashlib.sha256(lines.encode()).hexdigest()
