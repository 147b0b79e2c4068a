#!/usr/bin/env python3
"""Target bench: the controller step and the node-loop period, instruction by instruction, on
the Cortex-M0+ (fixed) and Cortex-M4F (float) images (docs/targets-perf.md has the method).

    make bench-target                     # = tools/bench/target_bench.py --out build/bench/target.json
    tools/bench/target_bench.py --check tools/bench/target_baseline.json   # regression guard

1. A real SIL run (build/bin/mehas-target-trace: the real plant, every node's real core) records
   one node's controller inputs (sensor samples, neighbour messages) and outputs, per build.
2. The bench image (build/bench/*-bench.elf: the shipped sources with the `make cross` flags,
   the bench port instead of the blank one) runs in unicorn. The host replays the recorded
   inputs and counts every instruction executed inside mehas_ctl_step and inside
   mehas_node_loop_period. Every step's command must equal the SIL run's, bit for bit.
3. Cycles are estimated from a per-instruction cycle table for each core (CYCLES below, with
   its source), zero wait states.
"""
from __future__ import annotations

import argparse
import json
import re
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "build"
TRACER = BUILD / "bin" / "mehas-target-trace"

try:
    import unicorn as uc_mod
    from unicorn import arm_const as A
except ImportError:  # the guard must fail, never pass, without its emulator
    sys.stderr.write("target_bench: the Python package 'unicorn' is missing (pinned in requirements.txt; "
                     "`make setup` installs it)\n")
    sys.exit(2)

CONDS = {"eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al"}

# ---- cycle tables ---------------------------------------------------------------------------------
# Cortex-M0+: ARM DDI 0484C, Cortex-M0+ Technical Reference Manual, section 3.3 "Instruction set
# summary" (Table 3-1); single-cycle multiplier (the common configuration); zero wait states.
# Cortex-M4F: ARM DDI 0439B, Cortex-M4 TRM, Table 3-1 "Cortex-M4 instruction set summary", and
# Table 7-1 "FPU instruction set" (FPU timings); zero wait states. P = pipeline refill after a taken
# branch, 1..3 cycles (TRM): P = 2 here. Loads and stores: 2 cycles each (the TRM lets back-to-back
# loads pipeline to 1 + N; not credited here). SDIV/UDIV: 2..12 (early termination): 12 here.
M4_P = 2


def reg_count(ops: str) -> tuple[int, bool]:
    """Registers in a {..} list (ranges r4-r7, s16-s31, d8-d15) and whether pc is among them."""
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 1, False
    n, pc = 0, False
    for part in m.group(1).split(","):
        part = part.strip()
        if part == "pc":
            pc = True
            continue
        r = re.match(r"([rsd])(\d+)-[rsd](\d+)", part)
        n += (int(r.group(3)) - int(r.group(2)) + 1) if r else 1
    return n, pc


