"""Validates the exact linear oracle (oracle.py) against an independent continuous-time
reference (reference.py: the nonlinear plant of paper eq. 1 under the continuous
feedback-linearizing controller, eq. 13 and the observers, integrated by solve_ivp with
rtol 1e-10).  Needs no C binary.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import scipy.linalg
import tomllib as tomli  # standard library since Python 3.11

from oracle import AC, BC, LinearOracle, assert_oracle_valid, oracle_trajectory, x_to_z, z_to_x
from reference import NonlinearReference
from scenario import (KP1, KP3, KP_POLES, KP_SETS, PAPER_P, PAPER_X0, kp_from_poles, lambda2,
                      laplacian, paper_scenario, resolved_control, to_toml, weighted4_scenario)

T_END = 3.0
T_GRID = np.linspace(0.0, T_END, 3001)      # 1 ms grid
TOL = 1e-6                                  # ~1e-6 relative to the initial spread

CASES = {
    "paper2_Kp1": lambda obs: paper_scenario(observer=obs),
    "paper2_Kp3": lambda obs: paper_scenario(observer=obs, Kp=KP3),
    "weighted4_Kp1": lambda obs: weighted4_scenario(observer=obs),
}


def reference_for(scn, **overrides):
    ctl = resolved_control(scn)
    plant = scn["plant"]
    kw = dict(theta=plant["theta"], ps=plant["supply_pressure_Pa"], ap=plant["piston_area_m2"],
              adjacency=scn["topology"]["adjacency"], Kp=ctl["Kp"], P=ctl["P"], c=ctl["c"],
              observer=ctl["observer"], Qd=ctl["Qd"], Md=ctl["Md"],
              local_gain=ctl["local_observer_gain_per_s"])
    kw.update(overrides)
    return NonlinearReference(**kw)


def spread(scn):
    x1 = [r[0] for r in scn["initial"]["x"]]
    return max(x1) - min(x1)


_REF_CACHE: dict = {}


def reference_run(case, obs):
    key = (case, obs)
    if key not in _REF_CACHE:
        scn = CASES[case](obs)
        _REF_CACHE[key] = (scn, reference_for(scn).simulate(scn["initial"]["x"], T_GRID))
    return _REF_CACHE[key]


@pytest.mark.parametrize("observer", ["paper", "local", "none"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_oracle_matches_nonlinear_reference(case, observer, metric):
    scn, ref = reference_run(case, observer)
    orc = LinearOracle.from_scenario(scn)
    o = orc.simulate(scn["initial"]["x"], T_GRID)
    assert_oracle_valid(scn, o)          # no saturation / stops: the oracle claims exactness
    sp = spread(scn)
    e_x1 = np.abs(o.x[:, :, 0] - ref.x[:, :, 0]).max() / sp
    e_x2 = np.abs(o.x[:, :, 1] - ref.x[:, :, 1]).max() / np.abs(ref.x[:, :, 1]).max()
    e_x3 = np.abs(o.x[:, :, 2] - ref.x[:, :, 2]).max() / np.abs(ref.x[:, :, 2]).max()
    plant = scn["plant"]
    u_orc = orc.valve_input(o, plant["supply_pressure_Pa"], plant["piston_area_m2"])
    e_u = np.abs(u_orc - ref.u).max() / np.abs(ref.u).max()
    metric("x1_err_rel_spread", float(e_x1))
    metric("x3_err_rel", float(e_x3))
    assert e_x1 < TOL, f"x1 oracle vs nonlinear reference: {e_x1:.3e} of the spread"
    assert e_x2 < TOL, f"x2: {e_x2:.3e}"
    assert e_x3 < TOL, f"x3: {e_x3:.3e}"
    assert e_u < TOL, f"valve input: {e_u:.3e}"
    if observer == "paper":
        e_d = np.abs(o.dhat - ref.dhat).max() / np.abs(ref.dhat).max()
        metric("dhat_err_rel", float(e_d))
        assert np.abs(ref.dhat).max() > 1e-3, "paper observer should be excited by consensus error"
        assert e_d < TOL, f"dhat: {e_d:.3e}"
    else:
        # F_L = 0: the local observer's estimate stays at zero (the oracle drops that block)
        assert np.abs(ref.dhat).max() < 1e-9
        assert np.all(o.dhat == 0.0)


def _deviation(scn, ref, **oracle_overrides):
    ctl = resolved_control(scn)
    kw = dict(theta=scn["plant"]["theta"], adjacency=scn["topology"]["adjacency"], Kp=ctl["Kp"],
              P=ctl["P"], c=ctl["c"], observer=ctl["observer"], Qd=ctl["Qd"], Md=ctl["Md"])
    kw.update(oracle_overrides)
    o = LinearOracle(**kw).simulate(scn["initial"]["x"], T_GRID)
    return np.abs(o.x[:, :, 0] - ref.x[:, :, 0]).max() / spread(scn)


@pytest.mark.parametrize("mutation", ["c+5%", "Kp3rd+1", "Qd+10%", "Md+10%", "no_observer",
                                      "P_instead_of_Pinv", "unweighted_graph"])
def test_comparison_detects_wrong_oracle(mutation, metric):
    """The agreement above is not vacuous: small changes to the oracle's parameters move it
    far outside the tolerance (at least 100x; the agreement itself is ~1e-9)."""
    case = "weighted4_Kp1" if mutation == "unweighted_graph" else "paper2_Kp1"
    scn, ref = reference_run(case, "paper")
    ctl = resolved_control(scn)
    if mutation == "c+5%":
        kw = {"c": ctl["c"] * 1.05}
    elif mutation == "Kp3rd+1":
        kw = {"Kp": [ctl["Kp"][0], ctl["Kp"][1], ctl["Kp"][2] + 1.0]}
    elif mutation == "Qd+10%":
        kw = {"Qd": [q * 1.1 for q in ctl["Qd"]]}
    elif mutation == "Md+10%":
        kw = {"Md": [m * 1.1 for m in ctl["Md"]]}
    elif mutation == "no_observer":
        kw = {"observer": "none"}
    elif mutation == "P_instead_of_Pinv":
        # a plausible slip: Kv = -Bc^T P instead of -Bc^T P^-1
        kw = {"P": np.linalg.inv(ctl["P"])}
    else:
        a = (np.asarray(scn["topology"]["adjacency"]) > 0).astype(float)
        kw = {"adjacency": a}
    dev = _deviation(scn, ref, **kw)
    metric("x1_dev_rel_spread", float(dev))
    assert dev > 100 * TOL, f"{mutation}: deviation only {dev:.3e}"


@pytest.mark.parametrize("case,observer", [("paper2_Kp1", "paper"), ("weighted4_Kp1", "none"),
                                           ("weighted4_Kp1", "local")])
def test_average_follows_abar(case, observer):
    """Undirected graph: 1^T L = 0, so the node average obeys zbar' = Abar zbar (for the
    paper observer this holds when all q_i and m_i are equal, as in the paper's case)."""
    scn = CASES[case](observer)
    o = oracle_trajectory(scn, T_GRID)
    z0bar = x_to_z(np.asarray(scn["initial"]["x"]), scn["plant"]["theta"]).mean(axis=0)
    abar = AC + BC @ np.asarray([resolved_control(scn)["Kp"]])
    pred = np.array([scipy.linalg.expm(abar * t) @ z0bar for t in T_GRID[::50]])
    got = o.z[::50].mean(axis=1)
    scale = np.abs(pred).max(axis=0)
    assert np.all(np.abs(got - pred).max(axis=0) <= 1e-9 * scale)


