"""Section 5 on SIL: the paper's experiment on the 2-DOF arm with the bench as the scenario files
declare it (scenarios/paper_sec5*.toml, docs/arm.md): sensor noise and resolution, the force from
two pressure transducers, the velocity estimated in the node, a 16-bit DAC, the spool's lag, relief
valves, and the controller's nominal theta identified (and set +-10 % off).

Every figure is measured from the CSV mehas-sil writes, with the paper's criteria
(mehas_supervisor.report.sec5_figures): consensus = |x11 - x21| last above 2 mm; steady = max
|x11 - x21| from 5 s to the end (15 s); balance = both |x1| last above 1 mm (x1 = 0 is the arm's
balance pose). The bounds and why:
- steady |x11 - x21| <= 0.2 mm with the local observer: the issue's goal itself, for Kpa, Kpb,
  Kpc under +-10 % mismatch (measured 0.02-0.13 mm; docs/arm.md's table);
- consensus <= 2 s: the paper's figure for its bench (measured 0.42-1.15 s here); >= 0.2 s because
  the 78 mm initial spread cannot close faster through the valve (a run that skipped the
  transient would be wrong);
- the paper's observer: steady > 2 mm, the paper's own bound for its best gains (measured 7-27 mm:
  eq. 12 cannot estimate the arm's gravity), and at least 20 times the local observer's;
- Kpc reaches consensus before Kpb, Kpb before Kpa (the paper: larger gains converge faster).
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from harness import REPO_ROOT, load_csv, run_cli
from mehas_supervisor.report import SEC5_GOAL_M, sec5_figures

pytestmark = pytest.mark.sil

SCN = REPO_ROOT / "scenarios"
GAINS = {"Kpb": "paper_sec5.toml", "Kpa": "paper_sec5_kpa.toml", "Kpc": "paper_sec5_kpc.toml"}
NOMINAL = [[1.273, 0.1273, 0.001273, 5.63e5, 348.0, 1130.0], [6.092, 0.6092, 0.006092, 5.63e5, 348.0, 1130.0]]
MISMATCH = {"identified": (1.0, 1.0), "+10/-10%": (1.1, 0.9), "-10/+10%": (0.9, 1.1)}

_cache: dict = {}


def run(tmp_dir: Path, gain: str, observer: str, scale=(1.0, 1.0), subs: tuple = (), numeric: str = "float",
        theta_nominal: bool = True) -> dict:
    """sec5_figures of one SIL run of scenarios/<gain's file> with the observer, theta_nominal scaled
    per node, and regex substitutions (pattern, replacement) applied to the file's text."""
    key = (gain, observer, scale, subs, numeric, theta_nominal)
    if key in _cache:
        return _cache[key]
    text = (SCN / GAINS[gain]).read_text(encoding="utf-8")
    text, n = re.subn(r'(?m)^observer = "\w+"', f'observer = "{observer}"', text)
    assert n == 1
    theta = [[v * scale[0] for v in NOMINAL[0]], [v * scale[1] for v in NOMINAL[1]]]
    text, n = re.subn(r"(?m)^theta_nominal = .*\n", f"theta_nominal = {theta!r}\n" if theta_nominal else "", text)
    assert n == 1
    for pat, rep in subs:
        text, n = re.subn(pat, rep, text)
        assert n == 1, pat
    name = f"r{len(_cache)}"
    scn = tmp_dir / f"{name}.toml"
    scn.write_text(text, encoding="utf-8")
    out = tmp_dir / f"{name}.csv"
    proc = run_cli([scn, "-o", out, "--numeric", numeric])
    assert proc.returncode == 0, proc.describe()
    header, data = load_csv(out)
    col = {h: k for k, h in enumerate(header)}
    t = data[:, col["t"]]
    x = np.stack([np.stack([data[:, col[f"x{s}_{i}"]] for s in (1, 2, 3)], axis=1) for i in (1, 2)], axis=1)
    plant = tomllib.loads(text)["plant"]
    fig = sec5_figures(t, x, plant["supply_pressure_Pa"], plant["return_pressure_Pa"], plant["piston_area_m2"])
    _cache[key] = fig
    return fig


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("sec5")


def test_the_files_declare_the_bench():
    """The paper's experimental settings and the bench: sensors, estimated velocity, DAC, spool, relief."""
    for gain, f in GAINS.items():
        s = tomllib.loads((SCN / f).read_text(encoding="utf-8"))
        c, p, sn = s["control"], s["plant"], s["sensors"]
        assert c["observer"] == "paper" and c["Qd"] == [30.0, 30.0] and c["Md"] == [2.0, 2.0] and c["delta"] == 0.01
        assert c["Kp"] == {"Kpa": [-1200.0, -395.0, -36.0], "Kpb": [-4400.0, -860.0, -52.0],
                           "Kpc": [-6000.0, -1150.0, -65.0]}[gain]
        assert s["load"]["kind"] == "arm2dof" and p["end_stops_m"][1] - p["end_stops_m"][0] == pytest.approx(0.080)
        assert p["valve_dac_bits"] == 16 and p["spool_time_constant_s"] > 0 and p["relief_pressure_Pa"] > 0
        assert sn["velocity"] == "estimated" and sn["force_from"] == "pressures" and sn["position_noise_m"] > 0
        assert "theta_nominal" in c


