"""The lossless truth record of a run on an emulated bench.

LCM's udpm transport has no flow control: on a loaded host the supervisor's reader falls behind
and the kernel drops datagrams, so the truth that `mehas run` hears live is only for progress.
The emulator (`mehas-emu --truth-log DIR`, which `mehas bench up` passes) also writes every
period's `truth_t` and `io_sample_t` into its own LCM log, `DIR/run-<run id>.lcmlog`, renamed
from `.part` when the run ends. When the run is over, `mehas run` waits for that file and merges
it into the run's log: the live MEHAS_TRUTH/MEHAS_IO events are replaced by the emulator's
complete ones, and every event is ordered by timestamp. The merged file is written beside the
log and renamed over it, so a crash mid-merge leaves the previous log intact.

A real bench has no emulator and so no truth; there the run log holds what was heard live.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import lcm

from .lcmlog import encode_event
from .lcmtypes import truth_t

TRUTH_CHANNELS = ("MEHAS_TRUTH", "MEHAS_IO")


def bench_truth_dir(bench_dir: Path, bus: str) -> Path | None:
    """The truth folder of the local bench in bench_dir, if one is up on this bus."""
    state = Path(bench_dir) / "bench.json"
    try:
        info = json.loads(state.read_text())
    except (OSError, ValueError):
        return None
    td = info.get("truth_dir")
    if not td or info.get("bus") != bus:
        return None
    pid = info.get("pids", {}).get("emulator")
    try:
        os.kill(int(pid), 0)
    except (TypeError, ValueError, ProcessLookupError):
        return None  # a stale state file: that emulator is gone
    except PermissionError:
        pass
    return Path(td)


def wait_for_run_log(truth_dir: Path, run_id: int, stall_s: float) -> Path | None:
    """Waits for DIR/run-<id>.lcmlog while the emulator is still writing it: gives up only when
    the .part file has not grown for stall_s (progress, not a wall-clock guess)."""
    final = truth_dir / f"run-{run_id}.lcmlog"
    part = truth_dir / f"run-{run_id}.lcmlog.part"
    last_size, t_change = -1, time.monotonic()
    while True:
        if final.exists():
            return final
        try:
            size = part.stat().st_size
        except OSError:
            size = -1
        if size != last_size:
            last_size, t_change = size, time.monotonic()
        elif time.monotonic() - t_change > stall_s:
            return None
        time.sleep(0.05)


@dataclass
class MergeResult:
    truth: int            # truth_t events of this run now in the log
    first_tick: int
    last_tick: int
    distinct_ticks: int
    replaced_live: int    # live MEHAS_TRUTH/MEHAS_IO events that were dropped
    events: int           # events in the merged log


def _events(path: Path):
    log = lcm.EventLog(str(path), "r")
    try:
        for ev in log:
            yield ev.channel, ev.timestamp, ev.data
    finally:
        log.close()


def merge(run_log: Path, emu_log: Path, run_id: int) -> MergeResult:
    """Rewrites run_log with the emulator's complete truth of run_id in place of the live one."""
    kept, replaced = [], 0
    for i, (ch, ts, data) in enumerate(_events(run_log)):
        if ch in TRUTH_CHANNELS:
            replaced += 1
            continue
        kept.append((ts, i, ch, data))
    ticks = []
    base = len(kept) + replaced
    for j, (ch, ts, data) in enumerate(_events(emu_log)):
        if ch not in TRUTH_CHANNELS:
            continue
        if ch == "MEHAS_TRUTH":
            m = truth_t.decode(data)
            if m.run_id != run_id % 65536:
                continue
            ticks.append(int(m.tick))
        kept.append((ts, base + j, ch, data))
    kept.sort(key=lambda e: (e[0], e[1]))
    tmp = run_log.with_name(run_log.name + ".merge")
    with open(tmp, "wb") as fh:
        for n, (ts, _, ch, data) in enumerate(kept):
            fh.write(encode_event(n, int(ts), ch, data))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, run_log)
    return MergeResult(truth=len(ticks), first_tick=min(ticks, default=-1), last_tick=max(ticks, default=-1),
                       distinct_ticks=len(set(ticks)), replaced_live=replaced, events=len(kept))
