"""Interop of mehas's UDP bus (firmware/port/linux/mehas_bus_udp.c) with real python-can.

mehas-canpipe (tools/canframe/mehas_canpipe.c, built by make into build/bin or $MEHAS_BIN_DIR)
sends and receives frames on a mehas bus; python-can attaches to the same multicast group with
``interface='udp_multicast'``. Checked here:

- frames sent by mehas-canpipe arrive in python-can with equal ids, data and flags, and the
  datagrams are byte-identical to python-can's own ``pack_message`` encoding;
- frames sent by python-can arrive in mehas-canpipe; extended, remote and FD frames are skipped
  and counted;
- a burst of 2000 frames from C reaches python-can complete when paced. python-can reads with a
  default-sized socket buffer (rmem_default, 208 KiB here), so an unpaced burst overflows it
  (about 550 of 2000 arrived when measured); a 100 us pause after each frame (~0.5 s for the
  burst) is plenty: 10 us already delivered everything here.

Multicast must stay private: the checks run inside a private network namespace. When this file
is not already running in one (tools/netns-run.sh exports MEHAS_NETNS=1), a single test re-runs
this file under ``tools/netns-run.sh`` in a subprocess and asserts that it passed.
"""
from __future__ import annotations

import json
import os
import re
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
THIS = Path(__file__).resolve()
IN_NETNS = os.environ.get("MEHAS_NETNS") == "1"
GROUP, PORT = "239.74.163.2", 43113     # python-can's default IPv4 group and port
SPEC = f"udp:{GROUP}:{PORT}"
BURST_N = 2000
BURST_GAP_US = 100
RELAY_ENV = "MEHAS_PYCAN_METRICS_RELAY"  # inner run -> outer run: metric lines (JSON)

inner = pytest.mark.skipif(not IN_NETNS, reason="runs inside tools/netns-run.sh "
                           "(test_pycan_interop_in_private_netns does that)")


def canpipe() -> Path:
    p = Path(os.environ.get("MEHAS_BIN_DIR", str(REPO / "build" / "bin"))) / "mehas-canpipe"
    if not p.is_file() or not os.access(p, os.X_OK):
        pytest.fail(f"mehas-canpipe not found or not executable at {p}. Build it first (make), or "
                    f"point MEHAS_BIN_DIR at the directory that holds it.", pytrace=False)
    return p


def record(metric, name, value, unit="", note=""):
    metric(name, value, unit, note)
    relay = os.environ.get(RELAY_ENV)
    if relay:
        with open(relay, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"name": name, "value": value, "unit": unit, "note": note}) + "\n")


def frame_text(fid: int, data: bytes) -> str:
    return f"{fid:03X}#{data.hex().upper()}"


# ---- outside a namespace: re-run this file inside one ----------------------------------------

@pytest.mark.skipif(IN_NETNS, reason="already inside the private network namespace")
def test_pycan_interop_in_private_netns(tmp_path, metric):
    canpipe()  # fail here, clearly, when the binary is missing
    relay = tmp_path / "metrics.jsonl"
    env = dict(os.environ)
    env[RELAY_ENV] = str(relay)
    cmd = [str(REPO / "tools" / "netns-run.sh"), sys.executable, "-m", "pytest", str(THIS), "-q"]
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    out = (r.stdout + r.stderr)[-6000:]
    print(out)
    assert r.returncode == 0, f"{' '.join(cmd)} failed (exit {r.returncode}):\n{out}"
    n_inner = sum(1 for k, v in globals().items() if k.startswith("test_") and callable(v)) - 1
    m = re.search(r"(\d+) passed", r.stdout)
    assert m and int(m.group(1)) == n_inner, f"expected {n_inner} checks to pass inside the netns:\n{out}"
    if relay.exists():
        for line in relay.read_text(encoding="utf-8").splitlines():
            m = json.loads(line)
            metric(m["name"], m["value"], m["unit"], m["note"])


# ---- inside the namespace ---------------------------------------------------------------------

@pytest.fixture
def pycan_bus():
    import can
    bus = can.Bus(interface="udp_multicast", channel=GROUP, port=PORT, hop_limit=0)
    yield bus
    bus.shutdown()


