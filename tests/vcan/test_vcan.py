"""HIL over SocketCAN (vcan), `make test-vcan`.

This host's kernel has no SocketCAN, so the bench runs inside a micro-VM (tools/vm/vm-run.sh,
virtme-ng + a Debian kernel under TCG) with vcan0 (field bus) and vcan1 (I/O bus). Where the VM
cannot start, every test here is SKIPPED with the reason; nothing passes without running.

Checks:
- the truth over vcan equals SIL (same scenario, same numeric build) bit for bit, every column,
  with frames injected by cansend during the run (so the injections change nothing);
- the `candump -L` capture of the field bus decodes with cantools and the DBC, every node's
  STATE frames are all there, in counter order, with valid CRCs;
- the injected frames (bad CRC, repeated counter, unknown id, wrong length) were counted and
  dropped by every node;
- a SocketCAN bus-off error frame (cansend, CAN_ERR_BUSOFF) faults every node through
  CAN_RAW_ERR_FILTER; RESET_FAULT is refused until a "restarted" error frame (own VM run,
  tests/vcan/guest_busoff.sh);
- the supervisor's transport tests (tests/py/test_supervisor.py -m transport: gains round trip,
  e-stop from any process and reset, a run ended by a fault, a logged run read back with lcm's
  reader, the monitor) pass on socketcan:vcan0 inside the VM; the rest of that file does not
  depend on the bus and runs on the host only.
- the topologies and the bus model of issue 13 on the vcan bench (guest_cases.sh, in the same VM
  run): a directed chain and ring, a leader with three followers, and the [bus] model (classic
  CAN, delay, jitter, loss; the emulator relays each delivery on the I/O bus) with the local and
  the paper observer. Each case's truth equals SIL's bit for bit, and with [bus] the emulator's
  bus report equals SIL's;
- a VM that started on this machine before must start again (VM_MARKER below).
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "py"))
sys.path.insert(0, str(REPO / "supervisor"))

import harness  # noqa: E402
from scenario import paper_scenario, scenario_file, weighted4_scenario, write_scenario  # noqa: E402

import can  # noqa: E402
from mehas_supervisor import protocol  # noqa: E402

NUMERIC = "fixed"
N_NODES = 2
SCN = paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=1.0,
                     load_kind="sine", load_amplitude_N=[0.5, 0.3], load_omega_rad_s=1.5707963)

# issue 13's cases on the vcan bench: (scenario, numeric build). Cut to 0.2 s (2,000 periods): the
# guest runs about 12-20x slower than the host, and bit-for-bit equality does not need the whole
# transient. The [bus] table is test_hil_bus.py's own: classic 1 Mbit/s, 0.25 ms delay, 0.2 ms
# jitter, 5 % loss.
from test_hil_bus import BUS  # noqa: E402

CASE_DURATION_S = 0.2


def _with_bus(scn: dict) -> dict:
    scn["bus"] = dict(BUS)
    return scn


TOPOLOGY_CASES = {
    "chain4_directed": (lambda: scenario_file("chain4_directed"), "fixed"),
    "ring4_directed": (lambda: scenario_file("ring4_directed"), "float"),
    "leader3_sine": (lambda: scenario_file("leader3_sine"), "fixed"),
    "ring4_bus": (lambda: _with_bus(weighted4_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                                       duration_s=1.0, load_kind="none")), "float"),
    "paper2_bus": (lambda: _with_bus(paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                                    duration_s=1.0, load_kind="none")), "fixed"),
}


def _write_cases(cdir: Path) -> None:
    """CASES_DIR/<name>.toml and CASES_DIR/list for guest_cases.sh."""
    import shutil
    if cdir.exists():
        shutil.rmtree(cdir)
    cdir.mkdir(parents=True)
    lines = []
    for name, (make, numeric) in sorted(TOPOLOGY_CASES.items()):
        scn = make()
        scn.setdefault("run", {})["duration_s"] = CASE_DURATION_S
        write_scenario(cdir / f"{name}.toml", scn)
        n = len(scn["topology"]["adjacency"])
        lines.append(f"{name} {numeric} {n} {1 if 'bus' in scn else 0}")
    (cdir / "list").write_text("\n".join(lines) + "\n")


from vmmarker import VM_MARKER, skip_or_fail  # noqa: E402

VM_STATUS = REPO / "build" / "vm" / "status"   # one line for make test's summary


def _status(line: str) -> None:
    VM_STATUS.parent.mkdir(parents=True, exist_ok=True)
    VM_STATUS.write_text(line + "\n")


def _fresh_results(name: str) -> Path:
    """build/vm/<name>, emptied: the shared folder of one VM run."""
    res = REPO / "build" / "vm" / name
    if res.exists():
        for f in res.iterdir():
            if f.is_file():
                f.unlink()
    res.mkdir(parents=True, exist_ok=True)
    return res


@pytest.fixture(scope="module")
def vm_run():
    res = _fresh_results("vcan-hil")
    _status("vcan suite: did not finish")
    scn_path = write_scenario(res / "scenario.toml", SCN)
    _write_cases(res / "cases")
    for b in ("mehas-node", "mehas-emu", "mehas-canframe", "mehas-sil"):
        assert (REPO / "build" / "bin" / b).exists(), f"build/bin/{b} missing: run make"
    # no wall-clock guess here: vm-run.sh stops the VM when it makes no progress (its --stall,
    # scaled to this host's measured speed), and the guest scales its own limits
    cp = subprocess.run([str(REPO / "tools" / "vm" / "vm-run.sh"), str(res), "--",
                         "bash", "tests/vcan/guest_all.sh", str(res), str(scn_path), NUMERIC, str(N_NODES)],
                        capture_output=True, text=True, cwd=REPO)
    out = cp.stdout + cp.stderr
    (res / "vm-run.out").write_text(out)
    if cp.returncode == 77:
        reason = next((l for l in out.splitlines() if "SKIP" in l), "the VM could not start")
        failing = VM_MARKER.exists() and os.environ.get("MEHAS_ALLOW_VM_SKIP") != "1"
        _status(f"vcan suite: {'FAILED: the micro-VM started here before, now it cannot' if failing else 'SKIPPED'}: "
                f"{reason}")
        skip_or_fail(reason)
    if (res / "guest.started").exists():
        VM_MARKER.parent.mkdir(parents=True, exist_ok=True)
        VM_MARKER.write_text(f"booted {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}; guest time scale "
                             f"{(res / 'guest.timescale').read_text().strip() if (res / 'guest.timescale').exists() else '?'}\n")
    assert cp.returncode == 0, out[-4000:]
    _status(f"vcan suite: ran in the micro-VM (guest time scale "
            f"{(res / 'guest.timescale').read_text().strip() if (res / 'guest.timescale').exists() else '?'})")
    return res, scn_path


def _assert_truth_equals_sil(hil_csv: Path, scn_path: Path, numeric: str, label: str, tmp_path: Path,
                             sil_args: tuple = ()) -> None:
    """The emulator's truth CSV equals mehas-sil's on the same scenario and numeric build, bit for
    bit: every column of every row (both written with 17 significant digits), and byte for byte."""
    header, data = harness.load_csv(hil_csv)
    sil_csv = tmp_path / "sil.csv"
    subprocess.run([str(REPO / "build" / "bin" / "mehas-sil"), str(scn_path), "--numeric", numeric, "--digits", "17",
                    "-o", str(sil_csv), "--quiet", *sil_args], check=True)
    h2, d2 = harness.load_csv(sil_csv)
    assert header == h2 and data.shape == d2.shape, (data.shape, d2.shape)
    differing = int((data != d2).sum())
    print(f"[metric] vcan HIL vs SIL, {label}: {differing} values differ over {data.shape[0]} periods (17 digits)")
    assert differing == 0
    assert hil_csv.read_bytes() == sil_csv.read_bytes()


def test_vcan_truth_matches_sil_despite_injected_frames(vm_run, tmp_path):
    res, scn_path = vm_run
    assert (res / "emu.rc").read_text().strip() == "emulator rc 0", (res / "emu.log").read_text()
    _assert_truth_equals_sil(res / "hil.csv", scn_path, NUMERIC, f"paper pair ({NUMERIC}, injected frames)", tmp_path)


@pytest.mark.parametrize("name", sorted(TOPOLOGY_CASES))
def test_vcan_topology_and_bus_cases_match_sil(vm_run, name, tmp_path):
    """Directed graphs, a leader and the [bus] model on the vcan bench: the truth equals SIL's bit
    for bit; with [bus], so does the bus report, and the nodes took their neighbours only from the
    emulator's relay."""
    import json
    import tomllib
    res, _ = vm_run
    d = res / "cases" / name
    spath = res / "cases" / f"{name}.toml"
    numeric = TOPOLOGY_CASES[name][1]
    emu_log = (d / "emu.log").read_text() if (d / "emu.log").exists() else "(no emulator log: the case did not run)"
    assert (d / "emu.rc").exists() and (d / "emu.rc").read_text().strip() == "emulator rc 0", emu_log[-3000:]
    with_bus = "bus" in tomllib.loads(spath.read_text())
    sil_rep = tmp_path / "sil-bus.json"
    _assert_truth_equals_sil(d / "hil.csv", spath, numeric, f"{name} ({numeric})", tmp_path,
                             ("--bus-report", str(sil_rep)) if with_bus else ())
    if with_bus:
        assert (d / "bus.json").exists(), f"{name}: the emulator wrote no bus report"
        a, b = json.loads((d / "bus.json").read_text()), json.loads(sil_rep.read_text())
        assert a == b, (a, b)
        assert a["links"]["lost"] > 0 and a["links"]["delivered"] > 0, a
        for log in sorted(d.glob("node*.log")):
            m = re.search(r"neighbours via the I/O-bus relay: (\d+) frames relayed", log.read_text())
            assert m is not None and int(m.group(1)) > 0, log.read_text()[-1500:]


