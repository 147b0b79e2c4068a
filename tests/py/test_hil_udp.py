"""HIL over the user-space bus (python-can udp_multicast wire format) in a private network
namespace: the emulator plus one mehas-node process per node, lockstep.

- the truth equals SIL (same scenario, same numeric build) exactly: every column of every row,
  written with 17 significant digits (a double round-trips), so one bit anywhere fails;
- it matches the exact oracle to the same bound as SIL (1 % float, 1.5 % fixed);
- faults: a node killed mid-run is dropped by its neighbours, which run on (policy "continue") or
  stop (policy "fault", the default, naming it); a hung supervisor (the emulator, stopped) stops
  every node safely (u = 0, FAULT, reason given); a bus-off error frame faults the nodes, and
  only a RESET after the bus is back clears it.
"""
from __future__ import annotations

import os
import re
import signal
import threading
import time

import can
import numpy as np
import pytest

import harness
import hil
from scenario import paper_scenario, scenario_file, weighted4_scenario

from mehas_supervisor import protocol

BOUND = {"float": 0.01, "fixed": 0.015}
EXACT = ["--digits", "17"]          # mehas-sil: values that round-trip every double
EXACT_EMU = ["--csv-digits", "17"]  # mehas-emu: the same


def assert_identical(hil_run, sil_run):
    """HIL == SIL bit for bit: the same header, the same rows, every column equal."""
    assert hil_run.header == sil_run.header
    assert hil_run.data.shape == sil_run.data.shape, (hil_run.data.shape, sil_run.data.shape)
    diff = hil_run.data != sil_run.data
    if diff.any():
        k, c = np.argwhere(diff)[0]
        raise AssertionError(f"HIL differs from SIL in {int(diff.sum())} values; first at row {k} "
                             f"(t = {sil_run.data[k, 0]:.6g} s), column {sil_run.header[c]}: HIL "
                             f"{hil_run.data[k, c]!r} vs SIL {sil_run.data[k, c]!r}")
    assert hil_run.csv_path.read_bytes() == sil_run.csv_path.read_bytes()

CASES = {
    # paper's 2-node case with its observer; weighted 4-node graph with the default observer
    "paper2": lambda: paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                     duration_s=3.0, load_kind="none"),
    "weighted4": lambda: weighted4_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                            duration_s=3.0, load_kind="none"),
    # exchange every period: a neighbour is often one period ahead when its frame arrives
    "paper2_fullrate": lambda: paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=10000.0,
                                              duration_s=3.0, load_kind="none"),
    # directed graphs (issue 13): each node hears only its in-neighbours
    "chain4_directed": lambda: scenario_file("chain4_directed"),
    "ring4_directed": lambda: scenario_file("ring4_directed"),
    # a leader tracking a sine, three followers (docs/core.md "Leader and followers")
    "leader3_sine": lambda: scenario_file("leader3_sine"),
    "leader3_trapezoid": lambda: scenario_file("leader3_trapezoid"),
}


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_hil_matches_sil_and_oracle(case, numeric, sil, tmp_path, metric):
    hil.require_netns()
    scn = CASES[case]()
    res = hil.run_bench(scn, tmp_path, numeric=numeric, emu_args=EXACT_EMU)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert "0 nodes dropped" in res.emu_log and " 0 crc" in res.emu_log, res.emu_log
    ref = sil.run(scn, numeric=numeric, extra_args=EXACT)
    metric(f"{case}/{numeric} HIL vs SIL", int((res.run.data != ref.data).sum()), "values differing")
    metric(f"{case}/{numeric} lockstep rate", res.run.t.size / res.wall_s, "periods/s (incl. start-up)")
    assert_identical(res.run, ref)
    if "leader" in scn:  # the consensus oracle does not model a leader: tests/py/test_leader.py has its own
        return
    fid = harness.fidelity(scn, res.run)
    metric(f"{case}/{numeric} HIL vs oracle", 100 * fid.value, "% of spread")
    assert fid.value <= BOUND[numeric]


