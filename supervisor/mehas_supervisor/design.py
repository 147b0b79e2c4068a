"""``mehas design``: gains, graph, LMI (14) check or synthesis, transient prediction, node parameter files.

Everything follows Qi et al. (Sections 3-5) with the corrections of docs/sources.md §1-2:

- ``Kp`` from ``[control] poles`` (``Kp = -(a0, a1, a2)`` of ``s^3 + a2 s^2 + a1 s + a0``) or the given
  ``Kp``, which must be Hurwitz;
- the Laplacian ``L = D - A`` of the weighted undirected graph, its eigenvalues, ``lambda2`` and
  ``c`` (given, or ``1/lambda2``); for a directed graph (``[topology] directed = true``) instead the
  spanning-tree roots and the Fax-Murray per-eigenvalue test (:func:`directed_report`), and with a
  ``[leader]`` the leader-follower loop's abscissa (docs/core.md "Leader and followers");
- LMI (14) ``M = Abar P + P Abar^T + 2 delta I - 2 Bc Bc^T + k P < 0`` with ``Abar = Ac + Bc Kp``, for the
  given ``P`` and, with ``synthesize=True``, a ``P`` found by a cvxpy SDP;
- ``Kv = -Bc^T P^-1``;
- the initial transient predicted by the exact linear oracle (docs/sources.md §2, ``F_L = 0``) and the valve
  command along it, with warnings when it leaves the stroke or the valve range;
- the per-node core parameter sets exactly as ``sim/sil/sil_run.c`` ``sil_node_params`` maps them.

The scenario is read and validated by the C loader (``sim/sil/scenario.c``, through
``mehas-sil --check --json``): there is no second implementation of the format here. A problem
raises :class:`DesignError` whose text is the loader's line, ``file: section.key: problem``. The
design maths on top (LMI, SDP, the oracle's transient) is numpy, scipy and cvxpy. See
docs/design.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from . import consensus_theory as CT
from . import scenario as S

import numpy as np
import scipy.linalg

try:  # the package version, for the parameter-file header
    from . import __version__ as _VERSION
except ImportError:  # run as a plain script
    _VERSION = "?"

AC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
BC = np.array([[0.0], [0.0], [1.0]])

DEFAULT_DELTA = 0.1
DEFAULT_K = 1.0
PAPER_STROKE_M = 0.080         # paper Section 5: "The range of the hydraulic cylinder is 80 mm"
BUS_LOAD_WARN = 0.70           # share of the bitrate the planned traffic may take (docs/bus.md)
PREDICT_HORIZON_S = 3.0
PREDICT_DT_S = 2.5e-4
SYNTH_EPS = 1e-6               # P >= eps I
SYNTH_TRACE_MAX = 1e3          # trace(P) <= 1e3

class DesignError(ValueError):
    """A scenario problem: ``str(e)`` is the C loader's one line, ``"<file>: <section>.<key>: <problem>"``."""

    @property
    def key(self) -> str:
        parts = str(self).split(": ", 2)
        return parts[1] if len(parts) == 3 else ""

    @property
    def problem(self) -> str:
        return str(self).split(": ", 2)[-1]


class SynthesisError(RuntimeError):
    """The SDP solvers failed (not a scenario problem)."""


# ================================================================================================
# The scenario, from the C loader (mehas_supervisor.scenario: `mehas-sil --check --json`)
# ================================================================================================
def laplacian(adj: Sequence[Sequence[float]]) -> list[list[float]]:
    """L = D - A of the weighted undirected graph."""
    a = np.asarray(adj, dtype=float)
    return (np.diag(a.sum(axis=1)) - a).tolist()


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