def _candump_frames(path: Path):
    pat = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)$")
    for line in path.read_text().splitlines():
        m = pat.match(line.strip())
        assert m, f"not a candump -L line: {line!r}"
        yield float(m.group(1)), int(m.group(3), 16), bytes.fromhex(m.group(4))


def test_candump_capture_decodes_with_cantools(vm_run):
    res, _ = vm_run
    db = protocol.database()
    periods = int(SCN["run"]["duration_s"] * SCN["control"]["rate_hz"])
    divider = int(SCN["control"]["rate_hz"] / SCN["control"]["consensus_rate_hz"])
    states = {i: [] for i in range(1, N_NODES + 1)}
    kinds = {}
    bad = 0
    for ts, fid, data in _candump_frames(res / "field.candump"):
        d = protocol.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        kinds[d.kind] = kinds.get(d.kind, 0) + 1
        if not d.ok:
            bad += 1
            continue
        if d.kind == "STATE":
            # decode again straight from the DBC's own message for that node (1..8 are defined)
            msg = db.get_message_by_frame_id(fid)
            sig = msg.decode(data)
            assert abs(sig["z1"] - d.signals["z1"]) == 0
            states[d.node].append(d.counter)
    print(f"[metric] vcan field capture: {kinds}")
    for i, ctrs in states.items():
        assert len(ctrs) == periods // divider, (i, len(ctrs))
        assert all((b - a) % 15 == 1 for a, b in zip(ctrs, ctrs[1:])), f"node {i}: counter sequence broken"
    assert kinds.get("STATUS", 0) >= 2 * N_NODES
    assert kinds.get("RUN_CMD", 0) >= 3  # ARM, START, STOP
    # the injections are in the capture, and are exactly the frames that do not check out
    assert bad >= 5 * 3  # bad CRC, wrong length, unknown id (the repetition has a valid CRC)


