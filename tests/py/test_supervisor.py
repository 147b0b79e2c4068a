"""The supervisor (`mehas`) against a live HIL bench on the user-space bus, in a private network
namespace: gains round trip, refusal while running, a node that never answers, a run's LCM log
read back with lcm's own reader, and report metrics against the truth CSV."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

import harness
import hil
from scenario import paper_scenario, write_scenario

from mehas_supervisor import params as P
from mehas_supervisor import protocol
from mehas_supervisor.link import REPLY_TIMEOUT_S, Link, LinkError

REPO = Path(__file__).resolve().parents[2]
# the user-space bus here; tests/vcan runs this same file inside the micro-VM on SocketCAN
BUS = os.environ.get("MEHAS_TEST_BUS", "udp")
MEHAS = [sys.executable, "-m", "mehas_supervisor.cli"]
TS = harness.time_scale()  # wall-clock limits below were set on the reference machine (harness.py)
ENV = {**os.environ, "PYTHONPATH": f"{REPO / 'supervisor'}:{REPO / 'build' / 'gen' / 'py'}"}


def mehas(*args, timeout=120, check=False):
    cp = subprocess.run([*MEHAS, *map(str, args)], capture_output=True, text=True, timeout=timeout * TS, env=ENV,
                        cwd=REPO)
    if check and cp.returncode != 0:
        raise AssertionError(f"mehas {' '.join(map(str, args))} -> {cp.returncode}\n{cp.stdout}\n{cp.stderr}")
    return cp


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    hil.require_netns()
    hil.require_bins("mehas-node", "mehas-emu", "mehas-sil")
    d = tmp_path_factory.mktemp("bench")
    # shorter (0.5 s) inside the micro-VM, where the lockstep bench runs ~20x slower (TCG); there only the
    # tests marked `transport` run (the rest do not depend on the bus: tests/vcan/guest_all.sh)
    scn = paper_scenario(observer="paper", duration_s=0.5 if os.environ.get("MEHAS_IN_VM") else 2.0, load_kind="sine", load_amplitude_N=[0.5, 0.3],
                         load_omega_rad_s=1.5707963, rate_hz=10000.0, consensus_rate_hz=1000.0)
    spath = write_scenario(d / "scenario.toml", scn)
    mehas("bench", "up", spath, "--bus", BUS, "--dir", d / "state", check=True, timeout=60)
    yield {"dir": d, "scenario": spath, "scn": scn}
    mehas("bench", "down", "--dir", d / "state", timeout=60)


def test_param_table_matches_the_core(bench):
    """The supervisor's parameter names/ids are the C table's (mehas-sil --print-params order)."""
    out = subprocess.run([str(harness.bin_dir() / "mehas-sil"), str(bench["scenario"]), "--print-params"],
                         capture_output=True, text=True, check=True).stdout
    names = []
    for line in out.split("# node 2")[0].splitlines():
        if "=" in line:
            names.append(line.split("=")[0].strip().split("[")[0])
    dedup = list(dict.fromkeys(names))
    assert dedup == P.CORE


@pytest.mark.transport
def test_gains_round_trip(bench):
    r = mehas("gains", "set", "--bus", BUS, "--node", "1", "theta1=510", "kp2=-31.5", check=True)
    assert "theta1 = 510 (acknowledged, read back)" in r.stdout
    r = mehas("gains", "get", "--bus", BUS, "--node", "1", "theta1", "kp2", "nbr_id[0]", check=True)
    assert r.stdout.splitlines() == ["theta1 = 510", "kp2 = -31.5", "nbr_id[0] = 2"]
    # back, from a parameter file
    pf = bench["dir"] / "restore.params"
    pf.write_text("# test\ntheta1 = 500\nkp2 = -29\n")
    mehas("gains", "set", "--bus", BUS, "--node", "1", "--params", pf, check=True)
    r = mehas("gains", "get", "--bus", BUS, "--node", "1", "theta1", "kp2", check=True)
    assert r.stdout.splitlines() == ["theta1 = 500", "kp2 = -29"]


def test_gains_nack_names_the_code(bench):
    r = mehas("gains", "set", "--bus", BUS, "--node", "2", "theta3=-1")
    assert r.returncode == 1
    assert "node 2 refused theta3 = -1: value out of range (-3)" in r.stderr, r.stderr
    r = mehas("gains", "set", "--bus", BUS, "--node", "2", "bogus=1")
    assert r.returncode == 2 and "bogus: unknown parameter" in r.stderr


def test_gains_refused_while_running(bench):
    with Link(BUS) as link:
        link.wait_nodes([1, 2], lambda v: v.state == 1, "IDLE", 3 * TS)
        link.run_cmd("ARM", 77)
        link.wait_nodes([1, 2], lambda v: v.state == 2, "ARMED", 3 * TS)
        link.run_cmd("START", 77, 0)
        link.wait_nodes([1, 2], lambda v: v.state == 3, "RUNNING", 3 * TS)
        try:
            # a lockstep bench runs flat out; on a slow host (the TCG micro-VM) a fresh process
            # may need a while to catch up with the bus before it hears a heartbeat. This test is
            # the run's supervisor meanwhile: its loop sends the heartbeat (on by default, 500 ms)
            r = _while_beating(link, "gains", "set", "--bus", BUS, "--node", "1", "theta1=505", "--timeout", "30")
        finally:
            link.run_cmd("STOP", 77)
            link.wait_nodes([1, 2], lambda v: v.state == 1, "IDLE", 5 * TS)
    assert r.returncode == 1
    assert "node 1 refused theta1 = 505: not allowed in this state (-6) (the node is RUNNING; parameters can be set only in IDLE)" \
        in r.stderr, r.stderr
    r = mehas("gains", "get", "--bus", BUS, "--node", "1", "theta1", check=True)
    assert r.stdout.strip() == "theta1 = 500"


def _while_beating(link, *args, timeout=120):
    """Runs `mehas ARGS` while this process's supervision loop keeps the heartbeat going."""
    p = subprocess.Popen([*MEHAS, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=ENV, cwd=REPO)
    t_end = time.monotonic() + timeout
    while p.poll() is None and time.monotonic() < t_end:
        link.beat()
        time.sleep(0.02)
    if p.poll() is None:
        p.kill()
    out, err = p.communicate()
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


# The e-stop bound: 100 ms on a real host (the requirement). Inside the TCG micro-VM (tests/vcan,
# about 20x slower) the same suite allows 20x that: the bound there checks the path, not the host.
ESTOP_WITHIN_MS = "2000" if os.environ.get("MEHAS_IN_VM") else "100"


def _estop_ms(stdout: str) -> list[float]:
    return [float(v) for v in re.findall(r"confirmed ([0-9.]+) ms after the first ESTOP frame", stdout)]


@pytest.mark.transport
def test_estop_acts_from_any_process_and_reset_clears_it(bench):
    """The issue's reproduction: ESTOP from one `mehas` process, RESET and ARM from a second, then
    ESTOP from a third, whose counter starts at 0 again: every node stops each time, within
    100 ms of the burst (measured per node by `mehas estop`). `mehas status --json` shows it."""
    r = mehas("estop", "--bus", BUS, "--within-ms", ESTOP_WITHIN_MS, timeout=60)
    assert r.returncode == 0, r.stderr
    first = _estop_ms(r.stdout)
    assert len(first) == 2, r.stdout
    st = json.loads(mehas("status", "--bus", BUS, "--json", check=True).stdout)
    assert [(o["node"], o["state"], o["fault"]) for o in st] == [(1, "FAULT", "e-stop"), (2, "FAULT", "e-stop")]
    r = mehas("reset", "--bus", BUS, check=True)
    assert r.stdout.splitlines() == ["node 1: IDLE", "node 2: IDLE"]
    with Link(BUS) as link:
        link.wait_nodes([1, 2], lambda v: v.state == 1, "IDLE", 3)
        link.run_cmd("ARM", 91)
        link.wait_nodes([1, 2], lambda v: v.state == 2, "ARMED", 3)
        r = _while_beating(link, "estop", "--bus", BUS, "--within-ms", ESTOP_WITHIN_MS)
    assert r.returncode == 0, r.stderr
    second = _estop_ms(r.stdout)
    assert len(second) == 2, r.stdout
    print(f"\nmehas estop: FAULT(e-stop) confirmed {max(first + second):.1f} ms at worst after the burst "
          f"(node -> supervisor round trip, {BUS}; command: mehas estop --bus {BUS})")
    st = json.loads(mehas("status", "--bus", BUS, "--json", check=True).stdout)
    assert all(o["state"] == "FAULT" and o["fault"] == "e-stop" for o in st), st
    mehas("reset", "--bus", BUS, check=True)
    # one node only
    r = mehas("estop", "--bus", BUS, "--node", "2", "--within-ms", ESTOP_WITHIN_MS, check=True)
    assert len(_estop_ms(r.stdout)) == 1 and r.stdout.startswith("node 2:"), r.stdout
    st = {o["node"]: o["state"] for o in json.loads(mehas("status", "--bus", BUS, "--json", check=True).stdout)}
    assert st == {1: "IDLE", 2: "FAULT"}, st
    mehas("reset", "--bus", BUS, "--node", "2", check=True)


def test_estop_names_a_node_that_does_not_stop(bench):
    """`mehas estop --node 9` (no such node): non-zero, naming it."""
    r = mehas("estop", "--bus", BUS, "--node", "9", "--listen-s", "0.2", timeout=60)
    assert r.returncode == 1
    assert "node 9 did not report FAULT (e-stop) and sent no heartbeat" in r.stderr, r.stderr
    mehas("reset", "--bus", BUS, check=True)


@pytest.mark.transport
def test_run_ends_with_its_own_exit_code_on_a_fault(bench, tmp_path):
    """`mehas run` while an e-stop comes from elsewhere: exit 3, naming the node and the fault."""
    log = tmp_path / "estopped.lcmlog"
    p = subprocess.Popen([*MEHAS, "run", str(bench["scenario"]), "--bus", BUS, "--log", str(log)], env=ENV,
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and (not log.exists() or log.stat().st_size < 200_000):
        time.sleep(0.05)
    try:
        # from this process (a new `mehas estop` process can take seconds to start under emulation,
        # longer than the run); a session of its own, counters from 0: it acts all the same
        with Link(BUS) as link:
            link.estop()
        out, err = p.communicate(timeout=300)
        assert p.returncode == 3, err
        assert re.search(r"mehas run: node [12] entered FAULT \(e-stop\); run aborted", err), err
    finally:
        if p.poll() is None:
            p.kill()
        mehas("reset", "--bus", BUS)


def test_absent_node_is_a_clear_error_not_a_hang(bench):
    t0 = time.monotonic()
    r = mehas("gains", "get", "--bus", BUS, "--node", "9", "theta1", "--timeout", "1")
    assert r.returncode == 1 and time.monotonic() - t0 < 15 * TS
    from mehas_supervisor import canbus
    assert f"node 9 is absent (no heartbeat on {canbus.parse(BUS)[0].spec()})" in r.stderr, r.stderr


def test_silent_node_is_a_clear_error_not_a_hang(bench):
    """A node that sends heartbeats but never answers a parameter request."""
    stop = threading.Event()

    def fake_node():
        from mehas_supervisor import canbus
        bus = canbus.open_field(BUS)
        ctr = protocol.Counter()
        while not stop.is_set():
            bus.send(protocol.encode("STATUS", 12, ctr.next(), state=1))
            time.sleep(0.05)
        bus.shutdown()

    th = threading.Thread(target=fake_node, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        r = mehas("gains", "get", "--bus", BUS, "--node", "12", "theta1")
        dt = time.monotonic() - t0
    finally:
        stop.set()
        th.join(timeout=5)
    assert r.returncode == 1 and dt < 15 * TS + 9 * REPLY_TIMEOUT_S
    assert f"node 12 does not answer: no PARAM_RSP within {REPLY_TIMEOUT_S:g} s (3 tries)" in r.stderr, r.stderr


def _run(bench, name, **kw):
    log = bench["dir"] / f"{name}.lcmlog"
    # the nodes' supervisor-heartbeat timeout (500 ms by default), scaled like every other limit:
    # under TCG a Python heartbeat thread beside a flat-out bench is ~20x slower
    r = mehas("run", bench["scenario"], "--bus", BUS, "--log", log, "--bench-dir", bench["dir"] / "state",
              "--sup-timeout-ms", str(int(500 * TS)), timeout=180, **kw)
    assert r.returncode == 0, r.stderr
    return log, r


@pytest.mark.transport
def test_run_log_reads_back_with_lcm(bench):
    import lcm
    from mehas_supervisor.lcmtypes import node_state_t, run_meta_t, run_stats_t, truth_t
    log, r = _run(bench, "run1")
    assert "0 lost, 0 CRC failures" in r.stderr
    counts, states, truth_ticks, metas, stats = {}, {1: 0, 2: 0}, [], [], None
    ev_log = lcm.EventLog(str(log), "r")  # LCM's own reader
    for ev in ev_log:
        counts[ev.channel] = counts.get(ev.channel, 0) + 1
        if ev.channel == "MEHAS_NODE_STATE":
            states[node_state_t.decode(ev.data).node] += 1
        elif ev.channel == "MEHAS_TRUTH":
            truth_ticks.append(truth_t.decode(ev.data).tick)
        elif ev.channel == "MEHAS_RUN_META":
            metas.append(run_meta_t.decode(ev.data))
        elif ev.channel == "MEHAS_RUN_STATS":
            stats = run_stats_t.decode(ev.data)
    ev_log.close()
    # the emulator's own count of periods for this run, from its log
    emu_log = (bench["dir"] / "state" / "emu.log").read_text()
    periods = [int(x) for x in re.findall(r"(\d+) periods in", emu_log)][-1]
    divider = 10
    assert states == {1: periods // divider, 2: periods // divider}, (states, periods)
    assert stats is not None and list(stats.state_frames) == [periods // divider] * 2
    assert list(stats.lost_frames) == [0, 0] and stats.crc_failures == 0
    # the lossless truth: every period of the run, once, in order (the emulator's own log, merged)
    assert truth_ticks == list(range(periods)), (len(truth_ticks), periods)
    assert stats.truth_messages == stats.truth_messages_expected == periods
    assert counts["MEHAS_IO"] == periods
    assert f"{periods} truth messages (expected {periods}, every period, from the emulator)" in r.stderr, r.stderr
    assert len(metas) == 2 and metas[0].end_utime == 0 and metas[1].end_utime > 0
    assert "supply_pressure_Pa" in metas[0].scenario_toml and metas[0].n_nodes == 2
    assert counts["MEHAS_PARAMS"] == 2 and counts["MEHAS_CAN_FIELD"] > 2 * periods // divider
    # and lcm-logplayer accepts it (it replays to memq://, so nothing goes on the network)
    lp = subprocess.run([str(REPO / ".venv" / "bin" / "lcm-logplayer"), "--speed=0", "--lcm-url=memq://", str(log)],
                        capture_output=True, text=True, timeout=120 * TS)
    assert lp.returncode == 0, lp.stderr


def test_run_killed_midway_leaves_a_readable_log(bench):
    import signal
    from mehas_supervisor.lcmlog import read_log
    log = bench["dir"] / "killed.lcmlog"
    p = subprocess.Popen([*MEHAS, "run", str(bench["scenario"]), "--bus", BUS, "--log", str(log)], env=ENV,
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60 * TS
    while time.monotonic() < t_end and (not log.exists() or log.stat().st_size < 200_000):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    msgs = list(read_log(log))
    chans = [ch for ch, _, _ in msgs]
    assert chans[0] == "MEHAS_RUN_META" and "MEHAS_TRUTH" in chans and "MEHAS_RUN_STATS" not in chans
    run_id = msgs[0][2].run_id
    # the nodes noticed the supervisor is gone (heartbeat) and stopped safely; reset them
    with Link(BUS) as link:
        sup_s = float(os.environ.get("MEHAS_SUP_TIMEOUT_MS", "500")) / 1000.0
        link.wait_nodes([1, 2], lambda v: v.state == 4, "FAULT", 5 * TS + 2 * sup_s, fail_on_fault=False)
        assert all(link.nodes[i].fault == 1 for i in (1, 2))
    # the emulator's every-period truth of that run (not merged: its supervisor was killed) shows
    # each valve at exactly 0 V from the period after its node's fault on. The emulator renames
    # run-<id>.lcmlog.part to its final name when it ends that run; the bench's earlier runs left
    # their own logs in the same directory, so the name, not the newest file, picks this one.
    tlog = bench["dir"] / "state" / "truth" / f"run-{run_id}.lcmlog"
    t_end = time.monotonic() + 30 * TS
    while time.monotonic() < t_end and not tlog.exists():
        time.sleep(0.1)
    assert tlog.exists(), f"no truth log of the killed run {run_id}: {sorted(tlog.parent.iterdir())}"
    truth = hil.read_truth_log(tlog)
    for i in (1, 2):
        node_log = (bench["dir"] / "state" / f"node{i}.log").read_text()
        hil.assert_safe_from(truth, i, hil.fault_period(node_log))
    with Link(BUS) as link:
        link.run_cmd("RESET_FAULT", 0)
        link.wait_nodes([1, 2], lambda v: v.state == 1, "IDLE", 5 * TS, fail_on_fault=False)
    r = mehas("report", log)
    assert r.returncode == 0 and "incomplete" in (r.stdout + r.stderr).lower(), r.stdout + r.stderr


def test_report_matches_the_truth_csv(bench, tmp_path):
    """`mehas report` on a known run against metrics computed here, independently, from the
    emulator's truth CSV of the same run (a fresh emulator with --csv; the supervisor logs it)."""
    scn = dict(bench["scn"])
    d = tmp_path / "b"
    spath = write_scenario(tmp_path / "s.toml", scn)
    mehas("bench", "down", "--dir", bench["dir"] / "state")
    # a bench whose emulator writes its (first) run's truth as CSV, with every period on LCM
    bins = hil.require_bins("mehas-node", "mehas-emu")
    nodes = [subprocess.Popen([str(bins["mehas-node"]), "--bus", BUS, "--node", str(i), "--scenario", str(spath),
                               "--quiet"]) for i in (1, 2)]
    emu = subprocess.Popen([str(bins["mehas-emu"]), "--bus", BUS, "--scenario", str(spath), "--lockstep",
                            "--wait-start", "--csv", str(tmp_path / "truth.csv"), "--lcm-every", "10", "--quiet"])
    try:
        log = tmp_path / "known.lcmlog"
        r = mehas("run", spath, "--bus", BUS, "--log", log, timeout=180)
        assert r.returncode == 0, r.stderr
        emu.wait(timeout=60 * TS)
    finally:
        for p in nodes + [emu]:
            if p.poll() is None:
                p.terminate()
            p.wait(timeout=10)
        mehas("bench", "up", bench["scenario"], "--bus", BUS, "--dir", bench["dir"] / "state", check=True)
    header, data = harness.load_csv(tmp_path / "truth.csv")
    t, x, u, dhat = harness.split_columns(header, data[::10])  # the log holds every 10th period
    rep = json.loads(mehas("report", log, "--json", check=True).stdout)
    spread = np.ptp(x[:, :, 0], axis=1)
    ok = spread < 0.05 * spread[0]
    k = next(k for k in range(len(t)) if ok[k:].all())
    half = t >= t[-1] / 2
    flat = json.dumps(rep)
    peak_u = float(np.abs(u).max())
    steady = float(spread[half].max())
    assert rep is not None and flat
    got_ct = _find(rep, "consensus_time")
    got_peak = _find(rep, "peak_u")
    got_steady = _find(rep, "steady")
    assert abs(got_ct - t[k]) <= 1e-9, (got_ct, t[k])
    assert abs(got_peak - peak_u) <= 1e-6 * max(1, peak_u), (got_peak, peak_u)
    assert abs(got_steady - steady) <= 1e-9 + 1e-6 * steady, (got_steady, steady)


def _find(obj, needle):
    """The first numeric value in a nested report whose key contains `needle` (units may follow)."""
    if isinstance(obj, dict):
        for key, v in obj.items():
            if needle in key and isinstance(v, (int, float)) and not isinstance(v, bool):
                return float(v)
        for v in obj.values():
            r = _find(v, needle)
            if r is not None:
                return r
    return None


@pytest.mark.transport
def test_monitor_shows_the_bench(bench):
    r = mehas("monitor", "--bus", BUS, "--duration", "1.5", "--interval", "0.5", check=True, timeout=60)
    table = r.stdout.strip().split("\n\n")[-1]
    assert "frames/s" in table
    rows = [l.split() for l in table.splitlines()[2:]]
    assert [row[0] for row in rows[:2]] == ["1", "2"] and all(row[1] == "IDLE" for row in rows[:2]), table


def test_sim_writes_a_log_that_report_and_plot_read(bench, tmp_path):
    log = tmp_path / "sil.lcmlog"
    mehas("sim", bench["scenario"], "--numeric", "fixed", "--log", log, check=True)
    rep = json.loads(mehas("report", log, "--json", check=True).stdout)
    assert _find(rep, "consensus_time") is not None
    r = mehas("plot", log, "-o", tmp_path / "fig", check=True)
    assert (tmp_path / "fig" / "fig3_states.png").stat().st_size > 10_000, r.stdout
