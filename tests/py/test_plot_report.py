"""`mehas report` / `mehas plot` on synthetic run logs with known answers (docs/report.md).

The logs are written with the supervisor's own LogWriter from analytic data:

- log A (2 nodes, 1 kHz truth, 10 s, complete): position spread e(t) = E0 exp(-t/tau) + A0, so
  e < 5 % e(0) exactly when t > tau ln(E0/(0.05 E0 - 0.95 A0)); steady sync error = e(5 s); Gaussian valve
  pulses with known peaks; dhat = d + delta_i sin(2 pi t) (+ a 5 delta_i offset before 5 s, which
  the last-half window must exclude);
- log B (3 nodes, truth every 10th period at 2 kHz, 4 s): run stats, a fault, heartbeats, raw
  frames, a foreign run's truth message, node 3 reporting no estimate (NaN);
- log C: log A cut in the middle of an event: loads up to the last complete event, incomplete;
- log D (6 nodes, short): the many-node figure layouts.

No binary needed.
"""
from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "supervisor"))

import lcm  # noqa: E402
from mehas_supervisor.lcmlog import LogWriter  # noqa: E402
from mehas_supervisor.lcmtypes import (can_frame_t, fault_t, node_state_t, param_set_t,  # noqa: E402
                                       run_meta_t, run_stats_t, status_t, truth_t)
from mehas_supervisor import logdata, plot, report  # noqa: E402

THETA = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
AP = 4.91e-4
T0_US = 1_700_000_000_000_000            # start_utime of the synthetic runs

# log A
A_RATE, A_DUR = 1000.0, 10.0
E0, A0, TAU = 0.05, 0.0005, 0.5          # spread [m]: E0 exp(-t/tau) + A0
U_PEAKS = [(-7.5, 0.25), (3.2, 0.5)]     # (peak u [V], at t [s]) per node
DELTA = [0.02, 0.05]                     # dhat - d amplitude per node [m/s^2]
LOAD_AMP, LOAD_W = [0.5, 0.3], 1.5707963


def scenario_toml(n: int, kp=(-600.0, -250.0, -29.0), poles=None, observer="paper") -> str:
    adj = [[0 if i == j else 1 for j in range(n)] for i in range(n)]
    ctl = f"poles = {list(poles)}" if poles is not None else f"Kp = {list(kp)}"
    return f"""# synthetic
[plant]
theta = {THETA}
supply_pressure_Pa = 4.0e6
return_pressure_Pa = 2.0e5
piston_area_m2 = {AP}
[load]
kind = "sine"
amplitude_N = {[0.5] * n}
omega_rad_s = 1.5707963
[topology]
adjacency = {adj}
[control]
rate_hz = 1000
{ctl}
P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]
observer = "{observer}"
[initial]
x = {[[0.0, 0.0, 0.0]] * n}
[run]
duration_s = 10.0
"""


def meta_msg(run_id, n, rate, dur, toml, end=False) -> run_meta_t:
    m = run_meta_t()
    m.utime = T0_US + (int(dur * 1e6) + 200_000 if end else 0)
    m.run_id = run_id
    m.scenario_path = "scenarios/synthetic.toml"
    m.scenario_toml = toml
    m.software_version = "mehas 0.3.0 (test)"
    m.bus = "udp:239.74.163.2:43113"
    m.numeric = "float"
    m.n_nodes = n
    m.adjacency = [[0.0 if i == j else 1.0 for j in range(n)] for i in range(n)]
    m.rate_hz = rate
    m.consensus_rate_hz = rate
    m.duration_s = dur
    m.t0_tick = 0
    m.start_utime = T0_US
    m.end_utime = T0_US + int(dur * 1e6) + 150_000 if end else 0
    m.design_json = json.dumps({"Kp": [-600.0, -250.0, -29.0], "c": 0.5})
    return m


def truth_msg(run_id, tick, t, x, u, dhat, load, state=3) -> truth_t:
    n = len(u)
    m = truth_t()
    m.utime = T0_US + int(round(t * 1e6))
    m.run_id, m.tick, m.t_s, m.n_nodes = run_id, tick, t, n
    m.x1_m = [float(v) for v in x[:, 0]]
    m.x2_m_s = [float(v) for v in x[:, 1]]
    m.x3_N = [float(v) for v in x[:, 2]]
    m.u_V = [float(v) for v in u]
    m.dhat_m_s2 = [float(v) for v in dhat]
    m.load_N = [float(v) for v in load]
    m.node_state = [state] * n
    return m


