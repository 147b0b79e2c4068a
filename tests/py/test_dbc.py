"""The DBC (firmware/proto/mehas.dbc) and the C codec (firmware/proto/mehas_proto.c, driven
through build/bin/mehas-canframe) agree on every frame of docs/protocol.md, in both directions:

- C encodes, cantools decodes: every physical value equals the wire value the C codec must
  produce (round to nearest, saturate at the signal's range) times the DBC factor, exactly.
- cantools encodes (with scaling; CRC and counter inserted here per the doc), C decodes: the
  raw integer in the core's Q format equals the wire value times 2^shift, exactly.

The layout table below is an independent transcription of docs/protocol.md; the DBC is checked
against it too, and the checked-in DBC must equal the output of tools/gen_dbc.py.
"""
from __future__ import annotations

import math
import os
import random
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import cantools  # noqa: E402  (requirements: cantools)

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "firmware" / "proto" / "mehas.dbc"
GEN = REPO / "tools" / "gen_dbc.py"
NODES = range(1, 9)  # template nodes in the DBC

I32 = (-(1 << 31), (1 << 31) - 1)
U32 = (0, (1 << 32) - 1)
U16 = (0, (1 << 16) - 1)
U8 = (0, 255)
S8 = (-128, 127)


@dataclass(frozen=True)
class Sig:
    """One signal: DBC name, start|len, signedness, wire Q (factor 2^-q; None: 1), the
    mehas-canframe key, its C type range, and shift = core Q - wire Q (core = wire << shift)."""
    name: str
    start: int
    length: int
    signed: bool = False
    q: int | None = None
    key: str | None = None
    ctype: tuple[int, int] = U8
    shift: int = 0
    is_float: bool = False
    mask: bool = False  # run_id_lsb: the low bits, by definition (not saturated)

    @property
    def cli_key(self) -> str:
        return self.key or self.name

    @property
    def factor(self) -> float:
        return 1.0 if self.q is None else 2.0 ** -self.q

    @property
    def wire_range(self) -> tuple[int, int]:
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1


@dataclass(frozen=True)
class Kind:
    cli: str
    msg: str
    fn: int
    signals: tuple[Sig, ...]
    node0_name: str | None = None  # message name for node 0, if any
    per_node: bool = True


# docs/protocol.md, "Signals"
KINDS = [
    Kind("state", "STATE", 0x2, (
        Sig("z1", 12, 21, True, 20, "z1_m_q24", I32, 4),
        Sig("z2", 33, 16, True, 13, "z2_m_s_q24", I32, 11),
        Sig("z3", 49, 15, True, 3, "z3_m_s2_q16", I32, 13))),
    Kind("state_s", "STATE_S", 0x3, (
        Sig("s", 12, 28, True, 8, "s_m_s3_q8", I32, 0),
        Sig("dhat", 40, 20, True, 10, "dhat_m_s2_q16", I32, 6),
        Sig("limit_flags", 60, 4, mask=True))),
    Kind("sens_a", "IO_SENS_A", 0x4, (
        Sig("x1", 12, 26, True, 22, "x1_m_q24", I32, 2),
        Sig("x2", 38, 26, True, 22, "x2_m_s_q24", I32, 2))),
    Kind("sens_b", "IO_SENS_B", 0x5, (
        Sig("x3", 12, 32, True, 11, "x3_N_q11", I32, 0),)),
    Kind("valve", "IO_VALVE", 0x6, (
        Sig("u", 12, 32, True, 24, "u_V_q24", I32, 0),
        Sig("dhat", 44, 16, True, 10, "dhat_m_s2_q16", I32, 6),
        Sig("limit_flags", 60, 4, mask=True))),
    Kind("status", "STATUS", 0xE, (
        Sig("state", 12, 3), Sig("nv_fallback", 15, 1), Sig("fault", 16, 8), Sig("numeric", 24, 1, key="numeric_fixed"),
        Sig("n_active", 25, 5), Sig("n_stale", 30, 5), Sig("crc_errors", 35, 8),
        Sig("counter_errors", 43, 8), Sig("other_drops", 51, 8),
        Sig("run_id_lsb", 59, 5, mask=True))),
    Kind("sup_heartbeat", "SUP_HEARTBEAT", 0xE, (
        Sig("run_id", 12, 16, ctype=U16), Sig("sup_state", 28, 4), Sig("session_id", 32, 16, ctype=U16)),
        node0_name="SUP_HEARTBEAT", per_node=False),
    Kind("run_cmd", "RUN_CMD", 0x1, (
        Sig("cmd", 12, 4), Sig("run_id", 16, 16, ctype=U16), Sig("t0_tick", 32, 32, ctype=U32)),
        node0_name="RUN_CMD_ALL"),
    Kind("estop", "ESTOP", 0x0, (Sig("reason", 12, 8),), node0_name="ESTOP", per_node=False),
    Kind("param_req", "PARAM_REQ", 0xC, (
        Sig("op", 12, 4), Sig("param_id", 16, 8), Sig("param_index", 24, 8),
        Sig("value", 32, 32, key="value_f32", ctype=U32, is_float=True))),
    Kind("param_rsp", "PARAM_RSP", 0xB, (
        Sig("op", 12, 4), Sig("status", 16, 8, True, ctype=S8), Sig("param_id", 24, 8),
        Sig("value", 32, 32, key="value_f32", ctype=U32, is_float=True))),
]
KIND_IDS = [k.cli for k in KINDS]


