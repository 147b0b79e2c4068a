#!/usr/bin/env python3
"""Generates firmware/proto/mehas.dbc, the machine-readable form of docs/protocol.md.

The .dbc file is GENERATED from this script: edit the tables here (and docs/protocol.md), then
run ``python3 tools/gen_dbc.py``; never edit the .dbc by hand. Both are checked in.
tests/py/test_dbc.py checks that the checked-in .dbc equals this script's output, and that the
C codec (firmware/proto/mehas_proto.c, via build/bin/mehas-canframe) and cantools agree on
every frame in both directions.

IDs contain the node id (ID = function << 7 | node), so node-specific frames are written for
the template nodes 1..8 as separate messages (STATE_1 .. STATE_8, ...), plus ESTOP (0x000),
RUN_CMD_ALL (0x080) and SUP_HEARTBEAT (0x700).

Plain Python 3, no third-party packages:  python3 tools/gen_dbc.py [-o OUT.dbc]
"""
from __future__ import annotations

import argparse
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "firmware" / "proto" / "mehas.dbc"
NODE_IDS = range(1, 9)

SUPERVISOR, NODE, EMULATOR = "SUPERVISOR", "NODE", "EMULATOR"
NODES = (SUPERVISOR, NODE, EMULATOR)

# ---- value tables -------------------------------------------------------------------------
NODE_STATE = {0: "BOOT", 1: "IDLE", 2: "ARMED", 3: "RUNNING", 4: "FAULT"}
FAULT = {0: "none", 1: "supervisor_heartbeat_lost", 2: "sensor_timeout", 3: "e_stop",
         4: "core_error", 5: "configure_rejected", 6: "io_timeout", 7: "bus_off", 8: "tx_blocked",
         9: "no_neighbour_left"}
# 0x80 | id: neighbour id lost (policy "fault")
FAULT.update({0x80 | i: f"neighbour_{i}_lost" for i in range(1, 128)})
NUMERIC = {0: "float", 1: "fixed"}
SUP_STATE = {0: "idle", 1: "running"}
CMD = {1: "ARM", 2: "START", 3: "STOP", 4: "RESET_FAULT"}
OP = {1: "READ", 2: "WRITE", 3: "SAVE", 4: "RESTORE", 5: "DEFAULTS"}


class Sig:
    """One signal. q: the wire value is raw * 2^-q (q=None: factor 1). float32: IEEE binary32."""

    def __init__(self, name, start, length, signed=False, q=None, unit="", choices=None,
                 float32=False, comment="", maximum=None):
        self.name, self.start, self.length = name, start, length
        self.maximum = maximum  # physical maximum when below the field's range
        self.signed, self.q, self.unit = signed, q, unit
        self.choices, self.float32, self.comment = choices, float32, comment

    @property
    def factor(self) -> float:
        return 1.0 if self.q is None else 2.0 ** -self.q

    def limits(self) -> tuple[float, float]:
        if self.float32:
            m = (2.0 - 2.0 ** -23) * 2.0 ** 127
            return -m, m
        if self.signed:
            lo, hi = -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        else:
            lo, hi = 0, (1 << self.length) - 1
        if self.maximum is not None:
            hi = self.maximum
        return lo * self.factor, hi * self.factor


def e2e() -> list[Sig]:
    return [Sig("crc", 0, 8, comment="CRC-8 SAE J1850 over the 11-bit ID (low byte, high byte) "
                                      "and bytes 1..7"),
            Sig("counter", 8, 4, maximum=14, comment="alive counter 0..14, wraps 14 -> 0; 15 is never sent")]


