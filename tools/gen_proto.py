#!/usr/bin/env python3
"""Generates every copy of the mehas CAN protocol layout from firmware/proto/mehas_proto.toml.

The table is the one authority (docs/protocol.md, "One source"). From it this script writes:

- firmware/proto/mehas.dbc: the DBC (cantools reads it; the supervisor encodes with it);
- firmware/proto/mehas_proto_layout.h: the C identifiers, value codes and signal layout
  tables that firmware/proto/mehas_proto.c packs by (checked in: `make cross` and the target
  builds need no Python);
- docs/protocol.md: the tables between the ``<!-- GENERATED ... -->`` markers (the prose
  around them is hand-written).

The supervisor (supervisor/mehas_supervisor/protocol.py) reads the table itself.

    python3 tools/gen_proto.py            # rewrite the generated files
    python3 tools/gen_proto.py --check    # exit 1, naming each file that differs (make check-protocol)
    python3 tools/gen_proto.py --root DIR # work on a copy of the tree (the tests' mutations)

Plain Python 3.11 (tomllib), no third-party packages.
"""
from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    sys.exit("gen_proto: needs Python 3.11 or later (tomllib)")

REPO = Path(__file__).resolve().parents[1]
TABLE = Path("firmware/proto/mehas_proto.toml")
DBC = Path("firmware/proto/mehas.dbc")
HEADER = Path("firmware/proto/mehas_proto_layout.h")
DOC = Path("docs/protocol.md")
ID_BITS = 11
C_TYPES = {"uint8_t": (0, 0xFF), "uint16_t": (0, 0xFFFF), "uint32_t": (0, 0xFFFFFFFF),
           "int8_t": (-0x80, 0x7F), "int32_t": (-0x80000000, 0x7FFFFFFF)}


class SpecError(Exception):
    """The table breaks a rule of the protocol (overlap, range, unknown name...)."""


# ---- the table ---------------------------------------------------------------------------------
def load(root: Path = REPO) -> dict:
    """The table, checked and completed: every signal gets kind, shift, wire and C ranges."""
    path = root / TABLE
    try:
        spec = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise SpecError(f"{path}: {e}") from None
    p = spec["protocol"]
    fn_bits = ID_BITS - p["function_shift"]
    if p["node_mask"] != (1 << p["function_shift"]) - 1:
        raise SpecError("protocol.node_mask must be 2^function_shift - 1")
    names = set()
    for fr in spec["frame"]:
        if fr["name"] in names:
            raise SpecError(f"frame {fr['name']}: defined twice")
        names.add(fr["name"])
        if not 0 <= fr["fn"] < (1 << fn_bits):
            raise SpecError(f"frame {fr['name']}: fn {fr['fn']} needs more than {fn_bits} bits")
        for key in ("c_struct",):
            if key not in fr:
                raise SpecError(f"frame {fr['name']}: no {key}")
        for s in fr["signal"]:
            if "c" not in s or "c_type" not in s:
                raise SpecError(f"frame {fr['name']}, signal {s['name']}: no c or c_type")
        for ecu in fr["tx"] + fr["rx"]:
            if ecu not in spec["ecus"]:
                raise SpecError(f"frame {fr['name']}: unknown ECU {ecu}")
        used = [False] * 64
        for s in spec["e2e"]["signal"] + fr["signal"]:
            _complete(spec, fr["name"], s)
            for b in range(s["start"], s["start"] + s["len"]):
                if b >= 64 or used[b]:
                    raise SpecError(f"frame {fr['name']}: signal {s['name']} overlaps another "
                                    f"signal or leaves the 8 bytes (bit {b})")
                used[b] = True
    seen: dict[int, str] = {}
    for name, fid, _, _ in messages(spec):
        if fid in seen:
            raise SpecError(f"frames {seen[fid]} and {name} have the same ID 0x{fid:03X}")
        seen[fid] = name
    return spec


