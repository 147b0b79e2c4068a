"""Directed graphs (issue 13, part 2): the loader's directed rules, and SIL against the exact
oracle on the directed chain and ring of scenarios/ (both numeric builds).

The oracle (tests/py/oracle.py) builds L = D - A from the rows (node i hears node j with a_ij), so
it is the directed closed loop zeta' = (I (x) Abar + L (x) c Bc Kv) zeta as it stands (observer
"local": dhat = 0 with F_L = 0). Bounds: the same as tests/py/test_sil_oracle.py (1 % float,
1.5 % fixed of the initial spread), for the same sampled-loop reasons.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from harness import fidelity
from scenario import min_re_nonzero, scenario_file

from mehas_supervisor import consensus_theory as CT
from mehas_supervisor import scenario as S

pytestmark = pytest.mark.sil

BOUND = {"float": 0.01, "fixed": 0.015}
DIRECTED = ["chain4_directed", "ring4_directed"]


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("name", DIRECTED)
def test_directed_sil_matches_oracle(name, numeric, sil, metric):
    scn = scenario_file(name)
    run = sil.run(scn, numeric=numeric)
    f = fidelity(scn, run)
    metric(f"{name}/{numeric} fidelity", 100 * f.value, "%",
           f"(max dev {f.max_dev_m * 1e3:.4f} mm, node {f.worst_node}, t={f.worst_t:.4f} s)")
    assert f.value <= BOUND[numeric]


def test_directed_chain_root_hears_nobody(sil):
    """Node 0 of the chain has no in-neighbours: its trajectory must not depend on the others'
    initial states (change them; node 0's column stays bit for bit the same)."""
    a = scenario_file("chain4_directed")
    b = copy.deepcopy(a)
    b["initial"]["x"][3] = [0.05, 0.0, 0.0]
    b["run"]["duration_s"] = a["run"]["duration_s"] = 0.5
    ra, rb = sil.run(a, numeric="fixed"), sil.run(b, numeric="fixed")
    assert np.array_equal(ra.x[:, 0, :], rb.x[:, 0, :])
    assert not np.array_equal(ra.x[:, 2, :], rb.x[:, 3, :])


def _random_directed(rng, n):
    """A random weighted digraph with a spanning tree: a random tree grown from a random root,
    plus random extra edges."""
    a = np.zeros((n, n))
    order = rng.permutation(n)
    for k in range(1, n):
        parent = order[rng.integers(0, k)]
        a[order[k], parent] = rng.uniform(0.2, 3.0)
    extra = rng.random((n, n)) < 0.25
    a[extra] = np.maximum(a[extra], rng.uniform(0.2, 3.0, size=int(extra.sum())))
    np.fill_diagonal(a, 0.0)
    return a


@pytest.mark.parametrize("n", [2, 3, 5, 8, 16, 33])
def test_loader_directed_eigenvalues_match_numpy(n, metric):
    """The loader's Hessenberg-QR min Re lambda_k (c = 1/that) and roots against numpy."""
    rng = np.random.default_rng(1000 + n)
    worst = 0.0
    for trial in range(4):
        adj = _random_directed(rng, n)
        scn = scenario_file("ring4_directed")
        scn["topology"]["adjacency"] = adj.tolist()
        scn["initial"]["x"] = [[0.01 * (i % 3), 0.0, 0.0] for i in range(n)]
        res = S.check_text(S.to_toml(scn), f"random{n}_{trial}")
        ref = min_re_nonzero(adj)
        assert res["directed"] is True
        assert res["lambda2"] == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert res["c"] == pytest.approx(1.0 / ref, rel=1e-9)
        assert res["spanning_tree_roots"] == CT.spanning_tree_roots(adj)
        worst = max(worst, abs(res["lambda2"] - ref) / ref)
    metric(f"n={n} min Re lambda rel err", worst)


def test_undirected_output_keeps_lambda2():
    """directed absent or false: lambda2 is the symmetric one (Jacobi) as before."""
    scn = scenario_file("ring4_weighted")
    res = S.check_text(S.to_toml(scn), "ring4")
    assert res["directed"] is False
    lap = np.diag(np.sum(scn["topology"]["adjacency"], axis=1)) - np.asarray(scn["topology"]["adjacency"])
    assert res["lambda2"] == pytest.approx(np.sort(np.linalg.eigvalsh(lap))[1], rel=1e-12)
