"""supervisor/mehas_supervisor/consensus_theory.py against closed forms, the exact oracle and a
direct simulation: the spanning-tree test, the directed-graph stability decomposition and the
delay margin of the pseudospectral method."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from harness import REPO_ROOT
from oracle import LinearOracle

sys.path.insert(0, str(REPO_ROOT / "supervisor"))

from mehas_supervisor import consensus_theory as T  # noqa: E402

KP1 = [-600.0, -250.0, -29.0]
P_SIM = np.array([[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]])
KV = (-(T.BC.T @ np.linalg.inv(P_SIM))).ravel()
THETA = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
RING4 = [[0, 1.0, 0.8, 2.0], [1.0, 0, 0.5, 0], [0.8, 0.5, 0, 1.0], [2.0, 0, 1.0, 0]]
CHAIN4 = [[0, 0, 0, 0], [1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]]       # 0 -> 1 -> 2 -> 3
DRING4 = [[0, 0, 0, 1.0], [1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]]     # 3 -> 0 -> 1 -> 2 -> 3
TWO_ROOTS = [[0, 0, 0], [0, 0, 0], [1.0, 1.0, 0]]                                # 0 -> 2 <- 1


def test_spanning_tree_roots():
    assert T.spanning_tree_roots(CHAIN4) == [0]
    assert T.spanning_tree_roots(DRING4) == [0, 1, 2, 3]
    assert T.spanning_tree_roots(RING4) == [0, 1, 2, 3]
    assert T.spanning_tree_roots(TWO_ROOTS) == []
    # a spanning tree <=> exactly one zero eigenvalue of L (Ren & Beard 2005, Lemma 3.1)
    for adj in (CHAIN4, DRING4, RING4, TWO_ROOTS):
        zeros = int(np.sum(np.abs(np.linalg.eigvals(T.laplacian(adj))) < 1e-9))
        assert (zeros == 1) == bool(T.spanning_tree_roots(adj))


def test_bad_adjacency_is_rejected():
    for bad in ([[0, -1], [1, 0]], [[1, 0], [0, 0]], [[0, 1, 0]], [[0, float("nan")], [1, 0]]):
        with pytest.raises(ValueError):
            T.laplacian(bad)


@pytest.mark.parametrize("adj", [RING4, CHAIN4, DRING4], ids=["ring4", "chain4", "dring4"])
def test_directed_decomposition_equals_full_spectrum(adj):
    """Fax & Murray: the union over lambda_k(L) of eig(Abar + c lambda_k Bc Kv) is the spectrum of
    the whole loop; the rightmost of each equals the full matrix's rightmost."""
    c = 0.7
    modes = T.directed_stability(adj, KP1, KV, c)
    M0, M1 = T.delayed_loop(adj, KP1, KV, c)
    full = np.linalg.eigvals(M0 + M1(0.0))
    assert max(m.abscissa for m in modes) == pytest.approx(float(np.max(full.real)), rel=1e-9, abs=1e-9)
    union = np.concatenate([np.linalg.eigvals(T.abar(KP1) + c * m.laplacian_eig * (T.BC @ KV[None, :]))
                            for m in modes])
    # The chain's L has a 3x3 Jordan block at 1: eigvals of the full (defective) matrix are then
    # only good to ~eps^(1/3) ~ 1e-5, hence the tolerance.
    assert np.allclose(np.sort_complex(union), np.sort_complex(full), rtol=0, atol=1e-4)


def test_undelayed_loop_is_the_oracle():
    """tau = 0: M0 + M1 is the oracle's closed loop (observer "local", d_hat = 0)."""
    c = 1.0 / np.sort(np.linalg.eigvalsh(T.laplacian(RING4)))[1]
    orc = LinearOracle(THETA, RING4, KP1, P_SIM, c, observer="local")
    M0, M1 = T.delayed_loop(RING4, KP1, KV, c)
    assert np.allclose(M0 + M1(0.0), orc.M, rtol=0, atol=1e-12)
    assert T.spectral_abscissa(M0, M1, 0.0) == pytest.approx(float(np.max(orc.eigenvalues().real)))


def test_margin_closed_forms():
    """x' = -b x(t) - a x(t - tau), a > |b|: tau* = acos(-b/a) / sqrt(a^2 - b^2) (b = 0: pi / 2a)."""
    for a, b in ((2.0, 0.0), (2.0, 1.0), (5.0, -3.0), (1.0, 0.9)):
        want = math.acos(-b / a) / math.sqrt(a * a - b * b)
        got = T.delay_margin(np.array([[-b]]), np.array([[-a]]), 10.0 * want)
        assert got == pytest.approx(want, rel=2e-5), (a, b)
    # |a| <= b: stable for every delay
    assert T.delay_margin(np.array([[-2.0]]), np.array([[1.5]]), 100.0) is None


def test_roots_converge_in_the_discretization():
    M0, M1 = T.delayed_loop(RING4, KP1, KV, 0.55, extrapolate=True)
    ref = T.dde_roots(M0, M1, 0.5, n_cheb=48)[0]
    got = T.dde_roots(M0, M1, 0.5)[0]
    assert abs(got - ref) <= 1e-8 * abs(ref)


def test_margin_against_direct_simulation():
    """At 0.85x the predicted margin a direct simulation decays; at 1.15x it grows."""
    c = 1.0 / np.sort(np.linalg.eigvalsh(T.laplacian(RING4)))[1]
    M0, M1 = T.delayed_loop(RING4, KP1, KV, c, extrapolate=True)
    tau = T.delay_margin(M0, M1, 5.0)
    assert tau is not None
    x0 = np.tile([0.03, 0.0, 0.0], 4) * np.array([1, 1, 1, 0.3, 0.3, 0.3, -0.3, -0.3, -0.3, -1, -1, -1])
    below = T.simulate_dde(M0, M1, 0.85 * tau, x0, 60 * tau)
    above = T.simulate_dde(M0, M1, 1.15 * tau, x0, 60 * tau)
    assert below[-1] < 0.5 * below[10]
    assert above[-1] > 2.0 * above[10]