def _wait_run_started(workdir, timeout_s: float = 60.0) -> None:
    """Until the emulator of hil.run_bench(workdir) reports that run 1 started."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and "run 1 started" not in (workdir / "emu.log").read_text():
        time.sleep(0.05)


def _status_listener(stop: threading.Event, seen: list):
    bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43113, hop_limit=0)
    try:
        while not stop.is_set():
            m = bus.recv(timeout=0.1)
            if m is None:
                continue
            d = protocol.decode(m)
            if d.ok and d.kind == "STATUS":
                seen.append((time.monotonic(), d.node, d.signals))
    finally:
        bus.shutdown()


def test_killed_node_is_dropped_and_the_rest_run_on(tmp_path):
    """Node 3 of the weighted 4-node graph is killed mid-run (SIGKILL), policy "continue". The
    emulator names it and holds its valve at 0 V; nodes 2 and 4 (its neighbours) stop waiting for
    it, drop it from the consensus sum once its data is older than the timeout, and the survivors
    still agree."""
    hil.require_netns()
    scn = weighted4_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=30.0,
                             load_kind="none")
    scn["control"]["neighbour_timeout_s"] = 0.02
    scn["safety"] = {"on_neighbour_loss": "continue"}
    seen: list = []
    stop = threading.Event()
    killed_at = {}

    def during(procs, emu):
        lt = threading.Thread(target=_status_listener, args=(stop, seen), daemon=True)
        lt.start()
        # wait until the run is well under way, then kill node 3
        _wait_run_started(tmp_path)
        time.sleep(0.7)
        procs[3].send_signal(signal.SIGKILL)
        killed_at["t"] = time.monotonic()
        emu.wait()
        stop.set()
        lt.join(timeout=5)

    # the emulator waits longer for a node (1.5 s) than a node waits for a neighbour (0.5 s)
    res = hil.run_bench(scn, tmp_path, emu_args=["--node-timeout-ms", str(int(1500 * harness.time_scale()))],
                        during=during)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert "node 3 sent no valve command" in res.emu_log and "1 nodes dropped" in res.emu_log, res.emu_log
    for nb in (2, 4):
        assert "neighbour 3 sent no state" in res.node_logs[nb], res.node_logs[nb]
    # the dead node's valve is 0 V in every period from the one the emulator dropped it on
    m = re.search(r"node 3 sent no valve command for period (\d+)", res.emu_log)
    assert m, res.emu_log
    hil.assert_safe_from(hil.Truth(tick=np.arange(res.run.t.size), u=res.run.u, x1=res.run.x1, state=None), 3,
                         int(m.group(1)))
    assert int(m.group(1)) < res.run.t.size - 1000
    # its neighbours report it stale in their heartbeats within a short wall time of the kill
    t_kill = killed_at["t"]
    stale = {nb: [t for (t, node, s) in seen if node == nb and s["n_stale"] >= 1 and t > t_kill] for nb in (2, 4)}
    for nb in (2, 4):
        assert stale[nb], f"node {nb} never reported a stale neighbour"
        assert stale[nb][0] - t_kill < 3.0 * harness.time_scale()
    # the survivors still reach consensus among themselves
    x1 = res.run.x1[:, [0, 1, 3]]
    assert np.ptp(x1[-1]) < 0.02 * harness.initial_spread(scn), x1[-1]


def test_killed_node_faults_its_neighbours_by_default(tmp_path):
    """Policy "fault" (the default): node 3 of the weighted 4-node graph is killed mid-run; every
    node that loses it (1, 2, 4) goes to FAULT naming it (fault 0x80 | 3) and puts its valve at
    0 V within the neighbour timeout plus one period, counted in the run's own periods."""
    hil.require_netns()
    scn = weighted4_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=30.0,
                             load_kind="none")
    scn["control"]["neighbour_timeout_s"] = 0.02  # 200 periods
    seen: list = []
    stop = threading.Event()

    def during(procs, emu):
        lt = threading.Thread(target=_status_listener, args=(stop, seen), daemon=True)
        lt.start()
        _wait_run_started(tmp_path)
        time.sleep(0.7)
        procs[3].send_signal(signal.SIGKILL)
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and not all(
                any(node == i and s["state"] == 4 for (_, node, s) in seen) for i in (1, 2, 4)):
            time.sleep(0.05)
        emu.wait()  # the run goes on to its end with every valve at 0 V
        stop.set()
        lt.join(timeout=5)

    res = hil.run_bench(scn, tmp_path, emu_args=["--node-timeout-ms", "1500"], during=during)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    for i in (1, 2, 4):
        assert "FAULT: neighbour 3 lost; valve at 0 V" in res.node_logs[i], res.node_logs[i]
        codes = {s["fault"] for (_, node, s) in seen if node == i and s["state"] == 4}
        assert codes == {0x83}, codes
    u = res.run.u
    k_dead = int(np.flatnonzero(u[:, 2] != 0.0)[-1]) + 1  # node 3's first period without a command
    timeout_periods = 200
    for i in (0, 1, 3):
        nz = np.flatnonzero(u[:, i] != 0.0)
        k_safe = int(nz[-1]) + 1  # 0 V from here to the end
        # node 3's last state was sampled at most one exchange period (10) before k_dead, and is
        # used one period later: stale after the timeout, safe in the period that sees it
        assert k_dead + timeout_periods - 10 <= k_safe <= k_dead + timeout_periods + 2, (i + 1, k_dead, k_safe)
        assert not u[k_safe:, i].any()


