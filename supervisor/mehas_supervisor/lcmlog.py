"""LCM log files, written so that a run killed midway leaves a readable log.

The writer emits the standard LCM log format (what lcm-logger writes and lcm.EventLog and
lcm-logplayer read): per event a big-endian header (sync 0xEDA1DA01, event number int64,
timestamp int64 us, channel length int32, data length int32), the channel, the data. Each event
goes to the file in one os.write() on an O_APPEND descriptor, so a kill never leaves half an
event behind the last complete one.
"""
from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import Any, Iterator

import lcm

from .lcmtypes import CHANNELS

SYNC = 0xEDA1DA01


def now_us() -> int:
    return int(time.time() * 1e6)


def encode_event(eventnum: int, utime: int, channel: str, data: bytes) -> bytes:
    """One event in the LCM log format: the header, the channel, the data."""
    ch = channel.encode()
    return struct.pack(">IqqII", SYNC, eventnum, utime, len(ch), len(data)) + ch + data


class LogWriter:
    def __init__(self, path: str | Path, append_after: int | None = None):
        """A new log at path, or (append_after = the number of events already in it) more
        events at the end of an existing one."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (0 if append_after is not None else os.O_TRUNC)
        self.fd = os.open(self.path, flags, 0o644)
        self.events = append_after or 0
        self.bytes = 0

    def write_raw(self, channel: str, data: bytes, utime: int | None = None) -> None:
        ev = encode_event(self.events, now_us() if utime is None else int(utime), channel, data)
        os.write(self.fd, ev)
        self.events += 1
        self.bytes += len(ev)

    def write(self, channel: str, msg: Any, utime: int | None = None) -> None:
        self.write_raw(channel, msg.encode(), utime)

    def close(self) -> None:
        if self.fd >= 0:
            os.fsync(self.fd)
            os.close(self.fd)
            self.fd = -1

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.close()


def read_log(path: str | Path, channels: set[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(channel, utime, decoded message) for every known channel, with lcm's own EventLog."""
    log = lcm.EventLog(str(path), "r")
    try:
        for ev in log:
            if channels is not None and ev.channel not in channels:
                continue
            t = CHANNELS.get(ev.channel)
            if t is None:
                continue
            yield ev.channel, ev.timestamp, t.decode(ev.data)
    finally:
        log.close()
