#!/usr/bin/env python3
"""Prints this machine's time scale: how many times slower than the machine the suite's
timeouts were set on it runs a fixed CPU-bound Python workload, now (load included).

    tools/timescale.py            # e.g. "1.3"; never below 1.0
    tools/timescale.py --verbose  # with the measured times

Tests multiply their wall-clock limits by it (harness.time_scale(), the micro-VM's guest
scripts via MEHAS_TIME_SCALE), so a limit set on the reference machine carries over to a
slower host, a loaded host, or Python under TCG in the micro-VM (about 20x here). It is the
median of five runs of a 300,000-iteration integer loop, against REFERENCE_S: that workload's
median on the reference machine (2 cores, 2026-12-15: 14-23 ms idle to busy).
"""
from __future__ import annotations

import statistics
import sys
import time

REFERENCE_S = 0.020
ROUNDS = 5


def workload() -> float:
    t = time.perf_counter()
    s = 0
    for i in range(300_000):
        s += i * i % 7
    return time.perf_counter() - t


def measure() -> tuple[float, list[float]]:
    times = [workload() for _ in range(ROUNDS)]
    return max(1.0, statistics.median(times) / REFERENCE_S), times


if __name__ == "__main__":
    scale, times = measure()
    if "--verbose" in sys.argv[1:]:
        print(f"time scale {scale:.2f} (workload median {statistics.median(times) * 1e3:.1f} ms, "
              f"reference {REFERENCE_S * 1e3:.1f} ms; runs {', '.join(f'{t * 1e3:.1f}' for t in times)} ms)")
    else:
        print(f"{scale:.2f}")
