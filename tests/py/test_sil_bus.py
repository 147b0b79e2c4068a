"""The [bus] table on SIL (docs/bus.md, "The bus in the SIL loop"; sim/bus/bus_net.c).

- kind = "ideal" with no delay or loss is today's delivery bit for bit, in both numeric builds;
- a constant link delay shifts every delivered message's age (receiver period - sender's tick) by
  exactly the delay in periods, and the ages on a classic bus follow the frames' arbitration;
- independent loss lands within binomial bounds for a fixed seed; the same seed gives the same
  run, another seed another one; Gilbert-Elliott bursts lose the stationary bad-state share;
- 4 nodes at a 1 kHz exchange load classic CAN at 1 Mbit/s at most 60 %, as the planned load says;
- the overloaded bus (4 nodes, paper observer: two frames per broadcast) drops frames and ages
  the neighbour data;
- the delay sweep finds the destabilising delay of scenarios/ring4_strong_c.toml within a factor
  1.25 of consensus_theory's margin.

No network: mehas-sil only (tools/netns-run.sh like the rest of tests/py all the same).
"""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import harness

REPO = harness.REPO_ROOT
BIN = harness.bin_dir()
RING4 = REPO / "scenarios" / "ring4_weighted.toml"
STRONG = REPO / "scenarios" / "ring4_strong_c.toml"
TIMEOUT_S = 300.0


def sil(scn: Path, tmp: Path, *extra: str, numeric: str = "float", report: bool = True) -> tuple[bytes, dict | None]:
    out = tmp / f"{scn.stem}-{numeric}.csv"
    args = [str(BIN / "mehas-sil"), str(scn), "--numeric", numeric, "-o", str(out), "--digits", "17", "--quiet", *extra]
    rep = tmp / f"{scn.stem}-{numeric}.json"
    if report:
        args += ["--bus-report", str(rep)]
    cp = subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT_S * harness.time_scale())
    assert cp.returncode == 0, cp.stderr
    return out.read_bytes(), (json.loads(rep.read_text()) if report else None)


def with_bus(tmp: Path, name: str, bus: str, base: Path = RING4, edit: tuple[str, str] | None = None) -> Path:
    text = base.read_text(encoding="utf-8")
    if edit is not None:
        assert edit[0] in text, edit[0]
        text = text.replace(edit[0], edit[1], 1)
    p = tmp / f"{name}.toml"
    p.write_text(text + "\n[bus]\n" + bus + "\n", encoding="utf-8")
    return p


def ages(rep: dict) -> dict[int, int]:
    return {int(k): v for k, v in rep["age_periods"]["hist"].items()}


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("delay_periods", [1, 3])
def test_ideal_bus_is_todays_delivery_bit_for_bit(numeric, delay_periods, tmp_path):
    edit = ('observer = "local"', f'observer = "local"\nneighbour_delay_periods = {delay_periods}')
    plain = tmp_path / "plain.toml"
    plain.write_text(RING4.read_text(encoding="utf-8").replace(*edit, 1), encoding="utf-8")
    ideal = with_bus(tmp_path, "ideal", 'kind = "ideal"', edit=edit)
    a, _ = sil(plain, tmp_path, "--duration-s", "0.5", numeric=numeric, report=False)
    b, rep = sil(ideal, tmp_path, "--duration-s", "0.5", numeric=numeric)
    assert a == b, "an ideal [bus] changed the run"
    assert len(a.splitlines()) == 5001
    # every delivered message is exactly neighbour_delay_periods old (the ideal delivery)
    assert ages(rep) == {delay_periods: rep["links"]["delivered"]}
    assert rep["links"]["lost"] == rep["links"]["dropped"] == 0


def test_constant_delay_shifts_ages_by_exactly_the_delay(tmp_path):
    T = 1e-4                                                   # ring4_weighted: 10 kHz
    shift = 30
    _, r0 = sil(with_bus(tmp_path, "d0", 'kind = "classic"'), tmp_path, "--duration-s", "1")
    _, rd = sil(with_bus(tmp_path, "d30", f'kind = "classic"\ndelay_s = {shift * T!r}'), tmp_path, "--duration-s", "1")
    h0, hd = ages(r0), ages(rd)
    # classic 1 Mbit/s: four 135 us frames arbitrate by id after each 1 kHz broadcast, so the
    # ages spread over 2..7 periods; the delay moves every one by exactly `shift`
    assert min(h0) >= 2 and max(h0) <= 7, h0
    assert {a + shift for a in h0} == set(hd), (h0, hd)
    for a, n in h0.items():
        assert hd[a + shift] <= n
    # what the shorter run lacks is what was still in flight at its end
    assert sum(h0.values()) - sum(hd.values()) == rd["links"]["pending"] > 0
    # a per-link matrix: only the link 1 -> 0 (node 0 hearing node 1) delayed
    m = [[0.0] * 4 for _ in range(4)]
    m[0][1] = shift * T
    _, rm = sil(with_bus(tmp_path, "dm", f'kind = "classic"\ndelay_s = {m!r}'), tmp_path, "--duration-s", "1")
    hm = ages(rm)
    assert set(hm) <= set(h0) | {a + shift for a in h0}, hm
    # the bus's timing does not depend on the states: node 1's 1000 broadcasts are the only
    # messages as old as the delay, less those still in flight at the end
    assert sum(n for a, n in hm.items() if a >= shift) == 1000 - rm["links"]["pending"]
    assert rm["links"]["delivered"] + rm["links"]["pending"] == r0["links"]["delivered"]