def cost(core: str, base: str, ops: str) -> tuple[int, int, str]:
    """(cycles when not taken / plain, extra cycles when a conditional branch is taken, kind).
    kind: 'cb' conditional branch (outside or inside an IT block), 'br' always-taken branch, '' other."""
    writes_pc = ops.startswith("pc") or (base in ("pop", "ldm", "ldmia") and "pc" in ops)
    if core == "m0":
        if base == "b":
            return 2, 0, "br"
        if len(base) == 3 and base[0] == "b" and base[1:] in CONDS:
            return 1, 1, "cb"
        if base == "bl":
            return 3, 0, "br"
        if base in ("bx", "blx"):
            return 2, 0, "br"
        if base in ("push", "pop", "ldmia", "stmia", "ldm", "stm"):
            n, pc = reg_count(ops)
            return (3 + n if pc else 1 + n), 0, ("br" if pc else "")
        if base.startswith("ldr") or base.startswith("str"):
            return 2, 0, ""
        if writes_pc:
            return 2, 0, "br"
        return 1, 0, ""  # data processing, MULS (single-cycle multiplier), extend, reverse
    # Cortex-M4F
    if base == "b":
        return 1 + M4_P, 0, "br"
    if (len(base) == 3 and base[0] == "b" and base[1:] in CONDS) or base in ("cbz", "cbnz"):
        return 1, M4_P, "cb"
    if base in ("bl", "bx", "blx"):
        return 1 + M4_P, 0, "br"
    if base in ("push", "pop", "ldmia", "stmia", "ldm", "stm", "stmdb", "ldmdb"):
        n, pc = reg_count(ops)
        return (1 + n + M4_P if pc else 1 + n), 0, ("br" if pc else "")
    if base in ("vpush", "vpop", "vldmia", "vstmia", "vldm", "vstm", "vstmdb"):
        n, _ = reg_count(ops)
        return 1 + n, 0, ""
    if base in ("ldrd", "strd"):
        return 3, 0, ""
    if base.startswith("ldr") or base.startswith("str"):
        if writes_pc:
            return 2 + M4_P, 0, "br"
        return 2, 0, ""
    if base in ("mla", "mls"):
        return 2, 0, ""
    if base in ("sdiv", "udiv"):
        return 12, 0, ""
    if base in ("vdiv", "vsqrt"):
        return 14, 0, ""
    if base in ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"):
        return 3, 0, ""
    if base in ("vldr", "vstr"):
        return 2, 0, ""
    if base == "vmov" and len(re.findall(r"\br\d+\b|\b(?:ip|lr|sl|fp)\b", ops)) == 2:
        return 2, 0, ""
    if writes_pc:
        return 1 + M4_P, 0, "br"
    return 1, 0, ""  # data processing, MUL, UMULL/SMULL/UMLAL/SMLAL, IT, VADD/VMUL/VCVT/VCMP/VMOV...


class Disasm:
    """Address -> (size, cycles, taken extra, kind) for every instruction of the image."""

    LINE = re.compile(r"^\s*([0-9a-f]+):\s+([0-9a-f]{4})(?: ([0-9a-f]{4}))?\s+(\S+)\s*([^;]*)")

    def __init__(self, elf: Path, core: str):
        raw = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], check=True, capture_output=True,
                             text=True).stdout
        self.ins: dict[int, tuple[int, int, int, str]] = {}
        it_left = 0
        for line in raw.splitlines():
            m = self.LINE.match(line)
            if not m:
                continue
            addr = int(m.group(1), 16)
            size = 4 if m.group(3) else 2
            mnem, ops = m.group(4), m.group(5).strip()
            if mnem.startswith("."):  # literal pool data
                continue
            base = mnem.split(".")[0]
            in_it = it_left > 0
            if in_it:
                it_left -= 1
                if base[-2:] in CONDS and base not in ("b",):
                    base = base[:-2]
            if re.fullmatch(r"it[te]{0,3}", base):
                it_left = len(base) - 1
            cyc, extra, kind = cost(core, base, ops)
            if in_it and kind == "br":  # a conditional return/branch inside an IT block
                kind, extra, cyc = "cb", cyc - 1, 1
            self.ins[addr] = (size, cyc, extra, kind)
        self.cache: dict[tuple[int, int], tuple[int, int, int, int]] = {}

    def block(self, addr: int, size: int) -> tuple[int, int, int, int]:
        """(instructions, cycles not taken, taken extra of the last instruction, fall-through address)"""
        key = (addr, size)
        r = self.cache.get(key)
        if r is None:
            n = cyc = extra = 0
            a = addr
            while a < addr + size:
                s, c, e, kind = self.ins[a]
                n += 1
                cyc += c
                extra = e if kind == "cb" else 0
                a += s
            r = (n, cyc, extra, addr + size)
            self.cache[key] = r
        return r


def elf_segments(path: Path):
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 1:
        raise SystemExit(f"target_bench: {path}: not a 32-bit ELF")
    phoff, = struct.unpack_from("<I", data, 28)
    phentsize, phnum = struct.unpack_from("<HH", data, 42)
    for i in range(phnum):
        p_type, p_off, p_vaddr, _pa, p_filesz, p_memsz, _fl, _al = struct.unpack_from("<8I", data, phoff + i * phentsize)
        if p_type == 1:
            yield p_vaddr, data[p_off:p_off + p_filesz], p_memsz


