"""The [bus] table on the HIL bench (docs/bus.md, "The bus on the bench"), in a private network
namespace over the user-space bus: the emulator is the field bus between the nodes. It reads each
node's STATE/STATE_S frames, runs them through the SIL bus model (sim/bus/bus_net.c, the same
configuration and call sequence as sim/sil/sil_run.c) and relays each delivery to its receiver
on the I/O bus before that receiver's sensor pair of the delivery period.

- HIL == SIL bit for bit (17 significant digits) with a classic bus, a constant link delay,
  jitter and loss, in both numeric builds, for the weighted ring of 4 nodes (local observer: one
  frame per message) and the paper's 2-node case (paper observer: STATE_S + STATE);
- the emulator's bus report (--bus-report) equals mehas-sil's: the same counts, ages and
  latencies, and the loss did drop messages (so the equality is not that of an ideal bus);
- a node killed mid-run is dropped and no longer waited for, by the valve wait or the relay's;
- real time with a [bus] table: the model on the run's clock, the loop closes through it;
- `mehas bench up` + `mehas run` with a [bus] scenario: the run's truth equals SIL's; with a
  target image (which hears its neighbours directly) bench up refuses in one line.
The scenarios without [bus] are tests/py/test_hil_udp.py's, unchanged.
"""
from __future__ import annotations

import json
import re
import subprocess

import pytest

import harness
import hil
from scenario import paper_scenario, weighted4_scenario
from test_hil_udp import EXACT, EXACT_EMU, assert_identical

# jitter below the consensus period (1 ms): a link keeps its order (a reordered pair would be a
# repeated counter to the node's end-to-end check, and SIL's delivery has no such check)
BUS = {"kind": "classic", "bitrate_bps": 1000000.0, "delay_s": 0.00025, "jitter_s": 0.0002, "loss": 0.05,
       "seed": 7}

CASES = {
    "ring4": lambda: weighted4_scenario(observer="local", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                        duration_s=2.0, load_kind="none"),
    "paper2": lambda: paper_scenario(observer="paper", rate_hz=10000.0, consensus_rate_hz=1000.0,
                                     duration_s=2.0, load_kind="none"),
}


def with_bus(case: str) -> dict:
    scn = CASES[case]()
    scn["bus"] = dict(BUS)
    return scn


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_hil_bus_matches_sil(case, numeric, sil, tmp_path, metric):
    hil.require_netns()
    scn = with_bus(case)
    emu_rep = tmp_path / "emu-bus.json"
    res = hil.run_bench(scn, tmp_path / "hil", numeric=numeric, emu_args=[*EXACT_EMU, "--bus-report", str(emu_rep)])
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert "0 nodes dropped" in res.emu_log and " 0 crc" in res.emu_log, res.emu_log
    assert "without a node's state" in res.emu_log and " 0 broadcast periods without" in res.emu_log, res.emu_log
    sil_rep = tmp_path / "sil-bus.json"
    ref = sil.run(scn, numeric=numeric, extra_args=[*EXACT, "--bus-report", str(sil_rep)])
    metric(f"{case}/{numeric} HIL+bus vs SIL+bus", int((res.run.data != ref.data).sum()), "values differing")
    assert_identical(res.run, ref)
    a, b = json.loads(emu_rep.read_text()), json.loads(sil_rep.read_text())
    assert a == b, (a, b)
    assert a["links"]["lost"] > 0 and a["links"]["delivered"] > 0, a
    # every delivery went through the relay (one frame per message, two with the paper observer),
    # and the nodes took exactly those
    per_msg = 2 if scn["control"].get("observer") == "paper" else 1
    relayed = int(re.search(r"relay: (\d+) frames relayed", res.emu_log).group(1))
    assert relayed == per_msg * a["links"]["delivered"], (relayed, a["links"])
    taken = 0
    for i, log in res.node_logs.items():
        m = re.search(r"neighbours via the I/O-bus relay: (\d+) frames relayed, (\d+) direct", log)
        assert m is not None, log[-1500:]
        taken += int(m.group(1))
    assert taken == relayed
    # and the bus changed the run: the ideal delivery (no [bus]) gives another trajectory
    ideal = sil.run(CASES[case](), numeric=numeric, extra_args=EXACT)
    assert (ideal.data != ref.data).any()


