"""`mehas report LOG [--json]`: the metrics of one run log (docs/report.md).

- consensus time: the first truth time after which the position spread
  e(t) = max_i x1_i - min_i x1_i stays below 5 % of its initial value e(t_first) (None if never);
- steady sync error: max e(t) over the last half of the run;
- peak |u| per node and overall;
- observer error: RMS and max of |dhat - d| over the last half, d = -theta3 F_L;
- frame accounting (MEHAS_RUN_STATS), faults, node status, run id, duration, nodes, version.

Exit 0 on success, 2 (one line on stderr) for a missing or unreadable file or one that is not a
mehas run log. A log cut off mid-run is reported on what it holds, marked INCOMPLETE.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Sequence

import numpy as np

from .logdata import NODE_STATES, STATUS_FAULTS, RunData, RunLogError, load_run

CONSENSUS_FRAC = 0.05

# Section 5 (the 2-DOF arm, docs/arm.md): the paper's own criteria. Consensus is when
# |x11 - x21| last exceeds the paper's 2 mm; the steady error is max |x11 - x21| from 5 s on (the
# paper's Figs 10-12 settle within 2 s); the balance point is x1 = 0 for both cylinders (the pose
# balance_q_rad), reached when both stay within 1 mm of it.
SEC5_SYNC_M = 2e-3
SEC5_STEADY_FROM_S = 5.0
SEC5_BALANCE_M = 1e-3
SEC5_GOAL_M = 0.2e-3


# ------------------------------------------------------------------------------------------------
# metrics
# ------------------------------------------------------------------------------------------------
def spread(x: np.ndarray) -> np.ndarray:
    """max_i - min_i over the node axis (axis 1) of (K, N) or (K, N, 3)."""
    return x.max(axis=1) - x.min(axis=1)


def consensus_time(t: np.ndarray, e: np.ndarray, frac: float = CONSENSUS_FRAC) -> float | None:
    """First t_k after which e stays below frac * e[0] up to the last sample; None if e never
    settles (the last sample is not below) or e[0] is zero."""
    if e.size == 0 or not e[0] > 0:
        return None
    above = np.nonzero(~(e < frac * e[0]))[0]     # NaN counts as not below
    if above.size == 0:
        return float(t[0])
    k = int(above[-1]) + 1
    return float(t[k]) if k < t.size else None


def steady_window(run: RunData) -> tuple[float, float, str]:
    """(start, end, how) of the last half of the run. A complete run with a planned duration uses
    [t_first + D/2, t_first + D] (5-10 s for a 10 s run); otherwise the last half of the truth
    present, [(t_first + t_last)/2, t_last]."""
    t0, t1 = float(run.t[0]), float(run.t[-1])
    dur = float(run.meta.get("duration_s") or 0.0)
    if run.complete and dur > 0:
        return t0 + dur / 2, t0 + dur, "last half of the planned duration"
    return t0 + (t1 - t0) / 2, t1, "last half of the truth present"


def _last_above(t: np.ndarray, v: np.ndarray, level: float) -> float:
    """The last t at which v > level (t[0] if never): the settling time to within level."""
    k = np.nonzero(~(v <= level))[0]
    return float(t[k[-1]]) if k.size else float(t[0])


def sec5_figures(t: np.ndarray, x: np.ndarray, ps_pa: float | None = None, pr_pa: float | None = None,
                 area_m2: float | None = None) -> dict[str, Any]:
    """Section 5's figures of a 2-node run (t (K,), x (K, 2, 3) SI): consensus time (|x11 - x21|
    last above 2 mm; t[-1] means never settled), steady max |x11 - x21| from 5 s on (None if the
    run is shorter), the drift to the balance point (both |x1| last above 1 mm), the final
    positions, the force error |x13 - x23| (max over the run, max from 5 s on) and, with ps, pr and
    Ap, the highest chamber pressure (ps + pr + |x3|/Ap)/2 (the chambers of eq. 1's symmetric valve,
    as the pressure transducers read them)."""
    e = np.abs(x[:, 0, 0] - x[:, 1, 0])
    late = t >= t[0] + SEC5_STEADY_FROM_S
    fe = np.abs(x[:, 0, 2] - x[:, 1, 2])
    out: dict[str, Any] = {
        "sync_threshold_m": SEC5_SYNC_M, "steady_from_s": SEC5_STEADY_FROM_S, "balance_m": SEC5_BALANCE_M,
        "goal_m": SEC5_GOAL_M,
        "consensus_time_s": _last_above(t, e, SEC5_SYNC_M),
        "consensus_reached": bool(e[-1] <= SEC5_SYNC_M and _last_above(t, e, SEC5_SYNC_M) < t[-1]),
        "steady_sync_m": float(e[late].max()) if late.any() else None,
        "steady_sync_rms_m": float(np.sqrt(np.mean(e[late] ** 2))) if late.any() else None,
        "balance_time_s": _last_above(t, np.abs(x[:, :, 0]).max(axis=1), SEC5_BALANCE_M),
        "balance_reached": bool(np.abs(x[-1, :, 0]).max() <= SEC5_BALANCE_M),
        "final_x1_m": [float(x[-1, 0, 0]), float(x[-1, 1, 0])],
        "force_error_max_N": float(fe.max()),
        "force_error_steady_N": float(fe[late].max()) if late.any() else None,
        "chamber_pressure_max_Pa": None,
    }
    if ps_pa and area_m2:
        out["chamber_pressure_max_Pa"] = float((ps_pa + (pr_pa or 0.0) + np.abs(x[:, :, 2]).max() / area_m2) / 2)
    return out


def _sec5_of_run(run: RunData) -> dict[str, Any] | None:
    """sec5_figures of an arm2dof run with two nodes (None otherwise), with the bench's settings."""
    scn = run.meta.get("scenario") or {}
    if not isinstance(scn, dict) or (scn.get("load") or {}).get("kind") != "arm2dof" or run.n_nodes != 2 or run.K == 0:
        return None
    plant, sens, ctl = scn.get("plant") or {}, scn.get("sensors") or {}, scn.get("control") or {}
    m = sec5_figures(run.t, run.x, plant.get("supply_pressure_Pa"), plant.get("return_pressure_Pa"),
                     plant.get("piston_area_m2"))
    m["bench"] = {"valve_dac_bits": plant.get("valve_dac_bits", 0), "spool_time_constant_s": plant.get("spool_time_constant_s", 0),
                  "relief_pressure_Pa": plant.get("relief_pressure_Pa", 0), "velocity": sens.get("velocity", "measured"),
                  "velocity_bandwidth_rad_s": sens.get("velocity_bandwidth_rad_s", 300) if sens.get("velocity") == "estimated" else None,
                  "position_noise_m": sens.get("position_noise_m", 0), "force_from": sens.get("force_from", "direct"),
                  "theta_nominal_given": "theta_nominal" in ctl, "compute_latency_us": ctl.get("compute_latency_us", 0)}
    return m