# ---- log A: analytic 2-node convergence ---------------------------------------------------------
def log_a_data():
    t = np.arange(int(A_RATE * A_DUR) + 1) / A_RATE          # K+1 rows, t = 0 .. 10 s
    e = E0 * np.exp(-t / TAU) + A0
    c = 0.004 * np.sin(1.3 * t)                              # common motion, cancels in the spread
    x = np.zeros((t.size, 2, 3))
    x[:, 0, 0], x[:, 1, 0] = c + e / 2, c - e / 2
    x[:, 0, 1], x[:, 1, 1] = -e / (2 * TAU), e / (2 * TAU)
    x[:, 0, 2], x[:, 1, 2] = 100 * np.exp(-t), -100 * np.exp(-t)
    u = np.stack([p * np.exp(-((t - tp) / 0.05) ** 2) for p, tp in U_PEAKS], axis=1)
    load = np.stack([a * np.sin(LOAD_W * t) for a in LOAD_AMP], axis=1)
    d = -THETA[2] * load
    err = np.stack([dl * np.sin(2 * np.pi * t) + np.where(t < 5.0 - 1e-9, 5 * dl, 0.0) for dl in DELTA], axis=1)
    return t, x, u, d + err, load, d


def write_log_a(path: Path, run_id=7, kp=(-600.0, -250.0, -29.0), poles=None) -> list[int]:
    """Returns the byte offset after every event."""
    t, x, u, dhat, load, _ = log_a_data()
    toml = scenario_toml(2, kp=kp, poles=poles)
    ends = []
    with LogWriter(path) as w:
        w.write("MEHAS_RUN_META", meta_msg(run_id, 2, A_RATE, A_DUR, toml), utime=T0_US)
        ends.append(w.bytes)
        for k in range(t.size):
            m = truth_msg(run_id, k, t[k], x[k], u[k], dhat[k], load[k])
            w.write("MEHAS_TRUTH", m, utime=m.utime)
            ends.append(w.bytes)
        w.write("MEHAS_RUN_STATS", stats_msg(run_id, 2, [10000, 10000], [0, 0], [0, 0],
                                             truth=t.size, truth_exp=t.size), utime=T0_US + 10_100_000)
        ends.append(w.bytes)
        w.write("MEHAS_RUN_META", meta_msg(run_id, 2, A_RATE, A_DUR, toml, end=True), utime=T0_US + 10_200_000)
        ends.append(w.bytes)
    return ends


def stats_msg(run_id, n, rx, lost, rep, exp=None, crc=0, dlc=0, unk=0, late=0, truth=0, truth_exp=0):
    s = run_stats_t()
    s.utime = T0_US
    s.run_id, s.n_nodes = run_id, n
    s.state_frames = list(rx)
    s.state_frames_expected = list(exp if exp is not None else rx)
    s.lost_frames, s.repeated_frames = list(lost), list(rep)
    s.crc_failures, s.bad_dlc, s.unknown_ids, s.late_frames = crc, dlc, unk, late
    s.truth_messages, s.truth_messages_expected = truth, truth_exp
    return s


# ---- log B: 3 nodes, decimated truth, stats, a fault -------------------------------------------
B_RATE, B_DUR, B_EVERY, B_RUN = 2000.0, 4.0, 10, 42
B_LOAD = [10.0, -20.0, 30.0]                 # constant loads [N]
B_DHAT_ERR = [0.1, -0.3]                     # constant dhat - d for nodes 1, 2; node 3 reports NaN


