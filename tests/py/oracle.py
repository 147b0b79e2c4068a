"""The exact linear oracle of docs/sources.md §2.

With F_L = 0, no saturation and no end-stop or pressure-bound contact, feedback linearization
is exact and the continuous closed loop of paper eqs. (9), (12), (13) is linear:

    zeta'  = (I (x) Abar + L (x) c Bc Kv) zeta + (I (x) Bc) Qd dhat,      Kv = -Bc^T P^-1
    dhat'  = -Qd (L^T L (x) Bc^T P^-1) zeta - Md dhat                    (observer "paper")

with Abar = Ac + Bc Kp and z_i = [x1, x2, -th1 x1 - th2 x2 + th3 x3].  For observers "local"
and "none" dhat is identically zero (F_L = 0 and the local observer starts at dhat = 0), so the
dhat block is dropped.  ``LinearOracle.simulate`` evaluates the solution on any time grid with
matrix exponentials (exact up to floating-point rounding).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import scipy.linalg

from scenario import laplacian, resolved_control

AC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
BC = np.array([[0.0], [0.0], [1.0]])


def x_to_z(x: np.ndarray, theta: Sequence[float]) -> np.ndarray:
    """Physical states (..., 3) [m, m/s, N] -> linearizing coordinates z (..., 3)."""
    x = np.asarray(x, dtype=float)
    th1, th2, th3 = theta[0], theta[1], theta[2]
    z = np.empty_like(x)
    z[..., 0] = x[..., 0]
    z[..., 1] = x[..., 1]
    z[..., 2] = -th1 * x[..., 0] - th2 * x[..., 1] + th3 * x[..., 2]
    return z


def z_to_x(z: np.ndarray, theta: Sequence[float]) -> np.ndarray:
    """Inverse of ``x_to_z``: x3 = (z3 + th1 z1 + th2 z2) / th3."""
    z = np.asarray(z, dtype=float)
    th1, th2, th3 = theta[0], theta[1], theta[2]
    x = np.empty_like(z)
    x[..., 0] = z[..., 0]
    x[..., 1] = z[..., 1]
    x[..., 2] = (z[..., 2] + th1 * z[..., 0] + th2 * z[..., 1]) / th3
    return x


def lf3h(x: np.ndarray, theta: Sequence[float]) -> np.ndarray:
    """L_f^3 h of paper eq. (4) for states (..., 3)."""
    th1, th2, th3, th4, th5, _ = theta
    x = np.asarray(x, dtype=float)
    return (th1 * th2 * x[..., 0] - (th1 - th2 ** 2 + th3 * th4) * x[..., 1]
            - (th2 * th3 + th3 * th5) * x[..., 2])


def linearizing_input(x: np.ndarray, v: np.ndarray, theta: Sequence[float], ps: float,
                      ap: float) -> np.ndarray:
    """u = (v - Lf3h) / (th3 th6 phi), phi = sqrt(ps - sgn(u) x3/Ap), sgn(u) = sgn(w)
    (docs/sources.md §1).  Vectorized over leading axes; no saturation."""
    w = (np.asarray(v, dtype=float) - lf3h(x, theta)) / (theta[2] * theta[5])
    x3 = np.asarray(x, dtype=float)[..., 2]
    phi = np.sqrt(ps - np.sign(w) * x3 / ap)
    return w / phi


@dataclass
class OracleResult:
    t: np.ndarray          # (K,)
    z: np.ndarray          # (K, N, 3)
    x: np.ndarray          # (K, N, 3) physical states
    dhat: np.ndarray       # (K, N) (zeros for "local"/"none")
    v: np.ndarray          # (K, N) the linear control v of eq. (13)

    @property
    def x1(self) -> np.ndarray:
        return self.x[:, :, 0]


class LinearOracle:
    """Exact continuous-time closed loop for any N, weighted undirected graph and gains."""

    def __init__(self, theta: Sequence[float], adjacency: Sequence[Sequence[float]],
                 Kp: Sequence[float], P: Sequence[Sequence[float]], c: float,
                 observer: str = "paper", Qd: Sequence[float] | None = None,
                 Md: Sequence[float] | None = None):
        self.theta = [float(v) for v in theta]
        self.A = np.asarray(adjacency, dtype=float)
        self.n = self.A.shape[0]
        self.L = laplacian(self.A)
        self.Kp = np.asarray(Kp, dtype=float).reshape(1, 3)
        self.P = np.asarray(P, dtype=float)
        self.Pinv = np.linalg.inv(self.P)
        self.Kv = -(BC.T @ self.Pinv)                      # (1, 3)
        self.c = float(c)
        if observer not in ("paper", "local", "none"):
            raise ValueError(f"unknown observer {observer!r}")
        self.observer = observer
        n = self.n
        self.Qd = np.diag(np.asarray(Qd if Qd is not None else [10.0] * n, dtype=float))
        self.Md = np.diag(np.asarray(Md if Md is not None else [4.0] * n, dtype=float))
        self.Abar = AC + BC @ self.Kp
        In = np.eye(n)
        # Gain of eq. (13): v = (L (x) c Kv + I (x) Kp) zeta + Qd dhat
        self.Kzeta = np.kron(self.L, self.c * self.Kv) + np.kron(In, self.Kp)   # (n, 3n)
        Mzz = np.kron(In, self.Abar) + np.kron(self.L, self.c * (BC @ self.Kv))
        if observer == "paper":
            Mzd = np.kron(In, BC) @ self.Qd
            Mdz = -self.Qd @ np.kron(self.L.T @ self.L, BC.T @ self.Pinv)
            Mdd = -self.Md
            self.M = np.block([[Mzz, Mzd], [Mdz, Mdd]])
        else:
            self.M = Mzz
        self.dim = self.M.shape[0]

    @classmethod
    def from_scenario(cls, scn: Mapping) -> "LinearOracle":
        ctl = resolved_control(scn)
        return cls(theta=scn["plant"]["theta"], adjacency=scn["topology"]["adjacency"],
                   Kp=ctl["Kp"], P=ctl["P"], c=ctl["c"], observer=ctl["observer"],
                   Qd=ctl["Qd"], Md=ctl["Md"])

    # ----------------------------------------------------------------------------------------
    def initial_state(self, x0: Sequence[Sequence[float]],
                      dhat0: Sequence[float] | None = None) -> np.ndarray:
        z0 = x_to_z(np.asarray(x0, dtype=float).reshape(self.n, 3), self.theta).reshape(-1)
        if self.observer == "paper":
            d0 = np.zeros(self.n) if dhat0 is None else np.asarray(dhat0, dtype=float)
            return np.concatenate([z0, d0])
        return z0

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.M)

    def _propagate(self, X0: np.ndarray, t: np.ndarray, anchor_every: int) -> np.ndarray:
        """X(t_k) = expm(M (t_k - t_0)) X(t_0) with X(t_0) = X0.  On a uniform grid, one
        expm(M dt) is applied step by step and the chain is re-anchored on an exact
        expm(M (t_k - t_0)) every ``anchor_every`` points, so rounding cannot accumulate."""
        K = t.size
        out = np.empty((K, self.dim))
        if K == 0:
            return out
        rel = t - t[0]
        out[0] = X0
        if K == 1:
            return out
        d = np.diff(rel)
        dt = (rel[-1]) / (K - 1)
        uniform = dt > 0 and np.max(np.abs(d - dt)) <= 1e-9 * max(dt, 1e-300) + 1e-15
        if not uniform:
            for k in range(1, K):
                out[k] = scipy.linalg.expm(self.M * rel[k]) @ X0
            return out
        phi = scipy.linalg.expm(self.M * dt)
        X = X0.copy()
        for k in range(1, K):
            if k % anchor_every == 0:
                X = scipy.linalg.expm(self.M * (k * dt)) @ X0
            else:
                X = phi @ X
            out[k] = X
        return out

    def simulate(self, x0: Sequence[Sequence[float]], t: Sequence[float],
                 dhat0: Sequence[float] | None = None, t0: float = 0.0,
                 anchor_every: int = 500) -> OracleResult:
        """Trajectory on the grid ``t`` (seconds) for initial physical states ``x0`` at t0.
        The grid must be sorted and start at or after t0."""
        t = np.asarray(t, dtype=float)
        if t.ndim != 1:
            raise ValueError("t must be one-dimensional")
        if t.size and (np.any(np.diff(t) < 0) or t[0] < t0):
            raise ValueError("t must be sorted and >= t0")
        X0 = self.initial_state(x0, dhat0)
        if t.size and t[0] != t0:
            X0 = scipy.linalg.expm(self.M * (t[0] - t0)) @ X0
        X = self._propagate(X0, t, anchor_every)
        n = self.n
        zeta = X[:, : 3 * n]
        z = zeta.reshape(-1, n, 3)
        if self.observer == "paper":
            dhat = X[:, 3 * n:]
        else:
            dhat = np.zeros((t.size, n))
        v = zeta @ self.Kzeta.T + dhat @ self.Qd.T
        return OracleResult(t=t, z=z, x=z_to_x(z, self.theta), dhat=dhat, v=v)

    def valve_input(self, res: OracleResult, ps: float, ap: float) -> np.ndarray:
        """The valve voltage the continuous controller needs along ``res`` (K, N)."""
        return linearizing_input(res.x, res.v, self.theta, ps, ap)


def oracle_trajectory(scn: Mapping, t: Sequence[float]) -> OracleResult:
    """Oracle trajectory for a scenario dict on grid ``t`` (initial state from the scenario)."""
    orc = LinearOracle.from_scenario(scn)
    return orc.simulate(scn["initial"]["x"], t)


def validity_report(scn: Mapping, res: OracleResult) -> dict:
    """Quantities that must stay inside the physical limits for the oracle to be exact:
    max |u| (vs the valve limit), x1 range (vs end stops), max |x3| (vs Ap (ps - pr))."""
    plant = scn["plant"]
    ps, pr, ap = plant["supply_pressure_Pa"], plant["return_pressure_Pa"], plant["piston_area_m2"]
    orc = LinearOracle.from_scenario(scn)
    u = orc.valve_input(res, ps, ap)
    return {
        "max_abs_u_V": float(np.max(np.abs(u))),
        "valve_limit_V": float(plant.get("valve_limit_V", 10.0)),
        "x1_min_m": float(res.x[:, :, 0].min()),
        "x1_max_m": float(res.x[:, :, 0].max()),
        "end_stops_m": plant.get("end_stops_m"),
        "max_abs_x3_N": float(np.max(np.abs(res.x[:, :, 2]))),
        "x3_bound_N": float(ap * (ps - pr)),
    }


def assert_oracle_valid(scn: Mapping, res: OracleResult, margin: float = 0.9) -> dict:
    """Fail if the oracle trajectory leaves the region where it is exact (a test-design
    error, not a failure of the system under test)."""
    rep = validity_report(scn, res)
    assert rep["max_abs_u_V"] < margin * rep["valve_limit_V"], rep
    assert rep["max_abs_x3_N"] < margin * rep["x3_bound_N"], rep
    if rep["end_stops_m"] is not None:
        lo, hi = rep["end_stops_m"]
        assert lo < rep["x1_min_m"] and rep["x1_max_m"] < hi, rep
    assert all(math.isfinite(v) for v in (rep["max_abs_u_V"], rep["max_abs_x3_N"])), rep
    return rep