def run_send(frames: list[str], gap_us: int = 0, timeout: float = 60.0) -> None:
    cmd = [str(canpipe())]
    if gap_us:
        cmd += ["--gap-us", str(gap_us)]
    cmd += ["send", SPEC]
    r = subprocess.run(cmd, input="".join(f + "\n" for f in frames), capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"mehas-canpipe send failed: {r.stderr}"


def drain(bus, timeout=0.2) -> list:
    out = []
    while (m := bus.recv(timeout=timeout)) is not None:
        out.append(m)
    return out


CASES = [(0x000, b""), (0x001, b"\x00"), (0x07F, b"\x01\x02"), (0x080, b"\xff" * 3),
         (0x0FF, bytes(range(4))), (0x100, bytes(range(5))), (0x123, bytes.fromhex("DEADBEEF0102")),
         (0x2AB, bytes(range(7))), (0x7FF, bytes(range(0xF8, 0x100)))]


@inner
def test_c_to_pycan(pycan_bus):
    run_send([frame_text(i, d) for i, d in CASES])
    got = drain(pycan_bus, 1.0)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == CASES
    for m in got:
        assert not m.is_extended_id and not m.is_remote_frame and not m.is_error_frame
        assert not m.is_fd and not m.bitrate_switch and not m.error_state_indicator
        assert m.dlc == len(m.data)


@inner
def test_c_wire_bytes_equal_pycan_encoding():
    """A datagram from mehas is byte-for-byte what python-can's pack_message gives for the same
    message (timestamp taken from the datagram); it comes from a port other than the group's."""
    import can
    import msgpack
    from can.interfaces.udp_multicast.utils import pack_message

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    s.bind(("", PORT))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                 socket.inet_aton(GROUP) + struct.pack("@I", socket.INADDR_ANY))
    s.settimeout(2.0)
    try:
        for fid, data in CASES:
            t0 = time.time()
            run_send([frame_text(fid, data)])
            raw, (src_ip, src_port) = s.recvfrom(4096)
            d = msgpack.unpackb(raw, raw=False)
            assert abs(d["timestamp"] - t0) < 5.0, "timestamp is not CLOCK_REALTIME seconds"
            ref = pack_message(can.Message(timestamp=d["timestamp"], arbitration_id=fid, data=data,
                                           is_extended_id=False, channel=None))
            assert raw == ref, f"{frame_text(fid, data)}: {raw.hex()} != {ref.hex()}"
            assert src_port != PORT
    finally:
        s.close()


def start_recv(count: int, timeout_ms: int) -> subprocess.Popen:
    p = subprocess.Popen([str(canpipe()), "recv", SPEC, str(count), str(timeout_ms)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([p.stderr], [], [], 5.0)
    line = p.stderr.readline() if ready else ""
    if "listening on" not in line:
        p.kill()
        pytest.fail(f"mehas-canpipe recv did not start: {line!r}")
    return p


@inner
def test_pycan_to_c(pycan_bus):
    import can
    p = start_recv(len(CASES), 5000)
    # not ours: 29-bit, remote, FD -> skipped and counted by mehas
    pycan_bus.send(can.Message(arbitration_id=0x1234567, data=b"\x01\x02", is_extended_id=True))
    pycan_bus.send(can.Message(arbitration_id=0x321, is_remote_frame=True, dlc=4, is_extended_id=False))
    pycan_bus.send(can.Message(arbitration_id=0x321, data=bytes(12), is_fd=True, is_extended_id=False))
    for fid, data in CASES:
        pycan_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    out, err = p.communicate(timeout=10)
    assert p.returncode == 0, f"mehas-canpipe recv: exit {p.returncode}: {err}"
    assert out.split() == [frame_text(i, d) for i, d in CASES]
    assert "0 malformed, 3 non-classic" in err, err


@inner
def test_pycan_hears_its_own_frames(pycan_bus):
    """Unlike mehas (which drops datagrams from its own transmit port, like a SocketCAN raw
    socket), python-can 4.6.1's udp_multicast receives what it sent itself: its one socket has
    IP_MULTICAST_LOOP on and is bound to the group port, whatever receive_own_messages says.
    Python test harnesses on the bus must expect that echo."""
    import can
    pycan_bus.send(can.Message(arbitration_id=0x11, data=b"\x01", is_extended_id=False))
    echo = pycan_bus.recv(timeout=0.5)
    assert echo is not None and echo.arbitration_id == 0x11


def burst(pycan_bus, gap_us: int) -> tuple[int, bool, float]:
    got: list = []

    def rx():
        idle_deadline = None
        while len(got) < BURST_N:
            m = pycan_bus.recv(timeout=0.5)
            if m is None:
                if idle_deadline is None:
                    idle_deadline = time.monotonic() + 1.0
                elif time.monotonic() > idle_deadline:
                    return
                continue
            idle_deadline = None
            got.append(m)

    frames = [frame_text(i & 0x7FF, struct.pack("<H", i) + bytes(6)) for i in range(BURST_N)]
    t = threading.Thread(target=rx)
    t.start()
    t0 = time.monotonic()
    run_send(frames, gap_us)
    dt = time.monotonic() - t0
    t.join(timeout=60)
    seq = [struct.unpack("<H", bytes(m.data[:2]))[0] for m in got]
    return len(got), seq == sorted(seq), dt


@inner
def test_burst_2000_c_to_pycan(pycan_bus, metric):
    n0, _, dt0 = burst(pycan_bus, 0)
    record(metric, "unpaced burst received by python-can", n0, f"of {BURST_N}",
           f"sent in {dt0 * 1e3:.0f} ms; python-can keeps the default socket buffer")
    drain(pycan_bus, 0.3)
    n, ordered, dt = burst(pycan_bus, BURST_GAP_US)
    record(metric, "paced burst received by python-can", n, f"of {BURST_N}",
           f"{BURST_GAP_US} us after each frame, sent in {dt * 1e3:.0f} ms")
    assert n == BURST_N, f"paced burst: {n} of {BURST_N} frames arrived"
    assert ordered
