"""A leader with a reference trajectory and followers (docs/core.md "Leader and followers").

- The loop's eigenvalues: on the leader3 graph (a DAG, nodes in topological order) M is block
  lower triangular, so its spectrum is eig(Abar) for the leader and eig(Abar + c d_i Bc Kv) for
  each follower i (d_i its in-degree): checked against numpy on the whole 12-state matrix.
- The oracle itself: its steady sine response equals the closed-form frequency response of
  eps' = M eps + (b - 1 (x) Bc) r'''.
- SIL against the exact oracle (tests/py/leader_oracle.py), both numeric builds, sine and
  trapezoid, and each follower's steady tracking error under its bound.

The bound. The field bus carries a neighbour's state in fixed formats (firmware/proto/
mehas_proto.toml, STATE: z1 Q19, z2 Q13, z3 Q8, read from there) once per consensus period, and
the core extrapolates it over its age (z1 + tau z2 + tau^2/2 z3, ...; tau <= 1.1 ms here). So a
neighbour's state as a follower uses it is off by at most
    e = the wire's half LSBs (carried through the extrapolation) + [tau^3/6, tau^2/2, tau] J,
J the neighbour's largest |jerk| (z3') over the message's age, taken from the oracle per 1 ms bin.
A follower applies Kp to its state minus its in-neighbours' weighted mean (weights summing to 1)
and c Kv to sum_j a_ij (z_j - z_i), so its v is off by at most
    q_i(t) = |Kp| . max_j e_j(t) + c sum_j a_ij |Kv| . e_j(t).
For the linear loop the resulting error in x1_i is at most sum_j (|h_ij| * q_j)(t), h_ij the
impulse response from follower j's v to x1_i (a convolution on a 1 ms grid, each bin taking the
larger end of |h|). The SIL-vs-oracle deviation in each 1 ms bin is held to that bound + 1 %
(float) / 1.5 % (fixed) of the initial spread (the sampled loop's own deviation, the bound of
tests/py/test_sil_oracle.py), and each follower's steady tracking error over the last 2 s to
    the linear model's steady amplitude + the bound's largest value there + 1 % of the spread.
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
from mehas_supervisor import protocol

pytestmark = pytest.mark.sil

BOUND = {"float": 0.01, "fixed": 0.015}
# z1, z2, z3 on the field bus: the STATE frame's wire formats, from the protocol table
_STATE_SIGNALS = {s["name"]: s for s in next(f for f in protocol.SPEC["frame"] if f["name"] == "STATE")["signal"]}
WIRE_LSB = [2.0 ** -_STATE_SIGNALS[z]["q"] for z in ("z1", "z2", "z3")]


def _wire_bound(orc: LeaderOracle, scn, res) -> tuple[np.ndarray, np.ndarray]:
    """Per follower and 1 ms bin, a bound on |x1_i| error from what the field bus does to the
    neighbour states: the wire quantization and the core's extrapolation over the message age.
    Returns (bin start times [s], bound [bins, n])."""
    ctl = resolved_control(scn)
    T = 1.0 / ctl["rate_hz"]
    tau = 1.1 / ctl["consensus_rate_hz"]                 # message age bound [s] (+ T/2 of the core)
    lsb = np.array(WIRE_LSB)
    quant = np.array([lsb[0] / 2 + tau * lsb[1] / 2 + tau ** 2 / 2 * lsb[2] / 2,
                      lsb[1] / 2 + tau * lsb[2] / 2, lsb[2] / 2])
    # the extrapolation z1 + tau z2 + tau^2/2 z3 (and z2 + tau z3, z3) misses the jerk's terms:
    # at most tau^3/6 J, tau^2/2 J, tau J, J the neighbour's largest |z3'| over the message's age
    jerk = np.abs(np.diff(res.z[:, :, 2], axis=0)) / T    # (K-1, n), from the oracle
    per = int(round(1e-3 / T))
    nb = jerk.shape[0] // per
    jb = jerk[:nb * per].reshape(nb, per, orc.n).max(axis=1)
    J = np.maximum.reduce([jb, np.vstack([jb[:1], jb[:-1]]), np.vstack([jb[:2], jb[:-2]])])  # 3 bins back
    err = quant[None, None, :] + J[:, :, None] * np.array([tau ** 3 / 6, tau ** 2 / 2, tau])  # (nb, n, 3)
    q = np.zeros((nb, orc.n))
    for i in range(orc.n):
        nbrs = np.flatnonzero(orc.adj[i])
        if i == orc.leader or nbrs.size == 0:
            continue
        # Kp acts on zeta_i - (the in-neighbours' weighted mean: weights sum to 1), the consensus
        # term on sum_j a_ij (z_j - z_i)
        q[:, i] = (err[:, nbrs, :].max(axis=1) @ np.abs(orc.kp)
                   + orc.c * (orc.adj[i, nbrs][None, :, None] * err[:, nbrs, :]).sum(axis=1) @ np.abs(orc.kv))
    # |x1 error of i| <= sum_j int |h_ij(s)| q_j(t - s) ds, h_ij: follower j's v -> x1_i
    dt = 1e-3
    phi = scipy.linalg.expm(orc.M * dt)
    B = np.kron(np.eye(orc.n), BC)
    C = np.kron(np.eye(orc.n), np.array([[1.0, 0.0, 0.0]]))
    H = np.empty((nb, orc.n, orc.n))
    X = B.copy()
    for k in range(nb):
        H0 = np.abs(C @ X)
        X = phi @ X
        H[k] = np.maximum(H0, np.abs(C @ X))             # the larger end of the bin
    bound = np.zeros((nb, orc.n))
    for i in range(orc.n):
        for j in range(orc.n):
            if q[:, j].any():
                bound[:, i] += np.convolve(H[:, i, j], q[:, j])[:nb] * dt
    return np.arange(nb) * 1e-3, bound


def _per_bin_max(t: np.ndarray, v: np.ndarray, nb: int) -> np.ndarray:
    """max of v (K, n) over each 1 ms bin [m ms, (m + 1) ms]."""
    per = int(round(1e-3 / (t[1] - t[0])))
    return np.maximum(v[:nb * per].reshape(nb, per, -1).max(axis=1), v[per:(nb + 1) * per:per][:nb])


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
    tb, wb = _wire_bound(orc, scn, res)
    nb = min(tb.size, (K - 1) // int(round(1e-3 * float(scn["control"]["rate_hz"]))))   # whole bins of SIL's run
    tb, wb = tb[:nb], wb[:nb]
    dev = _per_bin_max(t, np.abs(x1 - res.x1[:K]), nb)
    allow = wb + BOUND[numeric] * spread
    for i in range(orc.n):
        k = int(np.argmax(dev[:, i] / allow[:, i]))
        metric(f"{name}/{numeric} node {i} |SIL - oracle|", dev[:, i].max() * 1e3, "mm",
               f"(bound {1e3 * allow[:, i].max():.3f} mm at most; closest at t = {tb[k]:.3f} s: "
               f"{1e3 * dev[k, i]:.3f} of {1e3 * allow[k, i]:.3f} mm)")
    assert np.all(dev <= allow), [(i, float(tb[np.argmax(dev[:, i] / allow[:, i])])) for i in range(orc.n)]
    # steady tracking: the last 2 s (the transient has decayed by e^-16 at t = 4 s)
    r = res.ref[:K, 0]
    last = t >= t[-1] - 2.0
    err = np.abs(x1[last] - r[last, None]).max(axis=0)
    model = np.abs(res.x1[:K][last] - r[last, None]).max(axis=0)
    bound = model + wb[tb >= t[-1] - 2.0].max(axis=0) + 0.01 * spread
    for i in range(orc.n):
        metric(f"{name}/{numeric} node {i} steady |x1 - r|", err[i] * 1e3, "mm",
               f"(model {model[i] * 1e3:.3f} mm, bound {bound[i] * 1e3:.3f} mm)")
    assert np.all(err <= bound), (err, bound)
    # the leader hears nobody: its bound is the model's (0 for the sine, whose jerk is fed forward;
    # the trapezoid's corners are not) + the sampled loop's 1 %
    assert err[orc.leader] <= model[orc.leader] + 0.01 * spread