def resolve(scn: dict | str | os.PathLike, synthesize: bool = False, name: str | None = None) -> dict:
    """The scenario as the C loader resolves it (defaults, Kp, lambda2, c, Kv, node parameter
    sets checked by both core builds). scn is a dict (written out as TOML), or a file path.
    With synthesize, a missing control.P is allowed (an identity placeholder stands in for the
    loader's check; "P_given" is then None). Raises DesignError with the loader's line."""
    if isinstance(scn, dict):
        text, label = S.to_toml(scn), name or "scenario"
    else:
        label = name or str(scn)
        try:  # the loader first: a file it refuses (missing, a directory, binary...) gets its message
            S.check(scn)
        except S.ScenarioError as exc:
            if not (synthesize and str(exc).endswith("control.P: missing required key")):
                raise DesignError(str(exc)) from None
        try:
            text = Path(scn).read_text(encoding="utf-8")
        except OSError as exc:
            raise DesignError(f"{label}: cannot open: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise DesignError(f"{label}: not a text file (UTF-8)") from None
    try:
        s = S.check_text(text, label)
        s["P_given"] = s["P"]
    except S.ScenarioError as exc:
        if not (synthesize and str(exc).endswith("control.P: missing required key")):
            raise DesignError(str(exc)) from None
        try:
            s = S.check_text(S.with_placeholder_P(text), label)
        except S.ScenarioError as exc2:
            raise DesignError(str(exc2)) from None
        s["P_given"] = None
    s["text"] = text
    s["laplacian"] = laplacian(s["adjacency"])
    return s


def kv_for(s: dict, P: Sequence[Sequence[float]]) -> tuple[list[float], list[dict]]:
    """Kv and the node parameter sets for P in place of the scenario's control.P, through the C
    loader and both core builds (`mehas-sil --check --P`). Raises DesignError."""
    try:
        r = S.check_text(s["text"] if s["P_given"] is not None else S.with_placeholder_P(s["text"]),
                         s["scenario"], P=P)
    except S.ScenarioError as exc:
        raise DesignError(str(exc)) from None
    return r["Kv"], r["node_params"]


# ================================================================================================
# Numerics
# ================================================================================================
def abar(kp: Sequence[float]) -> np.ndarray:
    return AC + BC @ np.asarray([kp], dtype=float)


def lmi14(kp: Sequence[float], P: Any, delta: float, k: float) -> np.ndarray:
    """M = Abar P + P Abar^T + 2 delta I - 2 Bc Bc^T + k P (paper eq. 14, docs/sources.md §1)."""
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
        "model": "exact linear oracle (docs/sources.md §2), F_L = 0, no saturation, d_hat(0) = 0",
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


# ================================================================================================
# The design
# ================================================================================================
def directed_report(s: dict) -> dict:
    """The design checks of a directed graph (docs/design.md, "Directed graphs and delays"): the
    spanning-tree roots (Ren & Beard 2005, Lemma 3.1) and, for every eigenvalue lambda_k of L,
    the spectral abscissa of Abar + c lambda_k Bc Kv (Fax & Murray 2004, Theorem 3: the loop is
    stable iff every one is < 0). Exact for the linear model; LMI (14) with c lambda2 >= 1 assumes
    a symmetric L and is not used."""
    roots = CT.spanning_tree_roots(s["adjacency"])
    modes = CT.directed_stability(s["adjacency"], s["Kp"], s["Kv"], s["c"])
    lam = np.linalg.eigvals(np.asarray(s["laplacian"], dtype=float))
    nz = sorted(lam, key=abs)[1:]
    min_re = float(min(z.real for z in nz)) if nz else float("nan")
    return {"spanning_tree_roots": roots, "criterion": "Fax & Murray 2004, Theorem 3 (per-eigenvalue)",
            "modes": [{"lambda": [m.laplacian_eig.real, m.laplacian_eig.imag], "abscissa": m.abscissa} for m in modes],
            "max_abscissa": max(m.abscissa for m in modes), "stable": all(m.abscissa < 0.0 for m in modes),
            "min_re_nonzero": min_re, "c_recommended": 1.0 / min_re if min_re > 0 else None}


def design(scn: dict | str | os.PathLike, synthesize: bool = False, name: str | None = None) -> dict:
    """Compute the design for a scenario (a dict of tables, or a file path). Raises DesignError
    for a bad scenario and SynthesisError when the SDP solvers fail. The result is JSON-serialisable."""
    s = resolve(scn, synthesize, name)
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
    directed = bool(s.get("directed", False))
    leig = np.linalg.eigvals(lap).real if directed else np.linalg.eigvalsh(lap)
    res.update(adjacency=s["adjacency"], laplacian=s["laplacian"], laplacian_eigenvalues=sorted(leig.tolist()),
               lambda2=s["lambda2"], c=s["c"], c_given=s["c_given"], c_lambda2=s["c"] * s["lambda2"])
    res["directed"] = directed
    if directed:
        res["directed_design"] = directed_report(s)   # replaces the LMI-lambda2 route (symmetric L only)
        if not res["directed_design"]["stable"]:
            m = max(res["directed_design"]["modes"], key=lambda d: d["abscissa"])
            warnings.append(f"the directed closed loop is NOT stable (Fax & Murray 2004, Theorem 3): "
                            f"Abar + c lambda_k Bc Kv for lambda_k = {_fmt_complex(complex(*m['lambda']))} has an "
                            f"eigenvalue with real part {m['abscissa']:+.4g} >= 0 (c = {s['c']:g})")
    ld = s.get("leader")
    res["leader_design"] = None
    if ld is not None:  # docs/core.md "Leader and followers": the loop with the reference is linear
        M, _ = CT.leader_follower_loop(s["adjacency"], ld["node"], s["Kp"], s["Kv"], s["c"])
        ab = float(np.max(np.linalg.eigvals(M).real))
        res["leader_design"] = {"node": ld["node"], "reference": ld["reference"], "abscissa": ab, "tracks": ab < 0.0}
        if ab >= 0.0:
            warnings.append(f"the leader-follower loop does not track: its matrix M (docs/core.md) has an eigenvalue "
                            f"with real part {ab:+.4g} >= 0")
    if not directed and s["c"] * s["lambda2"] < 1.0 - 1e-12:
        warnings.append(f"control.c = {s['c']:g} gives c*lambda2 = {s['c'] * s['lambda2']:.4g} < 1: the paper's "
                        "proof (eqs. 21-22) needs c*lambda2 >= 1; LMI (14) does not cover this c "
                        f"(default c = 1/lambda2 = {1.0 / s['lambda2']:.6g})")
    res.update(delta=delta, k=k)

    given = None
    if s["P_given"] is not None:
        Pg = s["P_given"]
        given = {"P": Pg, "P_eigenvalues": np.linalg.eigvalsh(np.asarray(Pg)).tolist(), "Kv": s["Kv"],
                 **lmi_report(kp, Pg, delta, k)}
    res["given"] = given

    synth = None
    if synthesize:
        sol = synthesize_P(kp, delta, k)
        Ps = sol["P"]
        if not np.all(np.linalg.eigvalsh(np.asarray(Ps)) > 0.0):
            raise SynthesisError("the synthesized P is not positive definite")
        kvs, synth_sets = kv_for(s, Ps)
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
    if given is not None and not given["lmi_satisfied"] and not directed:
        tail = ("; the synthesized P is used instead" if synthesize
                else "; Theorem 1 gives no guarantee for this P (try --synthesize)")
        warnings.append(f"LMI (14) VIOLATED by control.P: largest eigenvalue {given['lmi_max_eigenvalue']:+.4g} >= 0 "
                        f"(Kp = {kp_txt}, delta = {delta:g}, k = {k:g}){tail}")
    if synth is not None and not synth["lmi_satisfied"] and not directed:
        warnings.append(f"LMI (14) VIOLATED by the synthesized P too: largest eigenvalue "
                        f"{synth['lmi_max_eigenvalue']:+.4g} >= 0; no P with trace(P) <= {SYNTH_TRACE_MAX:g} "
                        f"satisfies it for Kp = {kp_txt}, delta = {delta:g}, k = {k:g}")

    if s["observer"] == "paper":
        bad = [i for i, m in enumerate(s["Md"]) if not m > 1.0]
        if bad:
            warnings.append(f"control.Md[{bad[0]}] = {s['Md'][bad[0]]:g} <= 1: the paper's alpha = min(k lambda_min(P), "
                            "2 lambda_min(Md - I)) is not positive, so Theorem 1's bound does not apply")

    # the parameter sets the C mapping gives and both core builds accept (the loader checked them)
    res["node_params"] = synth_sets if synthesize else s["node_params"]

    # predicted initial transient
    pred = predict_transient(s, res["Kv"], np.asarray(res["P"], dtype=float))
    res["predicted"] = pred
    if pred["closed_loop_max_real"] >= 0.0:
        warnings.append(f"the continuous closed loop (docs/sources.md §2) is not asymptotically stable: largest real "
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

    # the field bus the plan needs (the C bus model, sim/bus: worst-case stuffing, docs/bus.md)
    res["bus_plan"] = s.get("bus_plan")
    classic = (s.get("bus_plan") or {}).get("classic_1M")
    own = (s.get("bus_plan") or {}).get("scenario")
    if own is not None:  # the scenario names its bus: judge that one
        bus = s["bus"]
        rate = (f"{bus['bitrate_bps'] / 1e6:g} Mbit/s" if bus["kind"] == "classic" else
                f"{bus['bitrate_bps'] / 1e6:g}/{bus['data_bitrate_bps'] / 1e6:g} Mbit/s")
        if own["offered_load"] > BUS_LOAD_WARN:
            warnings.append(f"the planned field-bus traffic needs {100 * own['offered_load']:.0f} % of the scenario's "
                            f"{'classic CAN' if bus['kind'] == 'classic' else 'CAN FD'} at {rate} (more than "
                            f"{100 * BUS_LOAD_WARN:.0f} %): {n} nodes broadcasting at control.consensus_rate_hz = "
                            f"{s['consensus_rate_hz']:g} Hz"
                            f"{' with two frames each (observer paper)' if s['observer'] == 'paper' else ''}; "
                            f"lower the exchange rate or raise bus.bitrate_bps")
    elif classic is not None and classic["offered_load"] > BUS_LOAD_WARN:
        fd = s["bus_plan"]["fd_1M_5M"]["offered_load"]
        warnings.append(f"the planned field-bus traffic needs {100 * classic['offered_load']:.0f} % of classic CAN at "
                        f"1 Mbit/s (more than {100 * BUS_LOAD_WARN:.0f} %): {n} nodes broadcasting at "
                        f"control.consensus_rate_hz = {s['consensus_rate_hz']:g} Hz"
                        f"{' with two frames each (observer paper)' if s['observer'] == 'paper' else ''}; "
                        f"lower the exchange rate, or use CAN FD at 1/5 Mbit/s ({100 * fd:.0f} %)")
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
    dd = res.get("directed_design")
    if dd is not None:
        L.append(f"  directed graph: spanning-tree roots {dd['spanning_tree_roots']} (Ren & Beard 2005, Lemma 3.1)")
        L.append(f"  c         = {res['c']:.9g} ({'control.c' if res['c_given'] else 'default 1/min Re lambda_k'}); "
                 f"min Re lambda_k (nonzero) = {dd['min_re_nonzero']:.9g}")
        L.append(f"  Fax & Murray (2004, Th. 3): max Re eig(Abar + c lambda_k Bc Kv) per eigenvalue lambda_k of L:")
        for m in dd["modes"]:
            L.append(f"    lambda = {_fmt_complex(complex(*m['lambda']))}: {m['abscissa']:+.6g}")
        L.append(f"    -> {'stable' if dd['stable'] else 'NOT stable'} (largest {dd['max_abscissa']:+.6g})")
    else:
        L.append(f"  eig(L)    = {_vec(res['laplacian_eigenvalues'])};  lambda2 = {res['lambda2']:.9g}")
        L.append(f"  c         = {res['c']:.9g} ({'control.c' if res['c_given'] else 'default 1/lambda2'}); "
                 f"c*lambda2 = {res['c_lambda2']:.6g}")
    lds = res.get("leader_design")
    if lds is not None:
        L.append(f"  leader: node {lds['node']} tracks a {lds['reference']}; the followers apply Kp to zeta_i - "
                 f"(weighted mean of their in-neighbours): max Re eig(M) = {lds['abscissa']:+.6g} -> "
                 f"{'tracks' if lds['tracks'] else 'does NOT track'} (the transient below ignores the reference)")
    g = res["given"] if dd is None else None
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
        res = design(Path(path), synthesize=args.synthesize, name=path)
    except DesignError as exc:
        print(f"mehas design: {exc}", file=sys.stderr)
        return 2
    except SynthesisError as exc:
        print(f"mehas design: {path}: control.P: LMI synthesis failed: {exc}", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # mehas-sil missing
        print(f"mehas design: {exc}", file=sys.stderr)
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