def symbols(path: Path) -> dict[str, tuple[int, int]]:
    out = subprocess.run(["arm-none-eabi-nm", "-S", str(path)], check=True, capture_output=True, text=True).stdout
    syms = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) == 4:
            syms[f[3]] = (int(f[0], 16), int(f[1], 16))
        elif len(f) == 3:
            syms[f[2]] = (int(f[0], 16), 0)
    return syms


# bench_io_t layout (tools/bench/target/bench_port.c); every member is 4-byte aligned
MAX_NBR = 16
N_SCALAR = 26  # MEHAS_PARAM_NBR_ID


def set_params_words(n: int) -> None:
    """The bench_io_t offsets for a mehas_params_t of n 32-bit words: the image's size of
    bench_io gives n (Target), so the layout follows the core's parameter table instead of a copy
    of its size; the tracer's parameter set must then have n words too."""
    global PARAMS_WORDS, OFF_NODE_ID, OFF_TICK, OFF_SENS, OFF_NMSG, OFF_MSGS, OFF_RUN_CMD, OFF_RUN_T0
    global OFF_PAPER, OFF_DIV, OFF_RC, OFF_OUT, OFF_ST, OFF_LOOP_U, OFF_NODE_STATE, OFF_FRAMES, IO_SIZE
    PARAMS_WORDS = n
    OFF_NODE_ID = PARAMS_WORDS * 4
    OFF_TICK = OFF_NODE_ID + 4
    OFF_SENS = OFF_TICK + 4
    OFF_NMSG = OFF_SENS + 12
    OFF_MSGS = OFF_NMSG + 4
    OFF_RUN_CMD = OFF_MSGS + MAX_MSGS * MSG_SIZE
    OFF_RUN_T0 = OFF_RUN_CMD + 4
    OFF_PAPER = OFF_RUN_T0 + 4
    OFF_DIV = OFF_PAPER + 4
    OFF_RC = OFF_DIV + 4
    OFF_OUT = OFF_RC + 4          # mehas_output_t: u, dhat, v, flags, stale, n_active(u8), due(u8) -> 24 bytes
    OFF_ST = OFF_OUT + 24
    OFF_LOOP_U = OFF_ST + MSG_SIZE
    OFF_NODE_STATE = OFF_LOOP_U + 4
    OFF_FRAMES = OFF_NODE_STATE + 4
    IO_SIZE = OFF_FRAMES + 4


MSG_SIZE = 24  # tick, node_id (+pad), z1, z2, z3, s
MAX_MSGS = 32
OFF_PARAMS = 0
set_params_words(N_SCALAR + 2 * MAX_NBR)   # until a trace gives the real size

RET = 0x00000100  # a `b .` the host plants; entry points return there
STACK_TOP = 0x20100000