def _complete(spec: dict, frame: str, s: dict) -> None:
    where = f"frame {frame}, signal {s['name']}"
    s.setdefault("signed", False)
    s.setdefault("float32", False)
    s.setdefault("unit", "")
    s.setdefault("comment", "")
    if not 1 <= s["len"] <= 32:
        raise SpecError(f"{where}: len {s['len']} is not 1..32")
    if s["float32"] and (s["len"] != 32 or s["signed"] or "q" in s):
        raise SpecError(f"{where}: a float32 signal is 32 bits, without signed or q")
    q = s.get("q")
    s["shift"] = s.get("c_q", 0 if q is None else q) - (0 if q is None else q)
    if s["shift"] < 0:
        raise SpecError(f"{where}: c_q below q (the C side would lose wire resolution)")
    s["encode"] = s.get("encode", "saturate")
    if s["encode"] not in ("saturate", "mask"):
        raise SpecError(f"{where}: encode must be saturate or mask")
    s["kind"] = "MASK" if s["encode"] == "mask" else ("SIGNED" if s["signed"] else "UNSIGNED")
    if s["signed"] and s["encode"] == "mask":
        raise SpecError(f"{where}: a signed signal cannot be masked")
    if "values" in s and s["values"] not in spec["values"]:
        raise SpecError(f"{where}: unknown value table {s['values']}")
    if s["signed"]:
        s["wire_range"] = (-(1 << (s["len"] - 1)), (1 << (s["len"] - 1)) - 1)
    else:
        s["wire_range"] = (0, s.get("max", (1 << s["len"]) - 1))
    if "c_type" in s:
        if s["c_type"] not in C_TYPES:
            raise SpecError(f"{where}: unknown c_type {s['c_type']}")
        if s["signed"] != s["c_type"].startswith("int") or (s["signed"] and s["c_type"] == "int8_t" and s["len"] > 8):
            raise SpecError(f"{where}: c_type {s['c_type']} cannot carry this signal (a signed signal: "
                            "int8_t or int32_t; an unsigned one: uint8_t, uint16_t, uint32_t)")
        lo, hi = C_TYPES[s["c_type"]]
        wlo, whi = s["wire_range"]
        if not s["float32"] and (wlo << s["shift"] < lo or whi << s["shift"] > hi):
            raise SpecError(f"{where}: the wire range times 2^shift does not fit {s['c_type']}")


def factor(s: dict) -> float:
    return 1.0 if s.get("q") is None else 2.0 ** -s["q"]


def codes(spec: dict, table: str) -> dict[int, str]:
    """Value -> text of a value table, the range (e.g. neighbour id lost) expanded."""
    t = spec["values"][table]
    out = {c["v"]: c["text"] for c in t["codes"]}
    r = t.get("range")
    if r:
        out.update({r["base"] | i: r["text"].format(id=i) for i in range(r["first"], r["last"] + 1)})
    return out


def messages(spec: dict) -> list[tuple[str, int, dict, str]]:
    """The DBC's messages: (name, frame id, frame, comment) in ID order; per-node frames are
    written for the template nodes 1..template_nodes."""
    sh = spec["protocol"]["function_shift"]
    out = []
    for fr in spec["frame"]:
        base = fr["fn"] << sh
        if not fr["per_node"]:
            out.append((fr["name"], base | fr["node"], fr, fr["comment"]))
            continue
        if "all_name" in fr:
            out.append((fr["all_name"], base, fr, fr["comment"] + "; target 0 = all"))
        for n in range(1, spec["protocol"]["template_nodes"] + 1):
            out.append((f"{fr['name']}_{n}", base | n, fr, f"{fr['comment']}; node {n}"))
    out.sort(key=lambda m: m[1])
    return out


# ---- the DBC -----------------------------------------------------------------------------------
def num(x: float) -> str:
    """Shortest text that reads back as the same double (powers of two are exact)."""
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))


def choice_name(text: str) -> str:
    return re.sub(r"[^0-9A-Za-z]+", "_", text).strip("_")


