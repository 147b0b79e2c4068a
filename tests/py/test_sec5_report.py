"""The Section 5 figures of `mehas report` and `mehas plot` (report.sec5_figures, the sec5 block,
the Figs 10-14 files) on a synthetic arm log with known answers. No binary needed.

Signals: spread e(t) = 80 mm exp(-t / 0.25 s) + 50 um sin(7 t), common offset b(t) = 20 mm
exp(-t / 0.5 s), x1 = b +- e/2; forces 300 N +- 100 N exp(-t). So the consensus (e last above
2 mm) is where 80 exp(-t/0.25) + 0.05 sin 7t = 2 mm, the steady max from 5 s on is 50 um (the
sine's peak, sampled at 1 kHz), and the balance (max |x1| last above 1 mm) is where b + e/2 = 1 mm."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mehas_supervisor.lcmlog import LogWriter
from mehas_supervisor.logdata import load_run
from mehas_supervisor import plot as P
from mehas_supervisor import report as R
from test_plot_report import AP, T0_US, meta_msg, stats_msg, truth_msg

RATE, DUR = 1000.0, 10.0
ARM_TOML = """# synthetic Section 5 run
[plant]
theta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
supply_pressure_Pa = 4.0e6
return_pressure_Pa = 2.0e5
piston_area_m2 = 4.91e-4
valve_dac_bits = 16
relief_pressure_Pa = 3.0e6
[load]
kind = "arm2dof"
[topology]
adjacency = [[0, 1], [1, 0]]
[control]
rate_hz = 1000
Kp = [-4400.0, -860.0, -52.0]
P = [[0.39, -2.02, 0.18], [-2.02, 12.76, -30.9], [0.18, -30.9, 502.6]]
observer = "local"
[initial]
x = [[0.06, 0.0, 400.0], [-0.02, 0.0, 200.0]]
[run]
duration_s = 10.0
[sensors]
velocity = "estimated"
"""


def e_of(t):
    return 0.08 * np.exp(-t / 0.25) + 5e-5 * np.sin(7 * t)


def b_of(t):
    return 0.02 * np.exp(-t / 0.5)


def root(f, lo, hi):
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (f(mid) > 0) == (f(lo) > 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.fixture(scope="module")
def arm_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("sec5") / "arm_local.lcmlog"
    t = np.arange(int(RATE * DUR) + 1) / RATE
    e, b = e_of(t), b_of(t)
    x = np.zeros((t.size, 2, 3))
    x[:, 0, 0], x[:, 1, 0] = b + e / 2, b - e / 2
    x[:, 0, 2], x[:, 1, 2] = 300 + 100 * np.exp(-t), 300 - 100 * np.exp(-t)
    with LogWriter(path) as w:
        w.write("MEHAS_RUN_META", meta_msg(3, 2, RATE, DUR, ARM_TOML), utime=T0_US)
        for k in range(t.size):
            m = truth_msg(3, k, t[k], x[k], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
            w.write("MEHAS_TRUTH", m, utime=m.utime)
        w.write("MEHAS_RUN_STATS", stats_msg(3, 2, [10000, 10000], [0, 0], [0, 0], truth=t.size, truth_exp=t.size),
                utime=T0_US + 10_100_000)
        w.write("MEHAS_RUN_META", meta_msg(3, 2, RATE, DUR, ARM_TOML, end=True), utime=T0_US + 10_200_000)
    return path


def test_sec5_figures_against_the_analytic_signals(arm_log):
    m = R.metrics(load_run(arm_log))
    s = m["sec5"]
    assert s is not None
    t_cons = root(lambda t: e_of(t) - 2e-3, 0.5, 1.5)
    t_bal = root(lambda t: b_of(t) + e_of(t) / 2 - 1e-3, 0.5, 3.0)
    assert s["consensus_time_s"] == pytest.approx(t_cons, abs=1.5e-3)      # one sample
    assert s["consensus_reached"]
    assert s["steady_sync_m"] == pytest.approx(5e-5, rel=2e-3)
    assert s["balance_time_s"] == pytest.approx(t_bal, abs=1.5e-3)
    assert s["balance_reached"]
    assert s["force_error_max_N"] == pytest.approx(200.0, rel=1e-9)
    assert s["force_error_steady_N"] == pytest.approx(200 * math.exp(-5.0), rel=1e-9)
    assert s["chamber_pressure_max_Pa"] == pytest.approx((4.0e6 + 2.0e5 + 400.0 / AP) / 2, rel=1e-12)
    assert s["bench"]["valve_dac_bits"] == 16 and s["bench"]["velocity"] == "estimated"
    txt = R.format_text(m)
    assert "Section 5" in txt and "goal 0.2 mm: met" in txt


def test_sec5_never_settled_and_not_an_arm_run(arm_log, tmp_path):
    t = np.arange(6001) / 1000.0
    x = np.zeros((t.size, 2, 3))
    x[:, 0, 0] = 0.01                       # 10 mm apart for good
    s = R.sec5_figures(t, x)
    assert not s["consensus_reached"] and s["consensus_time_s"] == pytest.approx(6.0)
    assert s["steady_sync_m"] == pytest.approx(0.01) and not s["balance_reached"]
    short = R.sec5_figures(t[:3000], x[:3000])
    assert short["steady_sync_m"] is None
    summary = R.format_sec5_summary([("a", "paper", s), ("b", "local", R.metrics(load_run(arm_log))["sec5"])])
    lines = summary.splitlines()
    assert "never" in lines[1] and lines[1].rstrip().endswith("NOT met") and lines[2].rstrip().endswith("met")


def test_sec5_plots(arm_log, tmp_path):
    run = load_run(arm_log)
    assert P.is_sec5(run)
    written = P.plot_runs([run, run], tmp_path)
    names = {p.name for p in written}
    for n in ("sec5_fig12_positions.png", "sec5_fig13_velocities.png", "sec5_fig14_pressures.png",
              "sec5_sync_error.png"):
        assert n in names
    assert sum(1 for n in names if n.startswith("sec5_fig10_states")) == 2
    for p in written:
        assert p.stat().st_size > 10_000
