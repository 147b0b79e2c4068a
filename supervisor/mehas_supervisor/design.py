"""``mehas design``: gains, graph, LMI (14) check or synthesis, transient prediction, node parameter files.

Everything follows Qi et al. (Sections 3-5) with the corrections of ENGINEERING-NOTES.md sections 1-2:

- ``Kp`` from ``[control] poles`` (``Kp = -(a0, a1, a2)`` of ``s^3 + a2 s^2 + a1 s + a0``) or the given
  ``Kp``, which must be Hurwitz;
- the Laplacian ``L = D - A`` of the weighted undirected graph, its eigenvalues, ``lambda2`` and
  ``c`` (given, or ``1/lambda2``);
- LMI (14) ``M = Abar P + P Abar^T + 2 delta I - 2 Bc Bc^T + k P < 0`` with ``Abar = Ac + Bc Kp``, for the
  given ``P`` and, with ``synthesize=True``, a ``P`` found by a cvxpy SDP;
- ``Kv = -Bc^T P^-1``;
- the initial transient predicted by the exact linear oracle (notes section 2, ``F_L = 0``) and the valve
  command along it, with warnings when it leaves the stroke or the valve range;
- the per-node core parameter sets exactly as ``sim/sil/sil_run.c`` ``sil_node_params`` maps them.

The scenario is validated like the C loader (``sim/sil/scenario.c``); a problem raises
:class:`DesignError` whose text is ``section.key: problem``. See docs/design.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tomllib
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import scipy.linalg

try:  # the package version, for the parameter-file header
    from . import __version__ as _VERSION
except ImportError:  # run as a plain script
    _VERSION = "?"

AC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
BC = np.array([[0.0], [0.0], [1.0]])

MAX_NODES = 64                 # SCN_MAX_NODES
MAX_NEIGHBOURS = 16            # MEHAS_MAX_NEIGHBOURS (the core's neighbour table)
NBR_UNUSED = 255
DEFAULT_DELTA = 0.1
DEFAULT_K = 1.0
PAPER_STROKE_M = 0.080         # paper Section 5: "The range of the hydraulic cylinder is 80 mm"
PREDICT_HORIZON_S = 3.0
PREDICT_DT_S = 2.5e-4
SYNTH_EPS = 1e-6               # P >= eps I
SYNTH_TRACE_MAX = 1e3          # trace(P) <= 1e3
JACOBI_MAX_SWEEPS = 100
P_SYM_RTOL = 1e-9
DIVIDER_RTOL = 1e-9

# ------------------------------------------------------------------------------------------------
# The core's parameter table (firmware/core/src/mehas_params.c): name -> (integer?, min, max).
# Values are compared as binary32, like mehas_param_check.
# ------------------------------------------------------------------------------------------------
PARAM_RANGES: dict[str, tuple[bool, float, float]] = {
    "node_id": (True, 0, 127),
    "period_us": (True, 10, 100000),
    "consensus_divider": (True, 1, 1000),
    "linearization": (True, 0, 1),
    "observer": (True, 0, 2),
    "theta1": (False, 0, 1e7),
    "theta2": (False, 0, 1e5),
    "theta3": (False, 1e-6, 1e3),
    "theta4": (False, 0, 1e9),
    "theta5": (False, 0, 1e5),
    "theta6": (False, 1e-3, 1e7),
    "supply_pressure_Pa": (False, 1e4, 2e9),
    "piston_area_m2": (False, 1e-7, 1.0),
    "kp0": (False, -1e8, 0), "kp1": (False, -1e7, 0), "kp2": (False, -1e5, 0),
    "kv0": (False, -1e7, 1e7), "kv1": (False, -1e7, 1e7), "kv2": (False, -1e7, 1e7),
    "c": (False, 0, 1e4),
    "qd": (False, 0, 1e4),
    "md": (False, 0, 1e4),
    "local_gain_per_s": (False, 1e-2, 1e4),
    "valve_limit_V": (False, 1e-2, 100),
    "sqrt_margin_Pa": (False, 1, 1e9),
    "nbr_timeout_us": (True, 0, 1e7),
    "nbr_id": (True, 0, 255),
    "nbr_weight": (False, 0, 1e4),
}


class DesignError(ValueError):
    """A scenario problem. ``str(e)`` is ``"<section>.<key>: <problem>"`` (one line)."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class SynthesisError(RuntimeError):
    """The SDP solvers failed (not a scenario problem)."""


# ================================================================================================
# Scenario reading and validation (mirrors sim/sil/scenario.c; the same keys, defaults and checks)
# ================================================================================================
_ROOT_KEYS = ("plant", "load", "topology", "control", "initial", "run", "sensors", "safety")
_TABLE_KEYS = {
    "plant": ("theta", "supply_pressure_Pa", "return_pressure_Pa", "piston_area_m2", "valve_limit_V",
              "end_stops_m", "substeps"),
    "load": ("kind", "amplitude_N", "omega_rad_s"),
    "topology": ("adjacency",),
    "control": ("rate_hz", "consensus_rate_hz", "Kp", "poles", "P", "c", "observer", "Qd", "Md",
                "local_observer_gain_per_s", "linearization", "valve_limit_V", "sqrt_margin_Pa",
                "neighbour_delay_periods", "neighbour_timeout_s", "delta", "k"),
    "initial": ("x",),
    "run": ("duration_s",),
    "sensors": ("position_quantum_m", "velocity_quantum_m_s", "force_quantum_N", "position_noise_m",
                "velocity_noise_m_s", "force_noise_N", "seed"),
    "safety": ("on_neighbour_loss",),
}


def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def _quote(s: str) -> str:
    return "".join(f"\\x{ord(ch):02X}" if ord(ch) < 0x20 or ord(ch) == 0x7F else ch for ch in s)


def _nonfinite(f: float) -> str:
    return "nan" if math.isnan(f) else ("inf" if f > 0 else "-inf")