# ---- frames (docs/protocol.md) ------------------------------------------------------------
# name, function, per_node, sender, receivers, signals, comment
FRAMES = [
    ("ESTOP", 0x0, False, [SUPERVISOR], [NODE, EMULATOR], [
        Sig("reason", 12, 8, comment="free code, reported back in STATUS"),
    ], "emergency stop, supervisor -> all (field bus)"),
    ("RUN_CMD", 0x1, True, [SUPERVISOR, EMULATOR], [NODE], [
        Sig("cmd", 12, 4, choices=CMD),
        Sig("run_id", 16, 16, comment="ARM: the run id; START/STOP: must match"),
        Sig("t0_tick", 32, 32, comment="START: the control period at which every node begins"),
    ], "run command to node(s), target 0 = all (field bus)"),
    ("STATE", 0x2, True, [NODE], [NODE], [
        Sig("z1", 12, 21, signed=True, q=20, unit="m"),
        Sig("z2", 33, 16, signed=True, q=13, unit="m/s"),
        Sig("z3", 49, 15, signed=True, q=3, unit="m/s^2"),
    ], "node state in control coordinates, every consensus period (field bus)"),
    ("STATE_S", 0x3, True, [NODE], [NODE], [
        Sig("s", 12, 28, signed=True, q=8, unit="m/s^3"),
        Sig("dhat", 40, 20, signed=True, q=10, unit="m/s^2"),
        Sig("limit_flags", 60, 4, comment="MEHAS_LIMIT_VALVE, _SQRT, _NUMERIC, _NBR_STALE bits"),
    ], "s_j and dhat, every consensus period, just before STATE, same counter (field bus)"),
    ("IO_SENS_A", 0x4, True, [EMULATOR], [NODE], [
        Sig("x1", 12, 26, signed=True, q=22, unit="m"),
        Sig("x2", 38, 26, signed=True, q=22, unit="m/s"),
    ], "sensor samples x1, x2, one per control period, counter = tick mod 15 (I/O bus)"),
    ("IO_SENS_B", 0x5, True, [EMULATOR], [NODE], [
        Sig("x3", 12, 32, signed=True, q=11, unit="N"),
    ], "sensor sample x3 = Ap*pL, one per control period, counter = tick mod 15 (I/O bus)"),
    ("IO_VALVE", 0x6, True, [NODE], [EMULATOR], [
        Sig("u", 12, 32, signed=True, q=24, unit="V"),
        Sig("dhat", 44, 16, signed=True, q=10, unit="m/s^2"),
        Sig("limit_flags", 60, 4, comment="MEHAS_LIMIT_VALVE, _SQRT, _NUMERIC, _NBR_STALE bits"),
    ], "valve command, one per control period, echoes the sensor counter (I/O bus)"),
    ("PARAM_RSP", 0xB, True, [NODE], [SUPERVISOR], [
        Sig("op", 12, 4, choices=OP),
        Sig("status", 16, 8, signed=True, comment="0 ack, negative mehas_err_t (nack)"),
        Sig("param_id", 24, 8),
        Sig("value", 32, 32, float32=True, comment="the value now stored (READ, WRITE)"),
    ], "parameter response, node -> supervisor (field bus)"),
    ("PARAM_REQ", 0xC, True, [SUPERVISOR], [NODE], [
        Sig("op", 12, 4, choices=OP),
        Sig("param_id", 16, 8),
        Sig("param_index", 24, 8),
        Sig("value", 32, 32, float32=True, comment="WRITE: the value"),
    ], "parameter request, supervisor -> node (field bus)"),
    ("STATUS", 0xE, True, [NODE], [SUPERVISOR], [
        Sig("state", 12, 3, choices=NODE_STATE),
        Sig("nv_fallback", 15, 1, comment="1: the parameter set in use is not a stored record (why: parameter nv_status)"),
        Sig("fault", 16, 8, choices=FAULT, comment="mehas_fault_t; 0x80 | id: neighbour id lost (docs/node.md)"),
        Sig("numeric", 24, 1, choices=NUMERIC),
        Sig("n_active", 25, 5, comment="neighbours in the consensus sum (saturates at 31)"),
        Sig("n_stale", 30, 5, comment="configured neighbours not in the sum"),
        Sig("crc_errors", 35, 8, comment="saturating count since boot"),
        Sig("counter_errors", 43, 8, comment="repetitions + lost frames, saturating"),
        Sig("other_drops", 51, 8, comment="wrong DLC, unknown ID, counter 15, saturating"),
        Sig("run_id_lsb", 59, 5, comment="low 5 bits of the armed run id"),
    ], "node heartbeat, every 100 ms and on every state change (field bus)"),
]
SUP_HEARTBEAT = ("SUP_HEARTBEAT", 0xE, False, [SUPERVISOR], [NODE, EMULATOR], [
    Sig("run_id", 12, 16, comment="current run"),
    Sig("sup_state", 28, 4, choices=SUP_STATE),
    Sig("session_id", 32, 16, comment="random per supervisor process, never 0; a new one restarts counter tracking"),
], "supervisor heartbeat, sent by the loop that watches the run (field bus)")