def log_b_data():
    ticks = np.arange(0, int(B_RATE * B_DUR), B_EVERY)      # K rows, last t = 3.995 s
    t = ticks / B_RATE
    n = 3
    x = np.zeros((t.size, n, 3))
    offs = np.array([0.01, -0.02, 0.005])                   # spread 30 mm, never converges
    for i in range(n):
        x[:, i, 0] = offs[i] * (1 + 0.1 * np.sin(t))
        x[:, i, 1] = offs[i] * 0.1 * np.cos(t)
        x[:, i, 2] = 50.0 * (i + 1)
    u = np.stack([np.full(t.size, 0.5 * (i + 1)) * np.cos(3 * t) for i in range(n)], axis=1)
    load = np.tile(B_LOAD, (t.size, 1))
    d = -THETA[2] * load
    dhat = d.copy()
    dhat[:, 0] += B_DHAT_ERR[0]
    dhat[:, 1] += B_DHAT_ERR[1]
    dhat[:, 2] = np.nan
    return ticks, t, x, u, dhat, load


B_STATS = dict(rx=[7990, 7985, 7990], exp=[8000, 8000, 8000], lost=[10, 15, 10], rep=[0, 2, 0],
               crc=3, dlc=1, unk=2, late=4, truth=800, truth_exp=800)


def write_log_b(path: Path):
    ticks, t, x, u, dhat, load = log_b_data()
    toml = scenario_toml(3, poles=(-35.0, -15.0, -10.0), observer="local")
    with LogWriter(path) as w:
        w.write("MEHAS_RUN_META", meta_msg(B_RUN, 3, B_RATE, B_DUR, toml), utime=T0_US)
        p = param_set_t()
        p.utime, p.run_id, p.node, p.n, p.name, p.value = T0_US, B_RUN, 1, 1, ["c"], [0.5]
        w.write("MEHAS_PARAMS", p, utime=T0_US)
        # a stray truth message of another run, with a bogus position: must be ignored
        stray = truth_msg(B_RUN + 1, 0, 0.0, np.full((3, 3), 9.0), [99.0] * 3, [0.0] * 3, [0.0] * 3)
        w.write("MEHAS_TRUTH", stray, utime=T0_US)
        for k in range(t.size):
            w.write("MEHAS_TRUTH", truth_msg(B_RUN, int(ticks[k]), t[k], x[k], u[k], dhat[k], load[k]))
            if k % 100 == 0:
                for node in (1, 2, 3):
                    st = status_t()
                    st.utime, st.node = T0_US + int(t[k] * 1e6), node
                    faulted = node == 2 and t[k] >= 1.5
                    st.state, st.fault = (4, 2) if faulted else (3, 0)
                    st.numeric_fixed, st.n_active, st.n_stale = False, 2, 0
                    st.crc_errors, st.counter_errors, st.other_drops = k // 100, 0, 1 if node == 3 else 0
                    w.write("MEHAS_STATUS", st)
                    ns = node_state_t()
                    ns.utime, ns.run_id, ns.node, ns.counter = T0_US, B_RUN, node, k % 15
                    ns.z1_m = ns.z2_m_s = ns.z3_m_s2 = ns.s_m_s3 = ns.dhat_m_s2 = 0.0
                    w.write("MEHAS_NODE_STATE", ns)
                    fr = can_frame_t()
                    fr.utime, fr.bus, fr.id, fr.dlc, fr.data, fr.e2e = T0_US, "udp:x", 0x180 + node, 8, bytes(8), 0
                    w.write("MEHAS_CAN_FIELD", fr)
            if k == 300:                                   # t = 1.5 s
                f = fault_t()
                f.utime, f.run_id, f.node, f.fault, f.text = T0_US + 1_500_000, B_RUN, 2, 2, "node 2: sensor timeout"
                w.write("MEHAS_FAULT", f)
        s = B_STATS
        w.write("MEHAS_RUN_STATS", stats_msg(B_RUN, 3, s["rx"], s["lost"], s["rep"], exp=s["exp"], crc=s["crc"],
                                             dlc=s["dlc"], unk=s["unk"], late=s["late"], truth=s["truth"],
                                             truth_exp=s["truth_exp"]))
        w.write("MEHAS_RUN_META", meta_msg(B_RUN, 3, B_RATE, B_DUR, toml, end=True))