def gen_dbc(spec: dict) -> str:
    msgs = messages(spec)
    e2e = spec["e2e"]["signal"]
    lines = ['VERSION "mehas-proto 1"', "", "", "NS_ :"]
    lines += ["\t" + k for k in (
        "NS_DESC_ CM_ BA_DEF_ BA_ VAL_ CAT_DEF_ CAT_ FILTER BA_DEF_DEF_ EV_DATA_ ENVVAR_DATA_ "
        "SGTYPE_ SGTYPE_VAL_ BA_DEF_SGTYPE_ BA_SGTYPE_ SIG_TYPE_REF_ VAL_TABLE_ SIG_GROUP_ "
        "SIG_VALTYPE_ SIGTYPE_VALTYPE_ BO_TX_BU_ BA_DEF_REL_ BA_REL_ BA_DEF_DEF_REL_ BU_SG_REL_ "
        "BU_EV_REL_ BU_BO_REL_ SG_MUL_VAL_").split()]
    lines += ["", "BS_:", "", "BU_: " + " ".join(spec["ecus"]), "", ""]
    for name, fid, fr, _ in msgs:
        lines.append(f"BO_ {fid} {name}: 8 {fr['tx'][0]}")
        for s in e2e + fr["signal"]:
            lo, hi = s["wire_range"]
            if s["float32"]:
                hi = (2.0 - 2.0 ** -23) * 2.0 ** 127
                lo = -hi
            else:
                lo, hi = lo * factor(s), hi * factor(s)
            sign = "-" if s["signed"] or s["float32"] else "+"
            lines.append(f" SG_ {s['name']} : {s['start']}|{s['len']}@1{sign} ({num(factor(s))},0) "
                         f"[{num(lo)}|{num(hi)}] \"{s['unit']}\" {','.join(fr['rx'])}")
        lines.append("")
    lines.append("")
    lines += [f"BO_TX_BU_ {fid} : {','.join(fr['tx'])};" for _, fid, fr, _ in msgs if len(fr["tx"]) > 1]
    lines.append("")
    lines.append(f'CM_ "mehas CAN protocol (docs/protocol.md). GENERATED by tools/gen_proto.py from '
                 f'{TABLE.as_posix()}, do not edit; make check-protocol checks that they agree.";')
    lines += [f'CM_ BU_ {k} "{v}";' for k, v in spec["ecus"].items()]
    for _, fid, fr, comment in msgs:
        lines.append(f'CM_ BO_ {fid} "{comment}";')
        lines += [f'CM_ SG_ {fid} {s["name"]} "{s["comment"]}";'
                  for s in e2e + fr["signal"] if s["comment"]]
    for _, fid, fr, _ in msgs:
        for s in fr["signal"]:
            if "values" in s:
                vals = " ".join(f'{k} "{choice_name(v)}"'
                                for k, v in sorted(codes(spec, s["values"]).items(), reverse=True))
                lines.append(f"VAL_ {fid} {s['name']} {vals} ;")
    for _, fid, fr, _ in msgs:
        lines += [f"SIG_VALTYPE_ {fid} {s['name']} : 1;" for s in fr["signal"] if s["float32"]]
    lines.append("")
    return "\n".join(lines)


# ---- the C header ------------------------------------------------------------------------------
def c_ident(frame: str, sig: str) -> str:
    return f"MEHAS_SIG_{frame}_{sig.upper()}"