class _Reader:
    """Typed access to one table, with C-loader error messages."""

    def __init__(self, scn: dict, sect: str):
        self.sect = sect
        self.present = sect in scn
        self.t = scn.get(sect) or {}

    def fail(self, key: str | None, problem: str) -> DesignError:
        return DesignError(f"{self.sect}.{key}" if key is not None else self.sect, problem)

    def missing(self, key: str) -> DesignError:
        if not self.present:
            return self.fail(key, f"missing required key (no [{self.sect}] table)")
        return self.fail(key, "missing required key")

    def number(self, key: str, v: Any, where: str = "") -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"{where}expected a number, got {_type_name(v)}")
        f = float(v)
        if not math.isfinite(f):
            raise self.fail(key, f"{where}must be finite, got {_nonfinite(f)}")
        return f

    def req_number(self, key: str) -> float:
        if key not in self.t:
            raise self.missing(key)
        return self.number(key, self.t[key])

    def opt_number(self, key: str, default: float) -> tuple[float, bool]:
        if key not in self.t:
            return default, False
        return self.number(key, self.t[key]), True

    def opt_positive(self, key: str, default: float) -> float:
        v, _ = self.opt_number(key, default)
        if not v > 0.0:
            raise self.fail(key, f"must be > 0, got {v:g}")
        return v

    def opt_uint(self, key: str, default: int, lo: int, hi: int) -> int:
        if key not in self.t:
            return default
        v = self.t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"expected an integer, got {_type_name(v)}")
        if isinstance(v, int):
            if v < lo or v > hi:
                raise self.fail(key, f"must be an integer in [{lo}, {hi}], got {v}")
            return v
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {_nonfinite(v)}")
        if math.floor(v) != v:
            raise self.fail(key, f"expected an integer, got {v:g}")
        if v < lo or v > hi:
            raise self.fail(key, f"must be an integer in [{lo}, {hi}], got {v:g}")
        return int(v)

    def opt_choice(self, key: str, names: Sequence[str], default: str) -> str:
        if key not in self.t:
            return default
        v = self.t[key]
        if not isinstance(v, str):
            raise self.fail(key, f"expected a string, got {_type_name(v)}")
        if v not in names:
            allowed = ", ".join(f'"{n}"' for n in names)
            raise self.fail(key, f'unknown value "{_quote(v)}" (allowed: {allowed})')
        return v

    def vector(self, key: str, v: Any, want: int, what: str) -> list[float]:
        if not isinstance(v, list):
            raise self.fail(key, f"expected an array of {want} numbers ({what}), got {_type_name(v)}")
        if len(v) != want:
            raise self.fail(key, f"wrong length: expected {want} elements ({what}), got {len(v)}")
        return [self.number(key, x, f"element [{i}]: ") for i, x in enumerate(v)]

    def row(self, key: str, mname: str, row: Any, r: int, cols: int, what: str) -> list[float]:
        if not isinstance(row, list):
            raise self.fail(key, f"row {r}: expected an array of {cols} numbers, got {_type_name(row)}")
        if len(row) != cols:
            raise self.fail(key, f"row {r}: wrong length: expected {cols} elements ({what}), got {len(row)}")
        return [self.number(key, x, f"{mname}[{r}][{j}]: ") for j, x in enumerate(row)]


