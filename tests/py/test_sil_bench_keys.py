"""The bench keys of Section 5 on SIL (docs/scenario.md): each has its effect, and at its default
reproduces today's output bit for bit.

- control.compute_latency_us: the command takes effect that long into its period (the plant
  integrates the old command first). A delay in the loop costs phase margin, so the sync error
  must grow with it. Measured on paper_sec4.toml with the local observer (the 2 kg piston's
  hydraulic mode near 530 rad/s makes the loop sensitive; the heavy arm of Section 5 is not):
  steady max |x11 - x21| 0.0696 / 0.0743 / 0.0797 mm at 0 / 50 / 99 us (10 kHz), and 0.164 ->
  1.99 mm at 2 kHz from 0 to 499 us. Asserted: strictly increasing, +8 % at 99 us, x5 at 2 kHz.
- plant.relief_pressure_Pa, sensors.velocity: 0 / "measured" (the defaults) change nothing.
- Bad values: one line naming the key, exit 2.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from harness import REPO_ROOT, load_csv, run_cli

pytestmark = pytest.mark.sil

SEC4 = REPO_ROOT / "scenarios" / "paper_sec4.toml"
SEC5 = REPO_ROOT / "scenarios" / "paper_sec5.toml"


def sil(tmp_path: Path, name: str, text: str) -> Path:
    scn = tmp_path / f"{name}.toml"
    scn.write_text(text, encoding="utf-8")
    out = tmp_path / f"{name}.csv"
    proc = run_cli([scn, "-o", out])
    assert proc.returncode == 0, proc.describe()
    return out


def sec4(latency_us: float = 0.0, rate_hz: int = 10000, observer: str = "local", latency_key: bool = True) -> str:
    t = SEC4.read_text(encoding="utf-8")
    t, n = re.subn(r'(?m)^observer = "\w+"', f'observer = "{observer}"', t)
    assert n == 1
    if rate_hz != 10000:
        t, n = re.subn(r"(?m)^rate_hz = 10000", f"rate_hz = {rate_hz}", t)
        assert n == 1
        t, n = re.subn(r"(?m)^consensus_rate_hz = \d+", f"consensus_rate_hz = {rate_hz}", t)
        assert n == 1
    if latency_key:
        t = t.replace("[control]\n", f"[control]\ncompute_latency_us = {latency_us}\n", 1)
    return t


def steady_sync_m(csv: Path) -> float:
    header, data = load_csv(csv)
    t = data[:, header.index("t")]
    e = np.abs(data[:, header.index("x1_1")] - data[:, header.index("x1_2")])
    return float(e[t >= 5.0].max())


def test_defaults_reproduce_the_output_bit_for_bit(tmp_path):
    plain = sil(tmp_path, "plain", sec4(observer="paper", latency_key=False)).read_bytes()
    explicit = sec4(observer="paper", latency_us=0.0).replace(
        "[plant]\n", "[plant]\nrelief_pressure_Pa = 0\n", 1) + '\n[sensors]\nvelocity = "measured"\n'
    assert sil(tmp_path, "explicit", explicit).read_bytes() == plain
    # the Section 5 bench (estimated velocity, relief, DAC, ...) with the latency key written out
    t5 = SEC5.read_text(encoding="utf-8")
    a = sil(tmp_path, "sec5", t5).read_bytes()
    b = sil(tmp_path, "sec5_lat0", t5.replace("[control]\n", "[control]\ncompute_latency_us = 0\n", 1)).read_bytes()
    assert a == b


def test_latency_costs_phase_margin(tmp_path, metric):
    e = {lat: steady_sync_m(sil(tmp_path, f"lat{lat}", sec4(lat))) for lat in (0, 50, 99)}
    for lat, v in e.items():
        metric(f"sec4 local 10 kHz latency {lat} us steady |x11-x21|", v * 1e3, "mm")
    assert e[0] < e[50] < e[99], e
    assert e[99] >= 1.08 * e[0], e
    slow = {lat: steady_sync_m(sil(tmp_path, f"slow{lat}", sec4(lat, rate_hz=2000))) for lat in (0, 499)}
    metric("sec4 local 2 kHz latency 0 / 499 us steady |x11-x21|", f"{slow[0] * 1e3:.4f} / {slow[499] * 1e3:.4f}", "mm")
    assert slow[499] >= 5 * slow[0], slow


@pytest.mark.parametrize("edit,key", [
    (lambda t: t.replace("[control]\n", "[control]\ncompute_latency_us = 100\n", 1), "control.compute_latency_us"),
    (lambda t: t.replace("[control]\n", "[control]\ncompute_latency_us = -1\n", 1), "control.compute_latency_us"),
    (lambda t: re.sub(r"(?m)^relief_pressure_Pa = .*$", "relief_pressure_Pa = 1e6", t), "plant.relief_pressure_Pa"),
    (lambda t: re.sub(r"(?m)^relief_pressure_Pa = .*$", "relief_pressure_Pa = 5e6", t), "plant.relief_pressure_Pa"),
    (lambda t: re.sub(r'(?m)^velocity = .*$', 'velocity = "guessed"', t), "sensors.velocity"),
    (lambda t: re.sub(r"(?m)^velocity_bandwidth_rad_s = .*$", "velocity_bandwidth_rad_s = 3000", t),
     "sensors.velocity_bandwidth_rad_s"),
    (lambda t: re.sub(r"(?m)^velocity_bandwidth_rad_s = .*$", "velocity_bandwidth_rad_s = 300.5", t),
     "sensors.velocity_bandwidth_rad_s"),
    (lambda t: re.sub(r"(?m)^velocity_zeta = .*$", "velocity_zeta = 0", t), "sensors.velocity_zeta"),
], ids=["latency=period", "latency<0", "relief<mean", "relief>supply", "velocity", "bandwidth", "bandwidth-int",
        "zeta"])
def test_bad_values_are_one_line_exit_2(tmp_path, edit, key):
    scn = tmp_path / "bad.toml"
    scn.write_text(edit(SEC5.read_text(encoding="utf-8")), encoding="utf-8")
    proc = run_cli([scn, "-o", tmp_path / "bad.csv"])
    assert proc.returncode == 2, proc.describe()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in proc.stderr, proc.describe()