@pytest.mark.parametrize("observer", ["paper", "local", "none"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_closed_loop_stable_and_reaches_consensus(case, observer):
    scn = CASES[case](observer)
    orc = LinearOracle.from_scenario(scn)
    assert orc.eigenvalues().real.max() < 0
    o = orc.simulate(scn["initial"]["x"], [0.0, 3.0])
    x1 = o.x[:, :, 0]
    assert (x1[-1].max() - x1[-1].min()) < 1e-3 * (x1[0].max() - x1[0].min())


def test_uniform_stepping_equals_per_time_expm():
    scn = weighted4_scenario(observer="paper")
    orc = LinearOracle.from_scenario(scn)
    t_uni = np.arange(0, 20001) * 1e-4
    a = orc.simulate(scn["initial"]["x"], t_uni)
    sel = np.array([0, 1, 7, 499, 500, 501, 1234, 9999, 15000, 20000])
    t_non = t_uni[sel]                     # a non-uniform grid: per-time expm path
    b = orc.simulate(scn["initial"]["x"], t_non)
    scale = np.abs(a.x).max(axis=(0, 1))
    assert np.all(np.abs(a.x[sel] - b.x).max(axis=(0, 1)) <= 1e-11 * scale)
    # starting the grid later than t0 is handled as well
    c = orc.simulate(scn["initial"]["x"], t_uni[1000:])
    assert np.all(np.abs(c.x - a.x[1000:]).max(axis=(0, 1)) <= 1e-11 * scale)


def test_coordinate_transform_roundtrip():
    th = paper_scenario()["plant"]["theta"]
    x = np.array(PAPER_X0)
    z = x_to_z(x, th)
    assert z[0, 2] == pytest.approx(34.5)                # docs/sources.md §1: z3(0) = 34.5 m/s^2
    assert np.allclose(z_to_x(z, th), x, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("name", sorted(KP_SETS))
def test_kp_from_poles_paper_sets(name):
    assert kp_from_poles(KP_POLES[name]) == pytest.approx(KP_SETS[name], rel=1e-12)
    abar = AC + BC @ np.asarray([KP_SETS[name]])
    assert sorted(np.linalg.eigvals(abar).real) == pytest.approx(sorted(KP_POLES[name]), rel=1e-6)


@pytest.mark.parametrize("kp", [[-1200, -395, -36], [-4400, -860, -52], [-6000, -1150, -65]])
def test_experimental_kp_sets_have_real_stable_poles(kp):
    """Notes section 1: all five of the paper's Kp sets are -(a0, a1, a2) of a polynomial with
    real negative roots."""
    roots = np.roots([1.0, -kp[2], -kp[1], -kp[0]])
    assert np.all(np.abs(roots.imag) < 1e-9) and np.all(roots.real < 0)
    assert kp_from_poles(roots.real) == pytest.approx(kp, rel=1e-9)


def test_laplacian_and_lambda2():
    assert laplacian([[0, 1], [1, 0]]).tolist() == [[1, -1], [-1, 1]]   # not the paper's misprint
    assert lambda2([[0, 1], [1, 0]]) == pytest.approx(2.0)
    k4 = np.ones((4, 4)) - np.eye(4)
    assert lambda2(k4) == pytest.approx(4.0)
    path3 = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    assert lambda2(path3) == pytest.approx(1.0)
    w = weighted4_scenario()["topology"]["adjacency"]
    L = laplacian(w)
    assert np.allclose(L.sum(axis=1), 0) and np.allclose(L, L.T)
    assert lambda2(w) > 0.1


def test_resolved_defaults():
    scn = weighted4_scenario()
    del scn["control"]["Qd"], scn["control"]["Md"], scn["control"]["observer"]
    ctl = resolved_control(scn)
    assert ctl["c"] == pytest.approx(1.0 / lambda2(scn["topology"]["adjacency"]))
    assert ctl["Qd"] == [10.0] * 4 and ctl["Md"] == [4.0] * 4 and ctl["observer"] == "local"
    assert ctl["consensus_rate_hz"] == ctl["rate_hz"]
    scn["control"].pop("Kp")
    scn["control"]["poles"] = list(KP_POLES["Kp1"])
    assert resolved_control(scn)["Kp"] == pytest.approx(KP1)


def test_toml_writer_roundtrip():
    scn = paper_scenario(load=True, consensus_rate_hz=1000.0)
    scn["control"]["note"] = 'quote " backslash \\ tab \t'
    scn["control"]["substeps_like_int"] = 4
    scn["control"]["flag"] = True
    scn["plant"]["weird"] = [float("nan"), float("inf"), -float("inf"), 1e-300, 5.63e5]
    back = tomli.loads(to_toml(scn))
    weird = back["plant"].pop("weird")
    assert math.isnan(weird[0]) and weird[1] == math.inf and weird[2] == -math.inf
    assert weird[3] == 1e-300 and weird[4] == 5.63e5
    expect = copy.deepcopy(scn)
    expect["plant"].pop("weird")
    assert back == expect
    assert isinstance(back["control"]["substeps_like_int"], int)
    assert isinstance(back["control"]["rate_hz"], float)


@pytest.mark.parametrize("case", sorted(CASES))
def test_oracle_scenarios_stay_in_exact_region(case, metric):
    """The SIL fidelity tests rely on these scenarios never saturating the valve, touching
    the end stops or the pressure bound (where the oracle would stop being exact)."""
    for obs in ("paper", "local"):
        scn = CASES[case](obs)
        o = oracle_trajectory(scn, np.linspace(0, T_END, 30001))
        rep = assert_oracle_valid(scn, o)
        metric(f"{obs}_max_abs_u_V", rep["max_abs_u_V"], "V")
        metric(f"{obs}_x1_range_mm", f"[{rep['x1_min_m']*1e3:.1f}, {rep['x1_max_m']*1e3:.1f}]")


def test_paper_P_is_spd():
    assert np.allclose(np.asarray(PAPER_P), np.asarray(PAPER_P).T)
    assert np.linalg.eigvalsh(np.asarray(PAPER_P)).min() > 0
