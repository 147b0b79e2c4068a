"""Consensus over directed graphs and with communication delays: the design checks of docs/design.md, "Directed graphs and delays".

Conventions (the core's): ``adj[i][j] = a_ij >= 0`` is the weight with which node ``i`` *hears*
node ``j``; information flows ``j -> i``. ``L = D - A`` with ``D = diag(sum_j a_ij)``. An
undirected graph is the symmetric case.

The linear closed loop of the nodes in the linearizing coordinates (docs/sources.md §2, observer
"local" or "none" so that ``dhat = 0`` with ``F_L = 0``), node ``i``:

    zeta_i' = Abar zeta_i + c Bc Kv sum_j a_ij (zeta_i(t) - zeta_j(t - tau_ij))

(``Kv = -Bc^T P^-1``: the consensus term pulls ``zeta_i`` towards what it last heard of its
neighbours; its own state is not delayed).

Three checks, each exact for this linear model:

1. **Spanning tree.** Consensus over a directed graph needs a node from which every other node
   can be reached along the edges ``j -> i`` (Ren & Beard, "Consensus seeking in multiagent
   systems under dynamically changing interaction topologies", IEEE TAC 50(5), 2005, Lemma 3.1:
   then ``L`` has exactly one zero eigenvalue). :func:`spanning_tree_roots` lists those roots.
2. **Stability without delay.** ``I (x) Abar + L (x) c Bc Kv`` has the eigenvalues of
   ``Abar + c lambda_k Bc Kv`` over every eigenvalue ``lambda_k`` of ``L``, complex for a directed
   graph (Fax & Murray, "Information flow and cooperative control of vehicle formations",
   IEEE TAC 49(9), 2004, Theorem 3: the formation is stable iff each of these N systems is).
   :func:`directed_stability` evaluates every one; it is necessary and sufficient, unlike the
   sufficient LMI bound ``c >= 1/min Re lambda_k``.
3. **Delay margin.** With a delay ``tau`` on every link the loop is the retarded system
   ``x' = M0 x(t) + M1 x(t - tau)``. Its rightmost characteristic roots are computed by the
   pseudospectral (Chebyshev) discretization of the infinitesimal generator (Breda, Maset &
   Vermiglio, "Pseudospectral differencing methods for characteristic roots of delay differential
   equations", SIAM J. Sci. Comput. 27(2), 2005), and the delay at which the rightmost root
   crosses the imaginary axis is found by a scan and bisection (:func:`delay_margin`).

The bench samples: the consensus term is held for a whole exchange period ``T_ex``, which on
average delays the neighbour data by ``T_ex / 2`` on top of the link delay; docs/design.md
states how measured and predicted margins compare.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence, Union

import numpy as np

#: The delayed-term matrix: fixed, or a function of the delay (extrapolated neighbours).
DelayedTerm = Union[np.ndarray, Callable[[float], np.ndarray]]

AC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
BC = np.array([[0.0], [0.0], [1.0]])

#: Chebyshev points of the generator discretization. 24 gives the rightmost roots of the bench's
#: loops (|s tau| up to ~30) to better than 1e-8 relative; tests/py/test_consensus_theory.py
#: checks the margins against closed forms and a direct simulation.
DEFAULT_CHEB_POINTS = 24


def _adjacency(adj: Sequence[Sequence[float]]) -> np.ndarray:
    a = np.asarray(adj, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
        raise ValueError(f"adjacency must be a square matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError("adjacency weights must be finite and >= 0")
    if np.any(np.diag(a) != 0.0):
        raise ValueError("adjacency diagonal must be 0")
    return a


def laplacian(adj: Sequence[Sequence[float]]) -> np.ndarray:
    """``L = D - A`` with ``D`` the in-degrees (row sums): node i hears j with weight a_ij."""
    a = _adjacency(adj)
    return np.diag(a.sum(axis=1)) - a


def spanning_tree_roots(adj: Sequence[Sequence[float]]) -> list[int]:
    """Nodes from which every node is reachable along ``j -> i`` (``a_ij > 0``); empty: no spanning tree."""
    a = _adjacency(adj)
    n = a.shape[0]
    hears = [[i for i in range(n) if a[i, j] > 0.0] for j in range(n)]   # j -> those that hear j
    roots = []
    for r in range(n):
        seen = [False] * n
        seen[r] = True
        stack = [r]
        while stack:                       # bounded: each node is pushed once
            j = stack.pop()
            for i in hears[j]:
                if not seen[i]:
                    seen[i] = True
                    stack.append(i)
        if all(seen):
            roots.append(r)
    return roots


def is_undirected(adj: Sequence[Sequence[float]]) -> bool:
    a = _adjacency(adj)
    return bool(np.array_equal(a, a.T))


def abar(kp: Sequence[float]) -> np.ndarray:
    return AC + BC @ np.asarray([kp], dtype=float)


@dataclass
class ModeStability:
    laplacian_eig: complex          # lambda_k of L
    abscissa: float                 # max Re eig(Abar + c lambda_k Bc Kv)


def directed_stability(adj: Sequence[Sequence[float]], kp: Sequence[float], kv: Sequence[float],
                       c: float) -> list[ModeStability]:
    """One entry per eigenvalue of ``L`` (ascending real part): Fax & Murray's decomposition."""
    lam = np.linalg.eigvals(laplacian(adj))
    lam = lam[np.argsort(lam.real, kind="stable")]
    A = abar(kp)
    BK = BC @ np.asarray([kv], dtype=float)
    out = []
    for l in lam:
        ev = np.linalg.eigvals(A + float(c) * complex(l) * BK)
        out.append(ModeStability(complex(l), float(np.max(ev.real))))
    return out


