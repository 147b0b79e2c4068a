"""`mehas sim`: run the scenario in SIL (build/bin/mehas-sil) and write the same outputs as a HIL
run: an LCM log with run metadata and the truth, so `mehas plot` and `mehas report` apply."""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import scenario as S
from .lcmlog import LogWriter, now_us
from .lcmtypes import run_meta_t, run_stats_t, truth_t
from .runner import BIN, software_version


def main(argv: list[str]) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="mehas sim", description="run a scenario in software-in-the-loop")
    ap.add_argument("scenario")
    ap.add_argument("--numeric", choices=["float", "fixed"], default="float")
    ap.add_argument("--log", help="LCM log to write (default: SCENARIO stem + .sil.lcmlog in out/)")
    ap.add_argument("-o", "--csv", help="also keep the CSV here")
    ap.add_argument("--every", type=int, default=10, help="log every N-th period (default 10)")
    a = ap.parse_args(argv)
    scn_path = Path(a.scenario)
    try:
        scn = S.check(scn_path)          # the C loader decides what is valid
        text = scn_path.read_text()
    except S.ScenarioError as exc:
        print(f"mehas sim: {exc}", file=sys.stderr)
        return 2
    log = Path(a.log) if a.log else Path("out") / f"{scn_path.stem}.sil.lcmlog"
    with tempfile.TemporaryDirectory() as td:
        csv = Path(a.csv) if a.csv else Path(td) / "sil.csv"
        cp = subprocess.run([str(BIN / "mehas-sil"), str(scn_path), "--numeric", a.numeric, "-o", str(csv)],
                            capture_output=True, text=True)
        sys.stderr.write(cp.stderr)
        if cp.returncode != 0:
            return cp.returncode
        data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    n = (data.shape[1] - 1) // 5
    rate = float(scn["rate_hz"])
    amp = np.array(scn["load_amplitude_N"], dtype=float)
    om = float(scn["load_omega_rad_s"])
    kind = scn["load_kind"]
    meta = run_meta_t()
    meta.utime = meta.start_utime = now_us()
    meta.run_id = 0
    meta.scenario_path, meta.scenario_toml = str(scn_path.resolve()), text
    meta.software_version = software_version() + " SIL"
    meta.bus, meta.numeric, meta.n_nodes = "sil", a.numeric, n
    meta.adjacency = [[float(v) for v in r] for r in scn["adjacency"]]
    meta.rate_hz = rate
    meta.consensus_rate_hz = float(scn["consensus_rate_hz"])
    meta.duration_s = float(scn["duration_s"])
    meta.t0_tick, meta.end_utime, meta.design_json = 0, 0, ""
    count = 0
    with LogWriter(log) as w:
        w.write("MEHAS_RUN_META", meta)
        for k in range(0, data.shape[0], a.every):
            row = data[k]
            m = truth_t()
            m.utime, m.run_id, m.tick, m.t_s, m.n_nodes = now_us(), 0, k, float(row[0]), n
            m.x1_m = [float(row[1 + 5 * i]) for i in range(n)]
            m.x2_m_s = [float(row[2 + 5 * i]) for i in range(n)]
            m.x3_N = [float(row[3 + 5 * i]) for i in range(n)]
            m.u_V = [float(row[4 + 5 * i]) for i in range(n)]
            m.dhat_m_s2 = [float(row[5 + 5 * i]) for i in range(n)]
            if kind == "sine":
                m.load_N = [float(amp[i] * np.sin(om * row[0])) for i in range(n)]
            elif kind == "constant":
                m.load_N = [float(amp[i]) for i in range(n)]
            else:
                m.load_N = [0.0] * n
            m.node_state = [3] * n
            w.write("MEHAS_TRUTH", m)
            count += 1
        st = run_stats_t()
        st.utime, st.run_id, st.n_nodes = now_us(), 0, n
        st.state_frames = st.state_frames_expected = st.lost_frames = st.repeated_frames = [0] * n
        st.crc_failures = st.bad_dlc = st.unknown_ids = st.late_frames = 0
        st.truth_messages = st.truth_messages_expected = count
        w.write("MEHAS_RUN_STATS", st)
        meta.end_utime = now_us()
        w.write("MEHAS_RUN_META", meta)
    print(f"mehas sim: {count} truth samples written to {log}")
    return 0
