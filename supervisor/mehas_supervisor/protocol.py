"""The mehas CAN protocol in Python: the DBC (cantools) plus the end-to-end protection.

IDs carry the node id (ID = function << 7 | node). The DBC defines node-specific frames for the
template nodes 1..8; this module encodes and decodes any node 1..127 with the node-1 template,
so it works for every bench size. Physical values are SI (the DBC's scalings).

Function codes and value tables come from firmware/proto/mehas_proto.toml, the protocol's one
description (docs/protocol.md, "One source"); the DBC is generated from the same table.
"""
from __future__ import annotations

import struct
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "firmware" / "proto" / "mehas.dbc"
SPEC_PATH = REPO / "firmware" / "proto" / "mehas_proto.toml"
SPEC = tomllib.loads(SPEC_PATH.read_text(encoding="utf-8"))


def _codes(table: str) -> dict[int, str]:
    return {c["v"]: c["text"] for c in SPEC["values"][table]["codes"]}


def _code(table: str, c_name: str) -> int:
    return next(c["v"] for c in SPEC["values"][table]["codes"] if c["c"] == c_name)


FN_SHIFT = SPEC["protocol"]["function_shift"]
NODE_MASK = SPEC["protocol"]["node_mask"]
COUNTER_MOD = SPEC["protocol"]["counter_mod"]
FN = {f["name"]: f["fn"] for f in SPEC["frame"]}
# a received ID's frame: the fixed-ID frames (ESTOP at 0x000, SUP_HEARTBEAT at 0x700), else the
# per-node frame of that function (STATUS for 0x700 + n), else the function's frame (ESTOP + n)
_FIXED = {(f["fn"], f["node"]): f["name"] for f in SPEC["frame"] if not f["per_node"]}
FN_NAME = {f["fn"]: f["name"] for f in SPEC["frame"] if not f["per_node"]}
FN_NAME.update({f["fn"]: f["name"] for f in SPEC["frame"] if f["per_node"]})
_PER_NODE = {f["name"] for f in SPEC["frame"] if f["per_node"]}
_ALL_NAME = {f["name"]: f["all_name"] for f in SPEC["frame"] if "all_name" in f}
if [(s["start"], s["len"]) for s in SPEC["e2e"]["signal"]] != [(0, 8), (8, 4)]:
    raise ImportError(f"{SPEC_PATH}: this module expects crc at 0|8 and counter at 8|4")

STATE_NAMES = _codes("node_state")
NODE_STATE = {c["c"]: c["v"] for c in SPEC["values"]["node_state"]["codes"]}  # "IDLE": 1, ...
FAULT = {c["c"]: c["v"] for c in SPEC["values"]["fault"]["codes"]}  # "ESTOP": 3, ...
FAULT_NAMES = _codes("fault")
FAULT_ESTOP = _code("fault", "ESTOP")
_NBR_LOST = SPEC["values"]["fault"]["range"]
FAULT_NBR_LOST_BASE = _NBR_LOST["base"]  # base | id: neighbour id lost (policy "fault")
FAULT_CODES = sorted(FAULT_NAMES) + [FAULT_NBR_LOST_BASE | i for i in range(_NBR_LOST["first"], _NBR_LOST["last"] + 1)]


def fault_name(code: int) -> str:
    """The fault's text (docs/node.md, fault table); base | id names the lost neighbour."""
    code = int(code)
    if code & FAULT_NBR_LOST_BASE and code & NODE_MASK:
        return _NBR_LOST["text"].format(id=code & NODE_MASK)
    return FAULT_NAMES.get(code, f"fault code {code}")


CMD = {c["c"]: c["v"] for c in SPEC["values"]["cmd"]["codes"]}
OP = {c["c"]: c["v"] for c in SPEC["values"]["op"]["codes"]}
# mehas_err_t (firmware/core/include/mehas/mehas.h): the PARAM_RSP status of a nack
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
    """The frame's CRC (byte 0): over the ID (low byte, high byte) and bytes 1..7."""
    return crc8_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + bytes(data[1:8]))


def can_id(fn: str | int, node: int) -> int:
    f = FN[fn] if isinstance(fn, str) else fn
    return (f << FN_SHIFT) | (node & NODE_MASK)


_DB: cantools.database.Database | None = None


def database() -> cantools.database.Database:
    global _DB
    if _DB is None:
        _DB = cantools.database.load_file(str(DBC_PATH))
    return _DB


def _template(kind: str, node: int):
    """The DBC message that describes frame kind sent to node: the fixed-ID frame of that
    function for node 0 (STATUS to node 0 is SUP_HEARTBEAT), the all-nodes form, else node 1's."""
    db = database()
    fixed = _FIXED.get((FN[kind], node))
    if fixed is not None:
        return db.get_message_by_name(fixed)
    if node == 0 and kind in _ALL_NAME:
        return db.get_message_by_name(_ALL_NAME[kind])
    if kind in _PER_NODE:
        return db.get_message_by_name(f"{kind}_1")
    return db.get_message_by_name(kind)  # a fixed-ID frame addressed to one node (ESTOP + n)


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
    fn, node = (fid & 0x7FF) >> FN_SHIFT, fid & NODE_MASK
    kind = _FIXED.get((fn, node)) or FN_NAME.get(fn)
    if m.is_extended_id or kind is None:
        return Decoded("UNKNOWN", node, 0, False, "unknown", {})
    if len(m.data) != 8:
        return Decoded(kind, node, 0, False, "dlc", {})
    data = bytes(m.data)
    counter = data[1] & 0x0F
    sig = _template(kind, node).decode(data, decode_choices=False, scaling=True)
    if data[0] != e2e_crc(fid, data):
        return Decoded(kind, node, counter, False, "crc", sig)
    if counter >= COUNTER_MOD:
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