def test_hung_supervisor_stops_every_node(tmp_path):
    """The supervisor heartbeat is on by default (500 ms in ARMED/RUNNING) and is sent by the loop
    that runs the bench (here the emulator, which started the run): when that loop hangs
    (SIGSTOP), every node enters FAULT (reason 1) and holds u = 0. The timeout is the default's
    500 ms times the measured time scale (at least 1), as the other supervision tests use: on a
    loaded host a 500 ms stall of the emulator's own loop would fault the nodes before the
    SIGSTOP, which is the right reaction but not this test's case."""
    hil.require_netns()
    sup_s = 0.5 * max(1.0, harness.time_scale())
    scn = paper_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=60.0,
                         load_kind="none")
    stop_listen = threading.Event()
    seen: list = []
    marks = {}

    def during(procs, emu):
        lt = threading.Thread(target=_status_listener, args=(stop_listen, seen), daemon=True)
        lt.start()
        _wait_run_started(tmp_path)
        time.sleep(1.0)
        emu.send_signal(signal.SIGSTOP)
        marks["stop"] = time.monotonic()
        time.sleep(sup_s + 1.0)
        emu.send_signal(signal.SIGCONT)
        time.sleep(0.5)                   # periods after the fault, for the truth check below
        emu.send_signal(signal.SIGTERM)   # enough seen; end the long run early
        emu.wait()
        stop_listen.set()
        lt.join(timeout=5)

    # given explicitly: hil.run_bench would otherwise relax it to 5 s
    tdir = tmp_path / "truth"
    tdir.mkdir()
    res = hil.run_bench(scn, tmp_path, node_args=["--sup-timeout-ms", str(int(round(sup_s * 1000)))], during=during,
                        emu_args=["--truth-log", str(tdir)], csv=False)
    assert res.emu_rc in (0, 1), hil.describe(res)  # SIGTERM ends it early with 1
    truth = hil.read_truth_log(tdir / "run-1.lcmlog")
    for i in (1, 2):
        assert "FAULT: supervisor heartbeat lost; valve at 0 V" in res.node_logs[i], res.node_logs[i]
        # the truth: the valve command is 0 V in every period from the one after the fault on
        hil.assert_safe_from(truth, i, hil.fault_period(res.node_logs[i]))
        assert (truth.state[-1, i - 1]) == 4
        faults = [t for (t, node, s) in seen if node == i and s["state"] == 4 and s["fault"] == 1]
        assert faults, f"node {i} never reported FAULT(supervisor heartbeat lost)"
        dt = faults[0] - marks["stop"]
        # the timeout after the last heartbeat (every 50 ms), polled every 10 ms; later on a slow host
        assert sup_s - 0.1 < dt < sup_s + 0.9 * harness.time_scale(), (dt, sup_s, hil.describe(res))
        running_before = [t for (t, node, s) in seen if node == i and s["state"] == 3 and t < marks["stop"]]
        assert running_before, "the node was not running while the heartbeat was present"


