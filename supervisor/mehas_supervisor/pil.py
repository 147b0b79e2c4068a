"""Processor in the loop: the real firmware images on QEMU as bench nodes (docs/targets.md).

Each node is one `qemu-system-arm` running a board image; its UART is a TCP server that
`mehas-slcan-link` connects to and links to the bench's buses. The node id comes from the image's
strap word, which QEMU's generic loader writes before reset (a DIP switch or option byte on a
real board). Parameters reach the nodes over the field bus (PARAM_REQ), as on hardware.
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("MEHAS_BIN_DIR", REPO / "build" / "bin"))
ARM = Path(os.environ.get("MEHAS_ARM_DIR", REPO / "build" / "arm"))
STRAP_MAGIC = 0x4D48
STRAP_SELFTEST = 1 << 8
STRAP_REALTIME = 1 << 9


@dataclass(frozen=True)
class Target:
    name: str
    machine: str
    image: str          # product image (build/arm/IMAGE.elf); IMAGE-test.elf is the test build
    strap_addr: int
    numeric: str        # the core build the image carries
    cpu: str


TARGETS = {
    "qemu-m4f": Target("qemu-m4f", "mps2-an386", "mps2-an386", 0x203FFFFC, "float", "Cortex-M4F"),
    "qemu-m0": Target("qemu-m0", "microbit", "microbit", 0x20003FFC, "fixed", "Cortex-M0 (M0+ image)"),
}


class PilError(RuntimeError):
    """A PIL bench could not be brought up; the message says why."""


def qemu_binary() -> str | None:
    return shutil.which("qemu-system-arm")


def image_path(t: Target, test_build: bool = False) -> Path:
    return ARM / f"{t.image}{'-test' if test_build else ''}.elf"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def qemu_cmd(t: Target, node_id: int, port: int | None, test_build: bool = False, strap_flags: int = 0,
             extra: tuple[str, ...] = ()) -> list[str]:
    q = qemu_binary()
    if q is None:
        raise PilError("qemu-system-arm is not installed (make setup installs it)")
    img = image_path(t, test_build)
    if not img.exists():
        raise PilError(f"{img} is missing: run make cross")
    strap = (STRAP_MAGIC << 16) | strap_flags | (node_id & 0x7F)
    serial = f"tcp:127.0.0.1:{port},server=on,wait=off,nodelay=on" if port is not None else "null"
    cmd = [q, "-M", t.machine, "-nographic", "-monitor", "none", "-serial", serial, "-kernel", str(img),
           "-device", f"loader,addr={t.strap_addr:#x},data={strap:#x},data-len=4"]
    if test_build:
        cmd += ["-semihosting-config", "enable=on,target=native"]
    return cmd + list(extra)


class PilNodes:
    """QEMU nodes 1..n of a target plus the SLCAN link to `bus`. Use as a context manager; every
    process is stopped on exit. Logs go to log_dir."""

    def __init__(self, target: str, n: int, bus: str, log_dir: Path, test_build: bool = False,
                 handshake_timeout_s: float = 30.0, gdb: bool = False):
        if target not in TARGETS:
            raise PilError(f"--target {target}: one of {', '.join(['linux', *TARGETS])}")
        self.t = TARGETS[target]
        self.n, self.bus, self.log_dir = n, bus, Path(log_dir)
        self.test_build = test_build
        self.handshake_timeout_s = handshake_timeout_s
        self.qemus: list[subprocess.Popen] = []
        self.link: subprocess.Popen | None = None
        self.ports: list[int] = []
        self.gdb = gdb                   # each QEMU also serves its gdb stub (stack high-water reads)
        self.gdb_ports: list[int] = []

    def start(self) -> "PilNodes":
        self.log_dir.mkdir(parents=True, exist_ok=True)
        link_bin = BIN / "mehas-slcan-link"
        if not link_bin.exists():
            raise PilError(f"{link_bin} is missing: run make")
        for i in range(1, self.n + 1):
            port = free_port()
            self.ports.append(port)
            log = open(self.log_dir / f"qemu{i}.log", "w")
            extra: tuple[str, ...] = ()
            if self.gdb:
                self.gdb_ports.append(free_port())
                extra = ("-gdb", f"tcp:127.0.0.1:{self.gdb_ports[-1]}")
            self.qemus.append(subprocess.Popen(qemu_cmd(self.t, i, port, self.test_build, extra=extra), stdout=log,
                                               stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                               start_new_session=True))
        args = [str(link_bin), "--bus", self.bus, "--handshake-timeout-s", str(self.handshake_timeout_s)]
        for i, port in enumerate(self.ports, 1):
            args += ["--node", f"{i}=127.0.0.1:{port}"]
        self.link = subprocess.Popen(args, stdout=open(self.log_dir / "link.log", "w"), stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        return self

    def pids(self) -> dict[str, int]:
        d = {f"qemu{i}": p.pid for i, p in enumerate(self.qemus, 1)}
        if self.link is not None:
            d["slcan-link"] = self.link.pid
        return d

    def wait_linked(self, timeout_s: float) -> None:
        """Until the link reports every board handshaken; raises PilError with the logs' gist."""
        t_end = time.monotonic() + timeout_s
        log = self.log_dir / "link.log"
        while time.monotonic() < t_end:
            if log.exists() and "boards linked" in log.read_text():
                return
            if self.link is not None and self.link.poll() is not None:
                break
            dead = [i for i, q in enumerate(self.qemus, 1) if q.poll() is not None]
            if dead:
                raise PilError(f"QEMU node {dead[0]} exited with {self.qemus[dead[0] - 1].returncode}: "
                               + (self.log_dir / f"qemu{dead[0]}.log").read_text().strip()[-300:])
            time.sleep(0.05)
        raise PilError("the SLCAN link did not come up: " + (log.read_text().strip()[-300:] if log.exists() else "no log"))

    def stop(self) -> None:
        procs = ([self.link] if self.link is not None else []) + self.qemus
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def __enter__(self):
        return self.start()

    def __exit__(self, *a):
        self.stop()


