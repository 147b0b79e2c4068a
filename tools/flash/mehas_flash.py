#!/usr/bin/env python3
"""mehas_flash.py - load a firmware image over the GDB remote serial protocol (RSP), verify it,
reset the core and let it run. Any GDB server works: OpenOCD, pyOCD, J-Link GDB Server, QEMU's
gdb stub (docs/targets.md).

    mehas_flash.py --gdb HOST:PORT IMAGE.elf [--timeout-s S] [--no-run]

Steps: connect; read the target's memory map (qXfer:memory-map:read); write every PT_LOAD
segment of the ELF - with vFlashErase/vFlashWrite/vFlashDone where the map says flash, with M
packets elsewhere (RAM, or a server without a map such as QEMU's); read every byte back and
compare; reset - `monitor reset halt` where the server has one (OpenOCD, pyOCD), then SP, PC
and xPSR (Thumb bit) from the image's vector table, as the core loads them at reset (a server
such as QEMU's answers `monitor` without resetting the core); detach, so the core runs. Exit: 0 loaded and running, 1 failure (one line naming it), 2 bad
arguments. Standard library only.
"""
from __future__ import annotations

import argparse
import re
import socket
import struct
import sys
import time


class FlashError(RuntimeError):
    pass


# ---- ELF32 little-endian: the loadable segments ---------------------------------------------
def load_segments(path: str) -> tuple[list[tuple[int, bytes]], int]:
    """[(physical address, bytes)] of the PT_LOAD segments with file content, and the lowest
    address (the vector table's)."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise FlashError(f"{path}: not a 32-bit little-endian ELF file")
    (e_type, e_machine, _v, _entry, e_phoff, _shoff, _flags, _ehsize, e_phentsize, e_phnum) = struct.unpack_from(
        "<HHIIIIIHHH", data, 16)
    if e_machine != 40:
        raise FlashError(f"{path}: not an ARM image (e_machine {e_machine})")
    segs = []
    for i in range(e_phnum):
        p_type, p_offset, _vaddr, p_paddr, p_filesz, _memsz, _flags, _align = struct.unpack_from(
            "<IIIIIIII", data, e_phoff + i * e_phentsize)
        if p_type == 1 and p_filesz > 0:
            segs.append((p_paddr, data[p_offset:p_offset + p_filesz]))
    if not segs:
        raise FlashError(f"{path}: no loadable segment")
    segs.sort()
    return segs, segs[0][0]


# ---- the remote serial protocol ------------------------------------------------------------
class Rsp:
    def __init__(self, host: str, port: int, timeout_s: float):
        self.timeout_s = timeout_s
        t_end = time.monotonic() + timeout_s
        while True:
            try:
                self.s = socket.create_connection((host, port), timeout=timeout_s)
                break
            except OSError as exc:
                if time.monotonic() > t_end:
                    raise FlashError(f"cannot connect to the GDB server at {host}:{port}: {exc}") from None
                time.sleep(0.1)
        self.s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one round trip per packet, not 40 ms
        self.buf = b""
        self.ack = True
        self.packet_size = 1024
        # a server that halts a running core on connect sends its stop reply unasked (QEMU:
        # $T02...): take it, acknowledge it, start clean
        self.s.settimeout(0.3)
        try:
            while True:
                d = self.s.recv(4096)
                if not d:
                    break
                self.buf += d
        except socket.timeout:
            pass
        if b"$" in self.buf:
            self.s.sendall(b"+")
        self.buf = b""
        self.s.settimeout(timeout_s)

    def _read(self, n: int = 4096) -> bytes:
        try:
            d = self.s.recv(n)
        except socket.timeout:
            raise FlashError(f"the GDB server did not answer within {self.timeout_s:g} s") from None
        if not d:
            raise FlashError("the GDB server closed the connection")
        return d

    def send(self, payload: bytes) -> None:
        pkt = b"$" + payload + b"#" + f"{sum(payload) % 256:02x}".encode()
        for _ in range(3):
            self.s.sendall(pkt)
            if not self.ack:
                return
            while not self.buf:
                self.buf += self._read()
            c, self.buf = self.buf[:1], self.buf[1:]
            if c == b"+":
                return
        raise FlashError("the GDB server refused a packet three times")

    def recv(self) -> bytes:
        while True:
            while b"#" not in self.buf or len(self.buf) < self.buf.index(b"#") + 3:
                self.buf += self._read()
            start = self.buf.find(b"$")
            if start < 0:
                self.buf = b""
                continue
            end = self.buf.index(b"#", start)
            body, cs = self.buf[start + 1:end], self.buf[end + 1:end + 3]
            self.buf = self.buf[end + 3:]
            if int(cs, 16) != sum(body) % 256:
                if self.ack:
                    self.s.sendall(b"-")
                continue
            if self.ack:
                self.s.sendall(b"+")
            # run-length decoding (X* n): expand
            out = bytearray()
            i = 0
            while i < len(body):
                if body[i:i + 1] == b"*" and out:
                    out += out[-1:] * (body[i + 1] - 29)
                    i += 2
                else:
                    out += body[i:i + 1]
                    i += 1
            return bytes(out)

    def negotiate(self) -> None:
        """qSupported: the server's packet size."""
        sup = self.cmd("qSupported:multiprocess-;swbreak+;hwbreak+")
        m = re.search(rb"PacketSize=([0-9a-fA-F]+)", sup)
        if m:
            self.packet_size = int(m.group(1), 16)

    def cmd(self, payload: str | bytes) -> bytes:
        self.send(payload.encode() if isinstance(payload, str) else payload)
        return self.recv()

    def monitor(self, text: str) -> bytes | None:
        """qRcmd; None when the server has no such command (empty reply)."""
        r = self.cmd("qRcmd," + text.encode().hex())
        while r.startswith(b"O") and r != b"OK":  # console output
            r = self.recv()
        return None if r == b"" or r.startswith(b"E") else r


