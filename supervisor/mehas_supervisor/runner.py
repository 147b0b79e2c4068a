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
import tomllib
from pathlib import Path

import lcm

from . import __version__, protocol
from .lcmlog import LogWriter, now_us
from .lcmtypes import (can_frame_t, fault_t, node_state_t, param_set_t, run_meta_t, run_stats_t, status_t,
                       truth_t)
from .link import Link, LinkError, NodeFault
from .params import parse_key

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


class ScenarioError(ValueError):
    """The scenario is invalid: one line naming the key (the C loader's message)."""


def node_param_sets(scenario: Path) -> dict[int, dict[str, float]]:
    """Per-node core parameters, from the C scenario loader (the one implementation of the mapping
    and of the validation): ScenarioError with its one-line message when the scenario is invalid."""
    cp = subprocess.run([str(BIN / "mehas-sil"), str(scenario), "--print-params"], capture_output=True, text=True)
    if cp.returncode == 2:
        line = (cp.stderr.strip().splitlines() or ["invalid scenario"])[-1]
        raise ScenarioError(line.removeprefix("mehas-sil: "))
    if cp.returncode != 0:
        raise SystemExit(cp.stderr.strip() or f"mehas-sil --print-params failed ({cp.returncode})")
    sets: dict[int, dict[str, float]] = {}
    cur = None
    for line in cp.stdout.splitlines():
        if line.startswith("# node "):
            cur = sets.setdefault(int(line.split()[2]), {})
        elif "=" in line and cur is not None:
            k, _, v = line.partition("=")
            cur[k.strip()] = float(v)
    return sets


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
        sup_timeout_ms: int = 500, stall_s: float = 10.0, push: bool = True, design_json: str = "") -> int:
    scenario = Path(scenario).resolve()
    text = scenario.read_text()
    scn = tomllib.loads(text)
    n = len(scn["initial"]["x"])
    nodes = list(range(1, n + 1))
    rate = float(scn["control"]["rate_hz"])
    crate = float(scn["control"].get("consensus_rate_hz", rate))
    divider = int(round(rate / crate))
    duration = float(scn["run"]["duration_s"])
    periods = int(round(duration * rate))
    run_id = run_id if run_id is not None else int(time.time()) % 65535 + 1
    sets = node_param_sets(scenario)  # validates the scenario (exit 2 on a bad one) even with --no-push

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
    meta.adjacency = [[float(v) for v in row] for row in scn["topology"]["adjacency"]]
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

    lc.subscribe("MEHAS_TRUTH", on_truth)
    lc.subscribe("MEHAS_IO", on_truth)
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
        while True:
            if interrupted["sig"] is not None:
                raise KeyboardInterrupt
            done = truth["last_tick"] + max(truth["every"], 1)
            prog.update(done)
            if truth["last_tick"] >= 0 and done >= periods:
                break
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
        stats.truth_messages = truth["n"]
        stats.truth_messages_expected = int(math.ceil(periods / every))
        wlog("MEHAS_RUN_STATS", stats)
        meta.utime = meta.end_utime = now_us()
        wlog("MEHAS_RUN_META", meta)
        writer.close()
        missing = [i for i in nodes if st_frames[i] < stats.state_frames_expected[i - 1]]
        lost_truth = stats.truth_messages_expected - stats.truth_messages
        sys.stderr.write(
            f"mehas run: run {run_id}: {sum(st_frames.values())} state frames "
            f"(expected {sum(stats.state_frames_expected)}), {sum(st_lost.values())} lost, {stats.crc_failures} CRC failures, "
            f"{truth['n']} truth messages (expected {stats.truth_messages_expected}); log {log_path}\n")
        if rc == 0 and (missing or lost_truth > 0):
            sys.stderr.write(f"mehas run: WARNING: incomplete data: "
                             + (f"state frames missing from node(s) {missing}; " if missing else "")
                             + (f"{lost_truth} truth messages lost" if lost_truth > 0 else "") + "\n")
    return rc