def write_log_d(path: Path, n=6):
    t = np.arange(0, 501) / 500.0
    toml = scenario_toml(n, kp=(-2400.0, -580.0, -43.0))
    with LogWriter(path) as w:
        w.write("MEHAS_RUN_META", meta_msg(9, n, 500.0, 1.0, toml), utime=T0_US)
        for k in range(t.size):
            x = np.array([[0.01 * (i - n / 2) * math.exp(-3 * t[k]), 0.0, 10.0 * i] for i in range(n)])
            w.write("MEHAS_TRUTH", truth_msg(9, k, t[k], x, [0.1 * i for i in range(n)],
                                             [0.0] * n, [0.2] * n))
        w.write("MEHAS_RUN_META", meta_msg(9, n, 500.0, 1.0, toml, end=True))
        w.write("MEHAS_RUN_STATS", stats_msg(9, n, [500] * n, [0] * n, [0] * n, truth=501, truth_exp=501))


# ---- fixtures ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runlogs")
    a, b, c, dd = d / "a" / "run_a.lcmlog", d / "b" / "run_b.lcmlog", d / "c" / "run_c.lcmlog", d / "d.lcmlog"
    ends = write_log_a(a)
    write_log_b(b)
    write_log_d(dd)
    # C: A cut in the middle of the truth event with tick 6000 (event index 6001)
    raw = a.read_bytes()
    start, end = ends[6000], ends[6001]
    c.parent.mkdir(parents=True, exist_ok=True)
    c.write_bytes(raw[: start + (end - start) // 2])
    return {"a": a, "b": b, "c": c, "d": dd, "dir": d}


def run_main(mod, argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = mod.main(argv)
    return rc, out.getvalue(), err.getvalue()


# ---- the logs themselves --------------------------------------------------------------------------
def test_logs_readable_by_lcm_eventlog(logs):
    """LCM's own reader sees every event, in order, on the right channels, decodable."""
    from mehas_supervisor.lcmtypes import CHANNELS
    n_truth = int(A_RATE * A_DUR) + 1
    ev = list(lcm.EventLog(str(logs["a"]), "r"))
    assert [e.eventnum for e in ev] == list(range(n_truth + 3))
    assert [e.channel for e in ev[:2]] == ["MEHAS_RUN_META", "MEHAS_TRUTH"]
    assert [e.channel for e in ev[-2:]] == ["MEHAS_RUN_STATS", "MEHAS_RUN_META"]
    assert truth_t.decode(ev[1234].data).tick == 1233
    for name in ("b", "d"):
        for e in lcm.EventLog(str(logs[name]), "r"):
            CHANNELS[e.channel].decode(e.data)
    ev_c = list(lcm.EventLog(str(logs["c"]), "r"))
    assert len(ev_c) == 6001 and ev_c[-1].channel == "MEHAS_TRUTH"


def test_load_run_arrays_and_meta(logs):
    r = logdata.load_run(logs["a"])
    t, x, u, dhat, load, d = log_a_data()
    assert r.n_nodes == 2 and r.K == t.size
    assert r.x.shape == (t.size, 2, 3) and r.u.shape == r.dhat.shape == r.load_N.shape == (t.size, 2)
    assert r.node_state.shape == (t.size, 2) and (r.node_state == 3).all()
    np.testing.assert_array_equal(r.t, t)
    np.testing.assert_array_equal(r.x, x)
    np.testing.assert_array_equal(r.u, u)
    np.testing.assert_array_equal(r.dhat, dhat)
    np.testing.assert_array_equal(r.load_N, load)
    np.testing.assert_allclose(r.d, -0.5 * load, rtol=0, atol=0)      # d = -theta3 F_L
    assert r.meta["theta"] == THETA and r.meta["rate"] == A_RATE
    assert r.meta["scenario"]["plant"]["piston_area_m2"] == AP
    assert r.meta["design"]["c"] == 0.5
    assert r.meta["end_utime"] and r.has_end_meta and r.complete and r.stats is not None
    assert r.meta_first["end_utime"] == 0
    assert r.faults == [] and r.run_id == 7 and r.kp == [-600.0, -250.0, -29.0]
    assert r.label == "Kp = [-600, -250, -29], run 7"


def test_load_run_log_b_filters_and_counts(logs):
    r = logdata.load_run(logs["b"])
    ticks, t, x, *_ = log_b_data()
    assert r.K == t.size and r.n_nodes == 3
    np.testing.assert_array_equal(r.tick, ticks)
    np.testing.assert_array_equal(r.x, x)                # the stray run's message is not in
    assert any("other runs ignored" in n for n in r.notes)
    assert r.channel_counts["MEHAS_TRUTH"] == t.size + 1
    assert r.channel_counts["MEHAS_CAN_FIELD"] == r.channel_counts["MEHAS_NODE_STATE"] == 3 * 8
    assert r.channel_counts["MEHAS_PARAMS"] == 1 and r.channel_counts["MEHAS_STATUS"] == 3 * 8
    assert len(r.faults) == 1 and r.faults[0]["node"] == 2
    assert r.kp == [-5250.0, -1025.0, -60.0]              # from poles (-35, -15, -10), paper Kp3


def test_truncated_log_loads_to_last_complete_event(logs):
    r = logdata.load_run(logs["c"])
    assert r.K == 6000 and r.tick[-1] == 5999 and r.t[-1] == pytest.approx(5.999)
    assert not r.has_end_meta and r.stats is None and not r.complete
    t, x, *_ = log_a_data()
    np.testing.assert_array_equal(r.x, x[:6000])


# ---- metrics against the known values ------------------------------------------------------------
def expected_consensus_a():
    t = np.arange(int(A_RATE * A_DUR) + 1) / A_RATE
    # e(t) = 0.05 e(0) = 0.05 (E0 + A0)  <=>  E0 exp(-t/tau) = 0.05 E0 - 0.95 A0: t = 1.603 s
    t_cross = TAU * math.log(E0 / (0.05 * E0 - 0.95 * A0))
    return float(t[t > t_cross][0])


def test_metrics_log_a(logs, metric):
    m = report.metrics(logdata.load_run(logs["a"]))
    tc = expected_consensus_a()
    assert tc == pytest.approx(1.604)
    assert m["consensus_time_s"] == pytest.approx(tc, abs=1e-12)
    assert m["initial_spread_m"] == pytest.approx(E0 + A0, rel=1e-12)
    assert m["consensus_threshold_m"] == pytest.approx(0.05 * (E0 + A0), rel=1e-12)
    assert m["steady_window_s"] == [5.0, 10.0]
    assert m["steady_sync_error_m"] == pytest.approx(E0 * math.exp(-5.0 / TAU) + A0, rel=1e-9)
    assert m["steady_spread_x2_m_s"] == pytest.approx((E0 * math.exp(-5.0 / TAU) + A0) / TAU, rel=1e-9)
    assert m["steady_spread_x3_N"] == pytest.approx(200 * math.exp(-5.0), rel=1e-9)
    assert m["final_spread_m"] == pytest.approx(E0 * math.exp(-10 / TAU) + A0, rel=1e-9)
    assert m["peak_u_V"] == pytest.approx([7.5, 3.2], rel=1e-12)
    assert m["peak_u_overall_V"] == pytest.approx(7.5) and m["peak_u_node"] == 1
    assert m["peak_u_t_s"] == pytest.approx(0.25)
    # |dhat - d| = |delta sin(2 pi t)| on t = 5.000 .. 10.000: sum sin^2 = 2500 over 5001 samples
    rms = [dl * math.sqrt(2500 / 5001) for dl in DELTA]
    assert m["observer_rms_m_s2"] == pytest.approx(rms, rel=1e-6)
    assert m["observer_max_m_s2"] == pytest.approx(DELTA, rel=1e-9)
    assert m["observer_rms_overall_m_s2"] == pytest.approx(math.sqrt((rms[0] ** 2 + rms[1] ** 2) / 2), rel=1e-6)
    assert m["observer_max_overall_m_s2"] == pytest.approx(max(DELTA), rel=1e-9)
    assert m["complete"] and m["incomplete_reasons"] == []
    assert m["run_id"] == 7 and m["n_nodes"] == 2 and m["software_version"] == "mehas 0.3.0 (test)"
    assert m["duration_planned_s"] == 10.0 and m["wall_duration_s"] == pytest.approx(10.15)
    assert m["frames"]["available"] and m["frames"]["truth_messages"] == 10001
    assert m["faults"] == []
    metric("synthetic A consensus time", m["consensus_time_s"], "s", f"(expected {tc:.3f})")
    metric("synthetic A steady sync error", m["steady_sync_error_m"] * 1e3, "mm")


def test_metrics_log_b_stats_fault_nan(logs):
    m = report.metrics(logdata.load_run(logs["b"]))
    assert m["consensus_time_s"] is None                       # spread stays ~30 mm
    assert m["initial_spread_m"] == pytest.approx(0.03)
    assert m["steady_window_s"] == [2.0, 4.0]
    _, t, x, u, _, _ = log_b_data()
    w = t >= 2.0
    assert m["steady_sync_error_m"] == pytest.approx(float(np.ptp(x[w, :, 0], axis=1).max()), rel=1e-12)
    assert m["steady_sync_error_m"] == pytest.approx(0.03 * (1 + 0.1 * math.sin(2.0)), rel=1e-12)  # at t = 2 s
    assert m["peak_u_V"] == pytest.approx([0.5, 1.0, 1.5])
    assert m["peak_u_node"] == 3 and m["peak_u_t_s"] == 0.0
    assert m["observer_rms_m_s2"][:2] == pytest.approx([abs(v) for v in B_DHAT_ERR], rel=1e-9)
    assert m["observer_max_m_s2"][:2] == pytest.approx([abs(v) for v in B_DHAT_ERR], rel=1e-9)
    assert m["observer_rms_m_s2"][2] is None and m["observer_max_m_s2"][2] is None
    assert m["observer_rms_overall_m_s2"] == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2) / 2), rel=1e-9)
    assert m["observer_max_overall_m_s2"] == pytest.approx(0.3, rel=1e-9)
    assert m["observer"] == "local" and m["Kp"] == [-5250.0, -1025.0, -60.0]
    f = m["frames"]
    s = B_STATS
    assert f["state_frames"] == s["rx"] and f["state_frames_expected"] == s["exp"]
    assert f["state_frames_missing"] == [10, 15, 10] and f["state_frames_total"] == sum(s["rx"])
    assert f["lost_frames"] == s["lost"] and f["repeated_frames"] == s["rep"]
    assert f["lost_frames_total"] == 35 and f["repeated_frames_total"] == 2
    assert (f["crc_failures"], f["bad_dlc"], f["unknown_ids"], f["late_frames"]) == (3, 1, 2, 4)
    assert (f["truth_messages"], f["truth_messages_expected"], f["truth_messages_in_log"]) == (800, 800, 801)
    assert len(m["faults"]) == 1
    flt = m["faults"][0]
    assert (flt["node"], flt["fault"], flt["fault_name"]) == (2, 2, "sensor timeout")
    assert flt["t_rel_s"] == pytest.approx(1.5) and flt["text"] == "node 2: sensor timeout"
    ns = {s["node"]: s for s in m["node_status"]}
    assert ns[2]["last_state"] == "FAULT" and ns[2]["ever_fault"] and not ns[1]["ever_fault"]
    assert ns[1]["last_state"] == "RUNNING" and ns[1]["crc_errors"] == 7 and ns[3]["other_drops"] == 1
    assert m["complete"]


