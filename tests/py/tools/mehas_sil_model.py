#!/usr/bin/env python3
"""A slow Python stand-in for ``mehas-sil``, used only to check the Python test suite itself
(that its tests pass on a correct implementation and fail on flawed ones). It is NOT the
system under test and nothing in tests/py runs it by default.

Usage, same contract as the C program:
    mehas_sil_model.py SCENARIO.toml [--numeric float|fixed] -o OUT.csv [--duration-s S]

To use it in place of the binary: make a directory holding an executable ``mehas-sil`` that
runs this file with the venv's python, and set MEHAS_BIN_DIR to it.

Sampled-data model: each period T the node reads its own state, uses neighbour states (and,
for the paper observer, the neighbours' scalars s_j) sent ``neighbour_delay_periods`` earlier
and refreshed every rate/consensus_rate periods, computes u (naive: from x(t_k); predictive:
from the state predicted to t_k + T/2 by one Euler step of the model with the naive u, the
local observer's dhat included), integrates its observer with Euler, and the plant advances
with RK4 sub-steps, u held. "fixed" is the same computation with states quantized on input
(a crude emulation). Environment MEHAS_MODEL_FLAW selects deliberate flaws for mutation
checks of the tests: no_dist_pred, no_delay_comp, bad_header, extra_row, stderr_two_lines,
ignore_load, dhat_init, c_ignored.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

try:
    import tomllib as toml_reader  # Python 3.11+
except ImportError:  # pragma: no cover
    import tomli as toml_reader

PROG = "mehas-sil"
FLAW = os.environ.get("MEHAS_MODEL_FLAW", "")


class BadInput(Exception):
    pass


def die(msg: str) -> None:
    sys.stderr.write(f"{PROG}: {msg}\n")
    if FLAW == "stderr_two_lines":
        sys.stderr.write("extra line\n")
    sys.exit(2)


KNOWN = {
    "plant": {"theta", "supply_pressure_Pa", "return_pressure_Pa", "piston_area_m2",
              "valve_limit_V", "end_stops_m", "substeps"},
    "load": {"kind", "amplitude_N", "omega_rad_s"},
    "topology": {"adjacency"},
    "control": {"rate_hz", "consensus_rate_hz", "Kp", "poles", "P", "c", "observer", "Qd", "Md",
                "local_observer_gain_per_s", "linearization", "valve_limit_V", "sqrt_margin_Pa",
                "neighbour_delay_periods", "neighbour_timeout_s", "delta", "k"},
    "initial": {"x"},
    "run": {"duration_s"},
}


def load_scenario(path: str) -> dict:
    def err(key, problem):
        raise BadInput(f"{path}: {key}: {problem}")

    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise BadInput(f"{path}: cannot read: {exc.strerror}")
    try:
        doc = toml_reader.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, toml_reader.TOMLDecodeError) as exc:
        raise BadInput(f"{path}: malformed TOML: {str(exc).splitlines()[0]}")
    for k, v in doc.items():
        if k not in KNOWN:
            err(k, "unknown table" if isinstance(v, dict) else "unknown key")
        if not isinstance(v, dict):
            err(k, "expected a table")
        for kk in v:
            if kk not in KNOWN[k]:
                err(f"{k}.{kk}", "unknown key")

    def get(table, key, required=True):
        t = doc.get(table, {})
        if key not in t:
            if required:
                err(f"{table}.{key}", "missing required key")
            return None
        return t[key]

    def num(table, key, required=True, default=None, lo=None, lo_open=True):
        v = get(table, key, required)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            err(f"{table}.{key}", "expected a number")
        v = float(v)
        if not math.isfinite(v):
            err(f"{table}.{key}", f"not finite: {v}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            err(f"{table}.{key}", f"must be > {lo}")
        return v

    def vec(table, key, n, required=True, default=None):
        v = get(table, key, required)
        if v is None:
            return default
        if not isinstance(v, list) or any(isinstance(a, bool) or not isinstance(a, (int, float))
                                          for a in v):
            err(f"{table}.{key}", "expected an array of numbers")
        if n is not None and len(v) != n:
            err(f"{table}.{key}", f"expected {n} values, got {len(v)}")
        out = [float(a) for a in v]
        if not all(math.isfinite(a) for a in out):
            err(f"{table}.{key}", "not finite")
        return out

    def mat(table, key, rows=None, cols=None):
        v = get(table, key)
        if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
            err(f"{table}.{key}", "expected an array of arrays")
        if rows is not None and len(v) != rows:
            err(f"{table}.{key}", f"expected {rows} rows, got {len(v)}")
        for r in v:
            if any(isinstance(a, bool) or not isinstance(a, (int, float)) for a in r):
                err(f"{table}.{key}", "expected numbers")
            if cols is not None and len(r) != cols:
                err(f"{table}.{key}", f"expected {cols} columns")
        m = [[float(a) for a in r] for r in v]
        if any(not math.isfinite(a) for r in m for a in r):
            err(f"{table}.{key}", "not finite")
        return m

    s: dict = {}
    s["theta"] = vec("plant", "theta", 6)
    s["ps"] = num("plant", "supply_pressure_Pa", lo=0.0)
    s["pr"] = num("plant", "return_pressure_Pa", lo=0.0, lo_open=False)
    if s["ps"] <= s["pr"]:
        err("plant.supply_pressure_Pa", "must exceed plant.return_pressure_Pa")
    s["ap"] = num("plant", "piston_area_m2", lo=0.0)
    s["valve"] = num("plant", "valve_limit_V", False, 10.0, lo=0.0)
    es = get("plant", "end_stops_m", False)
    if es is not None:
        es = vec("plant", "end_stops_m", 2)
        if not es[0] < es[1]:
            err("plant.end_stops_m", "min must be < max")
    s["stops"] = es
    sub = get("plant", "substeps", False)
    if sub is None:
        sub = 4
    if isinstance(sub, bool) or not isinstance(sub, int) or sub < 1:
        err("plant.substeps", "expected an integer >= 1")
    s["substeps"] = sub

    x = get("initial", "x")
    adj = get("topology", "adjacency")
    if not isinstance(adj, list) or not all(isinstance(r, list) for r in adj):
        err("topology.adjacency", "expected an array of arrays")
    n = len(adj)
    if n == 0 or any(len(r) != n for r in adj):
        err("topology.adjacency", "not square")
    adj = mat("topology", "adjacency", n, n)
    for i in range(n):
        if adj[i][i] != 0:
            err("topology.adjacency", f"diagonal a[{i}][{i}] = {adj[i][i]} is not zero")
        for j in range(n):
            if adj[i][j] < 0:
                err("topology.adjacency", f"negative weight a[{i}][{j}]")
            if adj[i][j] != adj[j][i]:
                err("topology.adjacency",
                    f"not symmetric: a[{i}][{j}] = {adj[i][j]} but a[{j}][{i}] = {adj[j][i]}")
    L = np.diag(np.sum(adj, axis=1)) - np.asarray(adj)
    ev = np.sort(np.linalg.eigvalsh(L))
    if n > 1 and ev[1] <= 1e-9:
        err("topology.adjacency", "graph is not connected")
    s["adj"] = adj
    s["n"] = n
    xm = mat("initial", "x", None, 3)
    if len(xm) != n:
        err("initial.x", f"{len(xm)} rows but topology.adjacency has {n} nodes")
    bound = s["ap"] * (s["ps"] - s["pr"])
    for i, r in enumerate(xm):
        if abs(r[2]) > bound:
            err("initial.x", f"node {i + 1}: |x3| > Ap (ps - pr)")
        if es is not None and not es[0] <= r[0] <= es[1]:
            err("initial.x", f"node {i + 1}: x1 outside plant.end_stops_m")
    s["x0"] = xm

    kind = get("load", "kind", False) or "none"
    if kind not in ("none", "sine", "constant"):
        err("load.kind", f"unknown kind {kind!r}")
    s["load_kind"] = kind
    s["amp"] = vec("load", "amplitude_N", n, kind != "none", [0.0] * n)
    s["omega"] = num("load", "omega_rad_s", kind == "sine", 0.0)

    rate = num("control", "rate_hz", lo=0.0)
    crate = num("control", "consensus_rate_hz", False, rate, lo=0.0)
    div = rate / crate
    if crate > rate or abs(div - round(div)) > 1e-9:
        err("control.consensus_rate_hz", "rate_hz / consensus_rate_hz must be an integer >= 1")
    s["rate"], s["div"] = rate, int(round(div))
    kp = vec("control", "Kp", 3, False)
    poles = vec("control", "poles", 3, False)
    if kp is None and poles is None:
        err("control.Kp", "missing (give control.Kp or control.poles)")
    if kp is None:
        co = np.real(np.poly(poles))
        kp = [-float(co[3]), -float(co[2]), -float(co[1])]
    s["kp"] = kp
    P = mat("control", "P", 3, 3)
    Pn = np.asarray(P)
    if not np.allclose(Pn, Pn.T, rtol=0, atol=0):
        err("control.P", "not symmetric")
    if np.linalg.eigvalsh(Pn).min() <= 0:
        err("control.P", "not positive definite")
    s["prow"] = [float(v) for v in np.linalg.inv(Pn)[2]]
    s["c"] = num("control", "c", False, 1.0 / float(ev[1]) if n > 1 else 1.0, lo=0.0)
    if FLAW == "c_ignored":
        s["c"] = 1.0 / ev[1]
    obs = get("control", "observer", False) or "local"
    if obs not in ("paper", "local", "none"):
        err("control.observer", f"unknown observer {obs!r}")
    s["obs"] = obs
    s["q"] = vec("control", "Qd", n, False, [10.0] * n)
    s["m"] = vec("control", "Md", n, False, [4.0] * n)
    s["l"] = num("control", "local_observer_gain_per_s", False, 50.0, lo=0.0)
    lin = get("control", "linearization", False) or "predictive"
    if lin not in ("predictive", "naive"):
        err("control.linearization", f"unknown {lin!r}")
    s["lin"] = lin
    s["delay"] = int(get("control", "neighbour_delay_periods", False) or 1)
    s["duration"] = num("run", "duration_s", lo=0.0)
    return s


def simulate(s: dict, duration: float, fixed: bool):
    th1, th2, th3, th4, th5, th6 = s["theta"]
    ps, ap, n, A = s["ps"], s["ap"], s["n"], s["adj"]
    kp, prow, c, q, m, l, obs = s["kp"], s["prow"], s["c"], s["q"], s["m"], s["l"], s["obs"]
    kv = [-v for v in prow]
    T = 1.0 / s["rate"]
    vlim = s["valve"]
    kind, amp, om = s["load_kind"], s["amp"], s["omega"]
    if FLAW == "ignore_load":
        kind = "none"

    def FL(i, t):
        if kind == "sine":
            return amp[i] * math.sin(om * t)
        if kind == "constant":
            return amp[i]
        return 0.0

    def f(xx, u, fl):
        sg = 1.0 if u > 0 else (-1.0 if u < 0 else 0.0)
        phi = math.sqrt(max(ps - sg * xx[2] / ap, 0.0))
        return [xx[1], -th1 * xx[0] - th2 * xx[1] + th3 * xx[2] - th3 * fl,
                -th4 * xx[1] - th5 * xx[2] + th6 * phi * u]

    def zf(xx):
        return [xx[0], xx[1], -th1 * xx[0] - th2 * xx[1] + th3 * xx[2]]

    def lf3(xx):
        return th1 * th2 * xx[0] - (th1 - th2 * th2 + th3 * th4) * xx[1] - (th2 * th3 + th3 * th5) * xx[2]

    def fl_u(xx, v):
        w = (v - lf3(xx)) / (th3 * th6)
        sg = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
        return w / math.sqrt(max(ps - sg * xx[2] / ap, 1e4))

    def quant(xx):
        if not fixed:
            return xx
        return [round(xx[0] * 2 ** 24) / 2 ** 24, round(xx[1] * 2 ** 20) / 2 ** 20,
                round(xx[2] * 2 ** 12) / 2 ** 12]

    x = [list(r) for r in s["x0"]]
    deg = [sum(r) for r in A]
    dh = [0.0] * n
    xi = [(0.0 if FLAW == "dhat_init" else -l * x[i][1]) for i in range(n)]
    K = int(round(duration * s["rate"]))
    hist = []
    held = None
    s_prev = [0.0] * n
    rows = []
    delay = 0 if FLAW == "no_delay_comp" else s["delay"]
    for k in range(K):
        t = k * T
        xm = [quant(x[i]) for i in range(n)]
        zs = [zf(xm[i]) for i in range(n)]
        if obs == "local":
            dl = [xi[i] + l * xm[i][1] for i in range(n)]
            zc = [[zs[i][0], zs[i][1], zs[i][2] + dl[i]] for i in range(n)]
        else:
            dl = [0.0] * n
            zc = zs
        hist.append(([list(r) for r in zc], list(s_prev)))
        if k % s["div"] == 0:
            held = hist[max(0, len(hist) - 1 - delay)]
        nz, ns = held
        us, snew = [], [0.0] * n
        for i in range(n):
            e = [0.0, 0.0, 0.0]
            for j in range(n):
                if j != i and A[i][j] != 0:
                    for r in range(3):
                        e[r] += A[i][j] * (zc[i][r] - nz[j][r])
            snew[i] = sum(prow[r] * e[r] for r in range(3))
            extra = q[i] * dh[i] if obs == "paper" else (th2 * dl[i] if obs == "local" else 0.0)
            v = c * sum(kv[r] * e[r] for r in range(3)) + sum(kp[r] * zc[i][r] for r in range(3)) + extra
            u = fl_u(xm[i], v)
            if s["lin"] == "predictive":
                fl_hat = (-dl[i] / th3) if (obs == "local" and FLAW != "no_dist_pred") else 0.0
                dx = f(xm[i], u, fl_hat)
                xp = [xm[i][r] + 0.5 * T * dx[r] for r in range(3)]
                zp = zf(xp)
                zpc = [zp[0], zp[1], zp[2] + dl[i]]
                ep = [e[r] + deg[i] * (zpc[r] - zc[i][r]) for r in range(3)]
                v = c * sum(kv[r] * ep[r] for r in range(3)) + sum(kp[r] * zpc[r] for r in range(3)) + extra
                u = fl_u(xp, v)
            us.append(max(-vlim, min(vlim, u)))
        row = [t]
        for i in range(n):
            row += [x[i][0], x[i][1], x[i][2], us[i], dl[i] if obs == "local" else dh[i]]
        rows.append(row)
        if obs == "paper":
            for i in range(n):
                two = deg[i] * snew[i] - sum(A[j][i] * ns[j] for j in range(n) if j != i)
                dh[i] += T * (-q[i] * two - m[i] * dh[i])
        elif obs == "local":
            for i in range(n):
                xi[i] += T * (-l * (zs[i][2] + xi[i] + l * xm[i][1]))
        s_prev = snew
        h = T / s["substeps"]
        for sub in range(s["substeps"]):
            ts = t + sub * h
            for i in range(n):
                xx, u = x[i], us[i]
                k1 = f(xx, u, FL(i, ts))
                k2 = f([xx[r] + h / 2 * k1[r] for r in range(3)], u, FL(i, ts + h / 2))
                k3 = f([xx[r] + h / 2 * k2[r] for r in range(3)], u, FL(i, ts + h / 2))
                k4 = f([xx[r] + h * k3[r] for r in range(3)], u, FL(i, ts + h))
                x[i] = [xx[r] + h / 6 * (k1[r] + 2 * k2[r] + 2 * k3[r] + k4[r]) for r in range(3)]
                if s["stops"] is not None:
                    lo, hi = s["stops"]
                    if x[i][0] < lo or x[i][0] > hi:
                        x[i][0] = min(max(x[i][0], lo), hi)
                        x[i][1] = 0.0
    if FLAW == "extra_row":
        rows.append(rows[-1])
    return rows


def main(argv):
    args = argv[1:]
    scn = out = None
    numeric = "float"
    duration = None
    i = 0
    while i < len(args):
        a = args[i]
        if a in ("-o", "--numeric", "--duration-s"):
            if i + 1 >= len(args):
                die(f"{a}: missing value")
            val = args[i + 1]
            if a == "-o":
                out = val
            elif a == "--numeric":
                if val not in ("float", "fixed"):
                    die(f"--numeric: expected float or fixed, got {val!r}")
                numeric = val
            else:
                try:
                    duration = float(val)
                except ValueError:
                    die(f"--duration-s: not a number: {val!r}")
                if not math.isfinite(duration) or duration <= 0:
                    die(f"--duration-s: must be a positive finite number: {val!r}")
            i += 2
            continue
        if scn is None:
            scn = a
        else:
            die(f"unexpected argument {a!r}")
        i += 1
    if scn is None or out is None:
        die("usage: mehas-sil SCENARIO.toml [--numeric float|fixed] -o OUT.csv [--duration-s S]")
    try:
        s = load_scenario(scn)
    except BadInput as exc:
        die(str(exc))
    rows = simulate(s, duration if duration is not None else s["duration"], numeric == "fixed")
    n = s["n"]
    cols = ["t"] + [f"{c}_{i}" for i in range(1, n + 1) for c in ("x1", "x2", "x3", "u", "dhat")]
    if FLAW == "bad_header":
        cols[1] = "pos_1"
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(repr(float(v)) for v in r) + "\n")
    os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
