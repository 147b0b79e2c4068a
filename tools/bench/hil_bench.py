#!/usr/bin/env python3
"""HIL figures for `make bench` (not a test): lockstep periods/s for a bench of N nodes on a bus,
and the field-bus load per node at the default rates.

    tools/bench/hil_bench.py --bus udp --nodes 2 8 [--sim-s 2]          (inside tools/netns-run.sh)
    tools/bench/hil_bench.py --bus socketcan:vcan0 --nodes 2 8          (inside tools/vm/vm-run.sh)

Standard library only (it also runs inside the micro-VM, where imports are slow).
"""
from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = REPO / "build" / "bin"
BITS_WORST = 135  # 8-byte classic frame, 11-bit id, worst-case stuffing
BITS_NOSTUFF = 111


def scenario(n: int, sim_s: float, observer: str) -> str:
    adj = []
    for i in range(n):
        row = []
        for j in range(n):
            d = abs(i - j)
            row.append(1 if i != j and (d == 1 or d == n - 1 or (n > 4 and d == n // 2)) else 0)
        adj.append(row)
    x0 = [[round(0.03 * math.cos(i), 4), 0.0, 0.0] for i in range(n)]
    fmt = lambda rows: "[" + ", ".join("[" + ", ".join(str(v) for v in r) + "]" for r in rows) + "]"
    return f"""[plant]
theta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
supply_pressure_Pa = 4.0e6
return_pressure_Pa = 2.0e5
piston_area_m2 = 4.91e-4
[topology]
adjacency = {fmt(adj)}
[control]
rate_hz = 10000
consensus_rate_hz = 1000
Kp = [-600.0, -250.0, -29.0]
P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]
observer = "{observer}"
[initial]
x = {fmt(x0)}
[run]
duration_s = {sim_s}
"""


def run(bus: str, n: int, sim_s: float, observer: str, work: Path) -> dict:
    s = work / f"bench{n}{observer}.toml"
    s.write_text(scenario(n, sim_s, observer))
    nodes, logs = [], []
    for i in range(1, n + 1):
        lf = open(work / f"node{n}_{i}.log", "w+")
        logs.append(lf)
        nodes.append(subprocess.Popen([str(BIN / "mehas-node"), "--bus", bus, "--node", str(i), "--scenario", str(s)],
                                      stdout=lf, stderr=subprocess.STDOUT))
    emu = subprocess.run([str(BIN / "mehas-emu"), "--bus", bus, "--scenario", str(s), "--lockstep", "--lcm", "none",
                          "--quiet"], capture_output=True, text=True, timeout=600)
    for p in nodes:
        p.terminate()
    for p in nodes:
        p.wait(timeout=20)
    m = re.search(r"(\d+) periods in ([\d.]+) s \((\d+) periods/s\)", emu.stderr)
    if emu.returncode != 0 or not m:
        raise SystemExit(f"hil_bench: emulator failed on {bus} with {n} nodes:\n{emu.stderr}")
    bcasts = []
    for lf in logs:
        lf.seek(0)
        t = lf.read()
        mm = re.search(r"field tx: (\d+) frames", t)
        bc = re.search(r"stopped after (\d+) periods", t)
        bcasts.append((int(mm.group(1)) if mm else 0, int(bc.group(1)) if bc else 0))
        lf.close()
    periods = int(m.group(1))
    return {"periods": periods, "wall_s": float(m.group(2)), "rate": int(m.group(3)),
            "field_tx": [b[0] for b in bcasts]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bus", required=True)
    ap.add_argument("--nodes", type=int, nargs="+", default=[2, 8])
    ap.add_argument("--sim-s", type=float, default=2.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as td:
        work = Path(td)
        print(f"HIL lockstep on {a.bus}: emulator + N mehas-node processes, 10 kHz loop, 1 kHz consensus, "
              f"local observer, {a.sim_s:g} s simulated; periods/s measured by the emulator after start-up:")
        for n in a.nodes:
            r = run(a.bus, n, a.sim_s, "local", work)
            print(f"  {n:2d} nodes: {r['rate']:7d} periods/s ({r['periods']} periods in {r['wall_s']:.2f} s)")
        print("\nfield-bus load per node at the default rates (1 kHz consensus, 100 ms heartbeat), from the")
        print("frames each node sent in a 2-node lockstep run, scaled to real time:")
        for obs in ("local", "paper"):
            r = run(a.bus, 2, a.sim_s, obs, work)
            per_node = sum(r["field_tx"]) / len(r["field_tx"])
            # heartbeats follow the wall clock in lockstep; rescale them to 10 per simulated second
            hb_wall = 10.0 * r["wall_s"]
            state_fps = max(per_node - hb_wall, 0.0) / a.sim_s
            fps = state_fps + 10.0
            print(f"  observer {obs:5s}: {fps:7.0f} frames/s -> {fps * BITS_NOSTUFF / 1e3:6.1f} kbit/s "
                  f"(no stuffing) .. {fps * BITS_WORST / 1e3:6.1f} kbit/s (worst case) = "
                  f"{100 * fps * BITS_WORST / 1e6:4.1f} % of 1 Mbit/s; "
                  f"{int(0.7e6 // (fps * BITS_WORST))} nodes fit in 70 %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
