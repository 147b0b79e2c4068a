"""`mehas design` (supervisor/mehas_supervisor/design.py), docs/design.md.

- Kp from poles for the paper's five Kp sets (Kp1..3 of Section 4, Kpa..c of Section 5) and Kp1's
  second spelling; the poles reported back; non-Hurwitz Kp rejected.
- Laplacian, eigenvalues, lambda2 and c: the 2-node case (L = [[1,-1],[-1,1]], lambda2 = 2, c = 1/2)
  and weighted graphs against numpy.
- LMI (14): P_sim with Kp1 (delta 0.1, k 1) satisfies it (-0.111), P_exp with Kpb (delta 0.01, k 1)
  violates it (+0.795) and the tool says so; the SDP finds a feasible, positive definite P
  (docs/sources.md §1: -3.55 for Kpb, -23.9 for Kp1).
- The predicted transient equals the independent oracle of tests/py/oracle.py; the paper's case
  overshoots past 100 mm and is warned about.
- The command line: --json fields, text summary, exit codes, -o parameter files equal to
  `mehas-sil SCENARIO --print-params` (binary32 compare; needs build/bin/mehas-sil), and bad
  input (exit 2, one stderr line naming the key).

The CLI is run as `python -m mehas_supervisor.design` with PYTHONPATH including supervisor/.
"""
from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from harness import REPO_ROOT, run_cli
from oracle import LinearOracle
from scenario import to_toml

SUPERVISOR = REPO_ROOT / "supervisor"
sys.path.insert(0, str(SUPERVISOR))

from mehas_supervisor import design as D  # noqa: E402

PAPER_SCN = REPO_ROOT / "scenarios" / "paper_sec4.toml"
RING4_SCN = REPO_ROOT / "scenarios" / "ring4_weighted.toml"

P_SIM = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]
P_EXP = [[0.39, -2.02, 0.18], [-2.02, 12.76, -30.9], [0.18, -30.9, 502.6]]
KP1 = [-600.0, -250.0, -29.0]
KPB = [-4400.0, -860.0, -52.0]

# name: (poles, Kp) -- paper Sections 4.1, 4.2 and 5.2 (Kpa/Kpc poles from the check in docs/sources.md §1)
KP_SETS = {
    "Kp1": ((-10.0, -15.0, -4.0), [-600.0, -250.0, -29.0]),
    "Kp2": ((-15.0, -20.0, -8.0), [-2400.0, -580.0, -43.0]),
    "Kp3": ((-35.0, -15.0, -10.0), [-5250.0, -1025.0, -60.0]),
    "Kpa": ((-5.0, -15.0, -16.0), [-1200.0, -395.0, -36.0]),
    "Kpb": ((-10.0, -20.0, -22.0), [-4400.0, -860.0, -52.0]),
    "Kpc": ((-10.0, -15.0, -40.0), [-6000.0, -1150.0, -65.0]),
}


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def load(path: Path) -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def paper() -> dict:
    return load(PAPER_SCN)


def experimental() -> dict:
    """Paper Section 5: Kpb, P_exp, delta 0.01, k 1, Qd 30, Md 2, the bench's initial state,
    the 80 mm stroke as end stops (centred)."""
    s = paper()
    s["plant"]["end_stops_m"] = [-0.08, 0.08]
    s["load"] = {"kind": "none"}
    c = s["control"]
    c["Kp"] = list(KPB)
    c["P"] = copy.deepcopy(P_EXP)
    c["delta"] = 0.01
    c["k"] = 1.0
    c["Qd"] = [30.0, 30.0]
    c["Md"] = [2.0, 2.0]
    s["initial"]["x"] = [[-0.011, 0.0, -324.0], [0.067, 0.0, -325.0]]
    return s