def test_metrics_truncated(logs):
    m = report.metrics(logdata.load_run(logs["c"]))
    assert not m["complete"]
    assert any("RUN_META" in s for s in m["incomplete_reasons"])
    assert any("RUN_STATS" in s for s in m["incomplete_reasons"])
    assert m["consensus_time_s"] == pytest.approx(expected_consensus_a(), abs=1e-12)
    a, b = m["steady_window_s"]                               # last half of what is there
    assert (a, b) == (pytest.approx(5.999 / 2), pytest.approx(5.999))
    assert m["steady_sync_error_m"] == pytest.approx(E0 * math.exp(-3.0 / TAU) + A0, rel=1e-9)
    assert m["frames"] == {"available": False, "truth_messages_in_log": 6000}
    assert m["peak_u_V"] == pytest.approx([7.5, 3.2])


def test_consensus_time_edge_cases():
    t = np.arange(5.0)
    assert report.consensus_time(t, np.array([1.0, 0.5, 0.04, 0.03, 0.01])) == 2.0
    assert report.consensus_time(t, np.array([1.0, 0.04, 0.06, 0.03, 0.01])) == 3.0   # re-entered
    assert report.consensus_time(t, np.array([1.0, 0.5, 0.04, 0.03, 0.05])) is None  # not below at end
    assert report.consensus_time(t, np.zeros(5)) is None
    assert report.consensus_time(t[:0], np.zeros(0)) is None


