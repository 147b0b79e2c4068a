"""`mehas run`: check the bench, push the parameters, arm, start every node on the same period,
run for the scenario's duration with a progress bar, stop, and log everything to one LCM log.

Exit codes: 0 ok, 1 a bench or link failure, 2 bad input (scenario), 3 a node's FAULT ended the
run (the message names the node and the fault), 130 interrupted. The supervisor heartbeat is sent
by the loop below that watches the run (Link.beat), never by a thread of its own.

The log (docs/supervisor.md) holds MEHAS_RUN_META (first, and again at the end), MEHAS_PARAMS,
MEHAS_CAN_FIELD (every field-bus frame), MEHAS_NODE_STATE, MEHAS_STATUS, MEHAS_TRUTH and MEHAS_IO
(the emulator's LCM output), MEHAS_FAULT and MEHAS_RUN_STATS (last). Every event is written as it
arrives, so a run killed midway leaves a readable log.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import lcm

from . import __version__, protocol, truthlog
from .lcmlog import LogWriter, now_us, read_log
from .lcmtypes import (can_frame_t, fault_t, node_state_t, param_set_t, run_meta_t, run_stats_t, status_t,
                       truth_t)
from .link import Link, LinkError, NodeFault
from .params import parse_key
from .scenario import ScenarioError
from .scenario import check as scenario_check

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("MEHAS_BIN_DIR", REPO / "build" / "bin"))
DEFAULT_LCM = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"


def software_version() -> str:
    try:
        g = subprocess.run(["git", "-C", str(REPO), "describe", "--always", "--dirty"], capture_output=True,
                           text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        g = ""
    return f"mehas {__version__}" + (f" ({g})" if g else "")


def write_truth_csv(path: Path, rows: dict[int, tuple], n: int, periods: int) -> int:
    """The run's truth in the SIL CSV's columns (t,x1_i,x2_i,x3_i,u_i,dhat_i; %.10g like mehas-sil),
    one row per control period, through a temporary file. Returns 0, or 1 when periods are
    missing (the file then holds the ones received)."""
    tmp = path.with_name(path.name + f".tmp.{os.getpid()}")
    with open(tmp, "w") as f:
        f.write("t" + "".join(f",x1_{i},x2_{i},x3_{i},u_{i},dhat_{i}" for i in range(1, n + 1)) + "\n")
        for k in sorted(rows):
            t, vals = rows[k]
            f.write(f"{t:.10g}" + "".join("," + ",".join(f"{v:.10g}" for v in node) for node in vals) + "\n")
    os.replace(tmp, path)
    if len(rows) < periods:
        first = next((k for k in range(periods) if k not in rows), 0)
        sys.stderr.write(f"mehas run: --csv {path}: {periods - len(rows)} of {periods} periods missing (first: {first}); "
                         f"the bench must publish every period (mehas bench up --lcm-every 1)\n")
        return 1
    sys.stderr.write(f"mehas run: --csv {path}: {periods} periods\n")
    return 0


class Progress:
    def __init__(self, total: int, label: str):
        self.total, self.label = max(total, 1), label
        self.tty = sys.stderr.isatty()
        self.last = -1.0

    def update(self, done: int) -> None:
        frac = min(done / self.total, 1.0)
        if self.tty:
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f} %")
            sys.stderr.flush()
        elif frac - self.last >= 0.25 or frac >= 1.0 and self.last < 1.0:
            sys.stderr.write(f"{self.label}: {100 * frac:.0f} %\n")
            self.last = frac

    def done(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


def run(scenario: Path, bus: str, log_path: Path, run_id: int | None = None, lcm_url: str = DEFAULT_LCM,
        sup_timeout_ms: int = 500, stall_s: float = 10.0, push: bool = True, design_json: str = "",
        bench_dir: Path | None = None, csv_path: Path | None = None) -> int:
    try:
        scn = scenario_check(scenario)   # the C loader decides what is valid (scenario.py)
    except ScenarioError as exc:         # (named as the caller gave it: one line, exit 2)
        sys.stderr.write(f"mehas run: {exc}\n")
        return 2
    scenario = Path(scenario).resolve()
    text = scenario.read_text()
    from .canbus import parse as parse_bus
    parse_bus(bus)  # a bad --bus is one line (BusSpecError, exit 2) before any log is created
    n = int(scn["n_nodes"])
    nodes = list(range(1, n + 1))
    rate = float(scn["rate_hz"])
    crate = float(scn["consensus_rate_hz"])
    divider = int(scn["consensus_divider"])
    duration = float(scn["duration_s"])
    periods = int(round(duration * rate))
    run_id = run_id if run_id is not None else int(time.time()) % 65535 + 1
    sets = {i + 1: dict(p) for i, p in enumerate(scn["node_params"])} if push else {}

    # the lossless truth: the local emulated bench's own log of every period (truthlog.py)
    from .bench import DEFAULT_DIR as _BENCH_DIR
    bench_dir = Path(bench_dir or os.environ.get("MEHAS_BENCH_DIR") or _BENCH_DIR)
    truth_dir = truthlog.bench_truth_dir(bench_dir, bus)
    if truth_dir is None:
        sys.stderr.write(f"mehas run: no local emulated bench on {bus} in {bench_dir} (--bench-dir): the log keeps "
                         f"the truth heard live over LCM, which may drop messages\n")
    writer = LogWriter(log_path)
    wlock = threading.Lock()

    def wlog(channel, msg, utime=None):
        with wlock:
            writer.write(channel, msg, utime)

    def wraw(channel, data, utime):
        with wlock:
            writer.write_raw(channel, data, utime)

    meta = run_meta_t()
    meta.utime = now_us()
    meta.run_id = run_id
    meta.scenario_path = str(scenario)
    meta.scenario_toml = text
    meta.software_version = software_version()
    meta.bus = bus
    meta.numeric = ""
    meta.n_nodes = n
    meta.adjacency = [[float(v) for v in row] for row in scn["adjacency"]]
    meta.rate_hz, meta.consensus_rate_hz, meta.duration_s = rate, crate, duration
    meta.t0_tick = 0
    meta.start_utime = 0
    meta.end_utime = 0
    meta.design_json = design_json
    wlog("MEHAS_RUN_META", meta)

    # accounting
    st_frames = {i: 0 for i in nodes}
    st_lost = {i: 0 for i in nodes}
    st_rep = {i: 0 for i in nodes}
    last_ctr: dict[int, int] = {}
    bad = {"crc": 0, "dlc": 0, "counter": 0, "unknown": 0}
    running = threading.Event()
    s_cache: dict[int, tuple[int, dict]] = {}
    truth = {"n": 0, "last_tick": -1, "every": 0, "t_last": time.monotonic(), "late": 0, "first": -1}
    faults_seen: set = set()

    def tap(m, d):
        fr = can_frame_t()
        fr.utime = now_us()
        fr.bus = bus
        fr.id = m.arbitration_id
        fr.dlc = len(m.data)
        fr.data = bytes(m.data).ljust(8, b"\0")[:8]
        fr.e2e = {"": 0, "crc": 1, "dlc": 2, "counter": 3, "unknown": 4}.get(d.reason, 4)
        wlog("MEHAS_CAN_FIELD", fr, fr.utime)
        if not d.ok:
            bad[d.reason] = bad.get(d.reason, 0) + 1
            return
        if d.kind == "STATE_S":
            s_cache[d.node] = (d.counter, d.signals)
        elif d.kind == "STATE" and running.is_set() and d.node in st_frames:
            st_frames[d.node] += 1
            if d.node in last_ctr:
                gap = (d.counter - last_ctr[d.node]) % 15
                if gap == 0:
                    st_rep[d.node] += 1
                else:
                    st_lost[d.node] += gap - 1
            last_ctr[d.node] = d.counter
            ns = node_state_t()
            ns.utime, ns.run_id, ns.node, ns.counter = fr.utime, run_id, d.node, d.counter
            ns.z1_m, ns.z2_m_s, ns.z3_m_s2 = d.signals["z1"], d.signals["z2"], d.signals["z3"]
            c = s_cache.get(d.node)
            if c is not None and c[0] == d.counter:
                ns.s_m_s3, ns.dhat_m_s2, ns.limit_flags = c[1]["s"], c[1]["dhat"], int(c[1]["limit_flags"])
            else:
                ns.s_m_s3 = ns.dhat_m_s2 = float("nan")
                ns.limit_flags = 0
            wlog("MEHAS_NODE_STATE", ns, fr.utime)
        elif d.kind == "STATUS" and d.node > 0:
            s = status_t()
            s.utime, s.node = fr.utime, d.node
            sg = d.signals
            s.state, s.fault, s.numeric_fixed = int(sg["state"]), int(sg["fault"]), bool(sg["numeric"])
            s.n_active, s.n_stale = int(sg["n_active"]), int(sg["n_stale"])
            s.crc_errors, s.counter_errors, s.other_drops = int(sg["crc_errors"]), int(sg["counter_errors"]), int(sg["other_drops"])
            wlog("MEHAS_STATUS", s, fr.utime)
            if s.state == 4 and (d.node, s.fault) not in faults_seen:
                faults_seen.add((d.node, s.fault))
                f = fault_t()
                f.utime, f.run_id, f.node, f.fault = fr.utime, run_id, d.node, s.fault
                f.text = f"node {d.node} entered FAULT: {protocol.fault_name(s.fault)}"
                wlog("MEHAS_FAULT", f, fr.utime)
                sys.stderr.write(f"\nmehas run: {f.text}\n")

    # LCM: the emulator's truth and I/O samples, logged as received (raw bytes)
    lc = lcm.LCM(lcm_url)

    def on_truth(ch, data):
        t = now_us()
        wraw(ch, data, t)
        if ch == "MEHAS_TRUTH":
            m = truth_t.decode(data)
            if m.run_id != run_id % 65536:
                return
            if truth["last_tick"] >= 0 and m.tick <= truth["last_tick"]:
                truth["late"] += 1
            elif truth["last_tick"] >= 0:
                # the publication stride; the smallest gap seen (a lost message shows a larger one)
                gap = int(m.tick - truth["last_tick"])
                truth["every"] = gap if truth["every"] == 0 else min(truth["every"], gap)
            if truth["first"] < 0:
                truth["first"] = int(m.tick)
            truth["last_tick"] = max(truth["last_tick"], int(m.tick))
            truth["n"] += 1
            truth["t_last"] = time.monotonic()
            if csv_rows is not None and 0 <= m.tick < periods:
                csv_rows[int(m.tick)] = (m.t_s, [(m.x1_m[i], m.x2_m_s[i], m.x3_N[i], m.u_V[i], m.dhat_m_s2[i])
                                                 for i in range(m.n_nodes)])

    csv_rows: dict[int, tuple] | None = {} if csv_path is not None else None
    # LCM queues at most 30 unhandled messages per subscription by default and drops the rest:
    # a Python thread that loses the GIL for a few tens of milliseconds under load then loses
    # truth. Allow a minute's worth of periods at 10 kHz.
    for ch in ("MEHAS_TRUTH", "MEHAS_IO"):
        lc.subscribe(ch, on_truth).set_queue_capacity(1 << 20)
    lcm_stop = threading.Event()

    def lcm_loop():
        while not lcm_stop.is_set():
            lc.handle_timeout(50)

    lt = threading.Thread(target=lcm_loop, name="mehas-lcm", daemon=True)
    lt.start()

    interrupted = {"sig": None}

    def on_sig(signum, frame):
        interrupted["sig"] = signum

    old_int = signal.signal(signal.SIGINT, on_sig)
    old_term = signal.signal(signal.SIGTERM, on_sig)
    link = None
    rc = 0
    try:
        link = Link(bus)
        link.add_tap(tap)
        link.wait_nodes(nodes, lambda v: v.state == 1, "every node present and IDLE", 3.0)
        numerics = {int(link.nodes[i].signals.get("numeric", 0)) for i in nodes}
        meta.numeric = "fixed" if numerics == {1} else ("float" if numerics == {0} else "mixed")
        if push:
            for i in nodes:
                ps = param_set_t()
                ps.utime, ps.run_id, ps.node = now_us(), run_id, i
                names, values = [], []
                policy = 1.0 if scn.get("safety", {}).get("on_neighbour_loss", "fault") == "continue" else 0.0
                node_keys = [("sup_timeout_ms", float(sup_timeout_ms)), ("on_neighbour_loss", policy)]
                for key, value in list(sets[i].items()) + node_keys:
                    if key.startswith("node_id"):
                        continue
                    values.append(link.write(i, key, value))
                    names.append(key)
                ps.n, ps.name, ps.value = len(names), names, values
                wlog("MEHAS_PARAMS", ps)
            sys.stderr.write(f"mehas run: parameters pushed and read back on {n} nodes\n")
        link.supervise(run_id)
        link.heartbeat()
        time.sleep(0.1)
        link.run_cmd("ARM", run_id)
        link.wait_nodes(nodes, lambda v: v.state == 2, "every node ARMED", 3.0)
        running.set()
        link.run_cmd("START", run_id, 0)
        link.wait_nodes(nodes, lambda v: v.state == 3, "every node RUNNING", 3.0)
        meta.start_utime = now_us()
        truth["t_last"] = time.monotonic()
        prog = Progress(periods, f"run {run_id}")
        # the end of the run: the live truth reaches the last period, or (it may drop messages)
        # the emulator's own every-period log of the run is complete
        emu_final = truth_dir / f"run-{run_id % 65536}.lcmlog" if truth_dir is not None else None
        emu_part = truth_dir / f"run-{run_id % 65536}.lcmlog.part" if truth_dir is not None else None
        part_size = -1
        while True:
            if interrupted["sig"] is not None:
                raise KeyboardInterrupt
            done = truth["last_tick"] + max(truth["every"], 1)
            prog.update(done)
            if truth["last_tick"] >= 0 and done >= periods:
                break
            if emu_final is not None and emu_final.exists():
                prog.update(periods)
                break
            if emu_part is not None:
                try:
                    size = emu_part.stat().st_size
                except OSError:
                    size = -1
                if size != part_size:
                    part_size = size
                    truth["t_last"] = time.monotonic()  # the emulator is making progress
            faulted = [i for i in nodes if link.nodes[i].state == 4]
            if faulted:
                prog.done()
                i = faulted[0]
                raise NodeFault(i, link.nodes[i].fault,
                                f"node {i} entered FAULT ({protocol.fault_name(link.nodes[i].fault)}); run aborted")
            if time.monotonic() - truth["t_last"] > stall_s:
                prog.done()
                raise LinkError(f"no truth from the emulator for {stall_s:g} s (last period {truth['last_tick']}); "
                                f"is `mehas bench up` running with the same scenario and LCM URL?")
            link.beat()  # due every 50 ms; the nodes wait 500 ms
            time.sleep(0.05)
        prog.done()
        # the emulator publishes every N-th period, and LCM and CAN are read by different threads:
        # wait for the last broadcasts while they keep coming in, before STOP
        expected = int(math.ceil(periods / divider))
        last_total, t_quiet = -1, time.monotonic()
        while any(st_frames[i] < expected for i in nodes) and time.monotonic() - t_quiet < 3.0:
            total = sum(st_frames.values())
            if total != last_total:
                last_total, t_quiet = total, time.monotonic()
            link.beat()
            time.sleep(0.02)
    except KeyboardInterrupt:
        sys.stderr.write(f"\nmehas run: interrupted; stopping the run, the log is kept\n")
        rc = 130
    except NodeFault as exc:
        sys.stderr.write(f"mehas run: {exc}\n")
        f = fault_t()
        f.utime, f.run_id, f.node, f.fault, f.text = now_us(), run_id, exc.node, exc.fault, str(exc)
        wlog("MEHAS_FAULT", f)
        rc = 3
    except LinkError as exc:
        sys.stderr.write(f"mehas run: {exc}\n")
        f = fault_t()
        f.utime, f.run_id, f.node, f.fault, f.text = now_us(), run_id, 0, -1, str(exc)
        wlog("MEHAS_FAULT", f)
        rc = 1
    finally:
        if link is not None:
            try:
                link.run_cmd("STOP", run_id)
                if rc == 0:
                    link.wait_nodes(nodes, lambda v: v.state == 1, "every node IDLE after STOP", 3.0)
            except LinkError as exc:
                sys.stderr.write(f"mehas run: {exc}\n")
                rc = rc or 1
            running.clear()
            time.sleep(0.2)
            link.remove_tap(tap)
            link.close()
        lcm_stop.set()
        lt.join(timeout=2)
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        merged = None
        if truth_dir is not None and meta.start_utime:
            with wlock:
                writer.close()
                elog = truthlog.wait_for_run_log(truth_dir, run_id % 65536, stall_s)
                if elog is None:
                    sys.stderr.write(f"mehas run: WARNING: the emulator's truth log of run {run_id} did not appear in "
                                     f"{truth_dir}; the log keeps the truth heard live\n")
                    writer = LogWriter(log_path, append_after=writer.events)
                else:
                    merged = truthlog.merge(log_path, elog, run_id)
                    writer = LogWriter(log_path, append_after=merged.events)
                    elog.unlink()  # it is in the run log now
        every = max(truth["every"], 1)
        stats = run_stats_t()
        stats.utime, stats.run_id, stats.n_nodes = now_us(), run_id, n
        stats.state_frames = [st_frames[i] for i in nodes]
        stats.state_frames_expected = [int(math.ceil(periods / divider))] * n
        stats.lost_frames = [st_lost[i] for i in nodes]
        stats.repeated_frames = [st_rep[i] for i in nodes]
        stats.crc_failures, stats.bad_dlc = bad.get("crc", 0), bad.get("dlc", 0)
        stats.unknown_ids = bad.get("unknown", 0) + bad.get("counter", 0)
        stats.late_frames = truth["late"]
        if merged is not None:
            # every period of the run; a run cut short (fault, interrupt) up to its last period
            stats.truth_messages = merged.distinct_ticks
            stats.truth_messages_expected = periods if rc == 0 else merged.last_tick + 1
        else:
            stats.truth_messages = truth["n"]
            stats.truth_messages_expected = int(math.ceil(periods / every))
        wlog("MEHAS_RUN_STATS", stats)
        meta.utime = meta.end_utime = now_us()
        wlog("MEHAS_RUN_META", meta)
        writer.close()
        if csv_rows is not None:
            if merged is not None:  # every period, from the merged log rather than what was heard live
                csv_rows = {}
                for ch, _, m in read_log(log_path, {"MEHAS_TRUTH"}):
                    if m.run_id == run_id % 65536 and 0 <= m.tick < periods:
                        csv_rows[int(m.tick)] = (m.t_s, [(m.x1_m[i], m.x2_m_s[i], m.x3_N[i], m.u_V[i],
                                                          m.dhat_m_s2[i]) for i in range(n)])
            rc = write_truth_csv(Path(csv_path), csv_rows, n, periods) or rc
        missing = [i for i in nodes if st_frames[i] < stats.state_frames_expected[i - 1]]
        lost_truth = stats.truth_messages_expected - stats.truth_messages
        sys.stderr.write(
            f"mehas run: run {run_id}: {sum(st_frames.values())} state frames "
            f"(expected {sum(stats.state_frames_expected)}), {sum(st_lost.values())} lost, {stats.crc_failures} CRC failures, "
            f"{stats.truth_messages} truth messages (expected {stats.truth_messages_expected}"
            f"{', every period, from the emulator' if merged is not None else ', heard live'}); log {log_path}\n")
        if rc == 0 and (missing or lost_truth > 0):
            sys.stderr.write(f"mehas run: WARNING: incomplete data: "
                             + (f"state frames missing from node(s) {missing}; " if missing else "")
                             + (f"{lost_truth} truth messages lost" if lost_truth > 0 else "") + "\n")
    return rc