def write(tmp_path: Path, scn: dict, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(to_toml(scn), encoding="utf-8")
    return p


def run_design(args, cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SUPERVISOR)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-m", "mehas_supervisor.design", *[str(a) for a in args]],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


def parse_params(text: str) -> dict[int, dict[str, float]]:
    """`--print-params` output ('# node i' then 'name = value') or one file (node 0) -> binary32 values."""
    nodes: dict[int, dict[str, float]] = {}
    cur = 0
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("# node "):
            cur = int(s.split()[2])
            continue
        s = s.split("#", 1)[0].strip()
        if not s:
            continue
        name, value = (x.strip() for x in s.split("=", 1))
        d = nodes.setdefault(cur, {})
        assert name not in d, f"duplicate parameter {name}"
        d[name] = float(np.float32(float(value)))
    return nodes


def one_line_error(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert proc.stdout == ""
    return lines[0]


# ------------------------------------------------------------------------------------------------
# Kp and poles
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(KP_SETS))
def test_kp_from_poles_paper_sets(name, metric):
    poles, kp = KP_SETS[name]
    assert D.kp_from_poles(poles) == kp
    s = paper()
    del s["control"]["Kp"]
    s["control"]["poles"] = list(poles)
    res = D.design(s)
    assert res["Kp"] == kp and res["Kp_source"] == "control.poles" and res["hurwitz"]
    got = sorted(complex(a, b).real for a, b in res["poles"])
    assert np.allclose(got, sorted(poles), rtol=1e-9, atol=1e-9)
    assert all(abs(b) < 1e-6 for _, b in res["poles"])
    assert [res["node_params"][0][f"kp{i}"] for i in range(3)] == kp
    metric(f"{name}_from_poles", str(kp))


def test_kp_given_reports_poles():
    res = D.design(paper())
    assert res["Kp"] == KP1 and res["Kp_source"] == "control.Kp"
    assert np.allclose(sorted(p[0] for p in res["poles"]), [-15.0, -10.0, -4.0], atol=1e-9)


def test_non_hurwitz_kp_is_an_error():
    s = paper()
    s["control"]["Kp"] = [-600.0, -10.0, -29.0]   # a2 a1 = 290 < a0 = 600
    with pytest.raises(D.DesignError) as ei:
        D.design(s)
    assert ei.value.key == "control.Kp" and "not Hurwitz" in str(ei.value)
    assert np.max(D.kp_poles(s["control"]["Kp"]).real) > 0


# ------------------------------------------------------------------------------------------------
# graph
# ------------------------------------------------------------------------------------------------
def test_two_node_laplacian_lambda2_c():
    s = paper()
    del s["control"]["c"]
    res = D.design(s)
    assert res["laplacian"] == [[1.0, -1.0], [-1.0, 1.0]]
    assert res["lambda2"] == pytest.approx(2.0, abs=1e-15)
    assert np.allclose(res["laplacian_eigenvalues"], [0.0, 2.0], atol=1e-14)
    assert res["c"] == pytest.approx(0.5, abs=1e-15) and res["c_given"] is False
    assert res["node_params"][0]["c"] == 0.5


def _graph_cases():
    rng = np.random.default_rng(7)
    a6 = np.triu(rng.uniform(0.1, 3.0, (6, 6)) * (rng.uniform(size=(6, 6)) < 0.6), 1)
    a6[0, 1] = a6[1, 2] = a6[2, 3] = a6[3, 4] = a6[4, 5] = 0.7   # a path keeps it connected
    a6 = a6 + a6.T
    ring4 = load(RING4_SCN)["topology"]["adjacency"]
    return {"ring4_weighted": np.asarray(ring4, dtype=float), "random6": a6}


@pytest.mark.parametrize("case", ["ring4_weighted", "random6"])
def test_weighted_graph_vs_numpy(case, metric):
    adj = _graph_cases()[case]
    n = adj.shape[0]
    s = load(RING4_SCN)
    s["topology"]["adjacency"] = adj.tolist()
    s["initial"]["x"] = [[0.01 * (i - n / 2), 0.0, 0.0] for i in range(n)]
    res = D.design(s)
    lap = np.diag(adj.sum(axis=1)) - adj
    eig = np.linalg.eigvalsh(lap)
    assert np.allclose(res["laplacian"], lap, rtol=0, atol=1e-15)
    assert np.allclose(res["laplacian_eigenvalues"], eig, rtol=1e-12, atol=1e-12)
    assert res["lambda2"] == pytest.approx(eig[1], rel=1e-12)
    assert res["c"] == pytest.approx(1.0 / eig[1], rel=1e-12)
    assert res["c_lambda2"] == pytest.approx(1.0, rel=1e-12)
    # neighbour tables: ids and weights of row i
    for i in range(n):
        p = res["node_params"][i]
        nb = [(j + 1, adj[i, j]) for j in range(n) if adj[i, j] > 0]
        for k, (j, w) in enumerate(nb):
            assert p[f"nbr_id[{k}]"] == j and p[f"nbr_weight[{k}]"] == float(np.float32(w))
        slots = sum(1 for key in p if key.startswith("nbr_id["))  # the core's neighbour table size
        assert slots >= len(nb)
        for k in range(len(nb), slots):
            assert p[f"nbr_id[{k}]"] == 255 and p[f"nbr_weight[{k}]"] == 0.0
    metric("lambda2", res["lambda2"], note=case)


# ------------------------------------------------------------------------------------------------
# LMI (14)
# ------------------------------------------------------------------------------------------------
def test_lmi_simulation_set_satisfied(metric):
    res = D.design(paper())
    assert res["delta"] == 0.1 and res["k"] == 1.0          # paper_sec4.toml leaves the defaults
    v = metric("lmi_max_eig_P_sim_Kp1", res["lmi_max_eigenvalue"])
    assert v == pytest.approx(-0.111, abs=1e-3)
    assert res["lmi_satisfied"] is True and res["lmi_margin"] == pytest.approx(-v)
    assert not any("LMI" in w for w in res["warnings"])
    # independent recomputation
    A = D.AC + D.BC @ np.array([KP1])
    P = np.array(P_SIM)
    M = A @ P + P @ A.T + 0.2 * np.eye(3) - 2 * D.BC @ D.BC.T + P
    assert np.allclose(res["lmi_eigenvalues"], np.linalg.eigvalsh(M), atol=1e-12)


def test_lmi_experimental_set_violated_and_reported(tmp_path, metric):
    res = D.design(experimental())
    v = metric("lmi_max_eig_P_exp_Kpb", res["lmi_max_eigenvalue"])
    assert v == pytest.approx(0.795, abs=1e-3)
    assert res["lmi_satisfied"] is False
    assert any("LMI (14) VIOLATED" in w and "+0.795" in w for w in res["warnings"])
    path = write(tmp_path, experimental())
    proc = run_design([path])
    assert proc.returncode == 0, proc.stderr
    assert "warning: LMI (14) VIOLATED" in proc.stdout and "VIOLATED (margin -0.795" in proc.stdout
    strict = run_design([path, "--strict"])
    assert strict.returncode == 1 and "warning: LMI (14) VIOLATED" in strict.stdout
    ok = run_design([write(tmp_path, load(RING4_SCN), "ring.toml"), "--strict"])
    assert ok.returncode == 0 and "no warnings" in ok.stdout


@pytest.mark.parametrize("case,expect", [("Kpb", -3.55), ("Kp1", -23.9)])
def test_synthesized_P_feasible(case, expect, metric):
    scn = experimental() if case == "Kpb" else paper()
    res = D.design(scn, synthesize=True)
    sy = res["synthesis"]
    P = np.asarray(sy["P"])
    assert res["P_source"] == "synthesized" and res["P"] == sy["P"]
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0 and np.trace(P) <= D.SYNTH_TRACE_MAX * (1 + 1e-6)
    v = metric(f"lmi_max_eig_synth_{case}", res["lmi_max_eigenvalue"], note=sy["solver"])
    assert v < 0 and res["lmi_satisfied"] is True
    assert v == pytest.approx(float(np.linalg.eigvalsh(D.lmi14(res["Kp"], P, res["delta"], res["k"])).max()))
    assert v == pytest.approx(expect, abs=0.01)
    kv = -np.linalg.inv(P)[2]
    assert np.allclose(res["Kv"], kv, rtol=1e-9)
    assert [res["node_params"][0][f"kv{i}"] for i in range(3)] == [float(np.float32(x)) for x in res["Kv"]]
    # the given P's verdict is still reported
    assert res["given"]["lmi_satisfied"] is (case == "Kp1")
    if case == "Kpb":
        assert any("VIOLATED by control.P" in w and "synthesized P is used" in w for w in res["warnings"])


def test_synthesize_without_P():
    s = experimental()
    del s["control"]["P"]
    with pytest.raises(D.DesignError) as ei:
        D.design(s)
    assert ei.value.key == "control.P"
    res = D.design(s, synthesize=True)
    assert res["given"] is None and res["lmi_satisfied"]


# ------------------------------------------------------------------------------------------------
# predicted transient and warnings
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["paper", "ring4"])
def test_prediction_matches_oracle(case, metric):
    scn = paper() if case == "paper" else load(RING4_SCN)
    res = D.design(scn)
    pred = res["predicted"]
    orc = LinearOracle(scn["plant"]["theta"], scn["topology"]["adjacency"], res["Kp"], scn["control"]["P"],
                       res["c"], res["observer"], scn["control"].get("Qd"), scn["control"].get("Md"))
    t = np.arange(int(round(pred["horizon_s"] / pred["dt_s"])) + 1) * pred["dt_s"]
    o = orc.simulate(scn["initial"]["x"], t)
    assert np.allclose(pred["x1_max_m"], o.x1.max(axis=0), atol=1e-9)
    assert np.allclose(pred["x1_min_m"], o.x1.min(axis=0), atol=1e-9)
    u = orc.valve_input(o, scn["plant"]["supply_pressure_Pa"], scn["plant"]["piston_area_m2"])
    assert np.allclose(pred["u_max_abs_V"], np.abs(u).max(axis=0), rtol=1e-7, atol=1e-9)
    assert pred["closed_loop_max_real"] < 0
    metric("predicted_max_abs_x1_mm", pred["x1_peak"]["abs"] * 1e3, "mm", case)
    metric("predicted_max_abs_u_V", pred["u_peak"]["abs"], "V", case)