# ---- report CLI ---------------------------------------------------------------------------------
def test_report_text(logs):
    rc, out, err = run_main(report, [str(logs["b"])])
    assert rc == 0 and err == ""
    for s in ("run id", "42", "consensus time", "never", "steady sync error", "2.000-4.000 s",
              "STATE frames", "23965 received / 24000 expected", "CRC failures", "bad DLC",
              "unknown ids", "late frames", "truth messages", "800 / 800 expected", "Faults (1)",
              "sensor timeout", "t = +1.500 s", "mehas 0.3.0 (test)", "complete"):
        assert s in out, (s, out)
    rc, out, _ = run_main(report, [str(logs["a"])])
    assert rc == 0 and "1.6040 s" in out and "5.000-10.000 s" in out and "7.5000 V" in out
    assert "INCOMPLETE" not in out


def test_report_text_incomplete(logs):
    rc, out, err = run_main(report, [str(logs["c"])])
    assert rc == 0 and err == ""
    assert "INCOMPLETE" in out and "no MEHAS_RUN_STATS" in out and "not available" in out


def test_report_json(logs):
    for name in ("a", "b", "c", "d"):
        rc, out, err = run_main(report, [str(logs[name]), "--json"])
        assert rc == 0 and err == ""
        assert out.count("\n") == 1
        obj = json.loads(out)                                 # strict: no NaN
        assert obj == json.loads(json.dumps(obj, allow_nan=False))
    obj = json.loads(run_main(report, [str(logs["a"]), "--json"])[1])
    assert obj["consensus_time_s"] == pytest.approx(expected_consensus_a())
    assert obj["steady_window_s"] == [5.0, 10.0]
    obj = json.loads(run_main(report, [str(logs["b"]), "--json"])[1])
    assert obj["consensus_time_s"] is None and obj["observer_rms_m_s2"][2] is None
    obj = json.loads(run_main(report, [str(logs["c"]), "--json"])[1])
    assert obj["complete"] is False