def chain_extrapolation(tau: float) -> np.ndarray:
    """``expm(Ac tau)``: the core's extrapolation of a neighbour's ``z`` over its age ``tau``
    (``z1 += tau z2 + tau^2/2 z3``, ``z2 += tau z3``; firmware/core/src/mehas_ctl.c)."""
    return np.array([[1.0, tau, 0.5 * tau * tau], [0.0, 1.0, tau], [0.0, 0.0, 1.0]])


def delayed_loop(adj: Sequence[Sequence[float]], kp: Sequence[float], kv: Sequence[float], c: float,
                 extrapolate: bool = False) -> tuple[np.ndarray, Callable[[float], np.ndarray]]:
    """``(M0, M1)`` of ``x' = M0 x(t) + M1(tau) x(t - tau)``, x the stacked zeta (3N).

    With ``extrapolate`` each node moves what it heard on over the message's age, as the core
    does with time-stamped neighbour states, so ``M1(tau) = -A (x) c Bc Kv expm(Ac tau)``."""
    a = _adjacency(adj)
    n = a.shape[0]
    cbk = float(c) * (BC @ np.asarray([kv], dtype=float))
    M0 = np.kron(np.eye(n), abar(kp)) + np.kron(np.diag(a.sum(axis=1)), cbk)
    M1_plain = -np.kron(a, cbk)
    if not extrapolate:
        return M0, lambda tau: M1_plain
    return M0, lambda tau: -np.kron(a, cbk @ chain_extrapolation(tau))