def _f(v: Any) -> Any:
    """JSON-safe number: NaN/inf -> None, numpy scalars -> python."""
    if v is None:
        return None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


def _lst(a) -> list:
    return [_f(v) for v in np.asarray(a).tolist()]


def _nanmax_or_none(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    return None if a.size == 0 or np.all(np.isnan(a)) else float(np.nanmax(a))


def metrics(run: RunData) -> dict[str, Any]:
    """All report metrics of a run as a JSON-ready dict (None where a value is not available)."""
    meta, n, K = run.meta, run.n_nodes, run.K
    scn = meta.get("scenario") or {}
    ctl = scn.get("control", {}) if isinstance(scn, dict) else {}
    start_us, end_us = int(meta.get("start_utime") or 0), int(meta.get("end_utime") or 0)
    incomplete = []
    if not run.has_end_meta:
        incomplete.append("no final MEHAS_RUN_META (end_utime unset)")
    if run.stats is None:
        incomplete.append("no MEHAS_RUN_STATS")
    if K == 0:
        incomplete.append("no MEHAS_TRUTH messages")

    m: dict[str, Any] = {
        "file": str(run.path),
        "run_id": run.run_id,
        "software_version": meta.get("software_version", ""),
        "scenario_path": meta.get("scenario_path", ""),
        "bus": meta.get("bus", ""),
        "numeric": meta.get("numeric", ""),
        "n_nodes": n,
        "rate_hz": _f(meta.get("rate_hz")),
        "consensus_rate_hz": _f(meta.get("consensus_rate_hz")),
        "observer": ctl.get("observer") if isinstance(ctl, dict) else None,
        "Kp": run.kp,
        "duration_planned_s": _f(meta.get("duration_s")),
        "wall_duration_s": _f((end_us - start_us) / 1e6) if start_us and end_us else None,
        "truth_samples": K,
        "t_first_s": _f(run.t[0]) if K else None,
        "t_last_s": _f(run.t[-1]) if K else None,
        "complete": run.complete and K > 0,
        "incomplete_reasons": incomplete,
        "consensus_frac": CONSENSUS_FRAC,
        "initial_spread_m": None, "consensus_threshold_m": None, "consensus_time_s": None,
        "final_spread_m": None,
        "steady_window_s": None, "steady_window_rule": None,
        "steady_sync_error_m": None, "steady_spread_x2_m_s": None, "steady_spread_x3_N": None,
        "peak_u_V": None, "peak_u_overall_V": None, "peak_u_node": None,
        "peak_u_t_s": None,
        "observer_window_s": None,
        "observer_rms_m_s2": None, "observer_max_m_s2": None,
        "observer_rms_overall_m_s2": None, "observer_max_overall_m_s2": None,
    }

    if K:
        e = spread(run.x[:, :, 0])
        m["initial_spread_m"] = _f(e[0])
        m["consensus_threshold_m"] = _f(CONSENSUS_FRAC * e[0])
        m["consensus_time_s"] = _f(consensus_time(run.t, e))
        m["final_spread_m"] = _f(e[-1])

        a, b, rule = steady_window(run)
        tol = 1e-9 * max(1.0, abs(b))
        w = (run.t >= a - tol) & (run.t <= b + tol)
        m["steady_window_s"] = [_f(a), _f(b)]
        m["steady_window_rule"] = rule
        if w.any():
            sx = spread(run.x[w])
            m["steady_sync_error_m"] = _f(np.nanmax(sx[:, 0]))
            m["steady_spread_x2_m_s"] = _f(np.nanmax(sx[:, 1]))
            m["steady_spread_x3_N"] = _f(np.nanmax(sx[:, 2]))

        au = np.abs(run.u)
        m["peak_u_V"] = [_f(_nanmax_or_none(au[:, i])) for i in range(n)]
        if not np.all(np.isnan(au)):
            k, i = np.unravel_index(int(np.nanargmax(au)), au.shape)
            m["peak_u_overall_V"] = _f(au[k, i])
            m["peak_u_node"] = int(i) + 1
            m["peak_u_t_s"] = _f(run.t[k])

        m["observer_window_s"] = m["steady_window_s"]
        if w.any():
            err = np.abs(run.dhat[w] - run.d[w])                  # (Kw, N); NaN without theta/dhat
            rms, mx = [], []
            for i in range(n):
                ei = err[:, i][~np.isnan(err[:, i])]
                rms.append(float(np.sqrt(np.mean(ei ** 2))) if ei.size else None)
                mx.append(float(ei.max()) if ei.size else None)
            m["observer_rms_m_s2"], m["observer_max_m_s2"] = rms, mx
            ea = err[~np.isnan(err)]
            if ea.size:
                m["observer_rms_overall_m_s2"] = float(np.sqrt(np.mean(ea ** 2)))
                m["observer_max_overall_m_s2"] = float(ea.max())

    m["sec5"] = _sec5_of_run(run)
    m["frames"] = _frames(run)
    m["faults"] = [_fault(run, f) for f in run.faults]
    m["node_status"] = _node_status(run)
    m["channel_counts"] = dict(sorted(run.channel_counts.items()))
    m["notes"] = list(run.notes)
    return m


def _frames(run: RunData) -> dict[str, Any] | None:
    s = run.stats
    truth_in_log = int(run.channel_counts.get("MEHAS_TRUTH", 0))
    if s is None:
        return {"available": False, "truth_messages_in_log": truth_in_log}
    rx = [int(v) for v in s["state_frames"]]
    exp = [int(v) for v in s["state_frames_expected"]]
    return {
        "available": True,
        "state_frames": rx,
        "state_frames_expected": exp,
        "state_frames_missing": [e - r for r, e in zip(rx, exp)],
        "state_frames_total": sum(rx),
        "state_frames_expected_total": sum(exp),
        "lost_frames": [int(v) for v in s["lost_frames"]],
        "repeated_frames": [int(v) for v in s["repeated_frames"]],
        "lost_frames_total": int(sum(s["lost_frames"])),
        "repeated_frames_total": int(sum(s["repeated_frames"])),
        "crc_failures": int(s["crc_failures"]),
        "bad_dlc": int(s["bad_dlc"]),
        "unknown_ids": int(s["unknown_ids"]),
        "late_frames": int(s["late_frames"]),
        "truth_messages": int(s["truth_messages"]),
        "truth_messages_expected": int(s["truth_messages_expected"]),
        "truth_messages_in_log": truth_in_log,
    }


def _rel_s(run: RunData, utime: int) -> float | None:
    """Seconds since the run's start_utime (or, without one, since the first meta message)."""
    st = int(run.meta.get("start_utime") or 0) or int(run.meta_first.get("utime") or 0)
    return (utime - st) / 1e6 if st and utime else None


def _fault(run: RunData, f: dict) -> dict[str, Any]:
    code = int(f.get("fault", 0))
    return {"utime": int(f.get("utime", 0)), "t_rel_s": _f(_rel_s(run, int(f.get("utime", 0)))),
            "run_id": int(f.get("run_id", 0)), "node": int(f.get("node", 0)), "fault": code,
            "fault_name": STATUS_FAULTS.get(code, f"code {code}"), "text": f.get("text", "")}


def _node_status(run: RunData) -> list[dict[str, Any]]:
    out = []
    for node in sorted({int(s["node"]) for s in run.statuses}):
        ss = [s for s in run.statuses if int(s["node"]) == node]
        last = ss[-1]
        out.append({
            "node": node, "messages": len(ss),
            "last_state": NODE_STATES.get(int(last["state"]), str(last["state"])),
            "last_fault": STATUS_FAULTS.get(int(last["fault"]), str(last["fault"])),
            "ever_fault": any(int(s["state"]) == 4 for s in ss),
            "crc_errors": max(int(s["crc_errors"]) for s in ss),
            "counter_errors": max(int(s["counter_errors"]) for s in ss),
            "other_drops": max(int(s["other_drops"]) for s in ss),
        })
    return out


# ------------------------------------------------------------------------------------------------
# text output
# ------------------------------------------------------------------------------------------------
def _num(v, scale=1.0, fmt="{:.3f}", none="-") -> str:
    return none if v is None else fmt.format(v * scale)


def format_text(m: dict[str, Any]) -> str:
    L: list[str] = []
    add = L.append
    add(f"mehas report: {m['file']}")
    kp = m["Kp"]
    scen = m["scenario_path"] or "(no path)"
    extra = []
    if kp is not None:
        extra.append("Kp = [" + ", ".join(f"{v:g}" for v in kp) + "]")
    if m["observer"]:
        extra.append(f"observer {m['observer']}")
    rows = [
        ("run id", str(m["run_id"])),
        ("software", m["software_version"] or "-"),
        ("scenario", scen + (f" ({', '.join(extra)})" if extra else "")),
        ("nodes", f"{m['n_nodes']}   rate {_num(m['rate_hz'], fmt='{:g}')} Hz, consensus "
                  f"{_num(m['consensus_rate_hz'], fmt='{:g}')} Hz, numeric {m['numeric'] or '-'}, "
                  f"bus {m['bus'] or '-'}"),
        ("duration", f"{_num(m['duration_planned_s'])} s planned; wall "
                     f"{_num(m['wall_duration_s'])} s; truth {_num(m['t_first_s'])}-"
                     f"{_num(m['t_last_s'])} s ({m['truth_samples']} samples)"),
        ("run", "complete" if m["complete"] else
                "INCOMPLETE: " + "; ".join(m["incomplete_reasons"])),
    ]
    for k, v in rows:
        add(f"  {k:<10} {v}")

    add("")
    add("Synchronization  (position spread e(t) = max_i x1_i - min_i x1_i)")
    win = m["steady_window_s"]
    wtxt = f"{win[0]:.3f}-{win[1]:.3f} s" if win else "-"
    ct = m["consensus_time_s"]
    rows = [
        ("initial spread", f"{_num(m['initial_spread_m'], 1e3)} mm at t = {_num(m['t_first_s'])} s"),
        ("consensus time", (f"{ct:.4f} s" if ct is not None else "never (null)") +
         f"  (first t after which e stays < {100 * m['consensus_frac']:g} % of the initial spread = "
         f"{_num(m['consensus_threshold_m'], 1e3)} mm)"),
        ("steady sync error", f"{_num(m['steady_sync_error_m'], 1e3, '{:.4f}')} mm  (max e over "
                              f"{wtxt}, {m['steady_window_rule'] or '-'})"),
        ("  velocity spread", f"{_num(m['steady_spread_x2_m_s'], 1e3, '{:.4f}')} mm/s  (same window)"),
        ("  force spread", f"{_num(m['steady_spread_x3_N'], 1.0, '{:.3f}')} N  (same window)"),
        ("final spread", f"{_num(m['final_spread_m'], 1e3, '{:.4f}')} mm"),
        ("peak |u|", f"{_num(m['peak_u_overall_V'], fmt='{:.4f}')} V"
                     + (f"  (node {m['peak_u_node']} at t = {m['peak_u_t_s']:.4f} s)"
                        if m["peak_u_node"] else "")),
        ("observer |dhat-d|", f"RMS {_num(m['observer_rms_overall_m_s2'], fmt='{:.4g}')} m/s^2, max "
                              f"{_num(m['observer_max_overall_m_s2'], fmt='{:.4g}')} m/s^2  "
                              f"(over {wtxt}; d = -theta3 F_L)"),
    ]
    for k, v in rows:
        add(f"  {k:<18} {v}")

    if m.get("sec5"):
        add("")
        L.extend(format_sec5_block(m["sec5"]))

    fr = m["frames"]
    n = m["n_nodes"]
    add("")
    hdr = (f"  {'node':>4}  {'peak|u| [V]':>11}  {'dhat err RMS':>12}  {'dhat err max':>12}"
           f"  {'STATE rx/expected':>19}  {'lost':>6}  {'repeated':>8}")
    add("Per node  (dhat errors in m/s^2, over the steady window)")
    add(hdr)
    for i in range(n):
        pu = m["peak_u_V"][i] if m["peak_u_V"] else None
        rr = m["observer_rms_m_s2"][i] if m["observer_rms_m_s2"] else None
        rm = m["observer_max_m_s2"][i] if m["observer_max_m_s2"] else None
        if fr.get("available") and i < len(fr["state_frames"]):
            rx = f"{fr['state_frames'][i]}/{fr['state_frames_expected'][i]}"
            lost, rep = str(fr["lost_frames"][i]), str(fr["repeated_frames"][i])
        else:
            rx, lost, rep = "-", "-", "-"
        add(f"  {i + 1:>4}  {_num(pu, fmt='{:.4f}'):>11}  {_num(rr, fmt='{:.4g}'):>12}  "
            f"{_num(rm, fmt='{:.4g}'):>12}  {rx:>19}  {lost:>6}  {rep:>8}")
    if fr.get("available"):
        add(f"  {'all':>4}  {_num(m['peak_u_overall_V'], fmt='{:.4f}'):>11}  "
            f"{_num(m['observer_rms_overall_m_s2'], fmt='{:.4g}'):>12}  "
            f"{_num(m['observer_max_overall_m_s2'], fmt='{:.4g}'):>12}  "
            f"{str(fr['state_frames_total']) + '/' + str(fr['state_frames_expected_total']):>19}  "
            f"{fr['lost_frames_total']:>6}  {fr['repeated_frames_total']:>8}")

    add("")
    if fr.get("available"):
        add("Frame accounting  (MEHAS_RUN_STATS)")
        rows = [
            ("STATE frames", f"{fr['state_frames_total']} received / {fr['state_frames_expected_total']}"
                             f" expected ({sum(fr['state_frames_missing'])} missing)"),
            ("lost / repeated", f"{fr['lost_frames_total']} / {fr['repeated_frames_total']}"
                                " (alive-counter gaps / repeats)"),
            ("CRC failures", str(fr["crc_failures"])),
            ("bad DLC", str(fr["bad_dlc"])),
            ("unknown ids", str(fr["unknown_ids"])),
            ("late frames", str(fr["late_frames"])),
            ("truth messages", f"{fr['truth_messages']} / {fr['truth_messages_expected']} expected"
                               f" ({fr['truth_messages_in_log']} in the log, {m['truth_samples']} used)"),
        ]
        for k, v in rows:
            add(f"  {k:<16} {v}")
    else:
        add(f"Frame accounting: not available (no MEHAS_RUN_STATS); "
            f"{fr['truth_messages_in_log']} truth messages in the log")

    add("")
    add(f"Faults ({len(m['faults'])})" + ("" if m["faults"] else ": none"))
    for f in m["faults"]:
        when = f"t = {f['t_rel_s']:+.3f} s" if f["t_rel_s"] is not None else f"utime {f['utime']}"
        who = f"node {f['node']}" if f["node"] else "bench"
        add(f"  {when}  {who}  fault {f['fault']} ({f['fault_name']}): {f['text']}")
    if m["node_status"]:
        add("")
        add("Node status  (MEHAS_STATUS heartbeats; error counters are the nodes' maxima)")
        add(f"  {'node':>4}  {'msgs':>6}  {'last state':<10}  {'last fault':<26}  {'crc':>4}  "
            f"{'counter':>7}  {'other':>5}")
        for s in m["node_status"]:
            add(f"  {s['node']:>4}  {s['messages']:>6}  {s['last_state']:<10}  {s['last_fault']:<26}  "
                f"{s['crc_errors']:>4}  {s['counter_errors']:>7}  {s['other_drops']:>5}")
    if m["notes"]:
        add("")
        add("Notes")
        for note in m["notes"]:
            add(f"  - {note}")
    return "\n".join(L) + "\n"


def format_sec5_block(s: dict[str, Any]) -> list[str]:
    """The Section 5 lines of one run's report (docs/report.md)."""
    b = s.get("bench") or {}
    ct = s["consensus_time_s"]
    bal = s["balance_time_s"]
    steady = s["steady_sync_m"]
    lines = ["Section 5  (2-DOF arm; the paper's criteria, docs/arm.md)"]
    rows = [
        ("consensus time", (f"{ct:.2f} s" if s["consensus_reached"] else "never (|x11 - x21| > 2 mm at the end)") +
         "  (|x11 - x21| last above 2 mm)"),
        ("steady |x11-x21|", (f"{steady * 1e3:.4f} mm max, {s['steady_sync_rms_m'] * 1e3:.4f} mm rms" if steady is not None
                              else "- (run shorter than 5 s)") + f"  (from {s['steady_from_s']:g} s on; goal "
                              f"{s['goal_m'] * 1e3:g} mm: {'met' if steady is not None and steady <= s['goal_m'] else 'NOT met'})"),
        ("balance point", (f"both |x1| within 1 mm of x1 = 0 from {bal:.2f} s on" if s["balance_reached"] else
                           "not reached") + f"  (final x1 = {s['final_x1_m'][0] * 1e3:.2f}, {s['final_x1_m'][1] * 1e3:.2f} mm)"),
        ("|x13 - x23|", f"{s['force_error_max_N']:.0f} N max" +
         (f", {s['force_error_steady_N']:.0f} N from 5 s on" if s["force_error_steady_N"] is not None else "")),
        ("chamber pressure", "-" if s["chamber_pressure_max_Pa"] is None else f"{s['chamber_pressure_max_Pa'] / 1e5:.1f} bar max"
         + (f"  (relief {b.get('relief_pressure_Pa') / 1e5:g} bar)" if b.get("relief_pressure_Pa") else "  (no relief valve)")),
        ("bench", f"DAC {b.get('valve_dac_bits') or 'ideal'} bits, spool {b.get('spool_time_constant_s') or 0:g} s, "
                  f"velocity {b.get('velocity')}"
                  + (f" ({b.get('velocity_bandwidth_rad_s')} rad/s)" if b.get("velocity_bandwidth_rad_s") else "")
                  + f", force from {b.get('force_from')}, position noise {float(b.get('position_noise_m') or 0) * 1e6:g} um,"
                  f" compute latency {b.get('compute_latency_us') or 0:g} us"),
    ]
    for k, v in rows:
        lines.append(f"  {k:<18} {v}")
    return lines


def format_sec5_summary(rows: Sequence[tuple[str, str, dict[str, Any]]]) -> str:
    """One table over several Section 5 runs: rows of (label, observer, sec5 figures)."""
    L = [f"  {'run':<30} {'observer':<8} {'consensus':>10} {'steady |x11-x21|':>17} {'rms':>10} {'balance':>9}"
         f" {'|x13-x23| max':>14} {'p max':>8}  goal 0.2 mm"]
    for label, obs, s in rows:
        st, rms = s["steady_sync_m"], s["steady_sync_rms_m"]
        cons = f"{s['consensus_time_s']:.2f} s" if s["consensus_reached"] else "never"
        bal = f"{s['balance_time_s']:.2f} s" if s["balance_reached"] else "never"
        steady = "-" if st is None else f"{st * 1e3:.4f} mm"
        rms_t = "-" if rms is None else f"{rms * 1e3:.4f} mm"
        pmax = "-" if s["chamber_pressure_max_Pa"] is None else f"{s['chamber_pressure_max_Pa'] / 1e5:.1f} bar"
        goal = "met" if st is not None and st <= SEC5_GOAL_M else "NOT met"
        L.append(f"  {label:<30} {obs:<8} {cons:>10} {steady:>17} {rms_t:>10} {bal:>9}"
                 f" {s['force_error_max_N']:>12.0f} N {pmax:>8}  {goal}")
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _Parser(prog="mehas report", description="Metrics of a mehas run log (docs/report.md).")
    ap.add_argument("log", metavar="LOG", help="run log written by `mehas run`")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    try:
        args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        run = load_run(args.log)
    except (RunLogError, ImportError) as exc:
        print(f"mehas report: {exc}", file=sys.stderr)
        return 2
    m = metrics(run)
    if args.json:
        sys.stdout.write(json.dumps(m, allow_nan=False) + "\n")
    else:
        sys.stdout.write(format_text(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