def _jacobi_eigenvalues(a: list[list[float]]) -> list[float]:
    """Cyclic Jacobi, the same operations in the same order as scenario.c (so lambda2 and the default
    c = 1/lambda2 are the very doubles the C loader computes)."""
    n = len(a)
    a = [list(r) for r in a]
    norm2 = 0.0
    for p in range(n):
        for q in range(n):
            norm2 += a[p][q] * a[p][q]
    for _ in range(JACOBI_MAX_SWEEPS):
        off2 = 0.0
        for p in range(n):
            for q in range(p + 1, n):
                off2 += 2.0 * a[p][q] * a[p][q]
        if off2 <= 1e-32 * norm2 or off2 == 0.0:
            break
        for p in range(n):
            for q in range(p + 1, n):
                apq = a[p][q]
                if apq == 0.0:
                    continue
                theta = (a[q][q] - a[p][p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                cs = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * cs
                a[p][p] -= t * apq
                a[q][q] += t * apq
                a[p][q] = 0.0
                a[q][p] = 0.0
                ap, aq = a[p], a[q]
                for r in range(n):
                    if r == p or r == q:
                        continue
                    ar = a[r]
                    arp = ar[p]
                    arq = ar[q]
                    ar[p] = cs * arp - sn * arq
                    ap[r] = ar[p]
                    ar[q] = sn * arp + cs * arq
                    aq[r] = ar[q]
    return sorted(a[i][i] for i in range(n))


def laplacian(adj: Sequence[Sequence[float]]) -> list[list[float]]:
    """L = D - A (diagonal of A is zero), as scenario.c builds it."""
    n = len(adj)
    lap = [[0.0] * n for _ in range(n)]
    for i in range(n):
        d = 0.0
        for j in range(n):
            lap[i][j] = -adj[i][j]
            d += adj[i][j]
        lap[i][i] = d
    return lap


def kp_from_poles(poles: Sequence[float]) -> list[float]:
    """Kp = -(a0, a1, a2) of (s - p1)(s - p2)(s - p3) = s^3 + a2 s^2 + a1 s + a0 (scenario.c order)."""
    q = [float(p) for p in poles]
    a2 = -(q[0] + q[1] + q[2])
    a1 = q[0] * q[1] + q[0] * q[2] + q[1] * q[2]
    a0 = -(q[0] * q[1] * q[2])
    return [-a0, -a1, -a2]


def kp_poles(kp: Sequence[float]) -> np.ndarray:
    """Roots of s^3 + a2 s^2 + a1 s + a0 with Kp = -(a0, a1, a2), sorted by real part, descending."""
    r = np.roots([1.0, -kp[2], -kp[1], -kp[0]])
    return r[np.lexsort((r.imag, -r.real))]


def kv_from_P(P: Sequence[Sequence[float]]) -> list[float]:
    """Kv = -Bc^T P^-1: Cholesky P = Lc Lc^T and two triangular solves, exactly as scenario.c.
    Raises ValueError when P is not positive definite."""
    Lc = [[0.0] * 3 for _ in range(3)]
    for j in range(3):
        d = P[j][j]
        for k in range(j):
            d -= Lc[j][k] * Lc[j][k]
        if not d > 0.0:
            raise ValueError(f"not positive definite (Cholesky pivot {j} = {d:g})")
        Lc[j][j] = math.sqrt(d)
        for i in range(j + 1, 3):
            e = P[i][j]
            for k in range(j):
                e -= Lc[i][k] * Lc[j][k]
            Lc[i][j] = e / Lc[j][j]
    z = [0.0] * 3
    y = [0.0] * 3
    for i in range(3):
        e = 1.0 if i == 2 else 0.0
        for k in range(i):
            e -= Lc[i][k] * z[k]
        z[i] = e / Lc[i][i]
    for i in (2, 1, 0):
        e = z[i]
        for k in range(i + 1, 3):
            e -= Lc[k][i] * y[k]
        y[i] = e / Lc[i][i]
    kv = [-v for v in y]
    if not all(math.isfinite(v) for v in kv):
        raise ValueError("inverse is not finite (P is near singular)")
    return kv


def load_scenario(scn: dict, require_P: bool = True) -> dict:
    """Validate a parsed scenario (tomllib dict) like scenario.c and return it resolved (defaults
    applied, Kp computed, P symmetrised, lambda2 computed). Raises DesignError."""
    if not isinstance(scn, dict):
        raise DesignError("scenario", f"expected a table, got {_type_name(scn)}")
    for key, val in scn.items():
        if key not in _ROOT_KEYS:
            raise DesignError(_quote(key), "unknown table" if isinstance(val, dict) else "unknown key")
        if not isinstance(val, dict):
            raise DesignError(key, f"expected a table, got {_type_name(val)}")
    for sect in _ROOT_KEYS:
        for key in (scn.get(sect) or {}):
            if key not in _TABLE_KEYS[sect]:
                raise DesignError(f"{sect}.{_quote(key)}", "unknown key")
    out: dict[str, Any] = {}

    # ---- [plant]
    r = _Reader(scn, "plant")
    if "theta" not in r.t:
        raise r.missing("theta")
    theta = r.vector("theta", r.t["theta"], 6, "theta1..theta6")
    for i, th in enumerate(theta):
        if th < 0.0:
            raise r.fail("theta", f"element [{i}]: theta{i + 1} must be >= 0, got {th:g}")
    if not theta[2] > 0.0:
        raise r.fail("theta", f"element [2]: theta3 = 1/m must be > 0, got {theta[2]:g}")
    if not theta[5] > 0.0:
        raise r.fail("theta", f"element [5]: theta6 must be > 0, got {theta[5]:g}")
    ps = r.req_number("supply_pressure_Pa")
    pr = r.req_number("return_pressure_Pa")
    if pr < 0.0:
        raise r.fail("return_pressure_Pa", f"must be >= 0, got {pr:g}")
    if not ps > pr:
        raise r.fail("supply_pressure_Pa", f"must be greater than plant.return_pressure_Pa ({pr:g}), got {ps:g}")
    ap = r.req_number("piston_area_m2")
    if not ap > 0.0:
        raise r.fail("piston_area_m2", f"must be > 0, got {ap:g}")
    plant_valve = r.opt_positive("valve_limit_V", 10.0)
    end_stops = None
    if "end_stops_m" in r.t:
        es = r.vector("end_stops_m", r.t["end_stops_m"], 2, "[min, max]")
        if not es[0] < es[1]:
            raise r.fail("end_stops_m", f"min must be < max, got [{es[0]:g}, {es[1]:g}]")
        end_stops = es
    r.opt_uint("substeps", 4, 1, 10000)
    out.update(theta=theta, supply_pressure_Pa=ps, return_pressure_Pa=pr, piston_area_m2=ap,
               plant_valve_limit_V=plant_valve, end_stops_m=end_stops)

    # ---- [topology]
    r = _Reader(scn, "topology")
    K = "adjacency"
    if K not in r.t:
        raise r.missing(K)
    v = r.t[K]
    if not isinstance(v, list):
        raise r.fail(K, f"expected an array of rows (N x N numbers), got {_type_name(v)}")
    n = len(v)
    if n < 2:
        raise r.fail(K, f"need at least 2 nodes, got {n}")
    if n > MAX_NODES:
        raise r.fail(K, f"too many nodes: {n} (limit {MAX_NODES})")
    a = []
    for i, row in enumerate(v):
        if isinstance(row, list) and len(row) != n:
            raise r.fail(K, f"not square: row {i} has {len(row)} elements but there are {n} rows")
        a.append(r.row(K, "a", row, i, n, "one per node"))
    for i in range(n):
        if a[i][i] != 0.0:
            raise r.fail(K, f"nonzero diagonal: a[{i}][{i}] = {a[i][i]:g}")
    for i in range(n):
        for j in range(n):
            if a[i][j] < 0.0:
                raise r.fail(K, f"negative weight: a[{i}][{j}] = {a[i][j]:g}")
    for i in range(n):
        for j in range(i + 1, n):
            if a[i][j] != a[j][i]:
                raise r.fail(K, f"not symmetric: a[{i}][{j}] = {a[i][j]:.12g} but a[{j}][{i}] = {a[j][i]:.12g}")
    seen = [False] * n
    seen[0] = True
    queue = [0]
    while queue:
        u = queue.pop(0)
        for j in range(n):
            if a[u][j] > 0.0 and not seen[j]:
                seen[j] = True
                queue.append(j)
    for i in range(n):
        if not seen[i]:
            raise r.fail(K, f"graph is disconnected: node {i} is not reachable from node 0")
    lap = laplacian(a)
    lambda2 = _jacobi_eigenvalues(lap)[1]
    if not (lambda2 > 0.0 and math.isfinite(lambda2)):
        raise r.fail(K, f"graph is numerically disconnected (lambda2 = {lambda2:g})")
    out.update(n_nodes=n, adjacency=a, laplacian=lap, lambda2=lambda2)

    # ---- [load]
    r = _Reader(scn, "load")
    kind = r.opt_choice("kind", ("none", "sine", "constant"), "none")
    if "amplitude_N" not in r.t and kind != "none":
        raise r.fail("amplitude_N", f'missing required key (needed for kind "{kind}")')
    amp = r.vector("amplitude_N", r.t["amplitude_N"], n, "one per node") if "amplitude_N" in r.t else None
    if "omega_rad_s" not in r.t and kind == "sine":
        raise r.fail("omega_rad_s", 'missing required key (needed for kind "sine")')
    omega = None
    if "omega_rad_s" in r.t:
        omega = r.number("omega_rad_s", r.t["omega_rad_s"])
        if not omega > 0.0:
            raise r.fail("omega_rad_s", f"must be > 0, got {omega:g}")
    out.update(load_kind=kind, load_amplitude_N=amp, load_omega_rad_s=omega)

    # ---- [control]
    r = _Reader(scn, "control")
    S = "control"
    rate = r.req_number("rate_hz")
    if not rate > 0.0:
        raise r.fail("rate_hz", f"must be > 0, got {rate:g}")
    crate, _ = r.opt_number("consensus_rate_hz", rate)
    if not crate > 0.0:
        raise r.fail("consensus_rate_hz", f"must be > 0, got {crate:g}")
    ratio = rate / crate
    div = math.floor(ratio + 0.5)
    if ratio < 1.0 - DIVIDER_RTOL:
        raise r.fail("consensus_rate_hz", f"must not exceed control.rate_hz ({rate:g}), got {crate:g}")
    if abs(ratio - div) > DIVIDER_RTOL * ratio:
        raise r.fail("consensus_rate_hz", f"must divide control.rate_hz to an integer: {rate:g} / {crate:g} = {ratio:.10g}")
    if div > 1000000:
        raise r.fail("consensus_rate_hz", f"rate_hz / consensus_rate_hz = {div:g} exceeds 1000000")
    out.update(rate_hz=rate, consensus_rate_hz=crate, consensus_divider=int(div))

    has_kp, has_poles = "Kp" in r.t, "poles" in r.t
    if has_kp and has_poles:
        raise r.fail("Kp", f"give exactly one of {S}.Kp and {S}.poles, not both")
    if not has_kp and not has_poles:
        raise r.fail("Kp", "missing required key (or give control.poles)")
    poles_given = None
    if has_poles:
        q = r.vector("poles", r.t["poles"], 3, "three real closed-loop poles")
        for i, p in enumerate(q):
            if not p < 0.0:
                raise r.fail("poles", f"element [{i}]: pole {p:g} is not in the open left half-plane (must be < 0)")
        kp = kp_from_poles(q)
        if not all(math.isfinite(x) for x in kp):
            raise r.fail("poles", "resulting Kp is not finite")
        poles_given = q
    else:
        kp = r.vector("Kp", r.t["Kp"], 3, "Kp[0..2]")
        a0, a1, a2 = -kp[0], -kp[1], -kp[2]
        if not (a2 > 0.0 and a0 > 0.0 and a2 * a1 > a0):
            roots = ", ".join(_fmt_complex(z) for z in kp_poles(kp))
            raise r.fail("Kp", f"not Hurwitz: s^3 + ({a2:g}) s^2 + ({a1:g}) s + ({a0:g}) needs a2 = -Kp[2] > 0, "
                               f"a0 = -Kp[0] > 0 and a2*a1 > a0 (poles {roots})")
    out.update(Kp=kp, Kp_from_poles=has_poles, poles_given=poles_given)

    P = None
    if "P" not in r.t:
        if require_P:
            raise r.fail("P", "missing required key (or use --synthesize)")
    else:
        v = r.t["P"]
        if not isinstance(v, list):
            raise r.fail("P", f"expected a 3 x 3 array of numbers, got {_type_name(v)}")
        if len(v) != 3:
            raise r.fail("P", f"wrong length: expected 3 rows, got {len(v)}")
        P = [r.row("P", "P", v[i], i, 3, "3 x 3") for i in range(3)]
        scale = max(abs(x) for row in P for x in row)
        for i in range(3):
            for j in range(i + 1, 3):
                if abs(P[i][j] - P[j][i]) > P_SYM_RTOL * scale:
                    raise r.fail("P", f"not symmetric: P[{i}][{j}] = {P[i][j]:.12g} but P[{j}][{i}] = {P[j][i]:.12g}")
                P[i][j] = P[j][i] = 0.5 * (P[i][j] + P[j][i])
        try:
            kv_from_P(P)
        except ValueError as exc:
            raise r.fail("P", str(exc)) from None
    out["P_given"] = P

    c, c_given = r.opt_number("c", 1.0 / lambda2)
    if not c > 0.0:
        raise r.fail("c", f"must be > 0, got {c:g}")
    out.update(c=c, c_given=c_given)
    out["observer"] = r.opt_choice("observer", ("paper", "local", "none"), "local")
    qd = [10.0] * n
    md = [4.0] * n
    if "Qd" in r.t:
        qd = r.vector("Qd", r.t["Qd"], n, "one per node")
    if "Md" in r.t:
        md = r.vector("Md", r.t["Md"], n, "one per node")
    for i in range(n):
        if qd[i] < 0.0:
            raise r.fail("Qd", f"element [{i}]: must be >= 0, got {qd[i]:g}")
        if md[i] < 0.0:
            raise r.fail("Md", f"element [{i}]: must be >= 0, got {md[i]:g}")
    out.update(Qd=qd, Md=md)
    out["local_observer_gain_per_s"] = r.opt_positive("local_observer_gain_per_s", 50.0)
    out["linearization"] = r.opt_choice("linearization", ("predictive", "naive"), "predictive")
    out["valve_limit_V"] = r.opt_positive("valve_limit_V", plant_valve)
    margin = r.opt_positive("sqrt_margin_Pa", 1e4)
    if not margin < ps:
        raise r.fail("sqrt_margin_Pa", f"must be < plant.supply_pressure_Pa ({ps:g}), got {margin:g}")
    out["sqrt_margin_Pa"] = margin
    out["neighbour_delay_periods"] = r.opt_uint("neighbour_delay_periods", 1, 1, 100000)
    out["neighbour_timeout_s"] = tmo = r.opt_positive("neighbour_timeout_s", 0.05)
    # as the node's core: at least two exchange periods, counted in whole control periods
    if math.floor(tmo * 1e6 + 0.5) / math.floor(1e6 / rate + 0.5) < 2.0 * out["consensus_divider"]:
        raise r.fail("neighbour_timeout_s", f"must be at least two exchange periods (2 / consensus_rate_hz = "
                                            f"{2.0 / crate:g} s), got {tmo:g}")
    out["delta"] = r.opt_positive("delta", DEFAULT_DELTA)
    out["k"] = r.opt_positive("k", DEFAULT_K)

    # ---- [initial]
    r = _Reader(scn, "initial")
    K = "x"
    fmax = ap * (ps - pr)
    if K not in r.t:
        raise r.missing(K)
    v = r.t[K]
    if not isinstance(v, list):
        raise r.fail(K, f"expected an array of rows [m, m/s, N], one per node, got {_type_name(v)}")
    if len(v) > MAX_NODES:
        raise r.fail(K, f"too many nodes: {len(v)} rows (limit {MAX_NODES})")
    if len(v) != n:
        raise r.fail(K, f"{len(v)} rows but topology.adjacency has {n} nodes")
    x0 = []
    for i in range(n):
        row = r.row(K, "x", v[i], i, 3, "m, m/s, N")
        if end_stops is not None and (row[0] < end_stops[0] or row[0] > end_stops[1]):
            raise r.fail(K, f"row {i}: position {row[0]:g} m is outside plant.end_stops_m "
                            f"[{end_stops[0]:g}, {end_stops[1]:g}]")
        if abs(row[2]) > fmax:
            raise r.fail(K, f"row {i}: force {row[2]:g} N exceeds the pressure bound Ap*(ps - pr) = {fmax:g} N")
        x0.append(row)
    out["x0"] = x0

    # ---- [run]
    r = _Reader(scn, "run")
    dur = r.req_number("duration_s")
    if not dur > 0.0:
        raise r.fail("duration_s", f"must be > 0, got {dur:g}")
    out["duration_s"] = dur

    # ---- [sensors] (validated only)
    r = _Reader(scn, "sensors")
    for key in _TABLE_KEYS["sensors"][:6]:
        val, _ = r.opt_number(key, 0.0)
        if val < 0.0:
            raise r.fail(key, f"must be >= 0, got {val:g}")
    seed, _ = r.opt_number("seed", 1.0)
    if seed < 0.0 or seed > 4294967295.0 or seed != math.floor(seed):
        raise r.fail("seed", f"must be an integer 0..4294967295, got {seed:g}")

    # ---- [safety]
    r = _Reader(scn, "safety")
    out["on_neighbour_loss"] = r.opt_choice("on_neighbour_loss", ("fault", "continue"), "fault")
    return out


# ================================================================================================
# Numerics
# ================================================================================================
def abar(kp: Sequence[float]) -> np.ndarray:
    return AC + BC @ np.asarray([kp], dtype=float)


def lmi14(kp: Sequence[float], P: Any, delta: float, k: float) -> np.ndarray:
    """M = Abar P + P Abar^T + 2 delta I - 2 Bc Bc^T + k P (paper eq. 14, notes section 1)."""
    A = abar(kp)
    P = np.asarray(P, dtype=float)
    m = A @ P + P @ A.T + 2.0 * delta * np.eye(3) - 2.0 * BC @ BC.T + k * P
    return 0.5 * (m + m.T)


def lmi_report(kp: Sequence[float], P: Any, delta: float, k: float) -> dict:
    m = lmi14(kp, P, delta, k)
    eig = np.linalg.eigvalsh(m)
    mx = float(eig.max())
    return {"lmi_matrix": m.tolist(), "lmi_eigenvalues": eig.tolist(), "lmi_max_eigenvalue": mx,
            "lmi_margin": -mx, "lmi_satisfied": bool(mx < 0.0)}


def synthesize_P(kp: Sequence[float], delta: float, k: float, eps: float = SYNTH_EPS,
                 trace_max: float = SYNTH_TRACE_MAX) -> dict:
    """SDP: minimize t s.t. M(P) <= t I, P >= eps I, trace(P) <= trace_max (P symmetric 3 x 3).
    Solver CLARABEL, falling back to SCS. Returns P (symmetrised), the solver's t, status, solver."""
    import cvxpy as cp

    A = abar(kp)
    const = 2.0 * delta * np.eye(3) - 2.0 * BC @ BC.T
    errors = []
    for solver in ("CLARABEL", "SCS"):
        P = cp.Variable((3, 3), symmetric=True)
        t = cp.Variable()
        m = A @ P + P @ A.T + const + k * P
        cons = [0.5 * (m + m.T) << t * np.eye(3), P >> eps * np.eye(3), cp.trace(P) <= trace_max]
        prob = cp.Problem(cp.Minimize(t), cons)
        try:
            prob.solve(solver=solver)
        except Exception as exc:  # solver missing or failed: try the next one
            errors.append(f"{solver}: {exc}")
            continue
        if prob.status in ("optimal", "optimal_inaccurate") and P.value is not None:
            Pv = np.asarray(P.value, dtype=float)
            Pv = 0.5 * (Pv + Pv.T)
            return {"P": Pv.tolist(), "t": float(t.value), "status": prob.status, "solver": solver,
                    "eps": eps, "trace_max": trace_max}
        errors.append(f"{solver}: status {prob.status}")
    raise SynthesisError("; ".join(errors))


def closed_loop(n: int, lap: np.ndarray, kp: Sequence[float], kv: Sequence[float], P: np.ndarray, c: float,
                observer: str, qd: Sequence[float], md: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Notes section 2. Returns (A_cl, V) with state [zeta (3N); dhat (N, "paper" only)] and v = V state."""
    In = np.eye(n)
    kvr = np.asarray([kv], dtype=float)
    kpr = np.asarray([kp], dtype=float)
    zz = np.kron(In, abar(kp)) + np.kron(lap, c * BC @ kvr)
    vz = np.kron(lap, c * kvr) + np.kron(In, kpr)
    if observer != "paper":
        return zz, vz
    Q = np.diag(qd)
    zd = np.kron(In, BC) @ Q
    dz = -Q @ np.kron(lap.T @ lap, BC.T @ np.linalg.inv(P))
    dd = -np.diag(md)
    A = np.block([[zz, zd], [dz, dd]])
    V = np.hstack([vz, Q])
    return A, V


def predict_transient(s: dict, kv: Sequence[float], P: np.ndarray, horizon_s: float = PREDICT_HORIZON_S,
                      dt: float = PREDICT_DT_S) -> dict:
    """Exact linear oracle (F_L = 0, no saturation) from [initial] x, and the valve command
    u = w / phi, w = (v - Lf3h)/(th3 th6), phi = sqrt(max(ps - sgn(w) x3/Ap, sqrt_margin))."""
    n = s["n_nodes"]
    th1, th2, th3, th4, th5, th6 = s["theta"]
    ps, ap = s["supply_pressure_Pa"], s["piston_area_m2"]
    lap = np.asarray(s["laplacian"], dtype=float)
    A, V = closed_loop(n, lap, s["Kp"], kv, P, s["c"], s["observer"], s["Qd"], s["Md"])
    x0 = np.asarray(s["x0"], dtype=float)
    z0 = np.column_stack([x0[:, 0], x0[:, 1], -th1 * x0[:, 0] - th2 * x0[:, 1] + th3 * x0[:, 2]])
    state = np.concatenate([z0.ravel(), np.zeros(A.shape[0] - 3 * n)])
    steps = int(round(horizon_s / dt))
    t = np.arange(steps + 1) * dt
    phi_dt = scipy.linalg.expm(A * dt)
    traj = np.empty((steps + 1, state.size))
    traj[0] = state
    for i in range(steps):
        traj[i + 1] = phi_dt @ traj[i]
    z = traj[:, :3 * n].reshape(steps + 1, n, 3)
    x1, x2 = z[:, :, 0], z[:, :, 1]
    x3 = (z[:, :, 2] + th1 * x1 + th2 * x2) / th3
    v = traj @ V.T
    lf3 = th1 * th2 * x1 - (th1 - th2 ** 2 + th3 * th4) * x2 - (th2 * th3 + th3 * th5) * x3
    w = (v - lf3) / (th3 * th6)
    arg = ps - np.sign(w) * x3 / ap
    u = w / np.sqrt(np.maximum(arg, s["sqrt_margin_Pa"]))
    eig = np.linalg.eigvals(A)

    def peak(arr: np.ndarray) -> dict:
        k, i = np.unravel_index(int(np.argmax(np.abs(arr))), arr.shape)
        return {"value": float(arr[k, i]), "abs": float(abs(arr[k, i])), "node": int(i) + 1, "t_s": float(t[k])}

    return {
        "model": "exact linear oracle (notes section 2), F_L = 0, no saturation, d_hat(0) = 0",
        "horizon_s": horizon_s, "dt_s": dt,
        "closed_loop_max_real": float(eig.real.max()),
        "x1_min_m": np.min(x1, axis=0).tolist(), "x1_max_m": np.max(x1, axis=0).tolist(),
        "x1_peak": peak(x1), "x3_peak": peak(x3), "u_peak": peak(u),
        "u_max_abs_V": np.max(np.abs(u), axis=0).tolist(),
        "sqrt_arg_min_Pa": float(arg.min()),
        "final_spread_m": float(np.ptp(x1[-1])),
    }


def _mm(v: float) -> str:
    t = f"{v * 1e3:.1f}"
    return "0.0" if t == "-0.0" else t


def _fmt_complex(z: complex) -> str:
    if abs(z.imag) <= 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.6g}"
    return f"{z.real:.6g}{z.imag:+.6g}j"


def f32(v: float) -> float:
    """The binary32 value the core stores for v."""
    return float(np.float32(v))


def _core_check(name: str, value: float, key: str) -> None:
    is_int, lo, hi = PARAM_RANGES[name]
    with np.errstate(over="ignore"):
        fv = np.float32(value)
    if not np.isfinite(fv):
        problem = "value not finite"
    elif is_int and not float(fv).is_integer():
        problem = "value must be an integer"
    elif not np.float32(lo) <= fv <= np.float32(hi) or (name == "nbr_id" and 127 < fv < NBR_UNUSED):
        problem = "value out of range"
    else:
        return
    raise DesignError(key, f"{value:.9g} rejected by the controller core (parameter {name}): {problem}")


def node_params(s: dict, kv: Sequence[float], i: int) -> list[tuple[str, float]]:
    """Node i's (0-based) core parameters in the order of sil_node_params, as
    [(name or name[index], binary32 value)]. Raises DesignError like sil_node_params."""
    period_us = 1e6 / s["rate_hz"]
    if abs(period_us - math.floor(period_us + 0.5)) > 1e-6:
        raise DesignError("control.rate_hz", f"the period 1e6/rate_hz = {period_us:.6g} us must be a whole "
                                             "number of microseconds")
    obs = {"paper": 0, "local": 1, "none": 2}[s["observer"]]
    kp_key = "control.poles" if s["Kp_from_poles"] else "control.Kp"
    items: list[tuple[str, float, str]] = [
        ("node_id", float(i + 1), "topology.adjacency (node id)"),
        ("period_us", float(math.floor(period_us + 0.5)), "control.rate_hz"),
        ("consensus_divider", float(s["consensus_divider"]), "control.consensus_rate_hz"),
        ("linearization", 1.0 if s["linearization"] == "naive" else 0.0, "control.linearization"),
        ("observer", float(obs), "control.observer"),
    ]
    items += [(f"theta{k + 1}", s["theta"][k], f"plant.theta[{k}]") for k in range(6)]
    items += [("supply_pressure_Pa", s["supply_pressure_Pa"], "plant.supply_pressure_Pa"),
              ("piston_area_m2", s["piston_area_m2"], "plant.piston_area_m2")]
    items += [(f"kp{k}", s["Kp"][k], kp_key) for k in range(3)]
    items += [(f"kv{k}", kv[k], "control.P") for k in range(3)]
    items += [("c", s["c"], "control.c"), ("qd", s["Qd"][i], "control.Qd"), ("md", s["Md"][i], "control.Md"),
              ("local_gain_per_s", s["local_observer_gain_per_s"], "control.local_observer_gain_per_s"),
              ("valve_limit_V", s["valve_limit_V"], "control.valve_limit_V"),
              ("sqrt_margin_Pa", s["sqrt_margin_Pa"], "control.sqrt_margin_Pa"),
              ("nbr_timeout_us", float(math.floor(s["neighbour_timeout_s"] * 1e6 + 0.5)),
               "control.neighbour_timeout_s")]
    nbrs = [(j + 1, s["adjacency"][i][j]) for j in range(s["n_nodes"]) if j != i and s["adjacency"][i][j] > 0.0]
    if len(nbrs) > MAX_NEIGHBOURS:
        raise DesignError("topology.adjacency", f"node {i + 1} has more than {MAX_NEIGHBOURS} neighbours "
                                                "(the core's table)")
    for name, value, key in items:
        _core_check(name, value, key)
    for j, w in nbrs:
        _core_check("nbr_id", float(j), "topology.adjacency")
        _core_check("nbr_weight", w, "topology.adjacency")
    out = [(name, f32(value)) for name, value, _ in items]
    ids = [float(j) for j, _ in nbrs] + [float(NBR_UNUSED)] * (MAX_NEIGHBOURS - len(nbrs))
    wts = [f32(w) for _, w in nbrs] + [0.0] * (MAX_NEIGHBOURS - len(nbrs))
    out += [(f"nbr_id[{k}]", ids[k]) for k in range(MAX_NEIGHBOURS)]
    out += [(f"nbr_weight[{k}]", wts[k]) for k in range(MAX_NEIGHBOURS)]
    return out


def _configure_checks(s: dict, params: list[tuple[str, float]]) -> None:
    """The whole-set checks of mehas_ctl_configure (on the binary32 values): a node would refuse to arm."""
    p = dict(params)
    a0, a1, a2 = -p["kp0"], -p["kp1"], -p["kp2"]
    if not (a0 > 0 and a2 > 0 and a1 * a2 > a0):
        raise DesignError("control.poles" if s["Kp_from_poles"] else "control.Kp",
                          "not Hurwitz after rounding to binary32 (the core would refuse to arm)")
    T = p["period_us"] * 1e-6
    if p["local_gain_per_s"] * T > 0.5:
        raise DesignError("control.local_observer_gain_per_s",
                          f"gain * period = {p['local_gain_per_s'] * T:g} > 0.5: the core refuses it (Euler step)")
    if p["md"] * T > 1.0:
        raise DesignError("control.Md", f"Md * period = {p['md'] * T:g} > 1: the core refuses it")


# ================================================================================================
# The design
# ================================================================================================
def design(scn: dict, synthesize: bool = False) -> dict:
    """Compute the design for a parsed scenario (the dict tomllib returns). Raises DesignError for a
    bad scenario and SynthesisError when the SDP solvers fail. The result is JSON-serialisable."""
    s = load_scenario(scn, require_P=not synthesize)
    n = s["n_nodes"]
    kp, delta, k = s["Kp"], s["delta"], s["k"]
    warnings: list[str] = []
    res: dict[str, Any] = {"n_nodes": n}

    poles = kp_poles(kp)
    res["Kp"] = list(kp)
    res["Kp_source"] = "control.poles" if s["Kp_from_poles"] else "control.Kp"
    res["poles_given"] = s["poles_given"]
    res["poles"] = [[float(z.real), float(z.imag)] for z in poles]
    res["hurwitz"] = bool(np.all(poles.real < 0))

    lap = np.asarray(s["laplacian"])
    leig = np.linalg.eigvalsh(lap)
    res.update(adjacency=s["adjacency"], laplacian=s["laplacian"], laplacian_eigenvalues=leig.tolist(),
               lambda2=s["lambda2"], c=s["c"], c_given=s["c_given"], c_lambda2=s["c"] * s["lambda2"])
    if s["c"] * s["lambda2"] < 1.0 - 1e-12:
        warnings.append(f"control.c = {s['c']:g} gives c*lambda2 = {s['c'] * s['lambda2']:.4g} < 1: the paper's "
                        "proof (eqs. 21-22) needs c*lambda2 >= 1; LMI (14) does not cover this c "
                        f"(default c = 1/lambda2 = {1.0 / s['lambda2']:.6g})")
    res.update(delta=delta, k=k)

    given = None
    if s["P_given"] is not None:
        Pg = s["P_given"]
        given = {"P": Pg, "P_eigenvalues": np.linalg.eigvalsh(np.asarray(Pg)).tolist(), "Kv": kv_from_P(Pg),
                 **lmi_report(kp, Pg, delta, k)}
    res["given"] = given

    synth = None
    if synthesize:
        sol = synthesize_P(kp, delta, k)
        Ps = sol["P"]
        try:
            kvs = kv_from_P(Ps)
        except ValueError as exc:
            raise SynthesisError(f"the synthesized P is unusable: {exc}") from None
        synth = {**sol, "P_eigenvalues": np.linalg.eigvalsh(np.asarray(Ps)).tolist(), "Kv": kvs,
                 **lmi_report(kp, Ps, delta, k)}
        used, res["P_source"] = synth, "synthesized"
    else:
        used, res["P_source"] = given, "control.P"
    res["synthesis"] = synth
    res["P"] = used["P"]
    res["P_eigenvalues"] = used["P_eigenvalues"]
    res["Kv"] = used["Kv"]
    for key in ("lmi_matrix", "lmi_eigenvalues", "lmi_max_eigenvalue", "lmi_margin", "lmi_satisfied"):
        res[key] = used[key]

    kp_txt = "[" + ", ".join(f"{x:g}" for x in kp) + "]"
    if given is not None and not given["lmi_satisfied"]:
        tail = ("; the synthesized P is used instead" if synthesize
                else "; Theorem 1 gives no guarantee for this P (try --synthesize)")
        warnings.append(f"LMI (14) VIOLATED by control.P: largest eigenvalue {given['lmi_max_eigenvalue']:+.4g} >= 0 "
                        f"(Kp = {kp_txt}, delta = {delta:g}, k = {k:g}){tail}")
    if synth is not None and not synth["lmi_satisfied"]:
        warnings.append(f"LMI (14) VIOLATED by the synthesized P too: largest eigenvalue "
                        f"{synth['lmi_max_eigenvalue']:+.4g} >= 0; no P with trace(P) <= {SYNTH_TRACE_MAX:g} "
                        f"satisfies it for Kp = {kp_txt}, delta = {delta:g}, k = {k:g}")

    if s["observer"] == "paper":
        bad = [i for i, m in enumerate(s["Md"]) if not m > 1.0]
        if bad:
            warnings.append(f"control.Md[{bad[0]}] = {s['Md'][bad[0]]:g} <= 1: the paper's alpha = min(k lambda_min(P), "
                            "2 lambda_min(Md - I)) is not positive, so Theorem 1's bound does not apply")

    # parameter sets (errors here are scenario errors, exit 2)
    node_sets = [node_params(s, res["Kv"], i) for i in range(n)]
    for ps_ in node_sets:
        _configure_checks(s, ps_)
    res["node_params"] = [dict(p) for p in node_sets]

    # predicted initial transient
    pred = predict_transient(s, res["Kv"], np.asarray(res["P"], dtype=float))
    res["predicted"] = pred
    if pred["closed_loop_max_real"] >= 0.0:
        warnings.append(f"the continuous closed loop (notes section 2) is not asymptotically stable: largest real "
                        f"part of its eigenvalues {pred['closed_loop_max_real']:+.4g}")
    load_note = (f"; the prediction ignores the [load] (kind \"{s['load_kind']}\")" if s["load_kind"] != "none" else "")
    pred["load_ignored"] = s["load_kind"] != "none"
    pk = pred["x1_peak"]
    lo_all, hi_all = min(pred["x1_min_m"]), max(pred["x1_max_m"])
    if s["end_stops_m"] is not None:
        es = s["end_stops_m"]
        if lo_all < es[0] or hi_all > es[1]:
            i = int(np.argmax([max(es[0] - lo, hi - es[1]) for lo, hi in zip(pred["x1_min_m"], pred["x1_max_m"])]))
            warnings.append(f"predicted initial transient leaves plant.end_stops_m [{es[0] * 1e3:g}, {es[1] * 1e3:g}] mm: "
                            f"node {i + 1} reaches x1 in [{_mm(pred['x1_min_m'][i])}, {_mm(pred['x1_max_m'][i])}] mm "
                            f"(F_L = 0, first {pred['horizon_s']:g} s){load_note}")
    elif pk["abs"] > PAPER_STROKE_M:
        warnings.append(f"predicted initial transient reaches x1 = {pk['value'] * 1e3:.1f} mm on node {pk['node']} at "
                        f"t = {pk['t_s']:.3f} s, beyond the paper's {PAPER_STROKE_M * 1e3:g} mm stroke "
                        f"(|x1| > {PAPER_STROKE_M * 1e3:g} mm; no plant.end_stops_m given){load_note}")
    up = pred["u_peak"]
    if up["abs"] > s["valve_limit_V"]:
        warnings.append(f"predicted valve command reaches u = {up['value']:+.3g} V on node {up['node']} at "
                        f"t = {up['t_s']:.4f} s, beyond control.valve_limit_V = {s['valve_limit_V']:g} V "
                        "(the command saturates and the linear prediction no longer holds)" + load_note)
    fmax = s["piston_area_m2"] * (s["supply_pressure_Pa"] - s["return_pressure_Pa"])
    xp = pred["x3_peak"]
    if xp["abs"] > fmax:
        warnings.append(f"predicted force x3 = {xp['value']:+.4g} N on node {xp['node']} at t = {xp['t_s']:.4f} s "
                        f"exceeds the pressure bound Ap*(ps - pr) = {fmax:.4g} N" + load_note)
    elif pred["sqrt_arg_min_Pa"] < s["sqrt_margin_Pa"]:
        warnings.append(f"predicted ps - sgn(u) x3/Ap falls to {pred['sqrt_arg_min_Pa']:.4g} Pa, below "
                        f"control.sqrt_margin_Pa = {s['sqrt_margin_Pa']:g} Pa (the linearization is guarded there)" + load_note)

    res["observer"] = s["observer"]
    res["rate_hz"] = s["rate_hz"]
    res["valve_limit_V"] = s["valve_limit_V"]
    res["end_stops_m"] = s["end_stops_m"]
    res["warnings"] = warnings
    return res


# ================================================================================================
# Output
# ================================================================================================
def _g(v: float) -> str:
    """%.9g of the binary32 value, as mehas-sil --print-params prints it."""
    return f"{f32(v):.9g}"


def params_text(res: dict, i: int, source: str = "") -> str:
    """Node i's (1-based) parameter file (docs/node.md format)."""
    head = [f"# mehas node {i} core parameters, generated by `mehas design` (mehas_supervisor {_VERSION})",
            f"# from {source or 'a scenario'}; the mapping is sim/sil/sil_run.c sil_node_params,",
            "# values are binary32 printed with %.9g (compare with `mehas-sil SCENARIO --print-params`).",
            f"# P: {res['P_source']}; LMI (14) largest eigenvalue {res['lmi_max_eigenvalue']:+.6g} "
            f"(delta = {res['delta']:g}, k = {res['k']:g}): {'satisfied' if res['lmi_satisfied'] else 'VIOLATED'}",
            "# node_id is informative only: mehas-node takes the id from --node."]
    body = [f"{name} = {_g(v)}" for name, v in res["node_params"][i - 1].items()]
    return "\n".join(head + body) + "\n"


def write_params(res: dict, outdir: str | os.PathLike, source: str = "") -> list[str]:
    """Write OUTDIR/node<i>.params for every node; returns the paths."""
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(1, res["n_nodes"] + 1):
        path = d / f"node{i}.params"
        tmp = d / f".node{i}.params.tmp.{os.getpid()}"
        tmp.write_text(params_text(res, i, source), encoding="utf-8")
        os.replace(tmp, path)
        paths.append(str(path))
    return paths


def _vec(v: Sequence[float], fmt: str = ".6g") -> str:
    return "[" + ", ".join(format(float(x), fmt) for x in v) + "]"


def _mat(m: Sequence[Sequence[float]], fmt: str = ".6g") -> str:
    return "[" + ", ".join(_vec(r, fmt) for r in m) + "]"


def summary_text(res: dict, source: str = "") -> str:
    L = []
    L.append(f"mehas design: {source} ({res['n_nodes']} nodes, observer {res['observer']}, {res['rate_hz']:g} Hz)")
    L.append(f"  Kp        = {_vec(res['Kp'])}   ({res['Kp_source']})")
    L.append(f"  poles     = {', '.join(_fmt_complex(complex(a, b)) for a, b in res['poles'])}   "
             f"({'Hurwitz' if res['hurwitz'] else 'NOT Hurwitz'})")
    L.append(f"  Laplacian = {_mat(res['laplacian'], 'g')}")
    L.append(f"  eig(L)    = {_vec(res['laplacian_eigenvalues'])};  lambda2 = {res['lambda2']:.9g}")
    L.append(f"  c         = {res['c']:.9g} ({'control.c' if res['c_given'] else 'default 1/lambda2'}); "
             f"c*lambda2 = {res['c_lambda2']:.6g}")
    g = res["given"]
    if g is not None:
        L.append(f"  P (control.P) = {_mat(g['P'])}")
        L.append(f"    LMI (14), delta = {res['delta']:g}, k = {res['k']:g}: eigenvalues {_vec(g['lmi_eigenvalues'], '.4g')}; "
                 f"largest {g['lmi_max_eigenvalue']:+.6g} -> {'satisfied' if g['lmi_satisfied'] else 'VIOLATED'}"
                 f" (margin {g['lmi_margin']:+.4g})")
    sy = res["synthesis"]
    if sy is not None:
        L.append(f"  P (synthesized, {sy['solver']} {sy['status']}, minimize t s.t. M(P) <= tI, P >= {sy['eps']:g} I, "
                 f"trace P <= {sy['trace_max']:g}; t = {sy['t']:.6g})")
        L.append(f"    = {_mat(sy['P'])}")
        L.append(f"    LMI (14), delta = {res['delta']:g}, k = {res['k']:g}: eigenvalues {_vec(sy['lmi_eigenvalues'], '.4g')}; "
                 f"largest {sy['lmi_max_eigenvalue']:+.6g} -> {'satisfied' if sy['lmi_satisfied'] else 'VIOLATED'}")
    L.append(f"  Kv = -Bc^T P^-1 = {_vec(res['Kv'], '.9g')}   (P: {res['P_source']})")
    p = res["predicted"]
    L.append(f"  predicted transient ({p['horizon_s']:g} s, F_L = 0, exact linear oracle): "
             f"max |x1| = {p['x1_peak']['abs'] * 1e3:.2f} mm (node {p['x1_peak']['node']}, t = {p['x1_peak']['t_s']:.3f} s), "
             f"max |u| = {p['u_peak']['abs']:.3g} V (node {p['u_peak']['node']}, t = {p['u_peak']['t_s']:.4f} s), "
             f"max |x3| = {p['x3_peak']['abs']:.4g} N, spread at {p['horizon_s']:g} s = {p['final_spread_m'] * 1e3:.3g} mm")
    for w in res["warnings"]:
        L.append(f"warning: {w}")
    if not res["warnings"]:
        L.append("  no warnings")
    return "\n".join(L) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="mehas design",
        description="Design check for a mehas scenario: Kp, graph, LMI (14), Kv, transient warnings, "
                    "node parameter files (docs/design.md).")
    ap.add_argument("scenario", metavar="SCENARIO.toml")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    ap.add_argument("--synthesize", action="store_true",
                    help="find P by an SDP (cvxpy, CLARABEL then SCS) and use it for Kv and the files")
    ap.add_argument("-o", dest="outdir", metavar="OUTDIR", help="write OUTDIR/node<i>.params for every node")
    ap.add_argument("--strict", action="store_true", help="exit 1 when there is any warning (e.g. LMI violated)")
    try:
        args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # usage error (2, message already printed) or --help (0)
        return exc.code if isinstance(exc.code, int) else 2
    path = args.scenario
    try:
        with open(path, "rb") as fh:
            scn = tomllib.load(fh)
    except OSError as exc:
        print(f"mehas design: {path}: cannot open: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except tomllib.TOMLDecodeError as exc:
        print(f"mehas design: {path}: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    try:
        res = design(scn, synthesize=args.synthesize)
    except DesignError as exc:
        print(f"mehas design: {path}: {exc}", file=sys.stderr)
        return 2
    except SynthesisError as exc:
        print(f"mehas design: {path}: control.P: LMI synthesis failed: {exc}", file=sys.stderr)
        return 1
    res["scenario"] = str(path)
    res["files"] = []
    if args.outdir is not None:
        try:
            res["files"] = write_params(res, args.outdir, str(path))
        except OSError as exc:
            print(f"mehas design: {args.outdir}: cannot write: {exc}", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        out = summary_text(res, str(path))
        for f in res["files"]:
            out += f"wrote {f}\n"
        sys.stdout.write(out)
    return 1 if args.strict and res["warnings"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
