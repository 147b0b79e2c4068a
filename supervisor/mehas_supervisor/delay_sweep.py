"""`mehas delay-sweep`: the steady sync error against the communication delay, on SIL.

    mehas delay-sweep SCENARIO.toml --delays 0,0.05,0.1 [-o sweep.csv] [--numeric float|fixed]
                      [--duration-s S] [--tail 0.25]

For each delay the scenario's [bus] table gets ``delay_s = d`` on every link (a scenario without
[bus] gets ``kind = "ideal"``), is written through the supervisor's scenario writer
(:func:`mehas_supervisor.scenario.to_toml`), checked by the C loader and run by mehas-sil. The
figures per delay (docs/bus.md, "Delays"):

- ``sync_error_m``: max over the last ``tail`` of the run of max_ij |x_i1 - x_j1|;
- ``diverged``: 1 when the run fails (plant bounds) or is not finite, or the sync error does not
  decay: its maximum over the last ``tail`` is at least half that over the ``tail`` before it while
  above 1 % of the initial spread (a stable run decays to the floor of the sampled loop; an
  unstable one grows or, bounded by a nonlinearity, keeps oscillating);
- the bus's load, STATE delivery latency p99 and the largest age at delivery (--bus-report).

It prints the destabilising delay found (the first diverged delay after the last stable one)
next to consensus_theory's margin for the same loop (delayed_loop with the core's
extrapolation; observer "local" or "none" with no load: the linear case).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Sequence

import numpy as np

from . import scenario as S

COLUMNS = ("delay_s", "sync_error_m", "sync_error_before_m", "diverged", "load", "delivery_p99_s", "age_max_periods",
           "theory_margin_s")


def sync_errors(csv_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, max_ij |x_i1 - x_j1|) of a mehas-sil CSV."""
    a = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    x1 = a[:, 1::5]
    return a[:, 0], x1.max(axis=1) - x1.min(axis=1)


def judge(e: np.ndarray, initial_spread: float, tail: float) -> tuple[float, float, bool]:
    """(sync error over the last tail, over the tail before it, diverged) of a sync-error series."""
    n = len(e)
    m = max(1, int(round(tail * n)))
    if n < 2 * m or not np.all(np.isfinite(e)):
        return math.nan, math.nan, True
    last, before = float(e[n - m:].max()), float(e[n - 2 * m:n - m].max())
    floor = 0.01 * initial_spread
    return last, before, bool(last >= 0.5 * before and last > floor)


def theory_margin(res: dict, tau_max: float = 10.0) -> float | None:
    """consensus_theory's delay margin (extrapolated neighbours) of the resolved scenario; None when
    the theory does not apply (paper observer, an external load) or finds none up to tau_max."""
    from . import consensus_theory as ct
    if res.get("observer") == "paper" or res.get("load_kind", "none") != "none":
        return None
    M0, M1 = ct.delayed_loop(res["adjacency"], res["Kp"], res["Kv"], res["c"], extrapolate=True)
    return ct.delay_margin(M0, M1, tau_max)


def run_one(base: dict, delay: float, workdir: Path, numeric: str, duration: float | None, tail: float) -> dict:
    scn = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    bus = dict(scn.get("bus", {"kind": "ideal"}))
    bus["delay_s"] = float(delay)
    scn["bus"] = bus
    path = workdir / f"delay_{delay:.9g}.toml"
    path.write_text(S.to_toml(scn), encoding="utf-8")
    res = S.check(path)
    out, rep = workdir / "run.csv", workdir / "bus.json"
    every = max(1, int(round(res["rate_hz"] / 1000.0)))        # 1 kHz rows: enough for the envelope
    args = [str(S.BIN / "mehas-sil"), str(path), "--numeric", numeric, "-o", str(out), "--every", str(every),
            "--quiet", "--bus-report", str(rep)]
    if duration is not None:
        args += ["--duration-s", repr(float(duration))]
    cp = subprocess.run(args, capture_output=True, text=True)
    x0 = np.asarray(res["x0"], dtype=float)[:, 0]
    spread = float(x0.max() - x0.min()) or 1e-3
    row = {"delay_s": delay, "load": math.nan, "delivery_p99_s": math.nan, "age_max_periods": math.nan}
    if cp.returncode != 0:
        row.update(sync_error_m=math.nan, sync_error_before_m=math.nan, diverged=1,
                   failure=(cp.stderr.strip().splitlines() or ["mehas-sil failed"])[-1])
        return row
    _, e = sync_errors(out)
    last, before, div = judge(e, spread, tail)
    r = json.loads(rep.read_text())
    row.update(sync_error_m=last, sync_error_before_m=before, diverged=int(div), load=r["load"],
               delivery_p99_s=r["delivery_latency_s"]["p99"], age_max_periods=r["age_periods"]["max"])
    return row


