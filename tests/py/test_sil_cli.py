"""Command-line contract of mehas-sil (needs build/bin/mehas-sil).

Bad input: exit code 2, exactly one non-empty line on stderr, starting "mehas-sil: " and
naming the scenario file and the offending key; the output file is not created (and nothing
else appears in the output directory); a pre-existing output file is left untouched.

Valid run: header exactly "t,x1_1,x2_1,x3_1,u_1,dhat_1,x1_2,..."; the row count is
duration_s * rate_hz, with one extra row allowed (the contract does not say whether the
state at t = duration_s is written): the tests accept K or K + 1 rows, K = duration*rate, and
require t_k = k / rate_hz starting at t_0 = 0, with row 0 equal to [initial] x.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from harness import check_time_column, expected_header, load_csv, run_cli, split_columns
from scenario import paper_scenario, to_toml, weighted4_scenario

pytestmark = pytest.mark.sil

BASE_DURATION_S = 0.01
SENTINEL = b"pre-existing output, must survive a failed run\n"


def base() -> dict:
    return paper_scenario(observer="paper", duration_s=BASE_DURATION_S, load=True)


def mutate(fn: Callable[[dict], None]) -> Callable[[], str]:
    def make() -> str:
        scn = base()
        fn(scn)
        return to_toml(scn)
    return make


def raw(text_fn: Callable[[str], str]) -> Callable[[], str]:
    return lambda: text_fn(to_toml(base()))


def _set(table, key, value):
    def f(s):
        s[table][key] = value
    return f


def _del(table, key):
    def f(s):
        del s[table][key]
    return f


def _disconnected(s):
    s["topology"]["adjacency"] = [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 2], [0, 0, 2, 0]]
    s["initial"]["x"] = [[0.01, 0, 0], [0.0, 0, 0], [-0.01, 0, 0], [0.02, 0, 0]]
    s["control"]["Qd"] = [10.0] * 4
    s["control"]["Md"] = [4.0] * 4
    s["load"]["amplitude_N"] = [0.1] * 4


def _no_kp(s):
    s["control"].pop("Kp", None)
    s["control"].pop("poles", None)


def _poles(p):
    def f(s):
        s["control"].pop("Kp", None)
        s["control"]["poles"] = list(p)
    return f


def _replace_once(old, new):
    def f(text):
        assert old in text, (old, text)
        return text.replace(old, new, 1)
    return f


# (case id, scenario-text maker, acceptable key names: the stderr line must contain one)
BAD_SCENARIOS = [
    # unknown names
    ("unknown_key", mutate(_set("control", "frobnicate", 1.0)), ["control.frobnicate"]),
    ("unknown_key_typo", mutate(_set("plant", "thetta", [1.0] * 6)), ["plant.thetta"]),
    ("unknown_table", raw(lambda t: t + "\n[bogus_table]\nx = 1\n"), ["bogus_table"]),
    ("unknown_toplevel_key", raw(lambda t: "frobnicate = 1\n" + t), ["frobnicate"]),
    # topology
    ("adjacency_not_square", mutate(_set("topology", "adjacency", [[0, 1, 1], [1, 0, 1]])),
     ["topology.adjacency"]),
    ("adjacency_ragged", mutate(_set("topology", "adjacency", [[0, 1], [1]])),
     ["topology.adjacency"]),
    ("adjacency_asymmetric", mutate(_set("topology", "adjacency", [[0, 1], [0.5, 0]])),
     ["topology.adjacency"]),
    ("adjacency_nonzero_diagonal", mutate(_set("topology", "adjacency", [[1, 1], [1, 0]])),
     ["topology.adjacency"]),
    ("adjacency_negative_weight", mutate(_set("topology", "adjacency", [[0, -1], [-1, 0]])),
     ["topology.adjacency"]),
    ("graph_disconnected", mutate(_disconnected), ["topology.adjacency"]),
    ("adjacency_size_vs_initial_x",
     mutate(_set("topology", "adjacency", [[0, 1, 1], [1, 0, 1], [1, 1, 0]])),
     # any of the per-node keys may be the one reported as not matching
     ["topology.adjacency", "initial.x", "control.Qd", "control.Md", "load.amplitude_N"]),
    # P
    ("P_not_symmetric", mutate(_set("control", "P", [[0.14, -0.33, -0.14], [-0.3, 1.03, -1.47],
                                                     [-0.14, -1.47, 15.89]])), ["control.P"]),
    ("P_not_positive_definite", mutate(_set("control", "P", [[1, 0, 0], [0, 1, 0], [0, 0, -1]])),
     ["control.P"]),
    ("P_singular", mutate(_set("control", "P", [[1, 1, 0], [1, 1, 0], [0, 0, 1]])),
     ["control.P"]),
    ("P_not_3x3", mutate(_set("control", "P", [[1, 0], [0, 1]])), ["control.P"]),
    # lengths
    ("theta_length_5", mutate(_set("plant", "theta", [500.0, 50.0, 0.5, 5.63e5, 348.0])),
     ["plant.theta"]),
    ("Qd_wrong_N", mutate(_set("control", "Qd", [10.0, 10.0, 10.0])), ["control.Qd"]),
    ("Md_wrong_N", mutate(_set("control", "Md", [4.0])), ["control.Md"]),
    ("amplitude_wrong_N", mutate(_set("load", "amplitude_N", [0.5])), ["load.amplitude_N"]),
    ("Kp_length_2", mutate(_set("control", "Kp", [-600.0, -250.0])), ["control.Kp"]),
    ("initial_x_row_length_2", mutate(_set("initial", "x", [[0.03, 0.01], [-0.02, -0.01]])),
     ["initial.x"]),
    ("end_stops_length_3", mutate(_set("plant", "end_stops_m", [-0.5, 0.0, 0.5])),
     ["plant.end_stops_m"]),
    # missing required keys
    ("missing_run_duration", mutate(_del("run", "duration_s")), ["run.duration_s"]),
    ("missing_theta", mutate(_del("plant", "theta")), ["plant.theta"]),
    ("missing_initial_x", mutate(_del("initial", "x")), ["initial.x"]),
    ("missing_adjacency", mutate(_del("topology", "adjacency")), ["topology.adjacency"]),
    ("missing_P", mutate(_del("control", "P")), ["control.P"]),
    ("missing_Kp_and_poles", mutate(_no_kp), ["control.Kp", "control.poles"]),
    ("Kp_and_poles_both", mutate(_set("control", "poles", [-10.0, -15.0, -4.0])),
     ["control.Kp", "control.poles"]),
    # NaN / inf
    ("theta_nan", mutate(_set("plant", "theta", [500.0, float("nan"), 0.5, 5.63e5, 348.0, 1130.0])),
     ["plant.theta"]),
    ("rate_inf", mutate(_set("control", "rate_hz", float("inf"))), ["control.rate_hz"]),
    ("initial_x_minus_inf", mutate(_set("initial", "x", [[0.03, -float("inf"), 100.0],
                                                         [-0.02, -0.01, -100.0]])),
     ["initial.x"]),
    ("P_nan", mutate(_set("control", "P", [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]])),
     ["control.P"]),
    ("c_nan", mutate(_set("control", "c", float("nan"))), ["control.c"]),
    ("Qd_inf", mutate(_set("control", "Qd", [10.0, float("inf")])), ["control.Qd"]),
    ("supply_pressure_inf", mutate(_set("plant", "supply_pressure_Pa", float("inf"))),
     ["plant.supply_pressure_Pa"]),
    ("omega_nan", mutate(_set("load", "omega_rad_s", float("nan"))), ["load.omega_rad_s"]),
    ("duration_nan", mutate(_set("run", "duration_s", float("nan"))), ["run.duration_s"]),
    # documented constraints (docs/scenario.md)
    ("theta3_zero", mutate(_set("plant", "theta", [500.0, 50.0, 0.0, 5.63e5, 348.0, 1130.0])),
     ["plant.theta"]),
    ("omega_zero_for_sine", mutate(_set("load", "omega_rad_s", 0.0)), ["load.omega_rad_s"]),
    ("Kp_not_hurwitz", mutate(_set("control", "Kp", [600.0, -250.0, -29.0])), ["control.Kp"]),
    ("poles_not_negative", mutate(_poles([-10.0, 0.0, -4.0])), ["control.poles"]),
    ("neighbour_delay_zero", mutate(_set("control", "neighbour_delay_periods", 0)),
     ["control.neighbour_delay_periods"]),
    # names
    ("bad_observer", mutate(_set("control", "observer", "luenberger")), ["control.observer"]),
    ("bad_linearization", mutate(_set("control", "linearization", "exact")),
     ["control.linearization"]),
    ("bad_load_kind", mutate(_set("load", "kind", "square")), ["load.kind"]),
    # types and ranges
    ("theta_is_string", mutate(_set("plant", "theta", "500 50 0.5")), ["plant.theta"]),
    ("rate_is_string", mutate(_set("control", "rate_hz", "fast")), ["control.rate_hz"]),
    ("rate_zero", mutate(_set("control", "rate_hz", 0.0)), ["control.rate_hz"]),
    ("rate_negative", mutate(_set("control", "rate_hz", -10000.0)), ["control.rate_hz"]),
    ("consensus_rate_not_divisor", mutate(_set("control", "consensus_rate_hz", 3000.0)),
     ["control.consensus_rate_hz"]),
    ("consensus_rate_above_rate", mutate(_set("control", "consensus_rate_hz", 20000.0)),
     ["control.consensus_rate_hz"]),
    ("supply_below_return", mutate(_set("plant", "supply_pressure_Pa", 1.0e5)),
     ["plant.supply_pressure_Pa", "plant.return_pressure_Pa"]),
    ("piston_area_zero", mutate(_set("plant", "piston_area_m2", 0.0)), ["plant.piston_area_m2"]),
    ("end_stops_reversed", mutate(_set("plant", "end_stops_m", [0.5, -0.5])),
     ["plant.end_stops_m"]),
    ("initial_outside_end_stops", mutate(_set("plant", "end_stops_m", [-0.01, 0.01])),
     ["initial.x", "plant.end_stops_m"]),
    ("initial_force_beyond_pressure_bound",
     mutate(_set("initial", "x", [[0.03, 0.01, 5000.0], [-0.02, -0.01, -100.0]])),
     ["initial.x"]),
    ("duration_negative", mutate(_set("run", "duration_s", -1.0)), ["run.duration_s"]),
    ("substeps_zero", mutate(_set("plant", "substeps", 0)), ["plant.substeps"]),
    ("substeps_fractional", mutate(_set("plant", "substeps", 2.5)), ["plant.substeps"]),
    ("valve_limit_negative", mutate(_set("plant", "valve_limit_V", -10.0)),
     ["plant.valve_limit_V"]),
    # malformed TOML: no key to name, the file name must be there
    ("toml_unterminated_table", raw(lambda t: t + "\n[plant\n"), []),
    ("toml_unterminated_string", raw(_replace_once('observer = "paper"', 'observer = "paper')), []),
    ("toml_bare_string", raw(_replace_once('observer = "paper"', "observer = paper")), []),
    ("toml_duplicate_key", raw(_replace_once("[run]\n", "[run]\nduration_s = 1.0\n")), []),
    ("toml_duplicate_table", raw(lambda t: t + "\n[run]\n"), []),
    ("toml_binary_garbage", lambda: b"\x00\x01\x02 = \xff\n", []),
]


def snapshot(d: Path) -> dict:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in d.iterdir()}


def check_bad_input(tmp_path: Path, args_before_o: list[str], keys: list[str],
                    must_name: str | None, out_name: str = "out.csv") -> str:
    """Run twice: once with no output file, once with a pre-existing one. Returns the line."""
    outdir = tmp_path / "outdir"
    outdir.mkdir()
    out = outdir / out_name

    # 1) output does not exist
    before = snapshot(outdir)
    p = run_cli(args_before_o + ["-o", str(out)], cwd=tmp_path)
    assert p.returncode == 2, p.describe()
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].strip(), f"want exactly one stderr line:\n{p.describe()}"
    line = lines[0]
    assert line.startswith("mehas-sil: "), line
    if must_name is not None:
        assert must_name in line, f"stderr line does not name {must_name!r}: {line!r}"
    if keys:
        assert any(k in line for k in keys), f"stderr line names none of {keys}: {line!r}"
    assert not out.exists(), f"output file created on bad input ({line!r})"
    assert snapshot(outdir) == before, f"files appeared in the output directory: {line!r}"

    # 2) output exists: left untouched (content and mtime)
    out.write_bytes(SENTINEL)
    st = out.stat()
    os.utime(out, ns=(st.st_atime_ns, st.st_mtime_ns - 10_000_000_000))  # distinguishable
    before = snapshot(outdir)
    p2 = run_cli(args_before_o + ["-o", str(out)], cwd=tmp_path)
    assert p2.returncode == 2, p2.describe()
    assert len(p2.stderr.splitlines()) == 1, p2.describe()
    assert out.read_bytes() == SENTINEL, "pre-existing output was modified"
    assert snapshot(outdir) == before, "output directory changed"
    return line


@pytest.mark.parametrize("make_text,keys", [c[1:] for c in BAD_SCENARIOS],
                         ids=[c[0] for c in BAD_SCENARIOS])
def test_bad_scenario(make_text, keys, tmp_path, sil_bin, metric):
    text = make_text()
    scn_path = tmp_path / "bad_case.toml"
    scn_path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    line = check_bad_input(tmp_path, [str(scn_path), "--numeric", "float"], keys,
                           must_name="bad_case.toml")
    metric("stderr", line)


def test_valid_base_scenario_is_accepted(tmp_path, sil_bin):
    """Guards the bad-input cases: the unmutated base scenario must run (exit 0)."""
    scn_path = tmp_path / "good.toml"
    scn_path.write_text(to_toml(base()))
    p = run_cli([str(scn_path), "--numeric", "float", "-o", str(tmp_path / "o.csv")])
    assert p.returncode == 0, p.describe()
    assert (tmp_path / "o.csv").is_file()


def test_nonexistent_scenario_file(tmp_path, sil_bin, metric):
    missing = tmp_path / "no_such_scenario.toml"
    line = check_bad_input(tmp_path, [str(missing), "--numeric", "float"], [],
                           must_name="no_such_scenario.toml")
    metric("stderr", line)


@pytest.mark.parametrize("value", ["double", "", "FLOAT "])
def test_bad_numeric_value(value, tmp_path, sil_bin, metric):
    scn_path = tmp_path / "good.toml"
    scn_path.write_text(to_toml(base()))
    line = check_bad_input(tmp_path, [str(scn_path), "--numeric", value], ["numeric"],
                           must_name=None)
    metric("stderr", line)


@pytest.mark.parametrize("value", ["abc", "-1", "nan"])
def test_bad_duration_override(value, tmp_path, sil_bin, metric):
    scn_path = tmp_path / "good.toml"
    scn_path.write_text(to_toml(base()))
    line = check_bad_input(tmp_path, [str(scn_path), "--numeric", "float",
                                      "--duration-s", value], ["duration"], must_name=None)
    metric("stderr", line)


# --------------------------------------------------------------------------------------------
# Valid runs
# --------------------------------------------------------------------------------------------
def _run_ok(tmp_path, scn, args, name="out.csv"):
    scn_path = tmp_path / "s.toml"
    scn_path.write_text(to_toml(scn))
    out = tmp_path / name
    p = run_cli([str(scn_path)] + args + ["-o", str(out)], cwd=tmp_path)
    assert p.returncode == 0, p.describe()
    assert out.is_file()
    return out, p


def _assert_table(out, scn, duration_s, rate_hz):
    n = len(scn["initial"]["x"])
    first = out.read_text(encoding="ascii").splitlines()[0]
    assert first == expected_header(n), f"header {first!r}"
    header, data = load_csv(out)
    K = int(round(duration_s * rate_hz))
    assert data.shape[0] in (K, K + 1), f"{data.shape[0]} rows, expected {K} (or {K + 1})"
    assert data.shape[1] == 1 + 5 * n
    assert np.all(np.isfinite(data))
    t, x, u, dhat = split_columns(header, data)
    assert t[0] == 0.0
    check_time_column(t, rate_hz)
    assert np.allclose(np.diff(t), 1.0 / rate_hz, rtol=1e-3, atol=0)
    x0 = np.asarray(scn["initial"]["x"])
    assert np.allclose(x[0], x0, rtol=1e-6, atol=1e-12), f"row 0 {x[0]} != initial {x0}"
    limit = scn["plant"].get("valve_limit_V", 10.0)
    assert np.abs(u).max() <= limit * (1 + 1e-9)
    return data


@pytest.mark.parametrize("numeric", ["float", "fixed"])
@pytest.mark.parametrize("which", ["paper2", "weighted4"])
def test_valid_run_header_rows_and_time(which, numeric, tmp_path, sil_bin, metric):
    scn = (paper_scenario(observer="paper", load=True, duration_s=0.05, rate_hz=10000.0)
           if which == "paper2" else weighted4_scenario(duration_s=0.05, rate_hz=10000.0))
    out, _ = _run_ok(tmp_path, scn, ["--numeric", numeric])
    data = _assert_table(out, scn, 0.05, 10000.0)
    metric("rows", data.shape[0], "", "(K = duration*rate = 500)")


def test_other_rate(tmp_path, sil_bin):
    scn = paper_scenario(observer="local", duration_s=0.1, rate_hz=5000.0,
                         consensus_rate_hz=1000.0)
    out, _ = _run_ok(tmp_path, scn, ["--numeric", "float"])
    _assert_table(out, scn, 0.1, 5000.0)


def test_duration_override(tmp_path, sil_bin):
    scn = paper_scenario(observer="paper", duration_s=5.0, rate_hz=10000.0)
    out, _ = _run_ok(tmp_path, scn, ["--numeric", "float", "--duration-s", "0.02"])
    _assert_table(out, scn, 0.02, 10000.0)


def test_numeric_default_runs(tmp_path, sil_bin):
    scn = paper_scenario(observer="paper", duration_s=0.01)
    out, _ = _run_ok(tmp_path, scn, [])
    _assert_table(out, scn, 0.01, 10000.0)


def test_overwrites_existing_output_on_success(tmp_path, sil_bin):
    (tmp_path / "out.csv").write_bytes(SENTINEL)
    scn = paper_scenario(observer="paper", duration_s=0.01)
    out, _ = _run_ok(tmp_path, scn, ["--numeric", "float"])
    assert out.read_bytes() != SENTINEL
    _assert_table(out, scn, 0.01, 10000.0)


def test_integer_literals_accepted(tmp_path, sil_bin):
    """TOML distinguishes 10000 from 10000.0; a person writes `rate_hz = 10000` and
    `theta = [500, 50, 0.5, 5.63e5, 348, 1130]`. Integers must be accepted for real keys."""
    text = to_toml(paper_scenario(observer="paper", duration_s=0.01))
    text = (text.replace("rate_hz = 10000.0", "rate_hz = 10000")
                .replace("theta = [500.0, 50.0,", "theta = [500, 50,")
                .replace("adjacency = [[0.0, 1.0], [1.0, 0.0]]", "adjacency = [[0, 1], [1, 0]]"))
    assert "rate_hz = 10000\n" in text and "[[0, 1], [1, 0]]" in text
    scn_path = tmp_path / "ints.toml"
    scn_path.write_text(text)
    p = run_cli([str(scn_path), "--numeric", "float", "-o", str(tmp_path / "o.csv")])
    assert p.returncode == 0, p.describe()


def test_same_input_same_output(tmp_path, sil_bin):
    """Deterministic: two runs of the same scenario give byte-identical CSVs."""
    scn = weighted4_scenario(duration_s=0.05)
    a, _ = _run_ok(tmp_path, scn, ["--numeric", "fixed"], name="a.csv")
    b, _ = _run_ok(tmp_path, scn, ["--numeric", "fixed"], name="b.csv")
    assert a.read_bytes() == b.read_bytes()
