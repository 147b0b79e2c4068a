"""Paper Section 4 in the SIL (needs build/bin/mehas-sil): two nodes, the paper's sine loads
F_L1 = 0.5 sin(0.5 pi t), F_L2 = 0.3 sin(0.5 pi t), 10 s at 10 kHz, predictive linearization,
observer "paper" and (separately) "local", Kp1..Kp3, both numeric builds.

Metrics (printed in the "mehas metrics" section):
- sync error e(t) = |x1_1 - x1_2|, initially 50 mm;
- consensus time = first time after which e stays below 5 % of e(0) (inf if never);
- steady sync error = max e over 5-10 s.

Expected values, continuous time (test_notes_figures.py re-derives them):
  consensus time  paper: Kp1 1.01 s, Kp2 0.77 s, Kp3 0.61 s;  local: 1.55 s, 0.75 s, 0.57 s
  steady error    paper: Kp1 1.10 mm, Kp3 0.70 mm;            local: 0.14 mm, 0.035 mm
"""
from __future__ import annotations

import numpy as np
import pytest

from harness import consensus_time, sync_error
from reference import paper_sec4_run
from scenario import (KP_SETS, PAPER_LOAD_AMPLITUDE_N, PAPER_LOAD_OMEGA, RATE_HZ,
                      paper_scenario)

pytestmark = pytest.mark.sil

DURATION_S = 10.0
SETTLE_FRAC = 0.05           # consensus threshold, fraction of the initial sync error
STEADY_FROM_S = 5.0
LOCAL_VS_PAPER_MIN = 5.0     # docs/sources.md §3: 7.9x (Kp1) and 19.6x (Kp3) in continuous time
NUMERICS = ["float", "fixed"]
# SIL (10 kHz, zero-order hold, predictive linearization, neighbour exchange at the control rate)
# against the continuous-time closed loop of reference.py. Measured here: within 0.6 % for the
# local observer (the reference's grid is 0.5 ms) and 3.5 % for the paper's, whose two-hop s_j
# reaches the neighbours one period late; bounds 1 % and 5 %.
CONSENSUS_TIME_REL_TOL = {"local": 0.01, "paper": 0.05}
OBSERVERS = ["paper", "local"]


def sec4_scenario(kp_name: str, observer: str) -> dict:
    return paper_scenario(Kp=KP_SETS[kp_name], observer=observer, load=True, rate_hz=RATE_HZ,
                          duration_s=DURATION_S)


def sec4_metrics(sil, kp_name, observer, numeric):
    run = sil.run(sec4_scenario(kp_name, observer), numeric=numeric)
    assert run.t[-1] >= DURATION_S - 2.0 / RATE_HZ, f"run ends at t={run.t[-1]}"
    e = sync_error(run)
    steady = float(e[run.t >= STEADY_FROM_S - 1e-9].max())
    tc = consensus_time(run.t, e, SETTLE_FRAC)
    return run, e, steady, tc


@pytest.mark.parametrize("kp_name", ["Kp1", "Kp2", "Kp3"])
@pytest.mark.parametrize("observer", OBSERVERS)
@pytest.mark.parametrize("numeric", NUMERICS)
def test_consensus_reached(numeric, observer, kp_name, sil, metric):
    run, e, steady, tc = sec4_metrics(sil, kp_name, observer, numeric)
    metric("consensus_time_s", tc, "s")
    metric("steady_sync_err_mm", steady * 1e3, "mm", f"(initial {e[0] * 1e3:.1f} mm)")
    assert e[0] == pytest.approx(0.05, rel=1e-6), "initial sync error should be 50 mm"
    assert np.all(np.isfinite(run.x))
    assert steady < SETTLE_FRAC * e[0], (
        f"sync error over {STEADY_FROM_S}-{DURATION_S} s is {steady * 1e3:.3f} mm, not small "
        f"against the initial {e[0] * 1e3:.1f} mm")
    assert tc < STEADY_FROM_S


@pytest.mark.parametrize("kp_name", ["Kp1", "Kp2", "Kp3"])
@pytest.mark.parametrize("observer", OBSERVERS)
@pytest.mark.parametrize("numeric", NUMERICS)
def test_consensus_time_matches_the_continuous_reference(numeric, observer, kp_name, sil, metric):
    """The consensus time of the sampled loop against the one computed independently from the
    continuous-time nonlinear closed loop (reference.py: solve_ivp, node by node)."""
    _, _, _, tc = sec4_metrics(sil, kp_name, observer, numeric)
    ref = paper_sec4_run(kp_name, observer)
    tc_ref = consensus_time(ref.t, np.abs(ref.x[:, 0, 0] - ref.x[:, 1, 0]), SETTLE_FRAC)
    metric("consensus_time_s", tc, "s", f"(continuous reference {tc_ref:.4f} s)")
    assert np.isfinite(tc_ref) and tc_ref < STEADY_FROM_S
    assert tc == pytest.approx(tc_ref, rel=CONSENSUS_TIME_REL_TOL[observer]), (tc, tc_ref)


