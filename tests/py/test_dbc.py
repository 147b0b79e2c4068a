"""The protocol's one description (firmware/proto/mehas_proto.toml), its generated copies, and
the C codec against the DBC:

- `tools/gen_proto.py --check` passes on the tree, and fails, naming the file, when any one copy
  (the DBC, the C layout header, docs/protocol.md) or the table alone is changed on a copy of
  the tree: a change in one place that is not carried to the others fails the build;
- cantools reads the DBC as the table says (IDs, positions, scaling, ranges, value tables);
- C encodes (firmware/proto/mehas_proto.c, driven through build/bin/mehas-canframe), cantools
  decodes: every physical value equals the wire value the C codec must produce (round to
  nearest, saturate at the signal's range) times the DBC factor, exactly;
- cantools encodes (with scaling; CRC and counter inserted here per the doc), C decodes: the raw
  integer in the C Q format equals the wire value times 2^shift, exactly.
"""
from __future__ import annotations

import importlib.util
import math
import os
import random
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import cantools  # noqa: E402  (requirements: cantools)

from mehas_supervisor.protocol import crc8_j1850, e2e_crc

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "firmware" / "proto" / "mehas.dbc"
GEN = REPO / "tools" / "gen_proto.py"
_spec = importlib.util.spec_from_file_location("gen_proto", GEN)
gen_proto = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_proto)
SPEC = gen_proto.load()
NODES = range(1, SPEC["protocol"]["template_nodes"] + 1)  # template nodes in the DBC


@dataclass(frozen=True)
class Sig:
    """One signal: DBC name, start|len, signedness, wire Q (factor 2^-q; None: 1), the
    mehas-canframe key (the C field), its C type range, and shift = C Q - wire Q."""
    name: str
    start: int
    length: int
    signed: bool
    q: int | None
    key: str
    ctype: tuple[int, int]
    shift: int
    is_float: bool
    mask: bool  # limit_flags, run_id_lsb: the low bits, by definition (not saturated)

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
    node0_name: str | None  # message name for node 0, if any
    per_node: bool


# mehas-canframe's name of each frame kind (tools/canframe/mehas_canframe.c)
CLI = {"ESTOP": "estop", "RUN_CMD": "run_cmd", "STATE": "state", "STATE_S": "state_s",
       "IO_SENS_A": "sens_a", "IO_SENS_B": "sens_b", "IO_VALVE": "valve", "PARAM_RSP": "param_rsp",
       "PARAM_REQ": "param_req", "STATUS": "status", "SUP_HEARTBEAT": "sup_heartbeat"}


def _kind(fr: dict) -> Kind:
    sigs = tuple(Sig(s["name"], s["start"], s["len"], s["signed"], s.get("q"), s["c"],
                     gen_proto.C_TYPES[s["c_type"]], s["shift"], s["float32"], s["kind"] == "MASK")
                 for s in fr["signal"])
    node0 = fr["name"] if not fr["per_node"] else fr.get("all_name")
    return Kind(CLI[fr["name"]], fr["name"], fr["fn"], sigs, node0, fr["per_node"])


KINDS = [_kind(fr) for fr in SPEC["frame"]]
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


def check(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(GEN), "--check", "--root", str(root)],
                          capture_output=True, text=True, timeout=120)


def test_generated_files_match_the_table():
    p = check(REPO)
    assert p.returncode == 0, p.stderr


@pytest.fixture
def tree(tmp_path):
    """A copy of the table and of every generated file."""
    for rel in (gen_proto.TABLE, gen_proto.DBC, gen_proto.HEADER, gen_proto.DOC):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / rel, tmp_path / rel)
    assert check(tmp_path).returncode == 0
    return tmp_path


