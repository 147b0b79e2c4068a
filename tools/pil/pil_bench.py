#!/usr/bin/env python3
"""pil_bench.py - measured PIL figures (not a test): image sizes, and the lockstep rate of the
paper's 2-node case with both nodes on QEMU, per target. Run inside tools/netns-run.sh:

    tools/netns-run.sh .venv/bin/python tools/pil/pil_bench.py [--duration-s 0.2] [--targets qemu-m4f qemu-m0]
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "supervisor"))

from mehas_supervisor import pil  # noqa: E402
from mehas_supervisor.link import Link  # noqa: E402

SCN = REPO / "scenarios" / "paper_sec4.toml"


def sizes(img: Path) -> str:
    out = subprocess.run(["arm-none-eabi-size", str(img)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return f"flash {text + data} B (text {text}, data {data}), RAM {data + bss} B static (data {data}, bss {bss})"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration-s", type=float, default=0.2)
    ap.add_argument("--targets", nargs="+", default=list(pil.TARGETS))
    a = ap.parse_args()
    print(f"PIL bench: {SCN.name}, 2 nodes on QEMU, lockstep over SLCAN/UART + udp bus, {a.duration_s:g} s simulated")
    for name in a.targets:
        t = pil.TARGETS[name]
        print(f"  {name} ({t.machine}, {t.cpu}, {t.numeric} core): {sizes(pil.image_path(t))}")
        with tempfile.TemporaryDirectory() as d:
            with pil.PilNodes(name, 2, "udp", Path(d)) as nodes, Link("udp") as link:
                nodes.wait_linked(60)
                link.wait_nodes(range(1, 3), lambda v: v.state == 1, "IDLE", 60)
                t0 = time.monotonic()
                n = pil.push_params(link, SCN, range(1, 3))
                t_push = time.monotonic() - t0
                cp = subprocess.run([str(pil.BIN / "mehas-emu"), "--bus", "udp", "--scenario", str(SCN), "--lockstep",
                                     "--duration-s", str(a.duration_s), "--lcm", "none", "--quiet"],
                                    capture_output=True, text=True, timeout=600)
        m = re.search(r"(\d+) periods in ([\d.]+) s \((\d+) periods/s\)", cp.stderr)
        if cp.returncode != 0 or not m:
            print(f"    run failed: {cp.stderr.strip()[-300:]}")
            return 1
        print(f"    {n} parameters pushed and read back over the bus in {t_push:.2f} s; "
              f"lockstep: {m.group(1)} periods in {m.group(2)} s = {m.group(3)} periods/s")
    print("command: tools/netns-run.sh .venv/bin/python tools/pil/pil_bench.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