def targets(kind: Kind) -> list[tuple[int, str]]:
    """(node, DBC message name) pairs the DBC defines for a kind."""
    out = []
    if kind.node0_name:
        out.append((0, kind.node0_name))
    if kind.per_node:
        out += [(n, f"{kind.msg}_{n}") for n in NODES]
    return out


# ---- the protocol, modelled here ------------------------------------------------------------
def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(frame_id: int, data: bytes) -> int:
    return crc8_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + bytes(data[1:8]))


def c_wire(sig: Sig, v: int) -> int:
    """The wire value the C codec must send for the core value v."""
    if sig.is_float:
        return v
    lo, hi = sig.wire_range
    if sig.mask:
        return v & hi
    if sig.shift:
        v = (v + (1 << (sig.shift - 1))) >> sig.shift  # Python >> is floor: round half up
    return min(max(v, lo), hi)


def f32(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def f32_bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


def rand_core(rng: random.Random, sig: Sig) -> int:
    """A C-side input: edges of the wire range in core units, the type's rails, or random."""
    lo_t, hi_t = sig.ctype
    if sig.is_float:
        while True:
            bits = rng.getrandbits(32)
            if math.isfinite(f32(bits)):
                return bits
    lo, hi = sig.wire_range
    edges = [lo_t, hi_t, 0, 1, -1, lo << sig.shift, hi << sig.shift, (hi << sig.shift) + 1,
             (lo << sig.shift) - 1, ((hi + 1) << sig.shift) - (1 << max(sig.shift - 1, 0))]
    r = rng.random()
    if r < 0.3:
        v = rng.choice(edges)
    elif r < 0.6:
        v = rng.randint(lo << sig.shift, hi << sig.shift)
    else:
        v = rng.randint(lo_t, hi_t)
    return min(max(v, lo_t), hi_t)


def rand_wire(rng: random.Random, sig: Sig) -> int:
    if sig.is_float:
        return rand_core(rng, sig)
    lo, hi = sig.wire_range
    return rng.choice([lo, hi, 0, rng.randint(lo, hi), rng.randint(lo, hi)])


# ---- fixtures -------------------------------------------------------------------------------
def bin_dir() -> Path:
    return Path(os.environ.get("MEHAS_BIN_DIR", str(REPO / "build" / "bin")))


@pytest.fixture(scope="session")
def canframe() -> Path:
    p = bin_dir() / "mehas-canframe"
    if not p.is_file() or not os.access(p, os.X_OK):
        pytest.fail(f"mehas-canframe not found or not executable at {p}. Build it first (make), "
                    f"or point MEHAS_BIN_DIR at the directory that holds it.", pytrace=False)
    return p


@pytest.fixture(scope="session")
def db():
    return cantools.database.load_file(str(DBC))


def run(exe: Path, *args: str) -> str:
    p = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, f"{exe.name} {' '.join(args)}: exit {p.returncode}: {p.stderr}"
    return p.stdout


def c_encode(exe: Path, kind: str, node: int, counter: int, values: dict[str, int]):
    out = run(exe, "encode", kind, str(node), str(counter),
              *[f"{k}={v}" for k, v in values.items()]).strip()
    ident, _, hexdata = out.partition("#")
    assert len(ident) == 3 and len(hexdata) == 16, out
    return int(ident, 16), bytes.fromhex(hexdata)


def c_decode(exe: Path, frame_id: int, data: bytes) -> dict[str, str]:
    out = run(exe, "decode", f"{frame_id:03X}#{data.hex().upper()}")
    return dict(line.split("=", 1) for line in out.splitlines())


# ---- tests ----------------------------------------------------------------------------------
def test_crc_check_value():
    assert crc8_j1850(b"123456789") == 0x4B


def test_dbc_is_generated_from_gen_dbc(tmp_path):
    out = tmp_path / "mehas.dbc"
    subprocess.run([sys.executable, str(GEN), "-o", str(out)], check=True, timeout=60)
    assert out.read_text() == DBC.read_text(), (
        "firmware/proto/mehas.dbc is out of date: run python3 tools/gen_dbc.py")


def test_dbc_layout_matches_protocol(db):
    expected = {name: (k, node) for k in KINDS for node, name in targets(k)}
    assert {m.name for m in db.messages} == set(expected)
    assert len(db.messages) == 3 + 9 * 8
    assert {n.name for n in db.nodes} == {"SUPERVISOR", "NODE", "EMULATOR"}
    for m in db.messages:
        kind, node = expected[m.name]
        assert m.frame_id == (kind.fn << 7) | node, m.name
        assert m.length == 8 and not m.is_extended_frame, m.name
        sigs = {s.name: s for s in m.signals}
        assert [s.name for s in m.signals][:2] == ["crc", "counter"], m.name
        assert (sigs["crc"].start, sigs["crc"].length) == (0, 8)
        assert (sigs["counter"].start, sigs["counter"].length) == (8, 4)
        assert set(sigs) == {"crc", "counter"} | {s.name for s in kind.signals}, m.name
        for s in kind.signals:
            d = sigs[s.name]
            assert (d.start, d.length, d.byte_order) == (s.start, s.length, "little_endian"), \
                (m.name, s.name)
            assert d.is_float == s.is_float, (m.name, s.name)
            assert d.is_signed == (s.signed or s.is_float), (m.name, s.name)
            assert d.scale == s.factor and d.offset == 0, (m.name, s.name)
            if not s.is_float:
                lo, hi = s.wire_range
                assert (d.minimum, d.maximum) == (lo * s.factor, hi * s.factor), (m.name, s.name)
    # value tables
    st = db.get_message_by_name("STATUS_1")
    assert {k: str(v) for k, v in st.get_signal_by_name("state").choices.items()} == {
        0: "BOOT", 1: "IDLE", 2: "ARMED", 3: "RUNNING", 4: "FAULT"}
    # mehas_fault_t 0..9 and 0x80 | id for every neighbour id 1..127 (docs/node.md, fault table)
    fault_choices = st.get_signal_by_name("fault").choices
    assert set(fault_choices) == set(range(10)) | {0x80 | i for i in range(1, 128)}
    from mehas_supervisor import protocol as P
    assert set(fault_choices) == set(P.FAULT_CODES)
    assert set(db.get_message_by_name("RUN_CMD_ALL").get_signal_by_name("cmd").choices) == {1, 2, 3, 4}
    assert set(db.get_message_by_name("PARAM_REQ_1").get_signal_by_name("op").choices) == {1, 2, 3, 4, 5}
    assert set(db.get_message_by_name("PARAM_RSP_1").get_signal_by_name("op").choices) == {1, 2, 3, 4, 5}
    assert db.get_message_by_name("STATE_1").get_signal_by_name("z3").unit == "m/s^2"


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_c_encode_cantools_decode(kind, canframe, db):
    rng = random.Random(f"c2dbc-{kind.cli}")
    for i in range(24):
        node, name = rng.choice(targets(kind))
        counter = i % 15
        values = {s.cli_key: rand_core(rng, s) for s in kind.signals}
        frame_id, data = c_encode(canframe, kind.cli, node, counter, values)
        msg = db.get_message_by_frame_id(frame_id)
        assert msg.name == name
        dec = db.decode_message(frame_id, data, decode_choices=False)
        assert dec["counter"] == counter
        assert dec["crc"] == e2e_crc(frame_id, data)
        for s in kind.signals:
            v = values[s.cli_key]
            got = dec[s.name]
            if s.is_float:
                assert f32_bits(got) == v, (name, s.name)
                continue
            want = c_wire(s, v) * s.factor
            assert got == want, f"{name}.{s.name}: C({s.cli_key}={v}) -> {got}, want {want}"
            d = msg.get_signal_by_name(s.name)
            assert d.minimum <= got <= d.maximum  # saturated, never wrapped


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_cantools_encode_c_decode(kind, canframe, db):
    rng = random.Random(f"dbc2c-{kind.cli}")
    for i in range(24):
        node, name = rng.choice(targets(kind))
        msg = db.get_message_by_name(name)
        counter = (7 * i) % 15
        wire = {s.name: rand_wire(rng, s) for s in kind.signals}
        phys = {s.name: (f32(w) if s.is_float else w * s.factor) for s, w in
                zip(kind.signals, wire.values())}
        data = bytearray(db.encode_message(name, {"crc": 0, "counter": counter, **phys},
                                           scaling=True, strict=True))
        data[0] = e2e_crc(msg.frame_id, data)
        out = c_decode(canframe, msg.frame_id, bytes(data))
        assert out["e2e"] == "ok", out
        assert out["kind"] == kind.cli and int(out["node"]) == node
        assert int(out["counter"]) == counter
        for s in kind.signals:
            want = wire[s.name] if s.is_float else wire[s.name] << s.shift
            assert int(out[s.cli_key]) == want, f"{name}.{s.name}: wire {wire[s.name]}"


def test_c_decode_e2e_outcomes(canframe):
    frame_id, data = c_encode(canframe, "state", 3, 5, {"z1_m_q24": 1 << 22})
    assert c_decode(canframe, frame_id, data)["e2e"] == "ok"
    for bit in range(64):  # any single-bit flip
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert c_decode(canframe, frame_id, bytes(bad))["e2e"] == "crc", bit
    assert c_decode(canframe, frame_id ^ 0x001, data)["e2e"] == "crc"  # wrong data ID
    bad = bytearray(data)
    bad[1] |= 0x0F
    bad[0] = e2e_crc(frame_id, bad)
    assert c_decode(canframe, frame_id, bytes(bad))["e2e"] == "bad_counter"
    assert c_decode(canframe, frame_id, data[:7])["e2e"] == "bad_dlc"
    assert c_decode(canframe, 0x7FF, data)["e2e"] == "unknown_id"
    assert c_decode(canframe, 0x001, data)["e2e"] == "unknown_id"  # ESTOP is node 0 only


def test_c_encode_rejects_bad_input(canframe):
    for args in (["state", "1", "15"], ["state", "128", "0"], ["estop", "1", "0"],
                 ["state", "1", "0", "nope=1"], ["status", "1", "0", "state=256"],
                 ["state", "1", "0", f"z1_m_q24={1 << 31}"], ["bogus", "1", "0"]):
        p = subprocess.run([str(canframe), "encode", *args], capture_output=True, text=True)
        assert p.returncode == 2 and p.stderr, args
