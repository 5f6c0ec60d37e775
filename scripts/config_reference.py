"""Prints the Markdown reference of cofreed's configuration keys: each key's doc comment from
the Rust source and its default from `cofreed default-config` (so the README's table cannot
drift from the code). Usage: python scripts/config_reference.py [path/to/cofreed]"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "crates" / "cofree-daemon" / "src"

SECTIONS = [
    ("robot", "config.rs", "RobotConfig"),
    ("estimator", "config.rs", "EstimatorConfig"),
    ("control", "config.rs", "ControlConfig"),
    ("arms.left / arms.right", "config.rs", "ArmConfig"),
    ("driver", "../../cofree-piper/src/driver/config.rs", "DriverConfig"),
    ("sim.left / sim.right", "../../cofree-piper/src/sim/mod.rs", "SimConfig"),
    ("[[sim.faults]]", "config.rs", "ScheduledFault"),
    ("ipc", "ipc/config.rs", "IpcConfig"),
    ("log", "logging/mod.rs", "LogConfig"),
    ("log.live", "logging/live.rs", "LiveConfig"),
]


def fields(path: Path, name: str) -> list[tuple[str, str]]:
    """(field, doc) of `pub struct name` in `path`."""
    text = path.read_text()
    m = re.search(rf"pub struct {name} \{{(.*?)\n\}}", text, re.S)
    if not m:
        raise SystemExit(f"{name} not found in {path}")
    out, doc = [], []
    for raw in m.group(1).splitlines():
        line = raw.strip()
        if line.startswith("///"):
            doc.append(line[3:].strip())
        elif line.startswith("pub "):
            f = line[4:].split(":")[0].strip()
            out.append((f, " ".join(doc)))
            doc = []
        elif not line.startswith("#"):
            doc = []
    return out


def lookup(d: dict, section: str, key: str):
    sec = section.split(" / ", maxsplit=1)[0].strip("[]")
    node = d
    for part in sec.split("."):
        if part == "faults":
            return None
        node = node.get(part, {})
    return node.get(key)


def fmt(v) -> str:
    if v is None:
        return "(none)"
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return "see `cofreed default-config`"
    if isinstance(v, dict):
        return "(table below)"
    return f"`{tomllib.loads('x = 0') and _toml(v)}`"


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return str(v)


def main() -> int:
    binary = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "target" / "release" / "cofreed")
    defaults = tomllib.loads(
        subprocess.run([binary, "default-config"], check=True, capture_output=True, text=True).stdout
    )
    for section, file, struct in SECTIONS:
        title = section if section.startswith("[[") else f"[{section}]"
        print(f"\n**`{title}`**\n")
        print("| key | default | meaning |")
        print("|---|---|---|")
        for f, raw in fields(SRC / file, struct):
            doc = re.sub(r"\s*Default:? [^.]*\.?\s*$", "", raw).replace("|", "\\|")
            print(f"| `{f}` | {fmt(lookup(defaults, section, f))} | {doc} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