def messages():
    """(name, frame_id, senders, receivers, signals, comment) in ID order."""
    out = []
    for name, fn, per_node, tx, rx, sigs, comment in FRAMES + [SUP_HEARTBEAT]:
        base = fn << 7
        if not per_node:
            out.append((name, base, tx, rx, e2e() + sigs, comment))
            continue
        if name == "RUN_CMD":
            out.append(("RUN_CMD_ALL", base, tx, rx, e2e() + sigs, comment + "; target 0 = all"))
        for n in NODE_IDS:
            out.append((f"{name}_{n}", base | n, tx, rx, e2e() + sigs, f"{comment}; node {n}"))
    out.sort(key=lambda m: m[1])
    return out


def num(x: float) -> str:
    """Shortest text that reads back as the same double (powers of two are exact)."""
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))


def generate() -> str:
    msgs = messages()
    lines = [
        'VERSION "mehas-proto 1"',
        "",
        "",
        "NS_ :",
        "\tNS_DESC_", "\tCM_", "\tBA_DEF_", "\tBA_", "\tVAL_", "\tCAT_DEF_", "\tCAT_",
        "\tFILTER", "\tBA_DEF_DEF_", "\tEV_DATA_", "\tENVVAR_DATA_", "\tSGTYPE_",
        "\tSGTYPE_VAL_", "\tBA_DEF_SGTYPE_", "\tBA_SGTYPE_", "\tSIG_TYPE_REF_",
        "\tVAL_TABLE_", "\tSIG_GROUP_", "\tSIG_VALTYPE_", "\tSIGTYPE_VALTYPE_",
        "\tBO_TX_BU_", "\tBA_DEF_REL_", "\tBA_REL_", "\tBA_DEF_DEF_REL_", "\tBU_SG_REL_",
        "\tBU_EV_REL_", "\tBU_BO_REL_", "\tSG_MUL_VAL_",
        "",
        "BS_:",
        "",
        "BU_: " + " ".join(NODES),
        "",
        "",
    ]
    for name, fid, tx, rx, sigs, _ in msgs:
        lines.append(f"BO_ {fid} {name}: 8 {tx[0]}")
        for s in sigs:
            lo, hi = s.limits()
            sign = "-" if s.signed or s.float32 else "+"
            lines.append(f" SG_ {s.name} : {s.start}|{s.length}@1{sign} ({num(s.factor)},0) "
                         f"[{num(lo)}|{num(hi)}] \"{s.unit}\" {','.join(rx)}")
        lines.append("")
    lines.append("")
    for name, fid, tx, _, _, _ in msgs:
        if len(tx) > 1:
            lines.append(f"BO_TX_BU_ {fid} : {','.join(tx)};")
    lines.append("")
    lines.append('CM_ "mehas CAN protocol (docs/protocol.md). GENERATED by tools/gen_dbc.py, '
                 'do not edit; tests/py/test_dbc.py checks that they agree.";')
    lines.append('CM_ BU_ SUPERVISOR "bench supervisor (node 0)";')
    lines.append('CM_ BU_ NODE "actuator node (template: node ids 1..8)";')
    lines.append('CM_ BU_ EMULATOR "HIL plant emulator (I/O bus)";')
    for name, fid, _, _, sigs, comment in msgs:
        lines.append(f'CM_ BO_ {fid} "{comment}";')
        for s in sigs:
            if s.comment:
                lines.append(f'CM_ SG_ {fid} {s.name} "{s.comment}";')
    for name, fid, _, _, sigs, _ in msgs:
        for s in sigs:
            if s.choices:
                vals = " ".join(f'{k} "{v}"' for k, v in sorted(s.choices.items(), reverse=True))
                lines.append(f"VAL_ {fid} {s.name} {vals} ;")
    for name, fid, _, _, sigs, _ in msgs:
        for s in sigs:
            if s.float32:
                lines.append(f"SIG_VALTYPE_ {fid} {s.name} : 1;")
    lines.append("")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_OUT,
                    help=f"output file (default {DEFAULT_OUT.relative_to(REPO)})")
    args = ap.parse_args()
    args.output.write_text(generate(), encoding="ascii", newline="\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
