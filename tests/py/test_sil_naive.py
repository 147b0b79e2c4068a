"""Naive linearization (u from x(t_k), held) has a first-order sampling error far above the
predictive scheme (needs build/bin/mehas-sil).

Justification of the bounds:
- docs/sources.md §3: at 10 kHz, paper case (2 nodes, Kp1, F_L = 0, spread 50 mm), naive
  14-17 mm (28-34 % of the spread) vs predictive 0.20-0.24 mm (0.4-0.5 %), a ratio of ~70;
- a Python model of the sampled loop gave naive 33 % (observer paper) / 49 % (local) and
  predictive 0.26 % / 0.56 % (ratios 130 and 86); for the weighted 4-node case naive 13 % /
  23 % vs predictive 0.25 % (ratios > 50).
So: naive > 10 % of the spread for the paper case, and naive > 10 x predictive everywhere.
"""
from __future__ import annotations

import pytest

from harness import fidelity
from scenario import fidelity_scenario

pytestmark = pytest.mark.sil

NAIVE_MIN_ABS = 0.10      # paper case only
MIN_RATIO = 10.0


@pytest.mark.parametrize("observer", ["paper", "local"])
@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("scenario_name", ["paper2", "weighted4"])
def test_naive_much_worse_than_predictive(scenario_name, numeric, observer, sil, metric):
    pred_scn = fidelity_scenario(scenario_name, observer, 10000.0, "predictive")
    naive_scn = fidelity_scenario(scenario_name, observer, 10000.0, "naive")
    f_pred = fidelity(pred_scn, sil.run(pred_scn, numeric=numeric))
    f_naive = fidelity(naive_scn, sil.run(naive_scn, numeric=numeric))
    ratio = f_naive.value / max(f_pred.value, 1e-12)
    metric("naive_fidelity_pct", 100 * f_naive.value, "%",
           f"(max dev {f_naive.max_dev_m * 1e3:.3f} mm)")
    metric("predictive_fidelity_pct", 100 * f_pred.value, "%",
           f"(max dev {f_pred.max_dev_m * 1e3:.4f} mm)")
    metric("naive_over_predictive", ratio)
    assert ratio > MIN_RATIO, f"naive/predictive = {ratio:.1f}, expected > {MIN_RATIO}"
    if scenario_name == "paper2":
        assert f_naive.value > NAIVE_MIN_ABS, (
            f"naive fidelity {100 * f_naive.value:.2f} % is not > {100 * NAIVE_MIN_ABS:.0f} %: "
            f"is 'naive' really computing u from x(t_k)?")