def test_realtime_with_bus_runs_the_model_on_the_clock(tmp_path):
    """Real time with a [bus] table: the emulator runs the model on the run's clock (states queued
    at their receive time, deliveries at each period start before the sensor pairs). Not
    deterministic, so not compared bit for bit: the loop must close (consensus) with messages lost
    and delivered, and every node took its neighbours from the relay only."""
    import signal
    import time

    import numpy as np
    hil.require_netns()
    bins = hil.require_bins("mehas-node", "mehas-emu")
    scn = paper_scenario(observer="local", rate_hz=2000.0, consensus_rate_hz=1000.0, duration_s=2.0, load_kind="none")
    scn["bus"] = dict(BUS)
    p = hil.write_scenario(tmp_path / "s.toml", scn)
    rep = tmp_path / "bus.json"
    emu, logs, wall = hil.run_realtime_pair(bins, p, tmp_path / "rt.csv", ("--bus-report", str(rep)))
    assert emu.returncode == 0, emu.stderr
    assert wall >= 2.0
    r = json.loads(rep.read_text())
    diag = f"{r}\nemulator: {emu.stderr[-1500:]}\nnodes: {[l[-800:] for l in logs]}"
    # whatever the host's timing: every delivery went through the relay, and the nodes took at
    # most those
    relayed = int(re.search(r"relay: (\d+) frames relayed", emu.stderr).group(1))
    assert relayed == r["links"]["delivered"], (relayed, diag)
    taken = [int(m.group(1)) for m in (re.search(r"neighbours via the I/O-bus relay: (\d+) frames relayed", l)
                                         for l in logs) if m]
    assert len(taken) == 2 and sum(taken) <= relayed, (taken, relayed, diag)
    header, data = harness.load_csv(tmp_path / "rt.csv")
    t, x, u, dhat = harness.split_columns(header, data)
    spread = np.ptp(x[:, :, 0], axis=1)
    # the reference: SIL with the same [bus] and the command latency the emulator measured
    ref = hil.realtime_sil_reference(scn, emu.stderr, 2000.0, tmp_path / "sil")
    sil_spread = np.ptp(ref.x[:, :, 0], axis=1)
    kept, timing = hil.realtime_kept_time(logs, len(t))
    print(f"[metric] real time + [bus]: final spread {1e3 * spread[-1]:.3f} mm (SIL with the same [bus] "
          f"{1e3 * sil_spread[-1]:.3f} mm) of {1e3 * spread[0]:.1f} mm; {r['messages_sent']} sent, "
          f"{r['links']['delivered']} delivered, {r['links']['lost']} lost; {timing}")
    assert np.isfinite(x).all() and np.abs(x[:, :, 0]).max() < 0.2
    # judged as test_hil_udp.py's real-time test: only on a run where the host kept time (a node
    # that faulted on a stalled host stops broadcasting, so even the message count needs it)
    if not kept:
        pytest.xfail(f"the host could not keep time ({timing}): real-time fidelity not judged on this run")
    # 2 nodes, 2000 broadcasts each, one link each way: almost every message offered, some lost
    assert r["messages_sent"] >= 3600, diag
    assert r["links"]["lost"] > 0 and r["links"]["delivered"] >= 0.8 * r["messages_sent"], diag
    assert sum(taken) >= 0.95 * relayed, (taken, relayed, diag)
    assert spread[-1] < 5 * sil_spread[-1] + 1e-3, (spread[-1], sil_spread[-1])