def test_paper_case_overshoot_warned():
    res = D.design(paper())
    assert res["predicted"]["x1_peak"]["abs"] > 0.100
    ws = [w for w in res["warnings"] if "80 mm stroke" in w]
    assert len(ws) == 1 and "node 2" in ws[0] and 'ignores the [load] (kind "sine")' in ws[0]
    assert res["predicted"]["load_ignored"] is True
    s = paper()
    s["plant"]["end_stops_m"] = [-0.2, 0.2]           # roomy end stops: no stroke warning
    assert not any("stroke" in w or "end_stops" in w for w in D.design(s)["warnings"])
    s["plant"]["end_stops_m"] = [-0.1, 0.1]
    assert any("leaves plant.end_stops_m" in w for w in D.design(s)["warnings"])
    assert not D.design(load(RING4_SCN))["warnings"]


def test_valve_and_c_warnings():
    s = paper()
    s["control"]["valve_limit_V"] = 0.1               # the transient needs ~0.25 V
    assert any("control.valve_limit_V = 0.1" in w for w in D.design(s)["warnings"])
    s = paper()
    s["control"]["c"] = 0.2                            # c lambda2 = 0.4 < 1
    assert any("c*lambda2 = 0.4 < 1" in w for w in D.design(s)["warnings"])