def flash_regions(rsp: Rsp) -> list[tuple[int, int, int]]:
    """(start, length, erase block size) of the flash regions in the target's memory map."""
    r = rsp.cmd("qXfer:memory-map:read::0,fff")
    if not r or r[:1] not in (b"m", b"l"):
        return []
    xml = r[1:].decode(errors="replace")
    out = []
    for m in re.finditer(r'<memory\s+type="flash"\s+start="(0x[0-9a-fA-F]+)"\s+length="(0x[0-9a-fA-F]+)"\s*>(.*?)</memory>',
                         xml, re.S):
        bs = re.search(r'name="blocksize">(0x[0-9a-fA-F]+|\d+)<', m.group(3))
        out.append((int(m.group(1), 16), int(m.group(2), 16), int(bs.group(1), 0) if bs else 0x400))
    return out


def escape_binary(b: bytes) -> bytes:
    out = bytearray()
    for c in b:
        if c in (0x23, 0x24, 0x7D, 0x2A):
            out += bytes([0x7D, c ^ 0x20])
        else:
            out.append(c)
    return bytes(out)


def write_segment(rsp: Rsp, addr: int, data: bytes, flash: list[tuple[int, int, int]]) -> str:
    region = next((r for r in flash if r[0] <= addr < r[0] + r[1]), None)
    chunk = max(64, (rsp.packet_size - 32) // 2)
    if region is None:
        for off in range(0, len(data), chunk):
            part = data[off:off + chunk]
            r = rsp.cmd(f"M{addr + off:x},{len(part):x}:{part.hex()}")
            if r != b"OK":
                raise FlashError(f"writing {len(part)} bytes at {addr + off:#x} failed: {r.decode(errors='replace')}")
        return "memory"
    start, _length, bs = region
    e0 = addr - (addr - start) % bs
    e1 = addr + len(data)
    e1 = e1 + (-(e1 - start)) % bs
    r = rsp.cmd(f"vFlashErase:{e0:x},{e1 - e0:x}")
    if r != b"OK":
        raise FlashError(f"erasing flash {e0:#x}..{e1:#x} failed: {r.decode(errors='replace')}")
    for off in range(0, len(data), chunk):
        part = data[off:off + chunk]
        r = rsp.cmd(f"vFlashWrite:{addr + off:x}:".encode() + escape_binary(part))
        if r != b"OK":
            raise FlashError(f"flash write at {addr + off:#x} failed: {r.decode(errors='replace')}")
    r = rsp.cmd("vFlashDone")
    if r != b"OK":
        raise FlashError(f"vFlashDone failed: {r.decode(errors='replace')}")
    return "flash"


def verify_segment(rsp: Rsp, addr: int, data: bytes) -> None:
    chunk = max(64, (rsp.packet_size - 32) // 2)
    for off in range(0, len(data), chunk):
        n = min(chunk, len(data) - off)
        r = rsp.cmd(f"m{addr + off:x},{n:x}")
        try:
            got = bytes.fromhex(r.decode())
        except ValueError:
            raise FlashError(f"reading back {n} bytes at {addr + off:#x} failed: {r.decode(errors='replace')}") from None
        if got != data[off:off + n]:
            bad = next(i for i in range(n) if got[i:i + 1] != data[off + i:off + i + 1])
            raise FlashError(f"verify failed at {addr + off + bad:#x}: read {got[bad]:#04x}, image has {data[off + bad]:#04x}")


def read_xfer(rsp: Rsp, obj: str, annex: str) -> str:
    """A whole qXfer object ('' when the server has none)."""
    out, off = b"", 0
    while True:
        r = rsp.cmd(f"qXfer:{obj}:read:{annex}:{off:x},{max(rsp.packet_size - 16, 64):x}")
        if not r or r[:1] not in (b"m", b"l"):
            return out.decode(errors="replace")
        out += r[1:]
        off += len(r) - 1
        if r[:1] == b"l":
            return out.decode(errors="replace")


def register_numbers(rsp: Rsp) -> dict[str, int]:
    """Register name -> number from the target description (reading it also tells servers such as
    QEMU's that the client knows the layout, which they require before a P packet). Without a
    description: the classic ARM numbering (r0-r15, xpsr 25)."""
    regs: dict[str, int] = {}
    top = read_xfer(rsp, "features", "target.xml")
    if not top:
        return {"sp": 13, "pc": 15, "xpsr": 25}
    docs = [top] + [read_xfer(rsp, "features", h) for h in re.findall(r'<xi:include\s+href="([^"]+)"', top)]
    n = 0
    for doc in docs:
        for m in re.finditer(r"<reg\s([^>]*)>", doc):
            attrs = dict(re.findall(r'(\w+)="([^"]*)"', m.group(1)))
            if "regnum" in attrs:
                n = int(attrs["regnum"])
            regs[attrs.get("name", "").lower()] = n
            n += 1
    regs.setdefault("sp", regs.get("r13", 13))
    regs.setdefault("pc", regs.get("r15", 15))
    return regs


def set_reg(rsp: Rsp, n: int, v: int) -> None:
    r = rsp.cmd(f"P{n:x}={struct.pack('<I', v & 0xFFFFFFFF).hex()}")
    if r != b"OK":
        raise FlashError(f"writing register {n} failed: {r.decode(errors='replace') or 'not supported'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mehas_flash.py", description="load, verify, reset and run an image over GDB RSP")
    ap.add_argument("image")
    ap.add_argument("--gdb", required=True, help="HOST:PORT of the GDB server")
    ap.add_argument("--timeout-s", type=float, default=30.0, help="per answer of the server (default 30)")
    ap.add_argument("--no-run", action="store_true", help="leave the core halted after the reset")
    a = ap.parse_args(argv)
    host, _, port = a.gdb.rpartition(":")
    if not host or not port.isdigit():
        print(f"mehas-flash: --gdb {a.gdb}: expected HOST:PORT", file=sys.stderr)
        return 2
    try:
        segs, base = load_segments(a.image)
        rsp = Rsp(host, int(port), a.timeout_s)
        rsp.negotiate()
        rsp.cmd("?")  # the halt reason: the server is attached and the core halted
        flash = flash_regions(rsp)
        total = 0
        for addr, data in segs:
            how = write_segment(rsp, addr, data, flash)
            verify_segment(rsp, addr, data)
            total += len(data)
            print(f"mehas-flash: {addr:#010x}: {len(data)} bytes written ({how}) and verified")
        # a server's own reset (OpenOCD, pyOCD: peripherals too) where it has one; then the
        # core's reset sequence by hand, which is what a reset does to the core and is harmless
        # after a real one: some servers (QEMU's) answer `monitor` without resetting the core
        hw = rsp.monitor("reset halt") is not None
        vec = bytes.fromhex(rsp.cmd(f"m{base:x},8").decode())
        sp, pc = struct.unpack("<II", vec)
        regs = register_numbers(rsp)
        if "xpsr" not in regs:
            raise FlashError("the target description names no xpsr register: is this a Cortex-M target?")
        set_reg(rsp, regs["sp"], sp)
        set_reg(rsp, regs["pc"], pc & ~1)
        set_reg(rsp, regs["xpsr"], 0x01000000)  # Thumb
        how = ("monitor reset halt, then " if hw else "") + f"SP {sp:#x}, PC {pc & ~1:#x} from the vector table"
        print(f"mehas-flash: {total} bytes in {len(segs)} segments verified; reset: {how}")
        if not a.no_run:
            rsp.send(b"D")  # detach: the core runs
            try:
                rsp.recv()
            except FlashError:
                pass
            print("mehas-flash: detached, the core runs")
        rsp.s.close()
    except (FlashError, OSError) as exc:
        print(f"mehas-flash: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