def test_injected_frames_are_counted_and_dropped(vm_run):
    res, _ = vm_run
    for i in range(1, N_NODES + 1):
        log = (res / f"node{i}.log").read_text()
        m = re.search(r"field rx: \d+ frames, (\d+) ok, (\d+) crc, (\d+) repeated, (\d+) lost, (\d+) other", log)
        assert m, log
        ok, crc, rep, lost, other = map(int, m.groups())
        print(f"[metric] vcan node {i}: {ok} ok, {crc} crc, {rep} repeated, {lost} lost, {other} other")
        # node 1 sees node 2's bad-CRC STATE; node 2 does not check its own id's frames
        if i == 1:
            assert crc >= 5
        assert rep >= 5  # at least one repetition in each of the 5 injected triples
        assert other >= 5  # unknown id (+ wrong length where it is a neighbour's id)
        if i == 2:
            assert other >= 10


def test_supervisor_suite_on_socketcan(vm_run):
    res, _ = vm_run
    log = (res / "supervisor_pytest.log").read_text()
    rc = (res / "supervisor_pytest.rc").read_text().strip()
    summary = [l for l in log.splitlines() if " passed" in l or " failed" in l or " error" in l]
    print(f"[metric] vcan supervisor suite: {summary[-1] if summary else 'no summary'}")
    assert rc == "0", log[-6000:]
    assert summary and "failed" not in summary[-1] and "skipped" not in summary[-1], summary
    m = re.search(r"(\d+) passed", summary[-1])
    assert m and int(m.group(1)) >= 3, summary  # the transport tests really ran