@pytest.mark.parametrize("mismatch", list(MISMATCH), ids=list(MISMATCH))
@pytest.mark.parametrize("gain", ["Kpb", "Kpa", "Kpc"])
def test_local_observer_meets_the_goal(tmp_dir, gain, mismatch, metric):
    r = run(tmp_dir, gain, "local", MISMATCH[mismatch])
    metric(f"sec5 {gain} local {mismatch} steady |x11-x21|", r["steady_sync_m"] * 1e3, "mm")
    metric(f"sec5 {gain} local {mismatch} consensus", r["consensus_time_s"], "s")
    assert r["steady_sync_m"] <= SEC5_GOAL_M, r
    assert r["consensus_reached"] and 0.2 <= r["consensus_time_s"] <= 2.0, r
    assert r["balance_reached"] and r["balance_time_s"] <= 2.0, r


@pytest.mark.parametrize("gain", ["Kpb", "Kpa", "Kpc"])
def test_the_paper_observer_is_worse(tmp_dir, gain, metric):
    """Eq. 12 is driven by the consensus error only: it cannot estimate the arm's weight, so the
    arm stays off its balance point and the cylinders apart."""
    paper, local = run(tmp_dir, gain, "paper"), run(tmp_dir, gain, "local")
    metric(f"sec5 {gain} paper observer steady |x11-x21|", paper["steady_sync_m"] * 1e3, "mm")
    assert paper["steady_sync_m"] > 2e-3, paper
    assert paper["steady_sync_m"] > 20 * local["steady_sync_m"], (paper, local)
    assert not paper["balance_reached"] and max(abs(v) for v in paper["final_x1_m"]) > 3e-3, paper


def test_larger_gains_reach_consensus_sooner(tmp_dir):
    t = {g: run(tmp_dir, g, "local")["consensus_time_s"] for g in ("Kpa", "Kpb", "Kpc")}
    assert t["Kpc"] < t["Kpb"] < t["Kpa"], t


@pytest.mark.parametrize("gain", ["Kpb", "Kpa"])
def test_fixed_point_core_meets_the_goal(tmp_dir, gain):
    r = run(tmp_dir, gain, "local", MISMATCH["+10/-10%"], numeric="fixed")
    assert r["steady_sync_m"] <= SEC5_GOAL_M and r["consensus_reached"], r


def test_dac_resolution(tmp_dir, metric):
    """docs/arm.md: a 12-bit DAC on +-10 V leaves millimetres; 16 bits (the file's) and 18 bits meet 0.2 mm."""
    dac = {b: run(tmp_dir, "Kpb", "local", MISMATCH["+10/-10%"],
                  subs=((r"(?m)^valve_dac_bits = 16$", f"valve_dac_bits = {b}"),) if b != 16 else ())
           for b in (12, 16, 18)}
    for b, r in dac.items():
        metric(f"sec5 Kpb local DAC {b} bits steady |x11-x21|", r["steady_sync_m"] * 1e3, "mm")
    assert dac[12]["steady_sync_m"] > 1e-3, dac[12]          # measured 2.6 mm
    assert dac[16]["steady_sync_m"] <= SEC5_GOAL_M and dac[18]["steady_sync_m"] <= SEC5_GOAL_M


def test_estimated_velocity_slows_the_loop_but_meets_the_goal(tmp_dir):
    """The estimator's lag (2 zeta W / w rad at W) delays the consensus: measured 0.41 s with the
    true velocity, 0.67 s estimated at 300 rad/s (mismatch case); the steady error stays in the goal."""
    est = run(tmp_dir, "Kpb", "local", MISMATCH["+10/-10%"])
    meas = run(tmp_dir, "Kpb", "local", MISMATCH["+10/-10%"],
               subs=((r'(?m)^velocity = "estimated"$', 'velocity = "measured"'),))
    assert est["consensus_time_s"] >= meas["consensus_time_s"] + 0.1, (est, meas)
    assert est["steady_sync_m"] <= SEC5_GOAL_M and meas["steady_sync_m"] <= SEC5_GOAL_M


def test_without_the_arms_inertia_the_loop_fails(tmp_dir):
    """The plant's theta (the 2 kg piston alone) as the controller's model (the mismatch key's
    default): the loop fails, a cylinder ends on its stop (measured: node 2 at +69 mm)."""
    r = run(tmp_dir, "Kpb", "local", theta_nominal=False)
    assert r["steady_sync_m"] > 10e-3, r
    assert any(v in (pytest.approx(-0.011, abs=1e-9), pytest.approx(0.069, abs=1e-9)) for v in r["final_x1_m"]), r


def test_relief_valve_caps_the_chambers(tmp_dir, metric):
    """Kpa's transient drives a chamber to 34.8 bar without a relief valve; with the file's 30 bar
    relief no chamber exceeds 30 bar, and the force error's peak drops (the paper's Fig. 14: the
    pressure error falls as the relief valve opens)."""
    on = run(tmp_dir, "Kpa", "local")
    off = run(tmp_dir, "Kpa", "local", subs=((r"(?m)^relief_pressure_Pa = .*$", "relief_pressure_Pa = 0"),))
    metric("sec5 Kpa local peak chamber pressure, relief 30 bar / none",
           f"{on['chamber_pressure_max_Pa'] / 1e5:.2f} / {off['chamber_pressure_max_Pa'] / 1e5:.2f}", "bar")
    assert on["chamber_pressure_max_Pa"] <= 3.0e6 * (1 + 1e-9), on
    assert off["chamber_pressure_max_Pa"] > 3.2e6, off
    assert on["force_error_max_N"] < 0.8 * off["force_error_max_N"], (on, off)
    assert on["steady_sync_m"] <= SEC5_GOAL_M
