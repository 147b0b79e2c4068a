"""HIL == SIL bit for bit with the 2-DOF arm load (scenarios/paper_sec5.toml, docs/arm.md): the
emulator and SIL link the same plant, so the coupled arm, the DAC and the spool lag must give the
same truth over the user-space bus (private network namespace), every column of every row; so must
the sensor model (noise, quantization, force from two pressure transducers), which both share, and
the bench keys of Section 5: velocity estimated in the node, a compute latency, the relief valve."""
from __future__ import annotations

import tomllib

import pytest

import hil
from harness import REPO_ROOT
from test_hil_udp import EXACT, EXACT_EMU, assert_identical


def sec5(observer: str, duration_s: float, **plant) -> dict:
    with (REPO_ROOT / "scenarios" / "paper_sec5.toml").open("rb") as fh:
        scn = tomllib.load(fh)
    scn["control"]["observer"] = observer
    scn["run"]["duration_s"] = duration_s
    scn["plant"].update(plant)
    return scn


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("case", ["paper", "local_dac_spool", "local_sensors", "bench_estimated_latency_relief"])
def test_hil_matches_sil_with_the_arm(case, numeric, sil, tmp_path, metric):
    hil.require_netns()
    if case == "paper":
        scn = sec5("paper", 1.0)
    elif case == "local_dac_spool":
        scn = sec5("local", 1.0, valve_dac_bits=16, spool_time_constant_s=0.002)
    else:
        # the bench's sensors: one model (sim/plant/eha_sensors.c) and one noise sequence in both
        scn = sec5("local", 1.0)
        scn["sensors"] = {"position_quantum_m": 1e-6, "position_noise_m": 2e-6, "velocity_noise_m_s": 1e-4,
                          "force_from": "pressures", "pressure_quantum_Pa": 1e3, "pressure_noise_Pa": 2e3,
                          "seed": 11}
    if case == "bench_estimated_latency_relief":
        # the Section 5 bench as a whole: velocity estimated in the node (the emulator sends none),
        # a declared compute latency (the command switches inside the period in both), relief valves
        scn = sec5("local", 1.0, valve_dac_bits=16, spool_time_constant_s=0.002, relief_pressure_Pa=3.0e6)
        scn["control"]["compute_latency_us"] = 60.0
        scn["sensors"] = {"position_quantum_m": 1e-6, "position_noise_m": 2e-6, "force_from": "pressures",
                          "pressure_quantum_Pa": 1e3, "pressure_noise_Pa": 2e3, "seed": 5,
                          "velocity": "estimated", "velocity_bandwidth_rad_s": 300}
    res = hil.run_bench(scn, tmp_path, numeric=numeric, emu_args=EXACT_EMU)
    assert res.emu_rc == 0 and res.run is not None, hil.describe(res)
    ref = sil.run(scn, numeric=numeric, extra_args=EXACT)
    metric(f"arm {case}/{numeric} HIL vs SIL", int((res.run.data != ref.data).sum()), "values differing")
    assert_identical(res.run, ref)