def bad_files(tmp: Path) -> dict[str, Path]:
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "text.lcmlog").write_text("this is not an LCM log\n" * 20)
    (tmp / "empty.lcmlog").write_bytes(b"")
    other = tmp / "other.lcmlog"
    m = truth_msg(1, 0, 0.0, np.zeros((2, 3)), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    with LogWriter(other) as w:                                # an LCM log, but not a run log
        w.write("SOMETHING_ELSE", m)
        w.write("MEHAS_TRUTH", m)
    return {"missing": tmp / "nope.lcmlog", "directory": tmp, "text": tmp / "text.lcmlog",
            "empty": tmp / "empty.lcmlog", "no meta": other}


@pytest.mark.parametrize("mod", [report, plot], ids=["report", "plot"])
def test_error_exits(tmp_path, mod):
    for what, p in bad_files(tmp_path / "bad").items():
        rc, out, err = run_main(mod, [str(p)])
        assert rc == 2, (what, out, err)
        assert out == "", what
        assert err.count("\n") == 1 and err.startswith(f"mehas {mod.__name__.rsplit('.', 1)[1]}: "), (what, err)
        assert str(p) in err, (what, err)
    assert "no such file" in run_main(mod, [str(tmp_path / "x.lcmlog")])[2]
    assert "not a mehas run log" in run_main(mod, [str(tmp_path / "bad" / "other.lcmlog")])[2]
    rc, _, err = run_main(mod, [])                             # usage error: exit 2, one line
    assert rc == 2 and err.count("\n") == 1


def test_error_messages_name_the_problem(tmp_path):
    f = bad_files(tmp_path)
    assert "no such file" in run_main(report, [str(f["missing"])])[2]
    assert "directory" in run_main(report, [str(f["directory"])])[2]
    assert "not an LCM log" in run_main(report, [str(f["text"])])[2]
    assert "not an LCM log" in run_main(report, [str(f["empty"])])[2]
    assert "no MEHAS_RUN_META" in run_main(report, [str(f["no meta"])])[2]


def test_plot_log_without_truth_exits_2(tmp_path):
    p = tmp_path / "meta_only.lcmlog"
    with LogWriter(p) as w:
        w.write("MEHAS_RUN_META", meta_msg(3, 2, 1000.0, 1.0, scenario_toml(2)))
    rc, out, err = run_main(plot, [str(p)])
    assert rc == 2 and "no MEHAS_TRUTH" in err and err.count("\n") == 1 and out == ""
    rc, out, _ = run_main(report, [str(p)])                   # report still reports what is there
    assert rc == 0 and "INCOMPLETE" in out and "no MEHAS_TRUTH" in out


def test_report_subprocess(logs):
    env = dict(os.environ, PYTHONPATH=str(REPO / "supervisor"))
    p = subprocess.run([sys.executable, "-m", "mehas_supervisor.report", str(logs["a"]), "--json"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["run_id"] == 7
    p = subprocess.run([sys.executable, "-m", "mehas_supervisor.report", str(logs["dir"] / "missing.lcmlog")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2 and p.stdout == "" and p.stderr.count("\n") == 1


# ---- plots ------------------------------------------------------------------------------------------
def check_png(path: Path):
    import matplotlib.image as mpimg
    assert path.is_file(), path
    assert path.stat().st_size > 10_000, (path, path.stat().st_size)
    img = mpimg.imread(path)
    assert img.shape[:2] == (int(plot.FIGSIZE[1] * plot.DPI), int(plot.FIGSIZE[0] * plot.DPI)), (path, img.shape)
    assert float(np.std(img[..., :3])) > 0.01, path            # not blank


def test_plot_one_log_default_outdir(logs):
    rc, out, err = run_main(plot, [str(logs["a"])])
    assert rc == 0 and err == ""
    names = ["fig3_states.png", "fig4_sync_errors.png", "fig5_observer.png"]
    want = [logs["a"].parent.resolve() / n for n in names]
    assert [Path(s) for s in out.split()] == want
    for p in want:
        check_png(p)
    assert not (logs["a"].parent / "fig6_positions_overlay.png").exists()


def test_plot_several_logs(logs, tmp_path):
    c_dir = logs["c"].parent
    # a third 2-node run with the paper's Kp2 (via poles), same file name in another directory
    e = logs["dir"] / "e" / "run_a.lcmlog"
    write_log_a(e, run_id=8, poles=(-15.0, -20.0, -8.0))
    out_dir = tmp_path / "figs"
    rc, out, err = run_main(plot, [str(logs["a"]), str(logs["c"]), str(e), "-o", str(out_dir)])
    assert rc == 0 and err == ""
    written = [Path(s) for s in out.split()]
    assert len(written) == 3 * 3 + 3 and all(p.parent == out_dir for p in written)
    names = {p.name for p in written}
    for n in ("fig6_positions_overlay.png", "fig7_velocities_overlay.png", "fig8_pressures_overlay.png",
              "fig3_states_1_run_a.png", "fig3_states_run_c.png", "fig5_observer_3_run_a.png"):
        assert n in names, names
    for p in written:
        check_png(p)
    assert not list(c_dir.glob("*.png"))
    labels = plot.unique_labels([logdata.load_run(p) for p in (logs["a"], logs["c"], e)])
    assert labels[2] == "Kp = [-2400, -580, -43], run 8"
    assert len(set(labels)) == 3


def test_plot_many_nodes_and_mixed(logs, tmp_path):
    rc, out, err = run_main(plot, [str(logs["d"]), str(logs["b"]), "-o", str(tmp_path)])
    assert rc == 0 and err == "", err
    written = [Path(s) for s in out.split()]
    assert len(written) == 9
    for p in written:
        check_png(p)
    rc, out, err = run_main(plot, [str(logs["b"]), "-o", str(tmp_path / "b")])
    assert rc == 0 and len(out.split()) == 3
    for p in out.split():
        check_png(Path(p))


def test_json_key_order_for_nested_lookups(logs):
    """The first numeric key holding 'consensus_time' / 'peak_u' / 'steady' is the headline
    metric (tests/py/test_supervisor.py looks metrics up this way)."""
    obj = json.loads(run_main(report, [str(logs["a"]), "--json"])[1])

    def first(needle):
        return next(k for k, v in obj.items() if needle in k and isinstance(v, (int, float))
                    and not isinstance(v, bool))
    assert first("consensus_time") == "consensus_time_s"
    assert first("peak_u") == "peak_u_overall_V"
    assert first("steady") == "steady_sync_error_m"
