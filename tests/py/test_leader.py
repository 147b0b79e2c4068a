"""A leader with a reference trajectory and followers (docs/core.md "Leader and followers").

- The loop's eigenvalues: on the leader3 graph (a DAG, nodes in topological order) M is block
  lower triangular, so its spectrum is eig(Abar) for the leader and eig(Abar + c d_i Bc Kv) for
  each follower i (d_i its in-degree): checked against numpy on the whole 12-state matrix.
- The oracle itself: its steady sine response equals the closed-form frequency response of
  eps' = M eps + (b - 1 (x) Bc) r'''.
- SIL against the exact oracle (tests/py/leader_oracle.py), both numeric builds, sine and
  trapezoid, and each follower's steady tracking error under its bound.

The bound. The field bus carries a neighbour's state in fixed formats (firmware/proto/
mehas_proto.toml: z1 Q20, z2 Q13, z3 Q3, i.e. 0.125 m/s^2 per LSB), and a follower applies Kp to
its neighbours' states, so each follower's v carries an error of at most
    q_v = sum_k |Kp_k| lsb_k / 2 + c sum_k |Kv_k| lsb_k / 2 (its neighbours' weights sum to 1 in the mean;
          the consensus term's weights sum to d_i)
plus the extrapolation of the quantized z3 over the message age (z1, z2 errors tau lsb3/2 and
tau^2/2 lsb3/2, tau <= 1.1 ms here). For the linear loop the resulting error in x1_i is at most
sum_j ||h_ij||_1 q_v,j, h_ij the impulse response from follower j's v to x1_i (integrated here
over 30 s, 12 e-folds of the slowest pole, on a 1 ms grid). The test's bound per follower is
    the linear model's steady amplitude + that L1 bound + 1 % of the initial spread
(the last term: the sampled loop's own deviation, the bound of tests/py/test_sil_oracle.py).
The SIL-vs-oracle deviation is held to the same L1 bound + 1 % (float) / 1.5 % (fixed) of the
initial spread.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from leader_oracle import LeaderOracle
from oracle import AC, BC
from scenario import resolved_control, scenario_file

from mehas_supervisor import consensus_theory as CT

pytestmark = pytest.mark.sil

BOUND = {"float": 0.01, "fixed": 0.015}
WIRE_LSB = [2.0 ** -20, 2.0 ** -13, 2.0 ** -3]   # z1, z2, z3 on the field bus (mehas_proto.toml)


def _quant_l1_bound(orc: LeaderOracle, scn) -> np.ndarray:
    """Per node, the bound on |x1_i| error from the wire quantization of the neighbour states."""
    ctl = resolved_control(scn)
    tau = 1.1 * ctl["rate_hz"] / ctl["consensus_rate_hz"] / ctl["rate_hz"]   # message age bound [s]
    lsb = np.array(WIRE_LSB)
    err = np.array([lsb[0] / 2 + tau * lsb[1] / 2 + tau ** 2 / 2 * lsb[2] / 2,
                    lsb[1] / 2 + tau * lsb[2] / 2, lsb[2] / 2])
    n = orc.n
    d = orc.adj.sum(axis=1)
    qv = np.array([0.0 if i == orc.leader else float(np.abs(orc.kp) @ err + orc.c * d[i] * np.abs(orc.kv) @ err)
                   for i in range(n)])
    dt, horizon = 1e-3, 30.0
    phi = scipy.linalg.expm(orc.M * dt)
    B = np.kron(np.eye(n), BC)                      # (3n, n): follower j's v
    C = np.kron(np.eye(n), np.array([[1.0, 0.0, 0.0]]))
    X = B.copy()
    l1 = np.zeros((n, n))
    for _ in range(int(horizon / dt)):             # trapezoid rule on |C expm(M t) B|
        y0 = np.abs(C @ X)
        X = phi @ X
        l1 += 0.5 * (y0 + np.abs(C @ X)) * dt
    return l1 @ qv


def test_leader_loop_spectrum():
    scn = scenario_file("leader3_sine")
    orc = LeaderOracle(scn)
    ev = np.sort_complex(np.linalg.eigvals(orc.M))
    Abar = AC + BC @ orc.kp.reshape(1, 3)
    blocks = [np.linalg.eigvals(Abar)]
    d = orc.adj.sum(axis=1)
    for i in range(orc.n):
        if i != orc.leader:
            blocks.append(np.linalg.eigvals(Abar + orc.c * d[i] * BC @ orc.kv.reshape(1, 3)))
    ref = np.sort_complex(np.concatenate(blocks))
    assert np.allclose(ev, ref, atol=1e-8)
    assert CT.leader_follower_abscissa(orc.adj, orc.leader, orc.kp, orc.kv, orc.c) < 0.0


def test_leader_oracle_matches_frequency_response():
    scn = scenario_file("leader3_sine")
    orc = LeaderOracle(scn)
    res = orc.simulate(8.0)
    last = res.t >= 6.0                             # one 2 s period after 6 s (e^-24 of the transient)
    got = np.abs(res.x1[last] - res.ref[last, 0:1]).max(axis=0)
    assert np.allclose(got, orc.steady_error_amplitude(), rtol=2e-3, atol=1e-7)


def _sil_x1(sil, scn, numeric):
    run = sil.run(scn, numeric=numeric)
    return run.t, run.x1


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("name", ["leader3_sine", "leader3_trapezoid"])
def test_leader_sil_matches_oracle_and_tracks(name, numeric, sil, metric):
    scn = scenario_file(name)
    orc = LeaderOracle(scn)
    t, x1 = _sil_x1(sil, scn, numeric)
    res = orc.simulate(float(scn["run"]["duration_s"]))
    K = t.size
    assert np.allclose(t, res.t[:K], atol=1e-9)
    spread = float(np.ptp(np.asarray(scn["initial"]["x"])[:, 0]))
    qb = _quant_l1_bound(orc, scn)
    dev = np.abs(x1 - res.x1[:K]).max(axis=0)
    for i in range(orc.n):
        metric(f"{name}/{numeric} node {i} |SIL - oracle|", dev[i] * 1e3, "mm",
               f"(bound {1e3 * (qb[i] + BOUND[numeric] * spread):.3f} mm)")
    assert np.all(dev <= qb + BOUND[numeric] * spread)
    # steady tracking: the last 2 s (the transient has decayed by e^-16 at t = 4 s)
    r = res.ref[:K, 0]
    last = t >= t[-1] - 2.0
    err = np.abs(x1[last] - r[last, None]).max(axis=0)
    model = np.abs(res.x1[:K][last] - r[last, None]).max(axis=0)
    bound = model + qb + 0.01 * spread
    for i in range(orc.n):
        metric(f"{name}/{numeric} node {i} steady |x1 - r|", err[i] * 1e3, "mm",
               f"(model {model[i] * 1e3:.3f} mm, bound {bound[i] * 1e3:.3f} mm)")
    assert np.all(err <= bound), (err, bound)
    # the leader hears nobody: its bound is the model's (0 for the sine, whose jerk is fed forward;
    # the trapezoid's corners are not) + the sampled loop's 1 %
    assert err[orc.leader] <= model[orc.leader] + 0.01 * spread
