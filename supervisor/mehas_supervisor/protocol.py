"""The mehas CAN protocol in Python: the DBC (cantools) plus the end-to-end protection.

IDs carry the node id (ID = function << 7 | node). The DBC defines node-specific frames for the
template nodes 1..8; this module encodes and decodes any node 1..127 with the node-1 template,
so it works for every bench size. Physical values are SI (the DBC's scalings).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "firmware" / "proto" / "mehas.dbc"

FN = {
    "ESTOP": 0x0, "RUN_CMD": 0x1, "STATE": 0x2, "STATE_S": 0x3, "IO_SENS_A": 0x4,
    "IO_SENS_B": 0x5, "IO_VALVE": 0x6, "PARAM_RSP": 0xB, "PARAM_REQ": 0xC, "STATUS": 0xE,
}
FN_NAME = {v: k for k, v in FN.items()}
COUNTER_MOD = 15

STATE_NAMES = {0: "BOOT", 1: "IDLE", 2: "ARMED", 3: "RUNNING", 4: "FAULT"}
FAULT_NAMES = {0: "none", 1: "supervisor heartbeat lost", 2: "sensor timeout", 3: "e-stop",
               4: "core error", 5: "configure rejected", 6: "I/O timeout", 7: "bus-off",
               8: "transmit queue blocked", 9: "no neighbour left"}
FAULT_ESTOP = 3
FAULT_NBR_LOST_BASE = 0x80  # 0x80 | id: neighbour id lost (policy "fault")
FAULT_CODES = sorted(FAULT_NAMES) + [FAULT_NBR_LOST_BASE | i for i in range(1, 128)]


def fault_name(code: int) -> str:
    """The fault's text (docs/node.md, fault table); 0x80 | id names the lost neighbour."""
    code = int(code)
    if code & FAULT_NBR_LOST_BASE and code & 0x7F:
        return f"neighbour {code & 0x7F} lost"
    return FAULT_NAMES.get(code, f"fault code {code}")

CMD = {"ARM": 1, "START": 2, "STOP": 3, "RESET_FAULT": 4}
OP = {"READ": 1, "WRITE": 2, "SAVE": 3, "RESTORE": 4, "DEFAULTS": 5}
ERR_NAMES = {0: "ok", -1: "bad argument", -2: "unknown parameter", -3: "value out of range",
             -4: "value not finite", -5: "value must be an integer", -6: "not allowed in this state",
             -7: "parameter set inconsistent", -8: "unknown node"}


def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(frame_id: int, data: bytes) -> int:
    return crc8_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + bytes(data[1:8]))


def can_id(fn: str | int, node: int) -> int:
    f = FN[fn] if isinstance(fn, str) else fn
    return (f << 7) | (node & 0x7F)


_DB: cantools.database.Database | None = None


def database() -> cantools.database.Database:
    global _DB
    if _DB is None:
        _DB = cantools.database.load_file(str(DBC_PATH))
    return _DB


def _template(kind: str, node: int):
    db = database()
    if kind == "ESTOP":
        return db.get_message_by_name("ESTOP")
    if kind == "RUN_CMD" and node == 0:
        return db.get_message_by_name("RUN_CMD_ALL")
    if kind == "STATUS" and node == 0:
        return db.get_message_by_name("SUP_HEARTBEAT")
    return db.get_message_by_name(f"{kind}_1")


def encode(kind: str, node: int, counter: int, **signals: Any) -> can.Message:
    """A protected frame: signals in physical units; missing ones are 0."""
    msg = _template(kind, node)
    values = {s.name: 0 for s in msg.signals}
    values.update(signals)
    values["counter"] = counter % COUNTER_MOD
    values["crc"] = 0
    data = bytearray(msg.encode(values, scaling=True, strict=True))
    fid = can_id(kind, node)
    data[0] = e2e_crc(fid, data)
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False, is_fd=False)


@dataclass
class Decoded:
    kind: str
    node: int
    counter: int
    ok: bool          # CRC and counter value valid
    reason: str       # "" or "crc" / "dlc" / "counter" / "unknown"
    signals: dict


def decode(m: can.Message) -> Decoded:
    fid = m.arbitration_id
    fn, node = (fid >> 7) & 0xF, fid & 0x7F
    kind = FN_NAME.get(fn)
    if m.is_extended_id or kind is None:
        return Decoded("UNKNOWN", node, 0, False, "unknown", {})
    if kind == "STATUS" and node == 0:
        kind = "SUP_HEARTBEAT"
    if len(m.data) != 8:
        return Decoded(kind, node, 0, False, "dlc", {})
    data = bytes(m.data)
    counter = data[1] & 0x0F
    tmpl = _template("STATUS" if kind == "SUP_HEARTBEAT" else kind, 0 if kind in ("SUP_HEARTBEAT",) else node)
    sig = tmpl.decode(data, decode_choices=False, scaling=True)
    if data[0] != e2e_crc(fid, data):
        return Decoded(kind, node, counter, False, "crc", sig)
    if counter == 15:
        return Decoded(kind, node, counter, False, "counter", sig)
    return Decoded(kind, node, counter, True, "", sig)


def f32_bits(v: float) -> int:
    return struct.unpack("<I", struct.pack("<f", v))[0]


def bits_f32(b: int) -> float:
    return struct.unpack("<f", struct.pack("<I", b & 0xFFFFFFFF))[0]


class Counter:
    """The alive counter of one transmitted ID: 0..14, wrapping."""

    def __init__(self) -> None:
        self.value = 0

    def next(self) -> int:
        v = self.value
        self.value = (v + 1) % COUNTER_MOD
        return v