def test_bench_up_runs_the_bus_model(sil, tmp_path):
    """`mehas bench up` + `mehas run` with a [bus] scenario: the nodes (given the scenario) take
    their neighbours from the relay, and the run's every-period truth equals SIL with the same
    [bus], positions and valve commands bit for bit."""
    import numpy as np

    import test_supervisor as TS_
    hil.require_netns()
    scn = with_bus("ring4")
    spath = hil.write_scenario(tmp_path / "scenario.toml", scn)
    state = tmp_path / "state"
    TS_.mehas("bench", "up", spath, "--bus", "udp", "--dir", state, check=True, timeout=60)
    try:
        r = TS_.mehas("run", spath, "--bus", "udp", "--log", tmp_path / "run.lcmlog", "--bench-dir", state,
                      "--sup-timeout-ms", str(int(500 * TS_.TS)), timeout=180)
        assert r.returncode == 0, r.stderr
        truth = hil.read_truth_log(tmp_path / "run.lcmlog")  # the emulator's every-period truth, merged
    finally:
        TS_.mehas("bench", "down", "--dir", state, timeout=60)
    emu_log = (state / "emu.log").read_text()
    assert "frames relayed on the I/O bus" in emu_log, emu_log[-2000:]
    for i in range(1, 5):
        assert "neighbours via the I/O-bus relay" in (state / f"node{i}.log").read_text()
    ref = sil.run(scn, numeric="float", extra_args=EXACT)
    k = truth.tick.size
    assert k == ref.data.shape[0], (k, ref.data.shape)
    assert np.array_equal(truth.x1, ref.x[:, :, 0]) and np.array_equal(truth.u, ref.u)


def test_bench_up_refuses_bus_on_a_target_image(tmp_path):
    """The target images hear their neighbours on the field bus directly: with a [bus] table
    `mehas bench up --target qemu-m4f` refuses in one line instead of bypassing the model."""
    import test_supervisor as TS_
    spath = hil.write_scenario(tmp_path / "scenario.toml", with_bus("ring4"))
    r = TS_.mehas("bench", "up", spath, "--bus", "udp", "--target", "qemu-m4f", "--dir", tmp_path / "state", timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode != 0 and len(lines) == 1 and "[bus]" in lines[0] and "qemu-m4f" in lines[0], r.stderr
    assert not (tmp_path / "state" / "bench.json").exists()


def test_killed_node_is_not_waited_for_by_the_relay(tmp_path):
    """Node 3 of the ring is killed mid-run with a [bus] table (policy "continue"): the emulator
    drops it (no valve command within --node-timeout-ms) and from then on does not wait for its
    state either; the relay keeps delivering the others' states, and the survivors agree."""
    import signal
    import time

    import numpy as np

    from test_hil_udp import _wait_run_started
    hil.require_netns()
    scn = with_bus("ring4")
    scn["run"]["duration_s"] = 10.0
    scn["control"]["neighbour_timeout_s"] = 0.02
    scn["safety"] = {"on_neighbour_loss": "continue"}

    def during(procs, emu):
        _wait_run_started(tmp_path)
        time.sleep(0.5)
        procs[3].send_signal(signal.SIGKILL)
        emu.wait()

    res = hil.run_bench(scn, tmp_path, emu_args=["--node-timeout-ms", str(int(1500 * harness.time_scale()))],
                        during=during)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    assert "node 3 sent no valve command" in res.emu_log and "1 nodes dropped" in res.emu_log, res.emu_log
    m = re.search(r"relay: (\d+) frames relayed on the I/O bus, (\d+) broadcast periods without", res.emu_log)
    assert m is not None and int(m.group(1)) > 0, res.emu_log
    assert int(m.group(2)) <= 1, res.emu_log  # at most the period it was killed in
    # the run went on at the lockstep rate, not one node timeout per broadcast period
    assert res.run.t.size == 100000
    x1 = res.run.x1[:, [0, 1, 3]]
    assert np.ptp(x1[-1]) < 0.02 * harness.initial_spread(scn), x1[-1]