def gen_header(spec: dict) -> str:
    p = spec["protocol"]
    sh, mask = p["function_shift"], p["node_mask"]
    fn_mask = (1 << (ID_BITS - sh)) - 1
    out = [
        f"/* mehas_proto_layout.h - GENERATED by tools/gen_proto.py from {TABLE.as_posix()}:",
        " * do not edit (`make check-protocol` fails when this file differs from what the table gives).",
        " * The identifiers, value codes and signal layout of the mehas CAN protocol (docs/protocol.md);",
        " * firmware/proto/mehas_proto.c packs and unpacks every frame by these tables. */",
        "#ifndef MEHAS_PROTO_LAYOUT_H",
        "#define MEHAS_PROTO_LAYOUT_H",
        "",
        "#include <stdint.h>",
        "",
        f"/* ---- identifiers: ID = function << {sh} | node ---- */",
        f"#define MEHAS_CAN_ID(fn, node) ((uint32_t)(((uint32_t)(fn) << {sh}) | ((uint32_t)(node) & 0x{mask:X}u)))",
        f"#define MEHAS_CAN_FN(id) (((uint32_t)(id) >> {sh}) & 0x{fn_mask:X}u)",
        f"#define MEHAS_CAN_NODE(id) ((uint32_t)(id) & 0x{mask:X}u)",
        f"#define MEHAS_COUNTER_MOD {p['counter_mod']}u /* alive counter 0..{p['counter_mod'] - 1} */",
    ]
    for fr in spec["frame"]:
        out.append(f"#define MEHAS_FN_{fr['name']} 0x{fr['fn']:X}u /* {fr['comment']} */")
    for fr in spec["frame"]:
        if not fr["per_node"]:
            out.append(f"#define MEHAS_ID_{fr['name']} MEHAS_CAN_ID(MEHAS_FN_{fr['name']}, {fr['node']}u)")
    crc, ctr = spec["e2e"]["signal"]
    out += [
        "/* mehas_e2e_protect and mehas_e2e_check keep the CRC in byte 0 and the counter in the low",
        " * nibble of byte 1: a table that moves them makes this typedef fail to compile. */",
        f"typedef char mehas_e2e_is_crc_0_8_counter_8_4[({crc['start']} == 0 && {crc['len']} == 8 && "
        f"{ctr['start']} == 8 && {ctr['len']} == 4) ? 1 : -1];",
    ]
    out += ["", "/* ---- value codes ---- */"]
    for name, t in spec["values"].items():
        if "c_prefix" not in t:
            continue
        if "c_enum" in t:
            out.append("typedef enum {")
            items = [(t["c_prefix"] + c["c"], str(c["v"]), c.get("comment", "")) for c in t["codes"]]
            r = t.get("range")
            if r:
                items.append((t["c_prefix"] + r["c"], f"0x{r['base']:X}", r.get("comment", "")))
            for i, (ident, v, comment) in enumerate(items):
                sep = "," if i + 1 < len(items) else ""
                out.append(f"    {ident} = {v}{sep}" + (f" /* {comment} */" if comment else ""))
            out.append(f"}} {t['c_enum']};")
        else:
            out.append(f"/* {name}: " + ", ".join(f"{c['v']} {c['c']}" for c in t["codes"]) + " */")
            out += [f"#define {t['c_prefix']}{c['c']} {c['v']}u" for c in t["codes"]]
    out += [
        "",
        "/* ---- signal layout: one table per frame, after crc 0|8 and counter 8|4 ---- */",
        "#define MEHAS_SIG_UNSIGNED 0u /* packing saturates at 2^len - 1 */",
        "#define MEHAS_SIG_SIGNED 1u   /* two's complement; packing rounds by shift, saturates */",
        "#define MEHAS_SIG_MASK 2u     /* the low len bits of the value, by definition */",
        "/* the C field's type */",
    ]
    out += [f"#define MEHAS_C_{c.upper()} {i}u" for i, c in enumerate(C_TYPES)]
    out += [
        "typedef struct {",
        "    uint8_t start;   /* first bit in the frame's 64-bit little-endian word */",
        "    uint8_t len;     /* bits, 1..32 */",
        "    uint8_t shift;   /* C Q format - wire Q: wire = C value >> shift (rounded), C = wire << shift */",
        "    uint8_t kind;    /* MEHAS_SIG_UNSIGNED, _SIGNED, _MASK */",
        "    uint8_t ctype;   /* MEHAS_C_UINT8_T ... : the type of the C field */",
        "    uint16_t offset; /* offsetof the C field in the frame's struct */",
        "} mehas_sig_layout_t;",
        "/* MEHAS_LAYOUT_<FRAME>: the initializer of the frame's table (uses offsetof: <stddef.h>) */",
    ]
    for fr in spec["frame"]:
        sigs = fr["signal"]
        desc = ", ".join(f"{s['name']} {s['start']}|{s['len']}"
                         + (f" Q{s['q']}" if s.get("q") is not None else "")
                         + (f" ({s['c']} Q{s['c_q']})" if "c_q" in s else "") for s in sigs)
        out.append(f"/* {fr['name']}: {desc} */")
        out.append("enum { " + ", ".join(c_ident(fr["name"], s["name"]) for s in sigs)
                   + f", MEHAS_SIG_{fr['name']}_COUNT }};")
        out.append(f"#define MEHAS_LAYOUT_{fr['name']} {{ "
                   + ", ".join(f"{{{s['start']}u, {s['len']}u, {s['shift']}u, MEHAS_SIG_{s['kind']}, "
                               f"MEHAS_C_{s['c_type'].upper()}, offsetof({fr['c_struct']}, {s['c']})}}"
                               for s in sigs) + " }")
    out += ["", "#endif /* MEHAS_PROTO_LAYOUT_H */", ""]
    return "\n".join(out)


# ---- the doc's tables --------------------------------------------------------------------------
def _rx_tx(spec: dict, fr: dict) -> str:
    return f"{', '.join(t.lower() for t in fr['tx'])} → {', '.join(r.lower() for r in fr['rx'])}"


def _range(s: dict) -> str:
    if s["float32"]:
        return "IEEE binary32"
    lo, hi = s["wire_range"]
    if s["signed"]:
        m = (hi + 1) * factor(s)
        return f"±{num(m)}"
    return f"{lo}..{hi}"


def _meaning(spec: dict, s: dict) -> str:
    text = s["comment"]
    if "values" in s:
        t = spec["values"][s["values"]]
        listed = ", ".join(f"{c['v']} {c['text']}" for c in t["codes"])
        r = t.get("range")
        if r:
            listed += f", 0x{r['base']:X} | id {r['text'].format(id='id')}"
        text = f"{listed}; {text}" if text else listed
    return text.replace("|", "\\|")


