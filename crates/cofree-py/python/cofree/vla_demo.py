"""A stand-in VLA process for trying `cofreed` on the simulated arms.

``python -m cofree.vla_demo [--duration 20] [--rate 10]`` publishes 16-step Cartesian chunks
over iceoryx2 (`cofree.vla.ChunkPublisher`) at ``--rate`` Hz: the two tools move towards each
other in the shared workspace (a hand-over), dwell, and move back, in cycles. The approach
deliberately overshoots so that the gate has something to block: watch the status it prints
(gate state, risk, clearance) and the daemon's MCAP log afterwards (`cofreed inspect`).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .vla import ChunkPublisher, StatusSubscriber

#: Steps per chunk and control period of the chunk (s).
H, DT = 16, 1.0 / 30.0


def chunk_at(t: float, speed: float, period: float, jaw: float = 0.02) -> np.ndarray:
    """The (H, 14) chunk of the hand-over cycle at time `t` (s): per step, per arm
    [dx dy dz (m) rx ry rz (rad) jaw (m)]. The left tool moves -y and the right +y during the
    first 45 % of each `period`, dwell, then back during the next 45 %."""
    a = np.zeros((H, 14))
    for s in range(H):
        phase = ((t + s * DT) % period) / period
        v = speed if phase < 0.45 else (0.0 if phase < 0.55 else -speed)
        a[s, 1] = -v * DT
        a[s, 8] = v * DT
        a[s, 2] = 0.2 * v * DT * np.sin(2 * np.pi * phase)
        a[s, 9] = 0.2 * v * DT * np.sin(2 * np.pi * phase)
        a[s, 6] = jaw
        a[s, 13] = jaw
    return a


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cofree.vla_demo", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds to publish")
    ap.add_argument("--rate", type=float, default=10.0, help="chunks per second")
    ap.add_argument("--speed", type=float, default=0.08, help="tool speed towards each other (m/s)")
    ap.add_argument("--period", type=float, default=8.0, help="seconds per approach-dwell-retreat cycle")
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
        pub.publish(chunk_at(now - t0, a.speed, a.period), stamp=now, z=z, dt=DT)
        n += 1
        while (s := sub.receive()) is not None:
            states[s["state"]] = states.get(s["state"], 0) + 1
            if not a.quiet and now - last_print >= 1.0:
                last_print = now
                print(f"t={now - t0:5.1f} s  gate {s['state']:<10} reason {s['reason']:<18} risk {s['risk']:.3f}  "
                      f"clearance {s['clearance_m'] * 1000:6.1f} mm", flush=True)
        next_t += 1.0 / a.rate
        time.sleep(max(0.0, next_t - time.monotonic()))
    print(f"published {n} chunks; status by gate state: {states}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
