"""Re-derives the continuous-time figures of docs/sources.md that the SIL tests lean on
(no C binary needed).  If one of these fails, a bound elsewhere in this suite has lost its
justification.

- section 1: LMI (14) largest eigenvalue, simulation set -0.111, experimental set +0.795.
- section 3: steady sync error max|x11 - x21| over 5-10 s with the paper's sine load
  (basis of test_sil_paper_sec4.py::test_local_vs_paper), and the consensus-time ranking of
  Kp1..Kp3 (basis of the ranking test).
"""
from __future__ import annotations

import numpy as np
import pytest

from harness import consensus_time
from oracle import AC, BC
from reference import paper_sec4_run
from scenario import KP_SETS, PAPER_P

P_EXP = [[0.39, -2.02, 0.18], [-2.02, 12.76, -30.9], [0.18, -30.9, 502.6]]
KP_B = [-4400.0, -860.0, -52.0]


def lmi14_max_eig(kp, P, delta, k):
    abar = AC + BC @ np.asarray([kp], dtype=float)
    P = np.asarray(P, dtype=float)
    m = abar @ P + P @ abar.T + 2 * delta * np.eye(3) - 2 * BC @ BC.T + k * P
    return float(np.linalg.eigvalsh(m).max())


def test_lmi14_simulation_set_feasible(metric):
    v = metric("lmi14_max_eig", lmi14_max_eig(KP_SETS["Kp1"], PAPER_P, 0.1, 1.0))
    assert v == pytest.approx(-0.111, abs=5e-4)


def test_lmi14_experimental_set_violated(metric):
    v = metric("lmi14_max_eig", lmi14_max_eig(KP_B, P_EXP, 0.01, 1.0))
    assert v == pytest.approx(0.795, abs=5e-4)


def loaded_run(kp_name, observer, q=10.0):
    return paper_sec4_run(kp_name, observer, q)


def steady_sync_error(res):
    d = np.abs(res.x[:, 0, 0] - res.x[:, 1, 0])
    return float(d[res.t >= 5.0].max())


# docs/sources.md §3 table, metres
NOTES_TABLE = {
    ("Kp1", "none", 10.0): 3.1e-3, ("Kp1", "paper", 10.0): 1.1e-3,
    ("Kp1", "paper", 30.0): 4.4e-3, ("Kp1", "local", 10.0): 0.14e-3,
    ("Kp3", "none", 10.0): 0.195e-3, ("Kp3", "paper", 10.0): 0.695e-3,
    ("Kp3", "paper", 30.0): 2.75e-3, ("Kp3", "local", 10.0): 0.035e-3,
}


@pytest.mark.parametrize("kp_name,observer,q", sorted(NOTES_TABLE))
def test_notes_section3_table(kp_name, observer, q, metric):
    got = metric("steady_sync_err_mm", steady_sync_error(loaded_run(kp_name, observer, q)) * 1e3,
                 "mm")
    assert got == pytest.approx(NOTES_TABLE[(kp_name, observer, q)] * 1e3, rel=0.05)


@pytest.mark.parametrize("observer", ["paper", "local"])
def test_continuous_consensus_time_ranking(observer, metric):
    tc = {}
    for name in ("Kp1", "Kp2", "Kp3"):
        res = loaded_run(name, observer)
        tc[name] = metric(f"{name}_consensus_time_s",
                          consensus_time(res.t, np.abs(res.x[:, 0, 0] - res.x[:, 1, 0])), "s")
    assert tc["Kp3"] < tc["Kp2"] < tc["Kp1"] < 5.0
