"""PIL over SocketCAN: the M0+ image on QEMU, linked to vcan0 by mehas-slcan-link, inside the
micro-VM (this host's kernel has no SocketCAN). The supervisor's link sees the node IDLE and reads
a parameter back over vcan0. SKIPPED with the reason where the VM cannot start; QEMU-in-the-VM is
doubly emulated, so this checks the socketcan path of the link, not speed."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from vmmarker import skip_or_fail

REPO = Path(__file__).resolve().parents[2]


def test_qemu_node_on_vcan_via_slcan_link():
    for f in ("build/bin/mehas-slcan-link", "build/arm/microbit.elf"):
        assert (REPO / f).exists(), f"{f} missing: run make"
    res = REPO / "build" / "vm" / "vcan-pil"
    res.mkdir(parents=True, exist_ok=True)
    for f in res.iterdir():
        if f.is_file():
            f.unlink()
    # limits by progress: vm-run.sh's watchdog (scaled to this host's speed), not a wall-clock guess
    cp = subprocess.run([str(REPO / "tools" / "vm" / "vm-run.sh"), str(res), "--",
                         "bash", "tests/vcan/guest_pil.sh", str(res)], capture_output=True, text=True, cwd=REPO)
    out = cp.stdout + cp.stderr
    if cp.returncode == 77:
        skip_or_fail(out.strip().splitlines()[-1] if out.strip() else "the micro-VM cannot start")
    assert cp.returncode == 0, out[-2000:]
    result = (res / "result.txt").read_text()
    assert result.startswith("idle numeric=1 theta1="), result
    link_log = (res / "link.log").read_text()
    assert "handshake done" in link_log, link_log