def push_params(link, scenario: Path, nodes: range) -> int:
    """Writes each node's scenario parameter set over the bus (WRITE + READ back). Returns the count."""
    from .link import keys_for_push
    from .scenario import check
    sets = {i + 1: dict(p) for i, p in enumerate(check(Path(scenario))["node_params"])}
    n = 0
    for i in nodes:
        for key, value in keys_for_push(sets[i]):
            link.write(i, key, value)
            n += 1
    return n


STACK_PAINT = 0x5AC4D0E5  # CM_STACK_PAINT (firmware/port/cortexm/cm_sys.h)


def _symbol(elf: Path, name: str) -> int:
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16)
    raise PilError(f"{elf}: no symbol {name}")


def stack_high_water(gdb_port: int, elf: Path, timeout_s: float = 30.0) -> tuple[int, int]:
    """(bytes of stack ever used, bytes available) of a running image, read over QEMU's gdb stub:
    startup paints the free stack, so the lowest overwritten word is the high-water mark. The core
    is halted while reading, then resumed."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("mehas_flash", REPO / "tools" / "flash" / "mehas_flash.py")
    fl = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fl)
    lo, top = _symbol(elf, "_cm_stack_limit"), _symbol(elf, "_estack")
    rsp = fl.Rsp("127.0.0.1", gdb_port, timeout_s)
    try:
        rsp.negotiate()
        rsp.cmd("?")
        paint = STACK_PAINT.to_bytes(4, "little")
        addr, chunk = lo, max(256, (rsp.packet_size - 16) // 2 // 4 * 4)
        lowest = top
        while addr < top:
            n = min(chunk, top - addr)
            data = bytes.fromhex(rsp.cmd(f"m{addr:x},{n:x}").decode())
            hit = next((i for i in range(0, len(data) - 3, 4) if data[i:i + 4] != paint), None)
            if hit is not None:
                lowest = addr + hit
                break
            addr += n
        rsp.send(b"D")
    finally:
        rsp.s.close()
    return top - lowest, top - lo
