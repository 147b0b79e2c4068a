"""Processor in the loop: the real firmware images (build/arm/*.elf) on QEMU as bench nodes.

Run by `make test-pil` inside tools/netns-run.sh (the udp bus and LCM multicast stay private).
Targets: qemu-m4f (mps2-an386, the M4F float image) and qemu-m0 (microbit, the M0+ fixed image on
QEMU's Cortex-M0). A target whose QEMU machine cannot start is SKIPPED with the reason; anything
else that goes wrong FAILS.

Time limits come from progress, not from this machine's speed: a run fails when the emulator
makes no progress (no truth message) for STALL_S, and every wait names what it waited for.
"""
from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "supervisor"))

from mehas_supervisor import pil, protocol  # noqa: E402
from mehas_supervisor.link import Link  # noqa: E402

BIN = REPO / "build" / "bin"
SCN = REPO / "scenarios" / "paper_sec4.toml"
BUS = "udp"
LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
STALL_S = 20.0        # no emulator progress for this long: the run is stuck
DURATION_S = 0.5      # the paper's 2-node case, shortened
TARGETS = list(pil.TARGETS)


def qemu_can_start(t: pil.Target) -> str | None:
    """None when QEMU runs this machine, else the reason it cannot."""
    q = pil.qemu_binary()
    if q is None:
        return "qemu-system-arm is not installed"
    try:
        cp = subprocess.run([q, "-machine", "help"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"qemu-system-arm does not start: {exc}"
    if cp.returncode != 0 or t.machine not in cp.stdout:
        return f"qemu-system-arm has no machine {t.machine}"
    return None


@pytest.fixture(params=TARGETS)
def target(request) -> pil.Target:
    t = pil.TARGETS[request.param]
    why = qemu_can_start(t)
    if why:
        pytest.skip(why)
    return t


class Progress:
    """Counts the emulator's MEHAS_TRUTH messages (its periods) over LCM."""

    def __init__(self):
        import lcm
        self.lc = lcm.LCM(LCM_URL)
        self.n = 0
        self.last_t = time.monotonic()
        self.lc.subscribe("MEHAS_TRUTH", self._on).set_queue_capacity(1 << 20)
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, daemon=True)
        self._th.start()

    def _on(self, ch, data):
        self.n += 1
        self.last_t = time.monotonic()

    def _loop(self):
        while not self._stop.is_set():
            self.lc.handle_timeout(50)

    def close(self):
        self._stop.set()
        self._th.join(timeout=2)


def run_emulator(tmp: Path, duration_s: float, lcm_every: int = 50) -> tuple[subprocess.CompletedProcess, float]:
    """mehas-emu in lockstep (it arms and starts the nodes itself), with a stall check."""
    prog = Progress()
    csv = tmp / "pil.csv"
    t0 = time.monotonic()
    p = subprocess.Popen([str(BIN / "mehas-emu"), "--bus", BUS, "--scenario", str(SCN), "--lockstep", "--duration-s",
                          str(duration_s), "--csv", str(csv), "--csv-digits", "17", "--lcm", LCM_URL,
                          "--lcm-every", str(lcm_every)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    prog.last_t = time.monotonic()
    try:
        while p.poll() is None:
            if time.monotonic() - prog.last_t > STALL_S:
                p.kill()
                out, err = p.communicate()
                pytest.fail(f"the emulator made no progress for {STALL_S:g} s after {prog.n * lcm_every} periods: {err[-600:]}")
            time.sleep(0.1)
        out, err = p.communicate()
    finally:
        prog.close()
    return subprocess.CompletedProcess(p.args, p.returncode, out, err), time.monotonic() - t0


def bring_up(nodes: pil.PilNodes, link: Link, params: bool = True) -> None:
    nodes.wait_linked(30)
    link.wait_nodes(range(1, nodes.n + 1), lambda v: v.state == 1, "every QEMU node IDLE", 30)
    if params:
        pil.push_params(link, SCN, range(1, nodes.n + 1))


def test_boot_smoke(target, tmp_path):
    """The test image boots: vector table, .data/.bss, FPU (M4F), SysTick, the node loop; it
    prints over semihosting and exits 0."""
    cmd = pil.qemu_cmd(target, 3, None, test_build=True, strap_flags=pil.STRAP_SELFTEST)
    cp = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    text = cp.stdout + cp.stderr
    assert cp.returncode == 0, text
    assert "node 3, " + target.numeric + " core" in text, text
    assert "state IDLE: yes" in text, text


def test_lockstep_equals_sil(target, tmp_path, capsys):
    """The paper's 2-node case for 0.5 s: the image's run equals mehas-sil of the same numeric
    build, every period. u crosses as int32 Q24 and the CSV's %.10g tells every Q24 value apart
    (|u| < 16 V), so equal u columns mean equal command sequences; the plant is the same code on
    both sides, so its states are then equal too (and are compared as well)."""
    with pil.PilNodes(target.name, 2, BUS, tmp_path / "logs", gdb=True) as nodes, Link(BUS) as link:
        bring_up(nodes, link)
        link.close()
        cp, wall = run_emulator(tmp_path, DURATION_S)
        used, avail = pil.stack_high_water(nodes.gdb_ports[0], pil.image_path(target))
    # the paint at the bottom of the stack must still be there: no overflow into .noinit/.bss
    assert 0 < used < avail, (used, avail)
    # and the linker script's stack floor must cover what the run used (a port to a part with
    # less RAM relies on that floor)
    floor = int(re.search(r"_estack - _cm_stack_limit >= (\d+)", (REPO / "firmware/port/cortexm/cm_sections.ld")
                          .read_text()).group(1))
    assert used <= floor, f"stack high-water {used} B above the linker script's floor of {floor} B"
    assert cp.returncode == 0, cp.stderr[-800:]
    # the link saw none of its boards' own frames come back from the bus (no echo)
    link_log = (tmp_path / "logs" / "link.log").read_text()
    assert "0 bus send errors, 0 node frames with a linked board's id from the bus" in link_log, link_log
    sil_csv = tmp_path / "sil.csv"
    # both with 17 significant digits: every double round-trips, so equal text is equal bits
    subprocess.run([str(BIN / "mehas-sil"), str(SCN), "--numeric", target.numeric, "--duration-s", str(DURATION_S),
                    "--digits", "17", "-o", str(sil_csv), "--quiet"], check=True, timeout=120)
    a = sil_csv.read_text().splitlines()
    b = (tmp_path / "pil.csv").read_text().splitlines()
    assert a[0] == b[0]
    assert len(b) == len(a) == round(DURATION_S * 10000) + 1
    diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
    assert not diff, f"first differing period {diff[0] - 1}:\nSIL {a[diff[0]]}\nPIL {b[diff[0]]}"
    periods = len(b) - 1
    rate = [ln for ln in cp.stderr.splitlines() if "periods/s" in ln][-1]
    with capsys.disabled():
        print(f"\n  PIL {target.name} ({target.cpu}, {target.numeric}): {periods} periods equal to "
              f"mehas-sil --numeric {target.numeric}; emulator: {rate.split('mehas-emu: ')[-1][:40]}; case {wall:.1f} s; "
              f"stack high-water {used} B of {avail} B")


def test_estop_puts_the_image_valve_safe(target, tmp_path):
    """ESTOP over the bus mid-run: both images go to FAULT (e-stop) and command 0 V from then on."""
    with pil.PilNodes(target.name, 2, BUS, tmp_path / "logs") as nodes, Link(BUS) as link:
        bring_up(nodes, link)
        result = {}

        def emu():
            result["cp"], _ = run_emulator(tmp_path, 0.3, lcm_every=10)

        th = threading.Thread(target=emu)
        th.start()
        link.wait_nodes(range(1, 3), lambda v: v.state == 3, "both nodes RUNNING", 60)
        time.sleep(0.3)
        link.estop(reason=7)
        link.wait_nodes(range(1, 3), lambda v: v.state == 4 and v.fault == 3, "FAULT (e-stop) on both nodes", 30,
                        fail_on_fault=False)
        th.join(timeout=300)
    assert result["cp"].returncode == 0, result["cp"].stderr[-600:]
    rows = (tmp_path / "pil.csv").read_text().splitlines()
    head = rows[0].split(",")
    last = dict(zip(head, rows[-1].split(",")))
    assert float(last["u_1"]) == 0.0 and float(last["u_2"]) == 0.0, rows[-1]
    moving = [r for r in rows[1:] if float(dict(zip(head, r.split(",")))["u_1"]) != 0.0]
    assert moving, "the nodes never commanded the valve before the e-stop"


def test_lost_supervisor_heartbeat_faults_the_image(target, tmp_path):
    """sup_timeout_ms written over the bus; ARMED with a supervisor heartbeat; the heartbeat
    stops: the image faults (supervisor heartbeat lost)."""
    with pil.PilNodes(target.name, 1, BUS, tmp_path / "logs") as nodes, Link(BUS) as link:
        bring_up(nodes, link, params=False)
        link.write(1, "sup_timeout_ms", 200)
        # this loop is the supervision loop: it beats (every 50 ms) while it watches the node
        link.supervise(9)
        link.heartbeat()
        link.run_cmd("ARM", 9, target=1)

        def beat_until(pred, limit_s):
            t_end = time.monotonic() + limit_s
            while time.monotonic() < t_end and not pred():
                link.beat()
                time.sleep(0.01)

        beat_until(lambda: link.nodes.get(1) is not None and link.nodes[1].state == 2, 20)
        assert link.nodes[1].state == 2, "node 1 did not arm"
        beat_until(lambda: False, 0.5)
        assert link.nodes[1].state == 2, "faulted while the heartbeat ran"
        # the loop stops beating (a hung supervisor): the image faults
        link.unsupervise()
        link.wait_nodes([1], lambda v: v.state == 4 and v.fault == 1, "FAULT (supervisor heartbeat lost)", 20,
                        fail_on_fault=False)


def _slcan_lines(sock: socket.socket, buf: bytearray):
    try:
        data = sock.recv(4096)
    except socket.timeout:
        return []
    if not data:
        raise ConnectionError("the board closed the connection")
    buf += data
    lines = []
    while b"\r" in buf:
        i = buf.index(b"\r")
        lines.append(bytes(buf[:i]))
        del buf[:i + 1]
    return lines


def _status(line: bytes):
    """A STATUS frame from an SLCAN line, decoded, or None."""
    import can
    if not line.startswith(b"t") or len(line) < 5:
        return None
    fid, dlc = int(line[1:4], 16), int(line[4:5], 16)
    data = bytes.fromhex(line[5:5 + 2 * dlc].decode())
    d = protocol.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    return d if d.ok and d.kind == "STATUS" else None


def test_forced_hardfault_reports_fault_with_valve_safe(target, tmp_path):
    """A test build's forced HardFault ('F' on the line: the valve commanded to 1 V, then an
    undefined instruction): the fault vector puts the valve safe, sends STATUS FAULT, and (test
    build) exits with code 3."""
    port = pil.free_port()
    q = subprocess.Popen(pil.qemu_cmd(target, 5, port, test_build=True), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 30
        sock = None
        while sock is None:
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=1)
            except OSError:
                assert time.monotonic() < t_end, "QEMU's serial server never accepted"
                time.sleep(0.05)
        sock.settimeout(0.1)
        buf = bytearray()
        opened = False
        seen_idle = False
        t_v = 0.0
        while not seen_idle:
            assert time.monotonic() < t_end, "no handshake / no IDLE heartbeat from the board"
            if not opened and time.monotonic() - t_v > 0.1:
                sock.sendall(b"V\r")
                t_v = time.monotonic()
            for ln in _slcan_lines(sock, buf):
                if ln.startswith(b"V") and not opened:
                    sock.sendall(b"O\r")
                    opened = True
                d = _status(ln)
                if d is not None and d.node == 5 and d.signals["state"] == 1:
                    seen_idle = True
        sock.sendall(b"F\r")
        fault = None
        while fault is None:
            assert time.monotonic() < t_end, "no FAULT status after the forced HardFault"
            try:
                lines = _slcan_lines(sock, buf)
            except ConnectionError:
                break
            for ln in lines:
                d = _status(ln)
                if d is not None and d.signals["state"] == 4:
                    fault = d
        assert fault is not None, "the board closed without reporting FAULT"
        assert fault.node == 5 and fault.signals["fault"] == 4  # a CPU fault reports 'core error'
        out, _ = q.communicate(timeout=30)
        assert q.returncode == 3, out
        # 'F' commands 1 V first: the handler must have taken the valve to its safe state
        assert "HardFault: valve safe (0 V), FAULT reported" in out, out
    finally:
        if q.poll() is None:
            q.kill()
            q.wait()


def test_bench_up_target_then_run_csv_equals_sil(target, tmp_path):
    """`mehas bench up --target qemu-*` brings up the emulator and QEMU nodes; `mehas run`
    (unchanged: it pushes the parameters over the bus, arms, starts) with --csv writes the truth
    in the SIL CSV's columns, one row per period, equal to mehas-sil."""
    scn = tmp_path / "paper_short.toml"
    text = SCN.read_text()
    assert "duration_s = 10.0" in text
    scn.write_text(text.replace("duration_s = 10.0", f"duration_s = {DURATION_S}"))
    mehas = [sys.executable, "-m", "mehas_supervisor.cli"]
    env = dict(__import__("os").environ, PYTHONPATH=str(REPO / "supervisor") + ":" + __import__("os").environ.get("PYTHONPATH", ""))
    state = tmp_path / "bench"
    up = subprocess.run(mehas + ["bench", "up", str(scn), "--bus", BUS, "--target", target.name, "--lcm-every", "1",
                                 "--dir", str(state)], capture_output=True, text=True, timeout=120, env=env)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        assert f"{target.name} nodes" in up.stdout
        # the run's own stall check (10 s without truth) bounds it; the timeout here is a backstop
        run = subprocess.run(mehas + ["run", str(scn), "--bus", BUS, "--log", str(tmp_path / "run.lcmlog"),
                                      "--csv", str(tmp_path / "run.csv")], capture_output=True, text=True,
                             timeout=900, env=env)
        assert run.returncode == 0, run.stderr[-1500:]
    finally:
        subprocess.run(mehas + ["bench", "down", "--dir", str(state)], capture_output=True, text=True, timeout=60, env=env)
    sil_csv = tmp_path / "sil.csv"
    subprocess.run([str(BIN / "mehas-sil"), str(scn), "--numeric", target.numeric, "-o", str(sil_csv), "--quiet"],
                   check=True, timeout=120)
    a = sil_csv.read_text().splitlines()
    b = (tmp_path / "run.csv").read_text().splitlines()
    assert len(b) == len(a) == round(DURATION_S * 10000) + 1
    diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
    assert not diff, f"first differing period {diff[0] - 1}:\nSIL {a[diff[0]]}\nrun {b[diff[0]]}"


def test_make_flash_over_qemu_gdb_stub_then_node_answers(target, tmp_path):
    """`make flash` against QEMU's gdb stub (-S: the core waits, memory empty): the image is
    loaded, verified, reset and run; the node then heartbeats and answers a parameter read over
    the bus."""
    gdb_port, ser_port = pil.free_port(), pil.free_port()
    strap = (pil.STRAP_MAGIC << 16) | 1
    q = subprocess.Popen([pil.qemu_binary(), "-M", target.machine, "-nographic", "-monitor", "none", "-serial",
                          f"tcp:127.0.0.1:{ser_port},server=on,wait=off,nodelay=on", "-S", "-gdb",
                          f"tcp:127.0.0.1:{gdb_port}", "-device",
                          f"loader,addr={target.strap_addr:#x},data={strap:#x},data-len=4"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    link = None
    try:
        fl = subprocess.run(["make", "-s", "--no-print-directory", "flash", f"BOARD={target.machine}",
                             f"GDB=127.0.0.1:{gdb_port}"], cwd=REPO, capture_output=True, text=True, timeout=300)
        assert fl.returncode == 0, fl.stdout + fl.stderr
        assert "verified" in fl.stdout and "the core runs" in fl.stdout, fl.stdout
        link = subprocess.Popen([str(BIN / "mehas-slcan-link"), "--bus", BUS, "--node", f"1=127.0.0.1:{ser_port}"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with Link(BUS) as lk:
            lk.wait_nodes([1], lambda v: v.state == 1, "the flashed node IDLE", 30)
            assert lk.nodes[1].signals["numeric"] == (1 if target.numeric == "fixed" else 0)
            assert lk.read(1, "theta1") > 0
    finally:
        for p in (link, q):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)


@pytest.mark.parametrize("args, msg", [
    (["--target", "qemu-x"], "invalid choice: 'qemu-x'"),
    (["--target", "qemu-m0", "--numeric", "float"], "the qemu-m0 image carries the fixed core"),
    (["--target", "qemu-m4f", "--numeric", "fixed"], "the qemu-m4f image carries the float core"),
])
def test_bench_up_target_bad_input(args, msg, tmp_path):
    """Bad --target / --numeric combinations: one line naming the problem, exit 2, nothing started."""
    env = dict(__import__("os").environ, PYTHONPATH=str(REPO / "supervisor"))
    cp = subprocess.run([sys.executable, "-m", "mehas_supervisor.cli", "bench", "up", str(SCN), "--bus", BUS,
                         "--dir", str(tmp_path / "b")] + args, capture_output=True, text=True, timeout=60, env=env)
    assert cp.returncode == 2, cp.stdout + cp.stderr
    assert msg in cp.stderr and "Traceback" not in cp.stderr
    assert not (tmp_path / "b" / "bench.json").exists()