@pytest.mark.parametrize("observer", OBSERVERS)
@pytest.mark.parametrize("numeric", NUMERICS)
def test_kp_ranking(numeric, observer, sil, metric):
    """Paper 4.2: the larger the gains, the faster the consensus: Kp3 fastest, Kp1 slowest."""
    tc = {}
    for name in ("Kp1", "Kp2", "Kp3"):
        tc[name] = sec4_metrics(sil, name, observer, numeric)[3]
        metric(f"{name}_consensus_time_s", tc[name], "s")
    assert tc["Kp3"] < tc["Kp2"] < tc["Kp1"], f"consensus times {tc}"


@pytest.mark.parametrize("kp_name", ["Kp1", "Kp3"])
@pytest.mark.parametrize("numeric", NUMERICS)
def test_local_vs_paper(numeric, kp_name, sil, metric):
    """Notes section 3: the paper's observer does not estimate d_L; the local disturbance
    observer must leave a steady sync error at least 5x smaller under the paper's load."""
    _, _, paper_ss, _ = sec4_metrics(sil, kp_name, "paper", numeric)
    _, _, local_ss, _ = sec4_metrics(sil, kp_name, "local", numeric)
    metric("paper_steady_sync_err_mm", paper_ss * 1e3, "mm")
    metric("local_steady_sync_err_mm", local_ss * 1e3, "mm")
    ratio = paper_ss / max(local_ss, 1e-15)
    metric("paper_over_local", ratio)
    # The load must really act: with observer "paper" the steady error is 0.7-1.1 mm in
    # continuous time (0.47-0.89 mm in a Python model of the sampled loop); ~0 means the
    # [load] table was ignored and the ratio below would be meaningless.
    assert paper_ss > 0.2e-3, f"paper-observer steady sync error only {paper_ss * 1e3:.4f} mm"
    assert ratio >= LOCAL_VS_PAPER_MIN, (
        f"{kp_name}: steady sync error local {local_ss * 1e3:.4f} mm vs paper "
        f"{paper_ss * 1e3:.4f} mm, ratio {ratio:.2f} < {LOCAL_VS_PAPER_MIN}")


def _true_d(run):
    amp = np.asarray(PAPER_LOAD_AMPLITUDE_N)
    theta3 = 0.5
    return -theta3 * amp[None, :] * np.sin(PAPER_LOAD_OMEGA * run.t)[:, None], theta3 * amp


@pytest.mark.parametrize("numeric", NUMERICS)
def test_local_observer_tracks_load(numeric, sil, metric):
    """The local observer's dhat column estimates d_L = -F_L/m [m/s^2]: in continuous time
    its steady error is 3.1 % of the amplitude (first-order lag omega/l = 1.57/50); allow 10 %."""
    run = sil.run(sec4_scenario("Kp1", "local"), numeric=numeric)
    d, amp = _true_d(run)
    m = run.t >= STEADY_FROM_S
    rel = np.abs(run.dhat[m] - d[m]).max(axis=0) / amp
    metric("dhat_err_rel_amplitude", float(rel.max()))
    assert np.all(rel < 0.10), f"local dhat error / amplitude per node: {rel}"


@pytest.mark.parametrize("numeric", NUMERICS)
def test_paper_observer_does_not_estimate_load(numeric, sil, metric):
    """Reproduction check of the paper's eq. 12 (docs/sources.md §3): its dhat is driven by the
    consensus error only, so it does not follow d_L (continuous: error 49 % and 189 % of the
    amplitude for nodes 1 and 2).  A dhat that tracks d_L would mean a different observer."""
    run = sil.run(sec4_scenario("Kp1", "paper"), numeric=numeric)
    d, amp = _true_d(run)
    m = run.t >= STEADY_FROM_S
    rel = np.abs(run.dhat[m] - d[m]).max(axis=0) / amp
    metric("dhat_err_rel_amplitude", float(rel.max()))
    assert rel.max() > 0.5
    # and, undirected graph with equal q_i, m_i: sum_i dhat_i stays 0 (1^T L = 0)
    assert np.abs(run.dhat.sum(axis=1)).max() <= 0.05 * np.abs(run.dhat).max()
