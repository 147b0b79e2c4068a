"""Section 5 on SIL: the 2-DOF arm load (scenarios/paper_sec5*.toml, docs/arm.md).

Each figure is measured from the CSV that mehas-sil writes: "consensus" is the last time
|x11 - x21| > 2 mm, "steady" the largest |x11 - x21| over 5 s .. the end (15 s). The bounds are
the claims docs/arm.md makes for this model, with a margin, not the paper's numbers: the paper's
bench had unknown arm dimensions, and its observer cannot reject the arm's gravity here.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from harness import REPO_ROOT, load_csv, run_cli

pytestmark = pytest.mark.sil

SEC5 = REPO_ROOT / "scenarios" / "paper_sec5.toml"
NOMINAL = [[1.273, 0.1273, 0.001273, 5.63e5, 348.0, 1130.0], [6.092, 0.6092, 0.006092, 5.63e5, 348.0, 1130.0]]


def run(tmp_path: Path, name: str, observer: str, theta_nominal=NOMINAL, plant_extra: str = "",
        base: Path = SEC5) -> dict:
    text = base.read_text(encoding="utf-8")
    text = text.replace('observer = "paper"', f'observer = "{observer}"')
    text = re.sub(r"theta_nominal = .*\n",
                  "" if theta_nominal is None else f"theta_nominal = {theta_nominal!r}\n", text)
    if plant_extra:
        text = text.replace("end_stops_m = [-0.011, 0.069]", "end_stops_m = [-0.011, 0.069]\n" + plant_extra)
    scn = tmp_path / f"{name}.toml"
    scn.write_text(text, encoding="utf-8")
    out = tmp_path / f"{name}.csv"
    proc = run_cli([scn, "-o", out])
    assert proc.returncode == 0, proc.describe()
    header, data = load_csv(out)
    t = data[:, header.index("t")]
    err = np.abs(data[:, header.index("x1_1")] - data[:, header.index("x1_2")])
    late = np.nonzero(err > 0.002)[0]
    return {"consensus_s": float(t[late[-1]]) if late.size else 0.0,
            "steady_m": float(err[t >= 5.0].max()),
            "final_m": (float(data[-1, header.index("x1_1")]), float(data[-1, header.index("x1_2")]))}


def test_sec5_files_run():
    for f in ("paper_sec5.toml", "paper_sec5_kpa.toml", "paper_sec5_kpc.toml"):
        assert (REPO_ROOT / "scenarios" / f).is_file()


@pytest.mark.parametrize("scale", [(1.0, 1.0), (1.1, 0.9), (0.9, 1.1)], ids=["identified", "+10/-10%", "-10/+10%"])
def test_local_observer_holds_the_arm_under_mismatch(tmp_path, scale):
    theta = [[v * scale[0] for v in NOMINAL[0]], [v * scale[1] for v in NOMINAL[1]]]
    r = run(tmp_path, "local", "local", theta)
    assert r["consensus_s"] < 1.0, r
    assert r["steady_m"] < 0.01e-3, r          # docs/arm.md: 0.0001-0.0002 mm


def test_paper_observer_leaves_the_gravity_error(tmp_path):
    """Eq. 12 is driven by the consensus error only: it cannot estimate the arm's weight."""
    r = run(tmp_path, "paper", "paper")
    assert r["steady_m"] > 2e-3, r             # docs/arm.md: 10 mm


def test_without_the_arms_inertia_the_loop_fails(tmp_path):
    """The plant's theta (the 2 kg piston alone) as the controller's model: the cylinders end on
    opposite stops."""
    r = run(tmp_path, "piston_only", "local", None)
    assert sorted(r["final_m"]) == pytest.approx([-0.011, 0.069], abs=1e-9), r


@pytest.mark.parametrize("bits,lo_m,hi_m", [(12, 1e-3, None), (18, None, 0.2e-3)])
def test_dac_resolution(tmp_path, bits, lo_m, hi_m):
    """docs/arm.md: a 12-bit DAC on +-10 V leaves millimetres; 18 bits meet 0.2 mm."""
    r = run(tmp_path, f"dac{bits}", "local", plant_extra=f"valve_dac_bits = {bits}")
    if lo_m is not None:
        assert r["steady_m"] > lo_m, r
    if hi_m is not None:
        assert r["steady_m"] < hi_m, r


@pytest.mark.parametrize("name", ["paper_sec5_kpa.toml", "paper_sec5_kpc.toml"])
def test_kpa_kpc_local(tmp_path, name):
    r = run(tmp_path, name[:-5], "local", base=REPO_ROOT / "scenarios" / name)
    assert r["consensus_s"] < 1.5, r
    assert r["steady_m"] < 0.01e-3, r