def test_bus_off_faults_the_nodes_until_reset_after_recovery(tmp_path):
    """A bus-off error frame (SocketCAN's layout, CAN_ERR_BUSOFF, carried by the user-space bus)
    while RUNNING faults every node (fault 7, valve 0 V); `mehas reset` is refused while the bus is
    off and clears the fault once a CAN_ERR_RESTARTED error frame says it is back."""
    hil.require_netns()
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": f"{repo / 'supervisor'}:{repo / 'build' / 'gen' / 'py'}"}
    mehas = [sys.executable, "-m", "mehas_supervisor.cli"]
    scn = paper_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=60.0,
                         load_kind="none")
    out = {}
    # a long run that ends by itself (the CSV is kept): the steps below take a few seconds

    def error_frame(err_class: int):
        bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43113, hop_limit=0)
        try:
            bus.send(can.Message(arbitration_id=err_class, is_error_frame=True, is_extended_id=False,
                                 data=bytes(8)))
        finally:
            bus.shutdown()

    def during(procs, emu):
        _wait_run_started(tmp_path)
        time.sleep(0.5)
        error_frame(0x40)  # CAN_ERR_BUSOFF
        time.sleep(0.5)
        out["status"] = subprocess.run([*mehas, "status", "--bus", "udp", "--json"], capture_output=True,
                                       text=True, env=env, timeout=60)
        out["refused"] = subprocess.run([*mehas, "reset", "--bus", "udp", "--timeout", "1"], capture_output=True,
                                        text=True, env=env, timeout=60)
        error_frame(0x100)  # CAN_ERR_RESTARTED: the controller is back
        time.sleep(0.3)
        out["reset"] = subprocess.run([*mehas, "reset", "--bus", "udp"], capture_output=True, text=True, env=env,
                                      timeout=60)
        out["emu_running"] = emu.poll() is None

    res = hil.run_bench(scn, tmp_path, during=during)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert out["emu_running"], "the run ended before the checks did: make it longer"
    import json
    st = json.loads(out["status"].stdout)
    assert [(r["node"], r["state"], r["fault"], r["fault_code"]) for r in st] == \
        [(1, "FAULT", "bus-off", 7), (2, "FAULT", "bus-off", 7)], out["status"].stdout
    for i in (1, 2):
        assert "FAULT: bus-off; valve at 0 V" in res.node_logs[i], res.node_logs[i]
    assert out["refused"].returncode == 1 and "still in FAULT (bus-off)" in out["refused"].stderr, out["refused"].stderr
    assert out["reset"].returncode == 0 and "node 1: IDLE" in out["reset"].stdout, out["reset"].stderr
    # each valve went to 0 V (each node in the period it read the error frame) and stayed there
    u = res.run.u
    for i in (0, 1):
        k = int(np.flatnonzero(u[:, i] != 0.0)[-1]) + 1
        assert k < len(u) - 1000 and not u[k:, i].any()