@pytest.fixture(scope="module")
def vm_busoff():
    res = _fresh_results("vcan-busoff")
    scn = paper_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=1.0,
                         load_kind="none")
    scn_path = write_scenario(res / "scenario.toml", scn)
    # limits by progress (vm-run.sh's watchdog), as for the HIL run above
    cp = subprocess.run([str(REPO / "tools" / "vm" / "vm-run.sh"), str(res), "--",
                         "bash", "tests/vcan/guest_busoff.sh", str(res), str(scn_path)],
                        capture_output=True, text=True, cwd=REPO)
    out = cp.stdout + cp.stderr
    (res / "vm-run.out").write_text(out)
    if cp.returncode == 77:
        skip_or_fail(next((l for l in out.splitlines() if "SKIP" in l), "the VM could not start"))
    assert cp.returncode == 0, out[-4000:]
    return res


def test_bus_off_error_frame_faults_the_nodes_on_vcan(vm_busoff):
    """A SocketCAN bus-off error frame (cansend 20000040#..., CAN_ERR_FLAG | CAN_ERR_BUSOFF) on
    vcan0 while the bench runs: every node (CAN_RAW_ERR_FILTER) enters FAULT bus-off (7) with its
    valve at 0 V; a RESET_FAULT is refused while the bus is off and accepted after a "restarted"
    error frame (20000100#...)."""
    res = vm_busoff
    for i in (1, 2):
        log = (res / f"node{i}.log").read_text()
        assert "RUNNING -> FAULT: bus-off; valve at 0 V" in log, log
        assert "FAULT -> IDLE" in log, log
    # in the capture: node STATUS between the two RESET_FAULT frames says FAULT (7), after the
    # second one IDLE
    rst = protocol.can_id("RUN_CMD", 0)
    phase, seen = 0, {0: set(), 1: set(), 2: set()}
    for ts, fid, data in _candump_frames(res / "field.candump"):
        if fid > 0x7FF:
            continue  # the injected error frames
        if fid == rst and len(data) == 8 and (data[1] >> 4) == 4:
            phase += 1
            continue
        d = protocol.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        if d.ok and d.kind == "STATUS" and d.node in (1, 2) and phase in (1, 2):
            seen[phase].add((d.node, int(d.signals["state"]), int(d.signals["fault"])))
    assert {(1, 4, 7), (2, 4, 7)} <= seen[1] and not any(s == 1 for _, s, _ in seen[1]), seen[1]
    assert {(1, 1, 0), (2, 1, 0)} <= seen[2], seen[2]
