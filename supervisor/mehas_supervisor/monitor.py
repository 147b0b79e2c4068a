"""`mehas monitor`: a live table of the nodes on a field bus: state, fault, neighbours, error
counters, state-frame rate, and the bus load."""
from __future__ import annotations

import sys
import time

from . import protocol
from .link import Link

BITS_WORST = 135


def table(link: Link, frames_per_s: float, state_rate: dict[int, float]) -> str:
    lines = [f"mehas monitor  {link.field_addr.spec()}   bus: {frames_per_s:7.0f} frames/s, "
             f"{100 * frames_per_s * BITS_WORST / 1e6:5.1f} % of 1 Mbit/s (worst-case stuffing)",
             f"{'node':>4} {'state':>8} {'fault':<26} {'nbrs':>5} {'stale':>5} {'crc':>4} {'ctr':>4} {'other':>5} "
             f"{'STATE/s':>8} {'z1 [mm]':>9} {'age':>6}"]
    now = time.monotonic()
    for n in sorted(link.nodes):
        v = link.nodes[n]
        s = v.signals
        age = now - v.last_status_t if v.last_status_t else float("inf")
        state = protocol.STATE_NAMES.get(v.state, "?") if age < 1.0 else "silent"
        lines.append(f"{n:>4} {state:>8} {protocol.fault_name(v.fault):<26} {s.get('n_active', 0):>5} "
                     f"{s.get('n_stale', 0):>5} {s.get('crc_errors', 0):>4} {s.get('counter_errors', 0):>4} "
                     f"{s.get('other_drops', 0):>5} {state_rate.get(n, 0.0):>8.0f} {1e3 * v.z1_m:>9.3f} {age:>5.1f}s")
    if not link.nodes:
        lines.append("  (no node heard yet)")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="mehas monitor", description="live table of node states, faults, neighbours and bus load")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--interval", type=float, default=0.5)
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = until Ctrl-C)")
    a = ap.parse_args(argv)
    tty = sys.stdout.isatty()
    with Link(a.bus) as link:
        t_end = time.monotonic() + a.duration if a.duration > 0 else float("inf")
        last_frames, last_t = link.rx_frames, time.monotonic()
        last_states = {}
        try:
            while time.monotonic() < t_end:
                time.sleep(a.interval)
                now = time.monotonic()
                dt = now - last_t
                fps = (link.rx_frames - last_frames) / dt
                rates = {n: (v.state_frames - last_states.get(n, 0)) / dt for n, v in link.nodes.items()}
                last_states = {n: v.state_frames for n, v in link.nodes.items()}
                last_frames, last_t = link.rx_frames, now
                out = table(link, fps, rates)
                sys.stdout.write(("\x1b[H\x1b[2J" if tty else "") + out + "\n" + ("" if tty else "\n"))
                sys.stdout.flush()
        except KeyboardInterrupt:
            pass
    return 0
