"""A stand-in VLA process for trying `cofreed` on the simulated arms.

``python -m cofree.vla_demo [--duration 20] [--rate 10]`` publishes 16-step chunks of absolute
joint targets over iceoryx2 (`cofree.vla.ChunkPublisher`) at ``--rate`` Hz: the two arms swing
towards each other into the shared workspace (a hand-over) and back, in cycles. The swing
deliberately goes too far (the tools would overlap) so that the gate has something to
block: watch the status it prints (gate state, risk, clearance) and the daemon's MCAP log
afterwards (`cofreed inspect`).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ._util import add_version
from .vla import ChunkPublisher, StatusSubscriber

#: Steps per chunk and control period of the chunk (s).
H, DT = 16, 1.0 / 30.0


#: Joint postures (left j1..6, right j1..6, left jaw, right jaw): the simulated arms' start
#: pose (tools ~0.3 m apart) and one where the tools would overlap in the middle.
APART = np.array([-0.3, 1.2, -1.0, 0.0, 0.5, 0.0, 0.3, 1.2, -1.0, 0.0, -0.5, 0.0, 0.02, 0.02])
TOGETHER = np.array([-0.8, 1.7, -1.4, 0.0, 0.6, 0.0, 0.8, 1.7, -1.4, 0.0, -0.6, 0.0, 0.02, 0.02])


def chunk_at(t: float, period: float, reach: float = 1.0) -> np.ndarray:
    """The (H, 14) absolute joint chunk of the hand-over cycle at time `t` (s): a smooth
    (cosine) swing from `APART` towards `TOGETHER` and back every `period` seconds; `reach`
    scales how far into the shared workspace it goes (1: until the tools overlap)."""
    s = (t + np.arange(H) * DT) % period / period
    w = reach * 0.5 * (1.0 - np.cos(2.0 * np.pi * s))
    return APART[None, :] + w[:, None] * (TOGETHER - APART)[None, :]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cofree.vla_demo", description=__doc__.splitlines()[0])
    add_version(ap)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds to publish")
    ap.add_argument("--rate", type=float, default=10.0, help="chunks per second")
    ap.add_argument("--period", type=float, default=8.0, help="seconds per approach-retreat cycle")
    ap.add_argument("--reach", type=float, default=1.0, help="how far into the shared workspace (1: overlap)")
    ap.add_argument("--z-dim", type=int, default=64, help="visual embedding size (the risk model's)")
    ap.add_argument("--service", default="cofree/chunks")
    ap.add_argument("--status-service", default="cofree/status")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    z = np.tanh(rng.normal(0.0, 0.5, a.z_dim))
    pub = ChunkPublisher(a.service)
    sub = StatusSubscriber(a.status_service)
    t0 = time.monotonic()
    next_t = t0
    states: dict[str, int] = {}
    last_print = 0.0
    n = 0
    while (now := time.monotonic()) - t0 < a.duration:
        pub.publish(chunk_at(now - t0, a.period, a.reach), stamp=now, z=z, dt=DT, mode="joint")
        n += 1
        while (s := sub.receive()) is not None:
            states[s["state"]] = states.get(s["state"], 0) + 1
            if not a.quiet and now - last_print >= 1.0:
                last_print = now
                print(
                    f"t={now - t0:5.1f} s  gate {s['state']:<10} reason {s['reason']:<18} risk {s['risk']:.3f}  "
                    f"clearance {s['clearance_m'] * 1000:6.1f} mm",
                    flush=True,
                )
        next_t += 1.0 / a.rate
        time.sleep(max(0.0, next_t - time.monotonic()))
    print(f"published {n} chunks; status by gate state: {states}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