def _cheb(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_j = cos(j pi / N) on [-1, 1] and the differentiation matrix (Trefethen)."""
    x = np.cos(np.pi * np.arange(N + 1) / N)
    cw = np.ones(N + 1)
    cw[0] = cw[-1] = 2.0
    cw *= (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(cw, 1.0 / cw) / (dX + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return x, D


def _lagrange_row(nodes: np.ndarray, t: float) -> np.ndarray:
    """Weights w with p(t) = sum_j w_j p(nodes_j) for the interpolant through ``nodes`` (barycentric)."""
    N = len(nodes) - 1
    bw = np.ones(N + 1)
    bw[0] = bw[-1] = 0.5
    bw *= (-1.0) ** np.arange(N + 1)
    d = t - nodes
    hit = np.nonzero(np.abs(d) < 1e-14 * max(1.0, abs(t)))[0]
    if hit.size:
        w = np.zeros(N + 1)
        w[hit[0]] = 1.0
        return w
    q = bw / d
    return q / q.sum()


def _m1(M1: DelayedTerm, tau: float) -> np.ndarray:
    return np.asarray(M1(tau) if callable(M1) else M1, dtype=float)


def dde_roots(M0: np.ndarray, M1: DelayedTerm, tau: float, n_cheb: int = DEFAULT_CHEB_POINTS) -> np.ndarray:
    """Approximate characteristic roots of ``x' = M0 x + M1 x(t - tau)``, rightmost first."""
    M0 = np.asarray(M0, dtype=float)
    M1 = _m1(M1, tau)
    d = M0.shape[0]
    if tau <= 0.0:
        ev = np.linalg.eigvals(M0 + M1)
        return ev[np.argsort(-ev.real, kind="stable")]
    x, D = _cheb(n_cheb)
    theta = tau * (x - 1.0) / 2.0             # theta_0 = 0 ... theta_N = -tau
    Dt = (2.0 / tau) * D                      # d/dtheta
    G = np.kron(Dt, np.eye(d))
    w = _lagrange_row(theta, -tau)            # = e_N exactly; kept general
    G[:d, :] = np.kron(np.eye(1, n_cheb + 1, 0), M0) + np.kron(w[None, :], M1)
    ev = np.linalg.eigvals(G)
    return ev[np.argsort(-ev.real, kind="stable")]


def spectral_abscissa(M0: np.ndarray, M1: DelayedTerm, tau: float, n_cheb: int = DEFAULT_CHEB_POINTS) -> float:
    return float(dde_roots(M0, M1, tau, n_cheb)[0].real)


def delay_margin(M0: np.ndarray, M1: DelayedTerm, tau_max: float, n_scan: int = 60,
                 rel_tol: float = 1e-5, n_cheb: int = DEFAULT_CHEB_POINTS) -> float | None:
    """Smallest delay in (0, tau_max] at which the loop has a root with Re >= 0, or None.

    The loop must be stable at tau = 0. A geometric scan from tau_max/1e6 brackets the first
    crossing (roots move continuously with tau for a retarded system), then bisection."""
    if spectral_abscissa(M0, M1, 0.0) >= 0.0:
        raise ValueError("the loop is unstable without delay")
    taus = np.geomspace(tau_max * 1e-6, tau_max, n_scan)
    lo = 0.0
    for t in taus:
        if spectral_abscissa(M0, M1, float(t), n_cheb) >= 0.0:
            hi = float(t)
            break
        lo = float(t)
    else:
        return None
    for _ in range(200):                      # bounded bisection
        if hi - lo <= rel_tol * hi:
            break
        mid = 0.5 * (lo + hi)
        if spectral_abscissa(M0, M1, mid, n_cheb) >= 0.0:
            hi = mid
        else:
            lo = mid
    return hi


def simulate_dde(M0: np.ndarray, M1: DelayedTerm, tau: float, x0: np.ndarray, t_end: float,
                 steps_per_delay: int = 64) -> np.ndarray:
    """Direct simulation (constant history x0 on [-tau, 0], RK4 on a grid dividing tau; the delayed
    term at half steps is the mean of its neighbours). For checking :func:`delay_margin`; returns
    the state norm at each multiple of tau."""
    M1 = _m1(M1, tau)
    h = tau / steps_per_delay
    n_steps = int(math.ceil(t_end / h))
    d = len(x0)
    hist = np.empty((n_steps + steps_per_delay + 1, d))
    hist[: steps_per_delay + 1] = x0
    k0 = steps_per_delay                      # index of t = 0
    norms = []
    for k in range(n_steps):
        i = k0 + k
        xd0 = hist[i - steps_per_delay]
        xd1 = hist[i - steps_per_delay + 1]
        xdm = 0.5 * (xd0 + xd1)
        x = hist[i]
        f = lambda y, yd: M0 @ y + M1 @ yd    # noqa: E731
        a1 = f(x, xd0)
        a2 = f(x + 0.5 * h * a1, xdm)
        a3 = f(x + 0.5 * h * a2, xdm)
        a4 = f(x + h * a3, xd1)
        hist[i + 1] = x + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
        if (k + 1) % steps_per_delay == 0:
            norms.append(float(np.linalg.norm(hist[i + 1])))
    return np.asarray(norms)


def _table() -> None:
    """The table of docs/design.md, "Directed graphs and delays", measured anew."""
    p = np.array([[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]])   # P_sim
    kp = [-600.0, -250.0, -29.0]                                                        # Kp1
    kv = (-(BC.T @ np.linalg.inv(p))).ravel()
    ring4 = [[0, 1, 0.8, 2], [1, 0, 0.5, 0], [0.8, 0.5, 0, 1], [2, 0, 1, 0]]
    cases = [("pair (undirected)", [[0, 1], [1, 0]], 1.0),
             ("ring4_weighted (undirected)", ring4, 1.0),
             ("directed chain 0->1->2->3", [[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], 1.0),
             ("directed ring 3->0->1->2->3", [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], 1.0),
             ("ring4_weighted, 10 c", ring4, 10.0), ("ring4_weighted, 100 c", ring4, 100.0),
             ("ring4_weighted, 1000 c", ring4, 1000.0)]
    tau_max = 10.0
    print(f"| graph | rightmost root, tau = 0 | margin, plain delay | margin, extrapolated |")
    print("|---|---|---|---|")
    for name, adj, scale in cases:
        lam = np.linalg.eigvals(laplacian(adj))
        c = scale / sorted(lam.real)[1]
        ab = max(m.abscissa for m in directed_stability(adj, kp, kv, c))
        cells = []
        for ex in (False, True):
            M0, M1 = delayed_loop(adj, kp, kv, c, extrapolate=ex)
            m = delay_margin(M0, M1, tau_max)
            cells.append(f"none up to {tau_max:g} s" if m is None else f"{m:.4g} s")
        print(f"| {name} | {ab:.4f} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    _table()


# ------------------------------------------------------------------------------------------------
# A leader with a reference trajectory (docs/core.md "Leader and followers")
# ------------------------------------------------------------------------------------------------
def leader_follower_loop(adj: Sequence[Sequence[float]], leader: int, kp: Sequence[float], kv: Sequence[float],
                         c: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M, b)`` of the leader-follower loop ``zeta' = M zeta + b w(t)``, ``w = r''' - Kp zeta_ref``.

    Leader ``l`` (no in-neighbours): ``v_l = Kp (zeta_l - zeta_ref) + r'''``. Follower ``i``:
    ``v_i = Kp (zeta_i - zbar_i) + c Kv e_i`` with ``e_i = (L zeta)_i`` and
    ``zbar_i = zeta_i - e_i / d_i`` (the a_ij-weighted mean of its in-neighbours), so
    ``Kp (zeta_i - zbar_i) = Kp (L zeta)_i / d_i``. Stacked (``E_l = e_l e_l^T``,
    ``Df = diag(1/d_i)`` over the followers, 0 for the leader):

        M = I (x) Ac + E_l (x) Bc Kp + (Df L) (x) Bc Kp + L (x) c Bc Kv,   b = e_l (x) Bc.

    The tracking errors ``eps_i = zeta_i - zeta_ref`` obey ``eps' = M eps - (1 (x) Bc) r''' + b r'''``
    (L 1 = 0), so the loop tracks iff M is Hurwitz: the leader's block is Abar, and the followers'
    block ``M_ff`` must be Hurwitz."""
    a = _adjacency(adj)
    n = a.shape[0]
    if np.any(a[leader] > 0.0):
        raise ValueError(f"the leader {leader} has in-neighbours")
    lap = np.diag(a.sum(axis=1)) - a
    d = a.sum(axis=1)
    df = np.diag([0.0 if i == leader else 1.0 / d[i] for i in range(n)])
    el = np.zeros((n, n))
    el[leader, leader] = 1.0
    bkp = BC @ np.asarray([kp], dtype=float)
    bkv = BC @ np.asarray([kv], dtype=float)
    M = np.kron(np.eye(n), AC) + np.kron(el, bkp) + np.kron(df @ lap, bkp) + np.kron(lap, float(c) * bkv)
    e = np.zeros((n, 1))
    e[leader, 0] = 1.0
    return M, np.kron(e, BC)


def leader_follower_abscissa(adj: Sequence[Sequence[float]], leader: int, kp: Sequence[float],
                             kv: Sequence[float], c: float) -> float:
    """Largest real part of eig(M) (:func:`leader_follower_loop`): < 0 iff the followers track."""
    M, _ = leader_follower_loop(adj, leader, kp, kv, c)
    return float(np.max(np.linalg.eigvals(M).real))