# ------------------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------------------
JSON_FIELDS = {"Kp", "poles", "lambda2", "c", "laplacian", "laplacian_eigenvalues", "Kv", "P", "delta", "k",
               "lmi_max_eigenvalue", "lmi_satisfied", "lmi_eigenvalues", "lmi_margin", "warnings",
               "predicted", "node_params", "synthesis", "given", "files", "scenario"}


def test_json_output(tmp_path):
    proc = run_design([PAPER_SCN, "--json"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert JSON_FIELDS <= set(d), JSON_FIELDS - set(d)
    assert d["Kp"] == KP1 and d["lambda2"] == 2.0 and d["c"] == 0.5
    assert d["laplacian"] == [[1.0, -1.0], [-1.0, 1.0]]
    assert d["P"] == P_SIM and d["P_source"] == "control.P"
    assert np.allclose(d["Kv"], [-6.14700855, -2.46153846, -0.34481074], atol=1e-8)
    assert d["delta"] == 0.1 and d["k"] == 1.0
    assert d["lmi_max_eigenvalue"] == pytest.approx(-0.111, abs=1e-3) and d["lmi_satisfied"] is True
    assert isinstance(d["warnings"], list) and any("80 mm stroke" in w for w in d["warnings"])
    assert d["files"] == [] and d["synthesis"] is None
    assert list(tmp_path.iterdir()) == []              # no -o: no files
    assert proc.stderr == ""


def test_text_output():
    proc = run_design([PAPER_SCN])
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for needle in ("Kp        = [-600, -250, -29]", "lambda2 = 2", "c         = 0.5",
                   "largest -0.111", "satisfied", "Kv = -Bc^T P^-1 = [-6.14700855, -2.46153846, -0.344810745]",
                   "warning: predicted initial transient reaches x1 = -110"):
        assert needle in out, (needle, out)


@pytest.mark.sil
@pytest.mark.parametrize("scn_path", [PAPER_SCN, RING4_SCN], ids=["paper_sec4", "ring4_weighted"])
def test_param_files_equal_print_params(scn_path, tmp_path, metric):
    ref = run_cli([scn_path, "--print-params"])        # fails the test (saying to run make) without the binary
    assert ref.returncode == 0, ref.stderr
    want = parse_params(ref.stdout)
    out = tmp_path / "params"
    proc = run_design([scn_path, "-o", out])
    assert proc.returncode == 0, proc.stderr
    n = len(want)
    assert sorted(p.name for p in out.iterdir()) == sorted(f"node{i}.params" for i in range(1, n + 1))
    compared = 0
    for i in range(1, n + 1):
        text = (out / f"node{i}.params").read_text()
        assert text.startswith("# ") and "mehas design" in text.splitlines()[0]
        got = parse_params(text)[0]
        assert set(got) == set(want[i]), set(got) ^ set(want[i])
        bad = {k: (got[k], want[i][k]) for k in want[i] if got[k] != want[i][k]}
        assert not bad, bad
        compared += len(got)
    metric("parameters_compared", compared, note=scn_path.name)


@pytest.mark.sil
def test_param_files_synthesized_kv(tmp_path):
    ref = parse_params(run_cli([PAPER_SCN, "--print-params"]).stdout)
    out = tmp_path / "o"
    proc = run_design([PAPER_SCN, "--synthesize", "--json", "-o", out])
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["files"] == [str(out / "node1.params"), str(out / "node2.params")]
    for i in (1, 2):
        got = parse_params((out / f"node{i}.params").read_text())[0]
        for name, v in ref[i].items():
            if name.startswith("kv"):
                assert v != got[name]
                assert got[name] == float(np.float32(d["Kv"][int(name[2])]))
            else:
                assert got[name] == v, name


def _asym(s):
    s["topology"]["adjacency"] = [[0, 1], [0.5, 0]]


def _non_hurwitz(s):
    s["control"]["Kp"] = [-600.0, -250.0, 29.0]


def _both(s):
    s["control"]["poles"] = [-10.0, -15.0, -4.0]


def _disconnected(s):
    s["topology"]["adjacency"] = [[0, 1, 0], [1, 0, 0], [0, 0, 0]]
    s["initial"]["x"] = [[0, 0, 0]] * 3


def _bad_shape(s):
    s["topology"]["adjacency"] = [[0, 1], [1, 0, 0]]


def _bad_P(s):
    s["control"]["P"] = [[1, 0, 0], [0, -1, 0], [0, 0, 1]]


def _unknown_key(s):
    s["control"]["Kpp"] = [1, 2, 3]


BAD = {
    "asymmetric": (_asym, "topology.adjacency: not symmetric"),
    "non_hurwitz": (_non_hurwitz, "control.Kp: not Hurwitz"),
    "kp_and_poles": (_both, "control.Kp: give exactly one of control.Kp and control.poles"),
    "disconnected": (_disconnected, "topology.adjacency: graph is disconnected"),
    "bad_shape": (_bad_shape, "topology.adjacency: not square"),
    "P_not_pd": (_bad_P, "control.P: not positive definite"),
    "unknown_key": (_unknown_key, "control.Kpp: unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exit_2(case, tmp_path, metric):
    fn, needle = BAD[case]
    s = paper()
    fn(s)
    path = write(tmp_path, s)
    out = tmp_path / "out"
    proc = run_design([path, "-o", out, "--json"])
    line = one_line_error(proc, needle, str(path))
    assert not out.exists()
    metric("stderr", line.replace(str(tmp_path), "$TMP"), note=case)


def test_main_returns_codes(capsys):
    assert D.main([str(RING4_SCN), "--strict"]) == 0
    assert D.main([str(PAPER_SCN), "--strict"]) == 1      # the stroke warning
    assert D.main([str(PAPER_SCN), "--bogus"]) == 2       # usage error: returned, not raised
    assert D.main([]) == 2
    capsys.readouterr()


def test_missing_file_and_bad_toml(tmp_path):
    one_line_error(run_design([tmp_path / "nope.toml"]), "cannot open")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\n", encoding="utf-8")
    one_line_error(run_design([bad]), str(bad))


@pytest.mark.sil
def test_bad_inputs_agree_with_c_loader(tmp_path):
    """The C loader rejects the same files, naming the same key."""
    for case, (fn, needle) in sorted(BAD.items()):
        s = paper()
        fn(s)
        path = write(tmp_path, s, f"{case}.toml")
        c = run_cli([path, "--print-params"])
        assert c.returncode == 2, (case, c.stdout)
        assert needle.split(":")[0] in c.stderr, (case, c.stderr)


def test_design_warns_when_the_planned_bus_load_is_too_high(tmp_path):
    """The bus model (sim/bus) behind `mehas-sil --check --json`: the paper's case at a 1 kHz
    exchange needs (2 * 2 * 1000 + 2 * 10 + 20) * 135 us = 54.5 % of 1 Mbit/s (no warning); at
    10 kHz it needs 541 % and the design says so, naming the key and the CAN FD figure."""
    s = paper()
    res = D.design(s)
    assert res["bus_plan"]["classic_1M"]["offered_load"] == pytest.approx((2 * 2 * 1000 + 2 * 10 + 20) * 135e-6)
    assert not any("field-bus" in w for w in res["warnings"])
    s["control"]["consensus_rate_hz"] = 10000.0
    res = D.design(s)
    w = [w for w in res["warnings"] if "field-bus" in w]
    assert w and "541 %" in w[0] and "consensus_rate_hz" in w[0] and "CAN FD" in w[0], res["warnings"]


def test_design_judges_the_scenarios_own_bus(tmp_path):
    """With a [bus] table of kind classic the plan is also made at its bitrate ("scenario") and
    the warning judges that bus: the paper's case at 1 kHz is 54.5 % of 1 Mbit/s but 109 % of
    500 kbit/s (every frame time doubles)."""
    s = paper()
    s["bus"] = {"kind": "classic", "bitrate_bps": 500000.0}
    res = D.design(s)
    own = res["bus_plan"]["scenario"]["offered_load"]
    assert own == pytest.approx(2 * res["bus_plan"]["classic_1M"]["offered_load"], rel=1e-9)
    w = [w for w in res["warnings"] if "field-bus" in w]
    assert w and "of the scenario's classic CAN at 0.5 Mbit/s" in w[0] and "bus.bitrate_bps" in w[0], res["warnings"]
    s["bus"]["bitrate_bps"] = 1e6
    res = D.design(s)
    assert not any("field-bus" in w for w in res["warnings"])
    # an ideal bus has no bitrate: the standard plans only, and the standard warning
    s["bus"] = {"kind": "ideal"}
    s["control"]["consensus_rate_hz"] = 10000.0
    res = D.design(s)
    assert "scenario" not in res["bus_plan"]
    assert any("of classic CAN at 1 Mbit/s" in w for w in res["warnings"])


# ------------------------------------------------------------------------------------------------
# directed graphs (docs/design.md "Directed graphs and delays")
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,roots", [("chain4_directed", [0]), ("ring4_directed", [0, 1, 2, 3])])
def test_directed_design_roots_and_fax_murray(name, roots, metric):
    """mehas design on a directed graph: the spanning-tree roots, and one Fax-Murray abscissa per
    eigenvalue of L; their maximum is the abscissa of the whole 3N-state closed loop (the
    decomposition is exact), and the LMI-lambda2 route is not reported."""
    from mehas_supervisor import consensus_theory as CT
    res = D.design(REPO_ROOT / "scenarios" / f"{name}.toml")
    dd = res["directed_design"]
    assert res["directed"] is True and dd["spanning_tree_roots"] == roots
    lam = np.linalg.eigvals(np.asarray(res["laplacian"]))
    assert len(dd["modes"]) == lam.size
    ref = CT.directed_stability(res["adjacency"], res["Kp"], res["Kv"], res["c"])
    assert [m["abscissa"] for m in dd["modes"]] == [m.abscissa for m in ref]
    assert dd["max_abscissa"] == pytest.approx(res["predicted"]["closed_loop_max_real"], abs=1e-8)
    assert dd["stable"] and not res["warnings"]
    assert res["c"] == pytest.approx(dd["c_recommended"], rel=1e-12)
    text = D.summary_text(res, name)
    assert "spanning-tree roots" in text and "Fax & Murray" in text and "LMI (14)" not in text
    metric(f"{name} max Fax-Murray abscissa", dd["max_abscissa"], "1/s")


def test_directed_unstable_is_warned():
    """A Kv that the directed ring's complex eigenvalues destabilize: P^-1 = [[10,0,5],[0,1,0],
    [5,0,3]] gives Kv = [-5, 0, -3]; with c = 100 on the unit 4-ring the lambda = 1 +- i modes
    have abscissa +0.029 (numpy, consensus_theory.directed_stability)."""
    s = load(REPO_ROOT / "scenarios" / "ring4_directed.toml")
    s["topology"]["adjacency"] = [[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                                  [0.0, 0.0, 1.0, 0.0]]
    s["control"]["P"] = np.linalg.inv(np.array([[10.0, 0.0, 5.0], [0.0, 1.0, 0.0], [5.0, 0.0, 3.0]])).tolist()
    s["control"]["c"] = 100.0
    res = D.design(s)
    assert res["Kv"] == pytest.approx([-5.0, 0.0, -3.0], abs=1e-9)
    dd = res["directed_design"]
    assert not dd["stable"] and dd["max_abscissa"] == pytest.approx(0.029, abs=1e-3)
    assert dd["max_abscissa"] == pytest.approx(res["predicted"]["closed_loop_max_real"], abs=1e-8)
    assert any("directed closed loop is NOT stable" in w for w in res["warnings"])