def test_emulator_waits_for_late_nodes(tmp_path):
    """Start order must not matter: the emulator starts first and the nodes 1.5 s later."""
    hil.require_netns()
    bins = hil.require_bins("mehas-node", "mehas-emu")
    import subprocess
    from scenario import write_scenario
    scn = paper_scenario(observer="local", duration_s=0.5, load_kind="none")
    p = write_scenario(tmp_path / "s.toml", scn)
    emu = subprocess.Popen([str(bins["mehas-emu"]), "--bus", "udp", "--scenario", str(p), "--lockstep",
                            "--csv", str(tmp_path / "o.csv"), "--lcm", "none"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(1.5)
    nodes = [subprocess.Popen([str(bins["mehas-node"]), "--bus", "udp", "--node", str(i), "--scenario", str(p),
                               "--quiet"]) for i in (1, 2)]
    out, _ = emu.communicate(timeout=60)
    for n in nodes:
        n.send_signal(signal.SIGTERM)
        n.wait(timeout=10)
    assert emu.returncode == 0, out
    header, data = harness.load_csv(tmp_path / "o.csv")
    assert data.shape[0] == 5000


def test_emulator_names_missing_nodes(tmp_path):
    hil.require_netns()
    bins = hil.require_bins("mehas-emu")
    import subprocess
    from scenario import write_scenario
    p = write_scenario(tmp_path / "s.toml", paper_scenario(duration_s=0.5))
    r = subprocess.run([str(bins["mehas-emu"]), "--bus", "udp", "--scenario", str(p), "--lockstep",
                        "--start-timeout-s", "1", "--lcm", "none"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1
    assert "waiting for heartbeats: node 1 (silent), 2 (silent)" in r.stderr, r.stderr


def test_emulator_publishes_truth_over_lcm(tmp_path):
    """The truth goes out over real LCM (udpm, TTL 0) as mehas.truth_t, every 10th period here
    (the lockstep emulator runs far faster than real time and UDP has no flow control), equal to
    the CSV rows."""
    hil.require_netns()
    import lcm
    from mehas import truth_t

    scn = paper_scenario(observer="local", duration_s=0.3, load_kind="sine", load_amplitude_N=[0.5, 0.3],
                         load_omega_rad_s=1.5707963)
    raw = []
    lc = lcm.LCM("udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608")
    lc.subscribe("MEHAS_TRUTH", lambda ch, data: raw.append(data))  # decode later: keep up
    stop = threading.Event()

    def pump():
        while not stop.is_set():
            lc.handle_timeout(50)

    th = threading.Thread(target=pump, daemon=True)
    th.start()
    res = hil.run_bench(scn, tmp_path, emu_args=["--lcm-every", "10"])
    time.sleep(0.3)
    stop.set()
    th.join(timeout=5)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    got = [truth_t.decode(d) for d in raw]
    n = res.run.t.size
    assert f"{n // 10} LCM messages" in res.emu_log, res.emu_log
    assert len(got) == n // 10, (len(got), n)
    assert [m.tick for m in got] == list(range(0, n, 10))
    last = got[-1]
    k = int(last.tick)
    assert last.n_nodes == 2
    assert abs(last.t_s - res.run.t[k]) < 1e-9
    np.testing.assert_allclose(last.x1_m, res.run.x1[k], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(last.u_V, res.run.u[k], rtol=1e-9, atol=1e-12)
    assert abs(last.load_N[0]) > 0 and all(s == 3 for s in last.node_state)  # RUNNING


def test_sensor_model_is_applied_and_reproducible(tmp_path, sil):
    """[sensors] noise makes the HIL truth differ from ideal-sensor SIL, a little, and the same
    seed gives the same run."""
    hil.require_netns()
    scn = paper_scenario(observer="local", duration_s=0.5, load_kind="none")
    scn["sensors"] = {"position_noise_m": 2e-6, "velocity_noise_m_s": 1e-4, "position_quantum_m": 1e-6, "seed": 7}
    a = hil.run_bench(scn, tmp_path / "a", emu_args=["--lcm", "none"])
    b = hil.run_bench(scn, tmp_path / "b", emu_args=["--lcm", "none"])
    assert a.emu_rc == 0 and b.emu_rc == 0, hil.describe(a)
    ideal = sil.run({k: v for k, v in scn.items() if k != "sensors"})
    d = float(np.abs(a.run.x1 - ideal.x1).max())
    assert 1e-7 < d < 1e-3, d
    assert np.array_equal(a.run.data, b.run.data)


def test_realtime_mode_runs_on_the_clock(tmp_path):
    """Real-time mode: the emulator and the nodes follow CLOCK_MONOTONIC (absolute
    clock_nanosleep; the nodes compute when their sample is in), start on the same period t0, and the
    loop closes (consensus) close to SIL when the host keeps time."""
    hil.require_netns()
    bins = hil.require_bins("mehas-node", "mehas-emu")
    import subprocess
    from scenario import write_scenario
    scn = paper_scenario(observer="local", rate_hz=2000.0, consensus_rate_hz=1000.0, duration_s=2.0, load_kind="none")
    p = write_scenario(tmp_path / "s.toml", scn)
    emu, logs, wall = hil.run_realtime_pair(bins, p, tmp_path / "rt.csv")
    assert emu.returncode == 0, emu.stderr
    assert "periods late" in emu.stderr
    header, data = harness.load_csv(tmp_path / "rt.csv")
    t, x, u, dhat = harness.split_columns(header, data)
    assert len(t) == 4000
    assert wall >= 2.0  # it really followed the clock
    spread = np.ptp(x[:, :, 0], axis=1)
    sil = hil.realtime_sil_reference(scn, emu.stderr, 2000.0, tmp_path / "sil")
    sil_spread = np.ptp(sil.x[:, :, 0], axis=1)
    kept, timing = hil.realtime_kept_time(logs, len(t))
    print(f"[metric] real-time mode: final spread {1e3 * spread[-1]:.3f} mm (SIL {1e3 * sil_spread[-1]:.3f} mm) "
          f"of {1e3 * spread[0]:.1f} mm; {timing}; "
          f"{next((l.split(': ', 1)[1] for l in emu.stderr.splitlines() if 'periods late' in l), '')}; "
          f"{'a clean run' if kept else 'the host did not keep time (fidelity not checked)'}")
    harness.record("test_realtime_mode_runs_on_the_clock", "final_spread_rt_mm", 1e3 * float(spread[-1]), "mm",
                   f"SIL {1e3 * sil_spread[-1]:.3f} mm; {timing}")
    # The loop runs and stays bounded, whatever the host's timing.
    assert np.isfinite(x).all() and np.abs(x[:, :, 0]).max() < 0.2
    assert any(u[:, 0] != 0)
    for log in logs:
        assert "real-time mode" in log and "periods skipped" in log, log
    # Fidelity is judged only on a run where the host kept time (hil.realtime_kept_time: no fault,
    # held-sample and skipped periods under 5 % per node). Then the run must end close to SIL's
    # outcome (the held and skipped commands are the only difference; mid-transient the spread is more sensitive to them:
    # +-45 % at 1 s seen here). Otherwise the run is marked xfail with the reason: it is never
    # passed without being judged.
    if not kept:
        pytest.xfail(f"the host could not keep time ({timing}): real-time fidelity not judged on this run")
    assert spread[-1] < 5 * sil_spread[-1] + 1e-3, (spread[-1], sil_spread[-1])


# The flooder: its own process, python-can on the field bus, paced at the most frames a classic
# CAN bus at 1 Mbit/s can carry (an 8-byte frame with an 11-bit id is at least 111 bits:
# 1e6 / 111 = 9009 frames/s). Half the frames have ids no mehas receiver knows (function 0x8),
# half are STATE frames of nodes 1 and 2 with a broken CRC. Runs until the file argv[2] exists,
# then prints "sent UNKNOWN BAD".
FLOODER = r"""
import pathlib, sys, time, can
from mehas_supervisor import protocol
rate, stop_file = float(sys.argv[1]), pathlib.Path(sys.argv[2])
bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43113, hop_limit=0)
unknown = can.Message(arbitration_id=(0x8 << 7) | 1, data=bytes(8), is_extended_id=False)
bad = []
for n in (1, 2):
    m = protocol.encode("STATE", n, 3, z1=0.01)
    d = bytearray(m.data); d[0] ^= 0x5A
    bad.append(can.Message(arbitration_id=m.arbitration_id, data=bytes(d), is_extended_id=False))
t0 = time.perf_counter(); sent = 0; nu = nb = 0
while not stop_file.exists():
    due = int((time.perf_counter() - t0) * rate)
    while sent < due:
        if sent % 2 == 0:
            bus.send(unknown); nu += 1
        else:
            bus.send(bad[(sent // 2) % 2]); nb += 1
        sent += 1
    time.sleep(0.0005)
bus.shutdown()
print("sent", nu, nb, flush=True)
"""


def test_flood_is_counted_and_the_run_stays_sil_exact(tmp_path, sil):
    """A process floods the field bus at the full rate of a 1 Mbit/s CAN bus during a lockstep
    run, with unknown ids and with neighbour STATE frames whose CRC is bad. The node handles at
    most 1024 field frames per drain, so the control periods go on: the run equals SIL (same
    CSV values), no period is missed (no sequence error, no neighbour waited out, no node
    dropped), and every flood frame is counted by both nodes."""
    hil.require_netns()
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": f"{repo / 'supervisor'}:{repo / 'build' / 'gen' / 'py'}"}
    scn = paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=1000.0, duration_s=6.0,
                         load_kind="none")
    rate = 9009.0
    out = {}

    def during(procs, emu):
        # from the run's start (every node's buses are open) until the emulator is done; the
        # nodes are stopped only after this returns, so they see every flood frame
        _wait_run_started(tmp_path)
        t0 = time.monotonic()
        fl = subprocess.Popen([sys.executable, "-c", FLOODER, str(rate), str(tmp_path / "stop")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        emu.wait()
        (tmp_path / "stop").write_text("")
        out["fl"] = fl.communicate(timeout=60) + (fl.returncode,)
        out["wall"] = time.monotonic() - t0
        time.sleep(0.3)  # the last frames in flight

    res = hil.run_bench(scn, tmp_path, during=during, emu_args=EXACT_EMU)
    fo, fe, frc = out["fl"]
    wall = out["wall"]
    assert frc == 0, fe
    n_unknown, n_bad = map(int, fo.split()[1:3])
    assert n_unknown + n_bad >= 0.5 * rate, "the flood did not overlap the run"  # >= 0.5 s of it
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert "0 nodes dropped" in res.emu_log, res.emu_log
    ref = sil.run(scn, numeric="float", extra_args=EXACT)
    assert_identical(res.run, ref)
    counted = {}
    for i in (1, 2):
        log = res.node_logs[i]
        assert "sent no state" not in log and "sensor pair counter" not in log, log
        m = re.search(r"field rx: (\d+) frames, (\d+) ok, (\d+) crc, (\d+) repeated, (\d+) lost, (\d+) other, "
                      r"(\d+) drains capped.*; (\d+) sequence errors", log)
        assert m, log
        rx, ok, crc, rep, lost, other, capped, seq = map(int, m.groups())
        assert seq == 0 and lost == 0 and rep == 0, hil.describe(res)
        counted[i] = (crc, other)
        # the node started before the flood and stopped before it ended: it saw every frame, once
        # (STATE_1 with a bad CRC is node 1's own id: unknown there, a CRC error at node 2)
        assert crc == n_bad // 2 or crc == n_bad - n_bad // 2, (i, crc, n_unknown, n_bad)
        assert other == n_unknown + (n_bad - crc), (i, other, n_unknown, n_bad)
    print(f"\nflood: {n_unknown + n_bad} frames in {wall:.1f} s ({rate:.0f}/s: {n_unknown} unknown ids, {n_bad} bad CRC); "
          f"counted by node 1 (crc, other) {counted[1]}, node 2 {counted[2]}; 0 periods missed, HIL == SIL "
          f"({res.run.t.size} periods); command: tools/netns-run.sh .venv/bin/python -m pytest -q -s "
          f"tests/py/test_hil_udp.py -k flood")