def destabilising(rows: Sequence[dict]) -> tuple[float | None, float | None]:
    """(largest stable delay before the first diverged one, that first diverged delay)."""
    stable = None
    for r in sorted(rows, key=lambda r: r["delay_s"]):
        if r["diverged"]:
            return stable, r["delay_s"]
        stable = r["delay_s"]
    return stable, None


def sweep(scenario: Path, delays: Sequence[float], numeric: str = "float", duration: float | None = None,
          tail: float = 0.25) -> tuple[list[dict], float | None]:
    res = S.check(scenario)                         # the loader's one line for a bad file
    with open(scenario, "rb") as f:
        base = tomllib.load(f)
    margin = theory_margin(res)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mehas-sweep-") as d:
        for delay in delays:
            row = run_one(base, delay, Path(d), numeric, duration, tail)
            row["theory_margin_s"] = math.nan if margin is None else margin
            rows.append(row)
    return rows, margin


def write_csv(rows: Sequence[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([("%.9g" % r[c]) if isinstance(r[c], float) else r[c] for c in COLUMNS])


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rd = csv.reader(f)
        head = next(rd)
        if "delay_s" not in head or "sync_error_m" not in head:
            raise ValueError(f"{path}: not a delay sweep (no delay_s, sync_error_m columns)")
        data = [[float(v) for v in row] for row in rd if row]
    a = np.asarray(data, dtype=float).reshape(-1, len(head))
    return {h: a[:, i] for i, h in enumerate(head)}


def _parse_delays(s: str) -> list[float]:
    try:
        ds = [float(v) for v in s.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--delays: comma-separated numbers of seconds, got '{s}'") from None
    if not ds or any(not (0.0 <= d <= 10.0) for d in ds):
        raise ValueError("--delays: one or more delays in [0, 10] s")
    return sorted(set(ds))


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _Parser(prog="mehas delay-sweep", description="steady sync error against a constant link delay, on SIL")
    ap.add_argument("scenario")
    ap.add_argument("--delays", required=True, help="comma-separated link delays [s], e.g. 0,0.05,0.1")
    ap.add_argument("-o", "--output", type=Path, default=Path("sweep.csv"), help="CSV (default sweep.csv)")
    ap.add_argument("--numeric", choices=["float", "fixed"], default="float")
    ap.add_argument("--duration-s", type=float, default=None, help="override [run] duration_s")
    ap.add_argument("--tail", type=float, default=0.25, help="share of the run judged as steady (default 0.25)")
    try:
        a = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        delays = _parse_delays(a.delays)
        if not 0.05 <= a.tail <= 0.5:
            raise ValueError("--tail: in [0.05, 0.5]")
        if a.duration_s is not None and not a.duration_s > 0:
            raise ValueError("--duration-s: a positive number of seconds")
    except ValueError as exc:
        print(f"mehas delay-sweep: {exc}", file=sys.stderr)
        return 2
    rows, margin = sweep(Path(a.scenario), delays, a.numeric, a.duration_s, a.tail)
    try:
        write_csv(rows, a.output)
    except OSError as exc:
        print(f"mehas delay-sweep: -o {a.output}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for r in rows:
        print(f"delay {r['delay_s']:.6g} s: sync error {r['sync_error_m']:.3g} m (before {r['sync_error_before_m']:.3g}), "
              f"{'DIVERGED' if r['diverged'] else 'stable'}" + (f" ({r['failure']})" if "failure" in r else ""))
    lo, hi = destabilising(rows)
    th = "not applicable" if margin is None else f"{margin:.4g} s"
    if hi is None:
        print(f"no swept delay destabilises the loop (largest {lo:.6g} s); theory margin {th}")
    else:
        print(f"destabilising delay in ({'0' if lo is None else f'{lo:.6g}'}, {hi:.6g}] s; theory margin {th}")
    print(a.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
