"""The report section of `make demo` for Section 5 (tools/demo_sec5.sh): the HIL runs' figures
(consensus time, steady |x11 - x21|, the drift to the balance point, paper vs local observer) from
their logs, and the DAC resolution's effect measured on SIL. Every number is measured here from the
logs and CSVs; the criteria are mehas_supervisor.report's (sec5_figures, docs/arm.md).

usage: demo_sec5_report.py --sil build/bin/mehas-sil --out DIR LOG...
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np

from mehas_supervisor.logdata import RunLogError, load_run
from mehas_supervisor.report import SEC5_GOAL_M, format_sec5_summary, metrics, sec5_figures

REPO = Path(__file__).resolve().parents[1]
NOMINAL = [[1.273, 0.1273, 0.001273, 5.63e5, 348.0, 1130.0], [6.092, 0.6092, 0.006092, 5.63e5, 348.0, 1130.0]]


def sil_figures(sil: Path, text: str, path: Path) -> dict:
    path.write_text(text, encoding="utf-8")
    csv = path.with_suffix(".csv")
    proc = subprocess.run([str(sil), str(path), "-o", str(csv)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"demo_sec5_report: {path}: mehas-sil failed: {proc.stderr.strip()}")
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    header = csv.read_text(encoding="ascii").split("\n", 1)[0].split(",")
    col = {h: k for k, h in enumerate(header)}
    t = data[:, col["t"]]
    x = np.stack([np.stack([data[:, col[f"x{s}_{i}"]] for s in (1, 2, 3)], axis=1) for i in (1, 2)], axis=1)
    plant = tomllib.loads(text)["plant"]
    return sec5_figures(t, x, plant["supply_pressure_Pa"], plant["return_pressure_Pa"], plant["piston_area_m2"])


def sub1(pat: str, rep: str, text: str) -> str:
    out, n = re.subn(pat, rep, text)
    if n != 1:
        raise SystemExit(f"demo_sec5_report: the scenario has no single line matching {pat!r}")
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="demo_sec5_report.py")
    ap.add_argument("--sil", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("logs", nargs="+", type=Path)
    a = ap.parse_args(argv)
    rows, by = [], {}
    for p in a.logs:
        try:
            m = metrics(load_run(p))
        except RunLogError as exc:
            print(f"demo_sec5_report: {exc}", file=sys.stderr)
            return 2
        s = m.get("sec5")
        if s is None:
            print(f"demo_sec5_report: {p}: not a Section 5 run (no arm2dof load)", file=sys.stderr)
            return 2
        label = f"{p.stem} ({m['numeric'] or '?'}, HIL {m['bus'] or '?'})"
        rows.append((label, m["observer"] or "?", s))
        by[p.stem] = (m, s)

    L = ["Section 5 — the paper's experiment on the HIL bench (2-DOF arm; docs/arm.md)", ""]
    b = rows[0][2]["bench"]
    L.append(f"  bench: DAC {b['valve_dac_bits']} bits on +-10 V, spool {b['spool_time_constant_s']:g} s, relief "
             f"{(b['relief_pressure_Pa'] or 0) / 1e5:g} bar, velocity {b['velocity']}"
             + (f" ({b['velocity_bandwidth_rad_s']} rad/s)" if b["velocity_bandwidth_rad_s"] else "")
             + f", position noise {float(b['position_noise_m'] or 0) * 1e6:g} um, force from {b['force_from']};"
             f" controller theta identified (theta_nominal)")
    L.append("  criteria: consensus = |x11 - x21| last above 2 mm; steady = max |x11 - x21| from 5 s on;"
             " balance = both |x1| within 1 mm of x1 = 0 (the balance pose)")
    L.append("")
    L.append(format_sec5_summary(rows).rstrip("\n"))
    L.append("")

    def fig(stem):
        return by.get(stem, (None, None))[1]

    L.append("What this shows")
    for g, name in (("kpb", "Kpb"), ("kpa", "Kpa"), ("kpc", "Kpc")):
        pp, lo = fig(f"{g}_paper"), fig(f"{g}_local")
        if pp is None or lo is None:
            continue
        L.append(f"  {name}: local observer {lo['steady_sync_m'] * 1e3:.3f} mm steady, consensus "
                 + (f"{lo['consensus_time_s']:.2f} s" if lo["consensus_reached"] else "never")
                 + ", balance " + (f"{lo['balance_time_s']:.2f} s" if lo["balance_reached"] else "never")
                 + f"; paper observer {pp['steady_sync_m'] * 1e3:.2f} mm steady ("
                 + f"{pp['steady_sync_m'] / max(lo['steady_sync_m'], 1e-12):.0f} x), final x1 = "
                 + f"{pp['final_x1_m'][0] * 1e3:.1f}, {pp['final_x1_m'][1] * 1e3:.1f} mm")
    tc = {g: fig(f"{g}_local")["consensus_time_s"] for g in ("kpa", "kpb", "kpc") if fig(f"{g}_local")}
    if len(tc) == 3:
        L.append(f"  consensus order (local): Kpc {tc['kpc']:.2f} s, Kpb {tc['kpb']:.2f} s, Kpa {tc['kpa']:.2f} s"
                 + (" — larger gains first, as in the paper" if tc["kpc"] < tc["kpb"] < tc["kpa"] else
                    " — NOT in the paper's order"))
    L.append("  the paper: consensus after about 2 s, drift to the balance point after 8.5 s under gravity,")
    L.append("  |x11 - x21| < 2 mm with Kpc. This model with the paper's observer settles within ~2 s at a static")
    L.append("  offset and never drifts: eq. 12 is driven by the consensus error only, so it cannot estimate the")
    L.append("  arm's weight, and the state feedback holds the arm off balance. The local disturbance observer")
    L.append("  estimates the weight and takes both cylinders to the balance point right after the consensus.")
    L.append("")
    L.append("Where the 0.2 mm goal is not met, and why")
    missed = [(lbl, obs, s) for lbl, obs, s in rows if s["steady_sync_m"] is None or s["steady_sync_m"] > SEC5_GOAL_M]
    if not missed:
        L.append("  every run meets it")
    for lbl, obs, s in missed:
        if obs == "paper":
            why = "the paper's observer cannot estimate the arm's gravity (eq. 12 sees the consensus error only)"
        elif (s["bench"]["valve_dac_bits"] or 99) <= 14:
            why = "the DAC's step turns into a limit cycle (see the DAC table)"
        else:
            why = "not explained by the observer or the DAC: see its figures"
        L.append(f"  {lbl}: {s['steady_sync_m'] * 1e3:.3f} mm — {why}")
    L.append("")

    # DAC resolution on SIL: Kpb, local observer, +10/-10 % theta mismatch
    base = (REPO / "scenarios" / "paper_sec5.toml").read_text(encoding="utf-8")
    base = sub1(r'(?m)^observer = "\w+"', 'observer = "local"', base)
    th = [[v * 1.1 for v in NOMINAL[0]], [v * 0.9 for v in NOMINAL[1]]]
    base = sub1(r"(?m)^theta_nominal = .*$", f"theta_nominal = {th!r}", base)
    L.append("DAC resolution (SIL, Kpb, local observer, theta_nominal +10 % / -10 %; command: mehas-sil on "
             "scenarios/paper_sec5.toml with observer, theta_nominal and valve_dac_bits edited)")
    L.append(f"  {'DAC':<34} {'steady |x11-x21|':>17}  goal")
    quiet = sub1(r"(?m)^position_noise_m = .*$", "position_noise_m = 0", base)
    quiet = sub1(r"(?m)^pressure_noise_Pa = .*$", "pressure_noise_Pa = 0", quiet)
    cases = [(f"{bits} bits", sub1(r"(?m)^valve_dac_bits = .*$", f"valve_dac_bits = {bits}", base)) for bits in (12, 14, 16, 18)]
    cases += [(f"{bits} bits, quiet sensors (no noise)", sub1(r"(?m)^valve_dac_bits = .*$", f"valve_dac_bits = {bits}", quiet))
              for bits in (16, 18)]
    for k, (name, text) in enumerate(cases):
        s = sil_figures(a.sil, text, a.out / f"dac_{k}.toml")
        L.append(f"  {name:<34} {s['steady_sync_m'] * 1e3:>14.4f} mm  {'met' if s['steady_sync_m'] <= SEC5_GOAL_M else 'NOT met'}")
    L.append("  The DAC sets the floor: each step of the held command becomes a limit cycle on this heavy arm.")
    L.append("  The sensors' noise dithers it; without that dither 16 bits miss the goal (docs/arm.md).")
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