def test_loss_within_binomial_bounds_and_deterministic(tmp_path):
    p = 0.2
    scn = with_bus(tmp_path, "loss", f'kind = "classic"\nloss = {p}\nseed = 7')
    csv1, r1 = sil(scn, tmp_path, "--duration-s", "2")
    csv2, r2 = sil(scn, tmp_path, "--duration-s", "2")
    assert csv1 == csv2 and r1 == r2, "same seed, different run"
    L = r1["links"]
    n = L["delivered"] + L["lost"] + L["pending"]
    assert n == 2000 * 10                                      # 2000 broadcasts x 10 directed links
    # the pending ones were not drawn yet: the lost share of the drawn links, 5 sigma
    drawn = L["delivered"] + L["lost"]
    sigma = math.sqrt(drawn * p * (1 - p))
    assert abs(L["lost"] - p * drawn) <= 5 * sigma, L
    _, r3 = sil(with_bus(tmp_path, "loss2", f'kind = "classic"\nloss = {p}\nseed = 8'), tmp_path, "--duration-s", "2")
    assert r3["links"]["lost"] != L["lost"], "another seed, the same losses"


def test_burst_loss_share(tmp_path):
    enter, exit_ = 0.01, 0.1
    scn = with_bus(tmp_path, "burst", f'kind = "classic"\nburst_enter = {enter}\nburst_exit = {exit_}\nseed = 3')
    _, r = sil(scn, tmp_path, "--duration-s", "5")
    L = r["links"]
    share = L["lost"] / (L["delivered"] + L["lost"])
    pi_bad = enter / (enter + exit_)                           # the chain's stationary bad-state share
    # bursts of mean 1/exit = 10 frames correlate the losses: 50 000 draws ~ 450 bursts, so a
    # 25 % relative band is about 5 standard deviations of the burst count
    assert abs(share - pi_bad) <= 0.25 * pi_bad, (share, pi_bad)


def test_four_nodes_1khz_classic_fits_60_percent_as_planned(tmp_path):
    scn = with_bus(tmp_path, "classic", 'kind = "classic"')
    _, r = sil(scn, tmp_path, "--duration-s", "2")
    assert 0.5 < r["load"] <= 0.60, r["load"]
    chk = subprocess.run([str(BIN / "mehas-sil"), str(scn), "--check", "--json"], capture_output=True, text=True,
                         timeout=TIMEOUT_S * harness.time_scale())
    plan = json.loads(chk.stdout)["bus_plan"]["classic_1M"]["offered_load"]
    assert abs(r["load"] - plan) <= 0.01, (r["load"], plan)
    assert r["frames_dropped"] == 0 and r["links"]["lost"] == 0
    st = r["frames"]["STATE"]["latency_s"]
    assert 135e-6 <= st["p50"] <= st["p99"] <= st["max"] <= 1e-3  # within one exchange period


def test_overloaded_bus_drops_and_ages(tmp_path):
    # the paper observer sends STATE_S + STATE: 8 frames of 135 us per 1 ms exchange = 108 %
    scn = with_bus(tmp_path, "over", 'kind = "classic"', edit=('observer = "local"', 'observer = "paper"'))
    _, r = sil(scn, tmp_path, "--duration-s", "2")
    assert r["load"] > 0.99
    assert r["frames_dropped"] > 0 and r["links"]["dropped"] > 0
    ok = with_bus(tmp_path, "fd", 'kind = "fd"', edit=('observer = "local"', 'observer = "paper"'))
    _, rf = sil(ok, tmp_path, "--duration-s", "2")
    assert rf["load"] < 0.6 and rf["frames_dropped"] == 0
    assert r["age_periods"]["max"] > 2 * rf["age_periods"]["max"]


def test_sweep_finds_the_destabilising_delay_near_the_theory(tmp_path):
    from mehas_supervisor import delay_sweep
    rows, margin = delay_sweep.sweep(STRONG, [0.06, 0.09, 0.13, 0.16], duration=12.0)
    assert margin is not None and 0.05 < margin < 0.2, margin
    lo, hi = delay_sweep.destabilising(rows)
    assert hi is not None, rows
    assert lo is not None and lo < hi
    # the destabilising delay is in (lo, hi]; the theory's margin within a factor 1.25 of it
    assert lo / 1.25 <= margin <= hi * 1.25, (lo, hi, margin)
    assert not rows[0]["diverged"] and rows[-1]["diverged"]
    # and `mehas plot` draws the curve from the sweep's CSV
    from mehas_supervisor import plot
    csv_path = tmp_path / "sweep.csv"
    delay_sweep.write_csv(rows, csv_path)
    back = delay_sweep.read_csv(csv_path)
    assert list(back["diverged"]) == [r["diverged"] for r in rows]
    assert plot.main([str(csv_path), "-o", str(tmp_path)]) == 0
    png = tmp_path / "sweep_sync_vs_delay.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bus_report_needs_a_bus_table(tmp_path):
    cp = subprocess.run([str(BIN / "mehas-sil"), str(RING4), "-o", str(tmp_path / "o.csv"), "--bus-report",
                         str(tmp_path / "b.json")], capture_output=True, text=True, timeout=TIMEOUT_S * harness.time_scale())
    lines = cp.stderr.strip().splitlines()
    assert cp.returncode == 2 and len(lines) == 1 and "[bus]" in lines[0], cp.stderr
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "b.json").exists()
