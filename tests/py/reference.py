"""Independent continuous-time reference: the nonlinear plant of paper eq. (1) under the
continuous feedback-linearizing controller, integrated with scipy's solve_ivp.

Written node by node, in the distributed form the firmware uses (docs/sources.md §1), and
deliberately without the Kronecker algebra of ``oracle.py``, so that it can check the oracle:

  plant (node i):  x1' = x2
                   x2' = -th1 x1 - th2 x2 + th3 x3 - th3 F_L,i(t)
                   x3' = -th4 x2 - th5 x3 + th6 sqrt(ps - sgn(u) x3/Ap) u
  controller:      z = [x1, x2, -th1 x1 - th2 x2 + th3 x3]
                   v_i = c Kv sum_j a_ij (z_i - z_j) + Kp z_i + (observer term)
                   w = (v - Lf3h)/(th3 th6),  u = w / sqrt(ps - sgn(w) x3/Ap)
  observer "paper" (eq. 12, two-hop form):
                   s_j = Bc^T P^-1 sum_k a_jk (z_j - z_k)
                   dhat_i' = -q_i (l_ii s_i - sum_j a_ji s_j) - m_i dhat_i,   term q_i dhat_i
  observer "local" (docs/sources.md §3): dhat = xi + l x2,  xi' = -l (z3 + xi + l x2);
                   the controller uses zbar = z + [0, 0, dhat] and adds th2 dhat to v.
  observer "none": no term.

No saturation, no end stops: the reference is only used where the oracle is exact or to
reproduce the continuous-time figures of docs/sources.md §3.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp


@dataclass
class RefResult:
    t: np.ndarray        # (K,)
    x: np.ndarray        # (K, N, 3)
    dhat: np.ndarray     # (K, N)
    u: np.ndarray        # (K, N)


class NonlinearReference:
    def __init__(self, theta: Sequence[float], ps: float, ap: float,
                 adjacency: Sequence[Sequence[float]], Kp: Sequence[float],
                 P: Sequence[Sequence[float]], c: float, observer: str = "paper",
                 Qd: Sequence[float] | None = None, Md: Sequence[float] | None = None,
                 local_gain: float = 50.0,
                 load: Callable[[int, float], float] | None = None):
        self.th = [float(v) for v in theta]
        self.ps = float(ps)
        self.ap = float(ap)
        self.a = [[float(v) for v in row] for row in adjacency]
        self.n = len(self.a)
        self.kp = [float(v) for v in Kp]
        pinv = np.linalg.inv(np.asarray(P, dtype=float))
        self.pinv_row3 = [float(v) for v in pinv[2]]   # Bc^T P^-1
        self.kv = [-v for v in self.pinv_row3]           # Kv = -Bc^T P^-1
        self.c = float(c)
        self.observer = observer
        self.q = [float(v) for v in (Qd if Qd is not None else [10.0] * self.n)]
        self.m = [float(v) for v in (Md if Md is not None else [4.0] * self.n)]
        self.l = float(local_gain)
        self.load = load if load is not None else (lambda i, t: 0.0)
        self.deg = [sum(row) for row in self.a]

    # --------------------------------------------------------------------------------------
    def _z(self, x):
        th1, th2, th3 = self.th[0], self.th[1], self.th[2]
        return [x[0], x[1], -th1 * x[0] - th2 * x[1] + th3 * x[2]]

    def _lf3h(self, x):
        th1, th2, th3, th4, th5, _ = self.th
        return (th1 * th2 * x[0] - (th1 - th2 * th2 + th3 * th4) * x[1]
                - (th2 * th3 + th3 * th5) * x[2])

    def _controller(self, xs, obs):
        """Returns (u per node, dhat per node, observer derivatives)."""
        n = self.n
        zs = [self._z(x) for x in xs]
        if self.observer == "local":
            dh = [obs[i] + self.l * xs[i][1] for i in range(n)]
            zc = [[zs[i][0], zs[i][1], zs[i][2] + dh[i]] for i in range(n)]
        elif self.observer == "paper":
            dh = list(obs)
            zc = zs
        else:
            dh = [0.0] * n
            zc = zs
        # neighbour sums  e_i = sum_j a_ij (zc_i - zc_j)
        e = []
        for i in range(n):
            acc = [0.0, 0.0, 0.0]
            for j in range(n):
                aij = self.a[i][j]
                if aij != 0.0 and j != i:
                    for r in range(3):
                        acc[r] += aij * (zc[i][r] - zc[j][r])
            e.append(acc)
        us = []
        for i in range(n):
            v = (self.c * sum(self.kv[r] * e[i][r] for r in range(3))
                 + sum(self.kp[r] * zc[i][r] for r in range(3)))
            if self.observer == "paper":
                v += self.q[i] * dh[i]
            elif self.observer == "local":
                v += self.th[1] * dh[i]
            w = (v - self._lf3h(xs[i])) / (self.th[2] * self.th[5])
            sg = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0)
            phi = math.sqrt(self.ps - sg * xs[i][2] / self.ap)
            us.append(w / phi)
        dobs = [0.0] * n
        if self.observer == "paper":
            s = [sum(self.pinv_row3[r] * e[j][r] for r in range(3)) for j in range(n)]
            for i in range(n):
                two_hop = self.deg[i] * s[i] - sum(
                    self.a[j][i] * s[j] for j in range(n) if j != i)
                dobs[i] = -self.q[i] * two_hop - self.m[i] * dh[i]
        elif self.observer == "local":
            for i in range(n):
                dobs[i] = -self.l * (zs[i][2] + obs[i] + self.l * xs[i][1])
        return us, dh, dobs

    def _plant(self, x, u, fl):
        th1, th2, th3, th4, th5, th6 = self.th
        sg = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
        phi = math.sqrt(self.ps - sg * x[2] / self.ap)
        return [x[1],
                -th1 * x[0] - th2 * x[1] + th3 * x[2] - th3 * fl,
                -th4 * x[1] - th5 * x[2] + th6 * phi * u]

    def rhs(self, t, y):
        n = self.n
        y = [float(v) for v in y]
        xs = [y[3 * i: 3 * i + 3] for i in range(n)]
        obs = y[3 * n:]
        us, _, dobs = self._controller(xs, obs)
        dy = []
        for i in range(n):
            dy.extend(self._plant(xs[i], us[i], self.load(i, t)))
        dy.extend(dobs)
        return dy

    def initial(self, x0):
        y = [float(v) for row in x0 for v in row]
        if self.observer == "local":
            # dhat(0) = 0  <=>  xi(0) = -l x2(0)
            y += [-self.l * float(row[1]) for row in x0]
        else:
            y += [0.0] * self.n
        return np.asarray(y)

    def simulate(self, x0, t_eval, rtol=1e-10, atol=1e-13, method="DOP853",
                 max_step=np.inf) -> RefResult:
        t_eval = np.asarray(t_eval, dtype=float)
        sol = solve_ivp(self.rhs, (0.0, float(t_eval[-1])), self.initial(x0), method=method,
                        t_eval=t_eval, rtol=rtol, atol=atol, max_step=max_step)
        if not sol.success:
            raise RuntimeError(sol.message)
        n = self.n
        Y = sol.y.T
        x = Y[:, : 3 * n].reshape(-1, n, 3)
        dh = np.empty((Y.shape[0], n))
        u = np.empty((Y.shape[0], n))
        for k in range(Y.shape[0]):
            us, d, _ = self._controller([[float(v) for v in x[k, i]] for i in range(n)],
                                        [float(v) for v in Y[k, 3 * n:]])
            dh[k] = d
            u[k] = us
        return RefResult(t=sol.t, x=x, dhat=dh, u=u)


def sine_load(amplitudes: Sequence[float], omega: float) -> Callable[[int, float], float]:
    amps = [float(a) for a in amplitudes]
    return lambda i, t: amps[i] * math.sin(omega * t)


_SEC4_RUNS: dict = {}


def paper_sec4_run(kp_name: str, observer: str, q: float = 10.0, t_end_s: float = 10.0) -> RefResult:
    """The paper's Section 4 (2 nodes, its sine loads, Kp1..Kp3) in continuous time, on a 0.5 ms
    grid; cached for the session (test_notes_figures.py and test_sil_paper_sec4.py share it)."""
    from scenario import (KP_SETS, PAPER_ADJACENCY, PAPER_AP_M2, PAPER_C, PAPER_LOAD_AMPLITUDE_N,
                          PAPER_LOAD_OMEGA, PAPER_MD, PAPER_P, PAPER_PS_PA, PAPER_THETA, PAPER_X0)
    key = (kp_name, observer, q, t_end_s)
    if key not in _SEC4_RUNS:
        ref = NonlinearReference(PAPER_THETA, PAPER_PS_PA, PAPER_AP_M2, PAPER_ADJACENCY,
                                 KP_SETS[kp_name], PAPER_P, PAPER_C, observer, [q, q], PAPER_MD,
                                 load=sine_load(PAPER_LOAD_AMPLITUDE_N, PAPER_LOAD_OMEGA))
        _SEC4_RUNS[key] = ref.simulate(PAPER_X0, np.linspace(0.0, t_end_s, int(round(t_end_s / 5e-4)) + 1),
                                       rtol=1e-9, atol=1e-12)
    return _SEC4_RUNS[key]