class Target:
    def __init__(self, elf: Path, core: str, profile: bool = False):
        self.core = core
        self.syms = symbols(elf)
        self.dis = Disasm(elf, core)
        mu = uc_mod.Uc(uc_mod.UC_ARCH_ARM, uc_mod.UC_MODE_THUMB | uc_mod.UC_MODE_MCLASS)
        mu.ctl_set_cpu_model(A.UC_CPU_ARM_CORTEX_M0 if core == "m0" else A.UC_CPU_ARM_CORTEX_M4)
        mu.mem_map(0, 0x100000)
        mu.mem_map(STACK_TOP - 0x100000, 0x100000)
        for vaddr, blob, memsz in elf_segments(elf):
            mu.mem_write(vaddr, blob + b"\0" * (memsz - len(blob)))
        mu.mem_write(RET, b"\xfe\xe7")  # b .
        self.mu = mu
        sz = self.syms["bench_io"][1]
        # the parameter set's size is the image's (its mehas.h); the rest of bench_io is fixed
        rest = IO_SIZE - PARAMS_WORDS * 4
        if sz > rest and (sz - rest) % 4 == 0:
            set_params_words((sz - rest) // 4)
        if sz != IO_SIZE:
            raise SystemExit(f"target_bench: bench_io is {sz} bytes in {elf}, the host expects {IO_SIZE}: "
                             "tools/bench/target/bench_port.c and target_bench.py disagree")
        self.io = self.syms["bench_io"][0]
        self.prof = {} if profile else None
        self._funcs = sorted((a & ~1, n) for n, (a, sz) in self.syms.items() if sz > 0)
        self._install_hook()

    def func_of(self, addr: int) -> str:
        import bisect
        i = bisect.bisect_right(self._funcs, (addr, "\xff")) - 1
        return self._funcs[i][1] if i >= 0 else "?"

    def w32(self, off: int, *vals: int) -> None:
        self.mu.mem_write(self.io + off, struct.pack(f"<{len(vals)}I", *[v & 0xFFFFFFFF for v in vals]))

    def r32s(self, off: int, n: int = 1) -> tuple[int, ...]:
        return struct.unpack(f"<{n}i", self.mu.mem_read(self.io + off, 4 * n))

    def call(self, name: str, measure: str | None = None) -> tuple[int, int]:
        """Runs entry point `name` to its return. With `measure`, counts the instructions and
        estimated cycles executed inside function `measure` (entry to return)."""
        mu = self.mu
        mu.reg_write(A.UC_ARM_REG_SP, STACK_TOP - 16)
        mu.reg_write(A.UC_ARM_REG_LR, RET | 1)
        st = self.st
        st.update(entry=(self.syms[measure][0] & ~1) if measure else None, on=False, ret=None, n=0, cyc=0,
                  prev_extra=0, prev_ft=None)
        mu.emu_start(self.syms[name][0] | 1, RET, count=50_000_000)
        if measure is not None and st["n"] == 0:
            raise SystemExit(f"target_bench: {measure} was not reached from {name}")
        return st["n"], st["cyc"]

    def _install_hook(self) -> None:
        """One block hook for the whole life of the emulator: unicorn instruments a block when it
        translates it, so a hook added later would miss blocks already translated."""
        st = self.st = {"entry": None, "on": False}
        block = self.dis.block
        prof = self.prof

        def hook(_mu, addr, size, _user):
            if not st["on"]:
                if addr != st["entry"]:
                    return
                st["on"] = True
                st["ret"] = _mu.reg_read(A.UC_ARM_REG_LR) & ~1
            elif addr == st["ret"]:
                st["on"] = False
                if st["prev_extra"] and addr != st["prev_ft"]:
                    st["cyc"] += st["prev_extra"]
                st["prev_extra"] = 0
                return
            if st["prev_extra"] and addr != st["prev_ft"]:
                st["cyc"] += st["prev_extra"]
            n, cyc, extra, ft = block(addr, size)
            if prof is not None:
                f = self.func_of(addr)
                prof[f] = prof.get(f, 0) + n
            st["n"] += n
            st["cyc"] += cyc
            st["prev_extra"], st["prev_ft"] = extra, ft

        self.mu.hook_add(uc_mod.UC_HOOK_BLOCK, hook)


# ---- traces from SIL -------------------------------------------------------------------------------
def weighted_star9(observer: str) -> str:
    """9 EHAs: node 1 with 8 weighted neighbours, the others on a ring among themselves too."""
    n = 9
    a = [[0.0] * n for _ in range(n)]
    for j in range(1, n):
        a[0][j] = a[j][0] = round(0.3 + 0.2 * j, 3)
    for j in range(1, n):
        k = 1 + (j % (n - 1))
        a[j][k] = a[k][j] = 0.5
    rows = ",\n".join("    [" + ", ".join(f"{v:.3f}" for v in r) + "]" for r in a)
    x0 = ",\n".join(f"    [{0.03 - 0.0075 * i:.4f}, 0.0, 0.0]" for i in range(n))
    return f"""# generated by tools/bench/target_bench.py: node 1 has 8 weighted neighbours
[plant]
theta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
supply_pressure_Pa = 4.0e6
return_pressure_Pa = 2.0e5
piston_area_m2 = 4.91e-4
[load]
kind = "sine"
amplitude_N = [{", ".join("0.5" for _ in range(n))}]
omega_rad_s = 1.5707963
[topology]
adjacency = [
{rows}
]
[control]
rate_hz = 10000
consensus_rate_hz = 1000
Kp = [-600.0, -250.0, -29.0]
P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]
observer = "{observer}"
linearization = "predictive"
[initial]
x = [
{x0}
]
[run]
duration_s = 1.0
"""


def ring4(observer: str) -> str:
    text = (ROOT / "scenarios" / "ring4_weighted.toml").read_text(encoding="utf-8")
    out, n = re.subn(r'(?m)^observer = "\w+"', f'observer = "{observer}"', text)
    if n != 1:
        raise SystemExit("target_bench: scenarios/ring4_weighted.toml: no observer line to set")
    return out


# (case name, scenario text builder, node id, neighbours)
CASES = [
    ("nbr2_local", lambda: ring4("local"), 2, 2),
    ("nbr2_paper", lambda: ring4("paper"), 2, 2),
    ("nbr8_local", lambda: weighted_star9("local"), 1, 8),
    ("nbr8_paper", lambda: weighted_star9("paper"), 1, 8),
]


def record(tmp: Path, name: str, scn_text: str, node: int, numeric: str, periods: int):
    scn = tmp / f"{name}.toml"
    scn.write_text(scn_text, encoding="utf-8")
    tr = tmp / f"{name}-{numeric}.trace"
    p = subprocess.run([str(TRACER), str(scn), str(node), numeric, str(periods), str(tr)], capture_output=True,
                       text=True)
    if p.returncode != 0:
        raise SystemExit(f"target_bench: {TRACER.name} failed on {name}: {p.stderr.strip()}")
    params, periods_l, msgs = None, [], []
    for line in tr.read_text().splitlines():
        f = line.split()
        if f[0] == "P":
            params = [int(v, 16) for v in f[1:]]
        elif f[0] == "M":
            msgs.append([int(v) for v in f[1:]])
        elif f[0] == "S":
            periods_l.append((msgs, [int(v) for v in f[1:]]))
            msgs = []
    if params is None or not periods_l:
        raise SystemExit(f"target_bench: {tr}: no parameter set or no steps recorded")
    if len(params) != PARAMS_WORDS:
        raise SystemExit(f"target_bench: {tr}: the tracer's parameter set has {len(params)} words, the image's "
                         f"{PARAMS_WORDS}: tools/bench/target_trace.c and mehas_params_t disagree")
    return params, periods_l


def write_msgs(t: Target, msgs) -> None:
    if len(msgs) > MAX_MSGS:
        raise SystemExit("target_bench: more neighbour messages in one period than the bench port holds")
    t.w32(OFF_NMSG, len(msgs))
    for i, m in enumerate(msgs):
        t.w32(OFF_MSGS + i * MSG_SIZE, m[0], m[1], m[2], m[3], m[4], m[5])


def bench_steps(t: Target, params, periods) -> dict:
    t.w32(OFF_PARAMS, *params)
    t.call("bench_ctl_setup")
    if t.r32s(OFF_RC)[0] != 0:
        raise SystemExit(f"target_bench: configure failed on the target (rc {t.r32s(OFF_RC)[0]})")
    ins, cyc, mism = [], [], 0
    for msgs, s in periods:
        tick, x1, x2, x3, u, dhat, v, _flags = s
        write_msgs(t, msgs)
        t.call("bench_ctl_feed")
        t.w32(OFF_TICK, tick, x1, x2, x3)
        n, c = t.call("bench_ctl_step", measure="mehas_ctl_step")
        rc, ut, dt, vt = t.r32s(OFF_RC, 4)
        if rc != 0:
            raise SystemExit(f"target_bench: mehas_ctl_step returned {rc} at tick {tick}")
        if (ut, dt, vt) != (u, dhat, v):
            mism += 1
        ins.append(n)
        cyc.append(c)
    return {"steps": len(ins), "instructions": ins, "cycles": cyc, "mismatches_vs_sil": mism}


def bench_loop(t: Target, params, periods, paper: bool, divider: int) -> dict:
    """The node loop over the bench port: ARM, START, then the recorded run period by period."""
    node_id = params[0]
    node_id = int(struct.unpack("<f", struct.pack("<I", node_id))[0])
    t.w32(OFF_PARAMS, *params)
    t.w32(OFF_NODE_ID, node_id)
    t.w32(OFF_PAPER, 1 if paper else 0)
    t.w32(OFF_DIV, divider)
    t.call("bench_loop_setup")
    if t.r32s(OFF_RC)[0] != 0:
        raise SystemExit(f"target_bench: node loop init failed on the target (rc {t.r32s(OFF_RC)[0]})")
    # boot: period 1 brings ARM, period 2 START for t0 = 4; periods 3 idle (armed)
    t0 = 4
    for cmd in (1, 2, 0):
        t.w32(OFF_RUN_CMD, cmd, t0)
        t.w32(OFF_NMSG, 0)
        t.w32(OFF_SENS, 0, 0, 0)
        t.call("bench_loop_prepare")
        t.call("bench_loop_period")
    t.w32(OFF_RUN_CMD, 0, 0)
    ins, cyc, mism = [], [], 0
    for msgs, s in periods:
        _tick, x1, x2, x3, u = s[:5]
        write_msgs(t, msgs)
        t.w32(OFF_SENS, x1, x2, x3)
        t.call("bench_loop_prepare")
        before = dict(t.prof) if t.prof is not None else None
        n, c = t.call("bench_loop_period", measure="mehas_node_loop_period")
        if before is not None and (not cyc or c > max(cyc)):
            t.worst_prof = {f: v - before.get(f, 0) for f, v in t.prof.items() if v - before.get(f, 0)}
        if t.r32s(OFF_NODE_STATE)[0] != 3:  # MEHAS_NODE_RUNNING
            raise SystemExit(f"target_bench: the node left RUNNING (state {t.r32s(OFF_NODE_STATE)[0]})")
        if t.r32s(OFF_LOOP_U)[0] != u:
            mism += 1
        ins.append(n)
        cyc.append(c)
    return {"periods": len(ins), "instructions": ins, "cycles": cyc, "mismatches_vs_sil": mism}


def summary(ins, cyc) -> dict:
    return {"instructions_mean": round(sum(ins) / len(ins), 1), "instructions_max": max(ins),
            "cycles_est_mean": round(sum(cyc) / len(cyc), 1), "cycles_est_max": max(cyc)}


BUILDS = [("m0_fixed", "fixed", "m0", BUILD / "bench" / "m0plus-fixed-bench.elf", 48e6),
          ("m4f_float", "float", "m4", BUILD / "bench" / "m4f-float-bench.elf", 168e6)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(BUILD / "bench" / "target.json"), help="JSON result file")
    ap.add_argument("--periods", type=int, default=1500, help="control periods recorded per case (default 1500)")
    ap.add_argument("--check", metavar="BASELINE", help="fail (exit 1) when a step's instruction count (mean or "
                    "max) grows more than --tolerance over this baseline")
    ap.add_argument("--tolerance", type=float, default=0.10)
    ap.add_argument("--profile", action="store_true", help="print where the step's instructions go (by function)")
    ap.add_argument("--only", nargs="*", help="(development) only these cases; no JSON checks then")
    ap.add_argument("--validate-counting", action="store_true", help="compare the block-hook count with a "
                    "per-instruction code hook over 30 steps of each build, and exit")
    args = ap.parse_args()
    if args.periods < 10:
        sys.stderr.write("target_bench: --periods must be at least 10\n")
        return 2
    for p in [TRACER] + [b[3] for b in BUILDS]:
        if not p.is_file():
            sys.stderr.write(f"target_bench: {p} is missing (make bench-target-images builds it)\n")
            return 2
    if args.validate_counting:
        return validate_counting()
    result: dict = {}
    with tempfile.TemporaryDirectory(prefix="mehas-tb-") as td:
        tmp = Path(td)
        for key, numeric, core, elf, _hz in BUILDS:
            r: dict = {"image": str(elf.relative_to(ROOT)), "core": "Cortex-M0+" if core == "m0" else "Cortex-M4F",
                       "cases": {}}
            r["primitives"] = check_primitives(Target(elf, core))
            for name, scn, node, nn in CASES:
                if args.only and name not in args.only:
                    continue
                t = Target(elf, core, profile=args.profile)
                params, periods = record(tmp, name, scn(), node, numeric, args.periods)
                b = bench_steps(t, params, periods)
                c = {"neighbours": nn, "observer": name.split("_")[1], "linearization": "predictive",
                     "steps": b["steps"], "mismatches_vs_sil": b["mismatches_vs_sil"]}
                c.update(summary(b["instructions"], b["cycles"]))
                r["cases"][name] = c
                if t.prof is not None:
                    tot = sum(t.prof.values())
                    print(f"profile {key} {name} (instructions per step, mean): " + ", ".join(
                          f"{f} {v / b['steps']:.0f} ({100 * v / tot:.0f}%)" for f, v in
                          sorted(t.prof.items(), key=lambda kv: -kv[1])[:12]))
                if name == "nbr2_local":
                    t2 = Target(elf, core, profile=args.profile)
                    lp = bench_loop(t2, params, periods, paper=False, divider=10)
                    if t2.prof is not None:
                        tot = sum(t2.prof.values())
                        print(f"profile {key} node-loop period (mean {tot / len(lp['instructions']):.0f} "
                              "instructions): " + ", ".join(f"{f} {v / len(lp['instructions']):.0f}" for f, v in
                              sorted(t2.prof.items(), key=lambda kv: -kv[1])[:16]))
                        print(f"profile {key} worst node-loop period: " + ", ".join(
                              f"{f} {v}" for f, v in sorted(t2.worst_prof.items(), key=lambda kv: -kv[1])))
                    r["period"] = {"periods": lp["periods"], "mismatches_vs_sil": lp["mismatches_vs_sil"]}
                    r["period"].update(summary(lp["instructions"], lp["cycles"]))
            if args.only:
                for name, c in r["cases"].items():
                    print(key, name, c)
                continue
            c2 = r["cases"]["nbr2_local"]
            r["step_instructions_mean"] = c2["instructions_mean"]
            r["step_instructions_max"] = c2["instructions_max"]
            r["step_cycles_est_mean"] = c2["cycles_est_mean"]
            r["step_cycles_est_max"] = c2["cycles_est_max"]
            r["period_instructions_mean"] = r["period"]["instructions_mean"]
            r["period_instructions_max"] = r["period"]["instructions_max"]
            r["period_cycles_est_mean"] = r["period"]["cycles_est_mean"]
            r["period_cycles_est_max"] = r["period"]["cycles_est_max"]
            result[key] = r
    if args.only:
        return 0
    result["method"] = {"emulator": f"unicorn {uc_mod.__version__}", "periods_per_case": args.periods,
                        "cycle_tables": "ARM DDI 0484C (Cortex-M0+ TRM, Table 3-1), ARM DDI 0439B (Cortex-M4 TRM, "
                                        "Tables 3-1 and 7-1); zero wait states; P = 2; docs/targets-perf.md",
                        "command": "make bench-target"}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print_table(result)
    print(f"target_bench: wrote {out} (command: make bench-target; {args.periods} periods per case)")
    bad = [f"{k} {c}" for k, *_ in BUILDS for c, v in result[k]["cases"].items() if v["mismatches_vs_sil"]]
    bad += [f"{k} primitives ({result[k]['primitives']})" for k, *_ in BUILDS
            if result[k]["primitives"]["bad_mul"] or result[k]["primitives"]["bad_acc"]]
    if result["m0_fixed"]["primitives"]["cases"] == 0:
        bad.append("m0_fixed primitives: none compared")
    bad += [f"{k} node loop" for k, *_ in BUILDS if result[k]["period"]["mismatches_vs_sil"]]
    if bad:
        print("target_bench: FAIL: the target differs from its reference (SIL run or C primitive): " + ", ".join(bad))
        return 1
    if args.check:
        return check(result, Path(args.check), args.tolerance)
    return 0


def check_primitives(t: "Target") -> dict:
    """The image's hand-written ARMv6-M primitives against their C references, on the target
    (tools/bench/target/bench_prims.c): the cases compared and the mismatches."""
    t.call("bench_prims_check")
    addr = t.syms["bench_prims"][0]
    n, bad_mul, bad_acc, asm_used = struct.unpack("<4I", t.mu.mem_read(addr, 16))
    return {"cases": n, "bad_mul": bad_mul, "bad_acc": bad_acc, "asm": bool(asm_used)}


def validate_counting() -> int:
    """The block-hook count against unicorn's per-instruction code hook, 30 steps per build."""
    for key, numeric, core, elf, _hz in BUILDS:
        t = Target(elf, core)
        per_insn = {"n": 0}

        def code_hook(_mu, _addr, _size, _user, st=t.st, c=per_insn):
            if st["on"]:
                c["n"] += 1

        t.mu.hook_add(uc_mod.UC_HOOK_CODE, code_hook)
        with tempfile.TemporaryDirectory(prefix="mehas-tb-") as td:
            params, periods = record(Path(td), "nbr2_local", ring4("local"), 2, numeric, 30)
        b = bench_steps(t, params, periods)
        blocks = sum(b["instructions"])
        print(f"{key}: 30 steps: block count {blocks}, code-hook count {per_insn['n']} "
              f"({100.0 * (blocks - per_insn['n']) / per_insn['n']:+.2f} %: IT-block instructions whose condition "
              f"failed are counted by the block count only)")
    return 0


def print_table(r: dict) -> None:
    print(f"{'build':10} {'case':11} {'instr mean':>10} {'instr max':>10} {'cyc mean':>9} {'cyc max':>8}")
    for key, _n, _c, _e, hz in BUILDS:
        for name, c in r[key]["cases"].items():
            print(f"{key:10} {name:11} {c['instructions_mean']:10.0f} {c['instructions_max']:10d} "
                  f"{c['cycles_est_mean']:9.0f} {c['cycles_est_max']:8d}")
        p = r[key]["period"]
        print(f"{key:10} {'loop period':11} {p['instructions_mean']:10.0f} {p['instructions_max']:10d} "
              f"{p['cycles_est_mean']:9.0f} {p['cycles_est_max']:8d}   "
              f"(step max {r[key]['step_cycles_est_max'] / hz * 1e6:.1f} us at {hz / 1e6:.0f} MHz)")


def check(result: dict, baseline: Path, tol: float) -> int:
    try:
        base = json.loads(baseline.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        print(f"test-bench-target: FAIL: cannot read the baseline {baseline}: {e}")
        return 1
    fails, n = [], 0
    for key, *_ in BUILDS:
        for name, c in result[key]["cases"].items():
            b = base.get(key, {}).get("cases", {}).get(name)
            if b is None:
                fails.append(f"{key} {name}: not in the baseline")
                continue
            for m in ("instructions_mean", "instructions_max"):
                n += 1
                if c[m] > b[m] * (1.0 + tol):
                    fails.append(f"{key} {name} {m} {c[m]} > {b[m]} + {tol:.0%}")
        # the node-loop period too: its budget is twice the step, and the frame path is its own code
        p, b = result[key].get("period"), base.get(key, {}).get("period")
        if p is not None:
            if b is None:
                fails.append(f"{key} node-loop period: not in the baseline")
            else:
                for m in ("instructions_mean", "instructions_max"):
                    n += 1
                    if p[m] > b[m] * (1.0 + tol):
                        fails.append(f"{key} node-loop period {m} {p[m]} > {b[m]} + {tol:.0%}")
    if fails:
        print("test-bench-target: FAIL: " + "; ".join(fails))
        return 1
    print(f"test-bench-target: {n} passed, 0 failed (step and period instruction counts within {tol:.0%} of {baseline})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