def mutate(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count(old) >= 1, old
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


# z1 of STATE is 20 bits: narrow it by one in one place only
MUTATIONS = {
    "dbc": (gen_proto.DBC, " SG_ z1 : 12|20@1-", " SG_ z1 : 12|19@1-"),
    "header": (gen_proto.HEADER, "{12u, 20u, 5u, MEHAS_SIG_SIGNED,", "{12u, 19u, 5u, MEHAS_SIG_SIGNED,"),
    "doc": (gen_proto.DOC, "| z1 | 12\\|20 |", "| z1 | 12\\|19 |"),
}


@pytest.mark.parametrize("where", sorted(MUTATIONS))
def test_a_changed_copy_fails_the_check(tree, where):
    rel, old, new = MUTATIONS[where]
    mutate(tree / rel, old, new)
    p = check(tree)
    assert p.returncode == 1, p.stderr
    assert str(rel) in p.stderr.splitlines()[-1], p.stderr
    others = {str(r) for r, _, _ in MUTATIONS.values()} - {str(rel)}
    assert not any(o in p.stderr.splitlines()[-1] for o in others), p.stderr


def test_a_changed_table_alone_fails_the_check(tree):
    mutate(tree / gen_proto.TABLE, '{ name = "z3", start = 48, len = 16,', '{ name = "z3", start = 48, len = 15,')
    p = check(tree)
    assert p.returncode == 1, p.stderr
    for r, _, _ in MUTATIONS.values():
        assert str(r) in p.stderr.splitlines()[-1], p.stderr
    # regenerating carries the change everywhere, and the copies agree again
    subprocess.run([sys.executable, str(GEN), "--root", str(tree)], check=True, capture_output=True, timeout=120)
    assert check(tree).returncode == 0
    assert "{48u, 15u, 8u, MEHAS_SIG_SIGNED," in (tree / gen_proto.HEADER).read_text()
    assert "| z3 | 48\\|15 |" in (tree / gen_proto.DOC).read_text()
    assert cantools.database.load_file(str(tree / gen_proto.DBC)).get_message_by_name(
        "STATE_3").get_signal_by_name("z3").length == 15


def test_dbc_layout_matches_protocol(db):
    """cantools reads the DBC as the table says (the writer and the reader agree)."""
    expected = {name: (k, node) for k in KINDS for node, name in targets(k)}
    assert {m.name for m in db.messages} == set(expected)
    assert len(db.messages) == len(gen_proto.messages(SPEC))
    assert {n.name for n in db.nodes} == set(SPEC["ecus"])
    shift = SPEC["protocol"]["function_shift"]
    for m in db.messages:
        kind, node = expected[m.name]
        assert m.frame_id == (kind.fn << shift) | node, m.name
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
        assert sigs["counter"].maximum == SPEC["protocol"]["counter_mod"] - 1
    # value tables: the DBC's choices and the supervisor's codes are the table's
    from mehas_supervisor import protocol as P
    for fr in SPEC["frame"]:
        m = db.get_message_by_name(targets(_kind(fr))[-1][1])
        for s in fr["signal"]:
            if "values" in s:
                assert set(m.get_signal_by_name(s["name"]).choices) == set(gen_proto.codes(SPEC, s["values"])), \
                    (m.name, s["name"])
    fault_choices = db.get_message_by_name("STATUS_1").get_signal_by_name("fault").choices
    assert set(fault_choices) == set(P.FAULT_CODES)
    assert {0x80 | i for i in range(1, 128)} <= set(fault_choices)  # every neighbour id
    assert P.fault_name(0x85) == "neighbour 5 lost" and P.STATE_NAMES[4] == "FAULT"
    assert db.get_message_by_name("STATE_1").get_signal_by_name("z3").unit == "m/s^2"


def test_node_doc_fault_table_matches_the_table():
    """docs/node.md's fault table (when each fault is raised, how to clear it) names the codes
    and texts of the protocol table: a code added or renamed in one place only fails here."""
    lines = (REPO / "docs" / "node.md").read_text(encoding="utf-8").splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| code | fault |"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip().replace("\x00", "|") for c in line.replace("\\|", "\x00").strip("|").split("|")]
        rows[cells[0]] = cells[1]
    t = SPEC["values"]["fault"]
    want = {str(c["v"]): c["text"] for c in t["codes"] if c["v"] != 0}
    want[f"0x{t['range']['base']:X} | id"] = t["range"]["text"].format(id="id")
    assert rows == want


@pytest.mark.parametrize("old,new,complaint", [
    ('{ name = "z2", start = 32,', '{ name = "z2", start = 31,', "overlaps"),            # z1 is 12|20
    ('name = "STATE_S"\nc_struct = "mehas_state_wire_t"\nfn = 0x3', 'name = "STATE_S"\nc_struct = "mehas_state_wire_t"\nfn = 0x2',
     "same ID"),
    ('{ name = "x3", start = 12, len = 32, signed = true, q = 11, unit = "N", c = "x3_N_q11", c_q = 11',
     '{ name = "x3", start = 12, len = 32, signed = true, q = 11, unit = "N", c = "x3_N_q11", c_q = 12', "does not fit"),
    ('c = "status", c_type = "int8_t"', 'c = "status", c_type = "uint8_t"', "cannot carry"),
])
def test_an_inconsistent_table_is_refused(tree, old, new, complaint):
    """The generator refuses a table that breaks the protocol's rules: one line, exit 2."""
    mutate(tree / gen_proto.TABLE, old, new)
    p = check(tree)
    assert p.returncode == 2 and complaint in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_c_encode_cantools_decode(kind, canframe, db):
    rng = random.Random(f"c2dbc-{kind.cli}")
    for i in range(24):
        node, name = rng.choice(targets(kind))
        counter = i % 15
        values = {s.key: rand_core(rng, s) for s in kind.signals}
        frame_id, data = c_encode(canframe, kind.cli, node, counter, values)
        msg = db.get_message_by_frame_id(frame_id)
        assert msg.name == name
        dec = db.decode_message(frame_id, data, decode_choices=False)
        assert dec["counter"] == counter
        assert dec["crc"] == e2e_crc(frame_id, data)
        for s in kind.signals:
            v = values[s.key]
            got = dec[s.name]
            if s.is_float:
                assert f32_bits(got) == v, (name, s.name)
                continue
            want = c_wire(s, v) * s.factor
            assert got == want, f"{name}.{s.name}: C({s.key}={v}) -> {got}, want {want}"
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
            assert int(out[s.key]) == want, f"{name}.{s.name}: wire {wire[s.name]}"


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