def _sig_row(spec: dict, s: dict) -> str:
    typ = "float32" if s["float32"] else ("signed" if s["signed"] else "unsigned")
    f = "1" if s.get("q") is None else f"2^-{s['q']}"
    unit = s["unit"].replace("^2", "²").replace("^3", "³") or "–"
    c = f"`{s['c']}`" + (f" Q{s['c_q']}" if "c_q" in s else "") if "c" in s else "–"
    return (f"| {s['name']} | {s['start']}\\|{s['len']} | {typ} | {f} | {unit} | {_range(s)} | {c} "
            f"| {_meaning(spec, s)} |")


SIG_HEAD = ["| signal | start\\|len | type | factor | unit | range | C field | meaning |",
            "|---|---|---|---|---|---|---|---|"]


def doc_blocks(spec: dict) -> dict[str, str]:
    """Generated doc blocks by key: "ids", "e2e" and one per frame name."""
    sh = spec["protocol"]["function_shift"]
    ids = ["| function | ID | frame | sender → receiver | bus |", "|---|---|---|---|---|"]
    for fr in spec["frame"]:
        base = fr["fn"] << sh
        ident = f"0x{base:03X} + n" if fr["per_node"] else f"0x{base | fr['node']:03X}"
        name = f"`{fr['name']}`" + (f" (0x{base:03X}: `{fr['all_name']}`, every node)" if "all_name" in fr else "")
        ids.append(f"| 0x{fr['fn']:X} | {ident} | {name} | {_rx_tx(spec, fr)} | {'I/O' if fr['bus'] == 'io' else 'field'} |")
    blocks = {"ids": "\n".join(ids), "e2e": "\n".join(SIG_HEAD + [_sig_row(spec, s) for s in spec["e2e"]["signal"]])}
    for fr in spec["frame"]:
        blocks[fr["name"]] = "\n".join(SIG_HEAD + [_sig_row(spec, s) for s in fr["signal"]])
    return blocks


BLOCK = re.compile(r"(<!-- GENERATED by tools/gen_proto\.py: (\S+) -->\n)(.*?)(<!-- END GENERATED -->)", re.S)


def gen_doc(spec: dict, text: str) -> str:
    """text with every generated block replaced; every frame must have its block."""
    blocks = doc_blocks(spec)
    seen = []

    def repl(m: re.Match) -> str:
        key = m.group(2)
        if key not in blocks:
            raise SpecError(f"{DOC}: a GENERATED block names {key!r}, which the table does not define")
        seen.append(key)
        return m.group(1) + blocks[key] + "\n" + m.group(4)

    out = BLOCK.sub(repl, text)
    missing = [k for k in blocks if k not in seen]
    if missing:
        raise SpecError(f"{DOC}: no GENERATED block for {', '.join(missing)}")
    return out


# ---- main --------------------------------------------------------------------------------------
def artefacts(root: Path) -> dict[Path, str]:
    spec = load(root)
    return {DBC: gen_dbc(spec), HEADER: gen_header(spec),
            DOC: gen_doc(spec, (root / DOC).read_text(encoding="utf-8"))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if a generated file differs from what the table gives")
    ap.add_argument("--root", type=Path, default=REPO, help="the tree to work on (default: this repo)")
    args = ap.parse_args(argv)
    try:
        want = artefacts(args.root)
    except (SpecError, OSError, KeyError, TypeError) as e:
        what = f"missing key {e}" if isinstance(e, KeyError) else str(e)
        print(f"gen_proto: {TABLE}: {what}", file=sys.stderr)
        return 2
    stale = []
    for rel, text in want.items():
        path = args.root / rel
        have = path.read_text(encoding="utf-8") if path.exists() else ""
        if have == text:
            continue
        if args.check:
            stale.append(rel)
            diff = difflib.unified_diff(have.splitlines(), text.splitlines(), f"{rel} (in the tree)",
                                        f"{rel} (from {TABLE})", n=0, lineterm="")
            print("\n".join(list(diff)[:12]), file=sys.stderr)
        else:
            path.write_text(text, encoding="utf-8", newline="\n")
            print(f"gen_proto: wrote {rel}")
    if stale:
        print(f"gen_proto: {', '.join(map(str, stale))} do not match {TABLE}: edit the table, "
              f"then run python3 tools/gen_proto.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
