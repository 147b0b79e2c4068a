"""Hardware-in-the-loop bench for tests: the emulator plus one mehas-node per node, as separate
processes on a real bus (python-can's UDP multicast inside a private network namespace, or
SocketCAN vcan inside the micro-VM)."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import harness
from scenario import write_scenario

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "supervisor"))


def require_netns() -> None:
    """UDP/LCM multicast tests only run in a private network namespace (make test-py sets it)."""
    if os.environ.get("MEHAS_NETNS") != "1" and os.environ.get("MEHAS_IN_VM") != "1":
        raise AssertionError("this test sends multicast traffic: run it through tools/netns-run.sh "
                             "(make test-py does), never on the host network")


def require_bins(*names: str) -> dict[str, Path]:
    out = {}
    for n in names:
        p = harness.bin_dir() / n
        if not p.exists():
            raise AssertionError(f"{p} is missing: run `make` first")
        out[n] = p
    return out


@dataclass
class HilResult:
    run: harness.SilRun | None
    emu_rc: int
    emu_log: str
    node_logs: dict[int, str]
    wall_s: float
    extra: dict = field(default_factory=dict)


def run_bench(scn: Mapping[str, Any], workdir: Path, *, bus: str = "udp", numeric: str = "float",
              node_args: Sequence[str] = (), emu_args: Sequence[str] = (), nodes: Sequence[int] | None = None,
              during: Callable[[dict[int, subprocess.Popen], subprocess.Popen], None] | None = None,
              timeout_s: float = 240.0, csv: bool = True) -> HilResult:
    """Starts the nodes first, then the emulator (start order must not matter), waits for the
    emulator, then stops the nodes with SIGTERM. `during` runs in a thread once all started."""
    bins = require_bins("mehas-node", "mehas-emu")
    if "--sup-timeout-ms" not in node_args:
        # Supervision (500 ms by default) has its own tests; here the host is shared and was seen
        # at a load of 13 on 2 cores, with gaps of 240 ms between the emulator's heartbeats, so
        # the bench runs with a generous timeout unless a test sets one.
        node_args = ["--sup-timeout-ms", os.environ.get("MEHAS_TEST_SUP_TIMEOUT_MS", "5000"), *node_args]
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    spath = write_scenario(workdir / "scenario.toml", scn)
    n = len(scn["initial"]["x"])
    ids = list(nodes) if nodes is not None else list(range(1, n + 1))
    procs: dict[int, subprocess.Popen] = {}
    logs = {}
    t0 = time.monotonic()
    for i in ids:
        logs[i] = open(workdir / f"node{i}.log", "w+")
        procs[i] = subprocess.Popen([str(bins["mehas-node"]), "--bus", bus, "--node", str(i), "--numeric", numeric,
                                     "--scenario", str(spath), *node_args],
                                    stdout=logs[i], stderr=subprocess.STDOUT)
    csv_path = workdir / "hil.csv"
    emu_log = open(workdir / "emu.log", "w+")
    emu = subprocess.Popen([str(bins["mehas-emu"]), "--bus", bus, "--scenario", str(spath), "--lockstep",
                            *(["--csv", str(csv_path)] if csv else []), *emu_args],
                           stdout=emu_log, stderr=subprocess.STDOUT)
    th = None
    if during is not None:
        th = threading.Thread(target=during, args=(procs, emu), daemon=True)
        th.start()
    try:
        rc = emu.wait(timeout=timeout_s * harness.time_scale())
    except subprocess.TimeoutExpired:
        emu.kill()
        rc = -999
    wall = time.monotonic() - t0
    if th is not None:
        th.join(timeout=30)
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs.values():
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    node_logs = {}
    for i, fh in logs.items():
        fh.seek(0)
        node_logs[i] = fh.read()
        fh.close()
    emu_log.seek(0)
    elog = emu_log.read()
    emu_log.close()
    run = None
    if csv and rc == 0 and csv_path.exists():
        header, data = harness.load_csv(csv_path)
        t, x, u, dhat = harness.split_columns(header, data)
        run = harness.SilRun(header=header, data=data, t=t, x=x, u=u, dhat=dhat, csv_path=csv_path,
                             proc=None, wall_s=wall)  # type: ignore[arg-type]
    return HilResult(run=run, emu_rc=rc, emu_log=elog, node_logs=node_logs, wall_s=wall)


def describe(res: HilResult) -> str:
    parts = [f"emulator rc={res.emu_rc}\n{res.emu_log[-3000:]}"]
    for i, log in res.node_logs.items():
        parts.append(f"--- node {i}\n{log[-1500:]}")
    return "\n".join(parts)


@dataclass
class Truth:
    """Every period's truth of one run, from the emulator's --truth-log (LCM log, full doubles)."""
    tick: Any      # (K,) int
    u: Any         # (K, N) valve commands applied in each period [V]
    x1: Any        # (K, N) positions [m]
    state: Any     # (K, N) node state as the emulator last heard it


def read_truth_log(path: Path) -> Truth:
    import lcm
    import numpy as np
    from mehas import truth_t
    rows = []
    log = lcm.EventLog(str(path), "r")
    try:
        for ev in log:
            if ev.channel == "MEHAS_TRUTH":
                rows.append(truth_t.decode(ev.data))
    finally:
        log.close()
    return Truth(tick=np.array([m.tick for m in rows]), u=np.array([list(m.u_V) for m in rows]),
                 x1=np.array([list(m.x1_m) for m in rows]), state=np.array([list(m.node_state) for m in rows]))


def fault_period(node_log: str) -> int:
    """The run period from which a faulted node says its valve command is 0 (mehas-node's log;
    its latest FAULT)."""
    m = re.findall(r"-> FAULT: .*; valve at 0 V from run period (\d+)", node_log)
    if not m:
        raise AssertionError(f"the node log names no FAULT period:\n{node_log[-2000:]}")
    return int(m[-1])


def assert_safe_from(truth: Truth, node: int, k_from: int) -> None:
    """Node `node` (1-based) ran before period k_from and its valve command is exactly the safe
    value (0 V) in every period from k_from to the end of the truth."""
    import numpy as np
    assert list(truth.tick) == list(range(len(truth.tick))), "the truth log skips periods"
    assert 0 < k_from < len(truth.tick), (k_from, len(truth.tick))
    u = truth.u[:, node - 1]
    assert np.any(u[:k_from] != 0.0), f"node {node} never commanded the valve before period {k_from}"
    bad = np.flatnonzero(u[k_from:] != 0.0)
    assert bad.size == 0, (f"node {node}: valve command {u[k_from + bad[0]]!r} V at period {k_from + bad[0]}, "
                           f"after its FAULT (safe from period {k_from})")


def realtime_sil_reference(scn: Mapping[str, Any], emu_stderr: str, rate_hz: float, workdir: Path):
    """SIL as the reference outcome of a real-time HIL run: the same scenario with the command
    latency the emulator measured. The emulator applies each command when its frame arrives; SIL's
    compute_latency_us is the same switch at a fixed instant, so the run's mean latency (at most
    90 % of the period) is the reference."""
    lat = re.search(r"command latency from the sensor samples: mean (\d+) us", emu_stderr)
    assert lat is not None, emu_stderr
    scn_ref = dict(scn, control=dict(scn["control"],
                                     compute_latency_us=min(float(lat.group(1)), 0.9 * 1e6 / rate_hz)))
    return harness.SilRunner(workdir).run(scn_ref)


def held_counts(logs: Sequence[str]) -> list[int]:
    """Per node, the periods computed with a held sensor sample (the nodes' exit lines)."""
    return [int(m.group(1)) for m in (re.search(r"(\d+) computed with the held sample", l) for l in logs) if m]


def realtime_kept_time(logs: Sequence[str], n_periods: int) -> tuple[bool, str]:
    """Whether the host kept time on a real-time run, from the nodes' exit lines: no node faulted,
    and each node computed under 5 % of the periods with a held sensor sample or skipped them
    (a stalled host shows as hundreds of either; a busy one as a handful). Returns
    (kept, the figures as one phrase). Real-time fidelity is judged only on such a run."""
    held = held_counts(logs)
    skipped = [int(m.group(1)) for m in (re.search(r"(\d+) periods skipped", l) for l in logs) if m]
    faulted = any("FAULT" in l for l in logs)
    kept = (len(held) == len(logs) and len(skipped) == len(logs) and not faulted
            and all(h + s < 0.05 * n_periods for h, s in zip(held, skipped)))
    return kept, f"held-sample periods per node {held} of {n_periods}, skipped {skipped}, fault {faulted}"


def run_realtime_pair(bins: Mapping[str, Path], scenario: Path, csv: Path, emu_extra: Sequence[str] = ()):
    """Two real-time mehas-node processes and a real-time mehas-emu on the udp bus (SCHED_FIFO 10
    where permitted). Returns (emu CompletedProcess, the nodes' logs, wall time [s]). Limits are
    scaled by harness.time_scale()."""
    nodes = [subprocess.Popen([str(bins["mehas-node"]), "--bus", "udp", "--node", str(i), "--scenario", str(scenario),
                               "--realtime", "--rt-prio", "10"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for i in (1, 2)]
    t0 = time.monotonic()
    emu = subprocess.run([str(bins["mehas-emu"]), "--bus", "udp", "--scenario", str(scenario), "--realtime",
                          "--rt-prio", "10", "--csv", str(csv), "--lcm", "none", *emu_extra],
                         capture_output=True, text=True, timeout=120 * harness.time_scale())
    wall = time.monotonic() - t0
    logs = []
    for n in nodes:
        n.send_signal(signal.SIGTERM)
        logs.append(n.communicate(timeout=10 * harness.time_scale())[0])
    return emu, logs, wall
