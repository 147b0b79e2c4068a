"""SIL fidelity against the exact oracle (needs build/bin/mehas-sil; fails if it is missing).

fidelity = max over t <= 3 s and nodes i of |x1_i(t_k) - oracle x1_i(t_k)|
           / (max_i x1_i(0) - min_i x1_i(0))
with F_L = 0, rate 10 kHz, predictive linearization.

Bounds: 1 % (float), 1.5 % (fixed) -- the issue's; docs/sources.md §3 measured 0.4-0.5 % at
10 kHz for the predictive scheme (0.20-0.24 mm of 50 mm) and 0.153 -> 0.156 % with a 1 kHz
neighbour exchange (3-node path).  A Python model of a sampled loop like the one described
(one-period neighbour delay, Euler observers, RK4 plant) gave 0.25-0.71 %; the 1 kHz exchange
with observer "paper" was the closest to the float bound at 0.71 %.
"""
from __future__ import annotations

import numpy as np
import pytest

from harness import fidelity
from scenario import (KP3, KP_POLES, RATE_HZ, SCENARIOS, fidelity_scenario, make_scenario,
                      paper_scenario, weighted4_scenario)

pytestmark = pytest.mark.sil

BOUND = {"float": 0.01, "fixed": 0.015}


@pytest.mark.parametrize("observer", ["paper", "local"])
@pytest.mark.parametrize("consensus_rate_hz", [10000.0, 1000.0], ids=["cons10k", "cons1k"])
@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("scenario_name", sorted(SCENARIOS))
def test_fidelity(scenario_name, numeric, consensus_rate_hz, observer, sil, metric):
    scn = fidelity_scenario(scenario_name, observer, consensus_rate_hz)
    run = sil.run(scn, numeric=numeric)
    f = fidelity(scn, run)
    metric("fidelity_pct", 100 * f.value, "%",
           f"(max dev {f.max_dev_m * 1e3:.4f} mm, node {f.worst_node}, t={f.worst_t:.4f} s)")
    for k, v in f.extra.items():
        metric(k, v, "", "(report only)")
    metric("wall_s", run.wall_s, "s")
    assert f.value <= BOUND[numeric], (
        f"fidelity {100 * f.value:.3f} % > {100 * BOUND[numeric]:.1f} % "
        f"(max |dx1| {f.max_dev_m * 1e3:.3f} mm at t={f.worst_t:.4f} s, node {f.worst_node})")


@pytest.mark.parametrize("numeric", ["float", "fixed"])
def test_defaults_match_oracle(numeric, sil, metric):
    """A scenario with every optional key left out (observer, c, Qd, Md, linearization,
    consensus_rate_hz, substeps, valve_limit_V, end stops) must behave as the documented
    defaults say: local observer, c = 1/lambda2, predictive linearization, ..."""
    scn = make_scenario(adjacency=weighted4_scenario()["topology"]["adjacency"],
                        x0=weighted4_scenario()["initial"]["x"], c=None, observer=None,
                        Qd=None, Md=None, linearization=None, consensus_rate_hz=None,
                        end_stops_m=None, substeps=None, valve_limit_V=None,
                        rate_hz=RATE_HZ, duration_s=3.0)
    run = sil.run(scn, numeric=numeric)
    f = fidelity(scn, run)
    metric("fidelity_pct", 100 * f.value, "%")
    assert f.value <= BOUND[numeric]


def test_poles_equivalent_to_kp(sil, metric):
    """[control] poles = (-35, -15, -10) is Kp3 (Remark 4)."""
    by_kp = paper_scenario(Kp=KP3, observer="paper", rate_hz=RATE_HZ, duration_s=3.0)
    by_poles = paper_scenario(Kp=None, poles=KP_POLES["Kp3"], observer="paper",
                              rate_hz=RATE_HZ, duration_s=3.0)
    assert "Kp" not in by_poles["control"] and "poles" in by_poles["control"]
    a = sil.run(by_kp, numeric="float")
    b = sil.run(by_poles, numeric="float")
    assert a.x.shape == b.x.shape
    diff = np.abs(a.x1 - b.x1).max() / 0.05
    metric("kp_vs_poles_max_dx1_rel_spread", float(diff))
    assert diff <= 1e-6
    f = fidelity(by_poles, b)
    metric("fidelity_pct", 100 * f.value, "%")
    assert f.value <= BOUND["float"]


@pytest.mark.parametrize("c", [1.5], ids=["c1.5"])
def test_explicit_c_is_used(c, sil, metric):
    """In the paper's case c = 0.5 = 1/lambda2, so it cannot tell an explicit c from the
    default; here c = 1.5 (c*lambda2 = 3 >= 1, still covered by the LMI argument)."""
    scn = paper_scenario(observer="paper", c=c, rate_hz=RATE_HZ, duration_s=3.0)
    run = sil.run(scn, numeric="float")
    f = fidelity(scn, run)
    metric("fidelity_pct", 100 * f.value, "%")
    assert f.value <= BOUND["float"]
