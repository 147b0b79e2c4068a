"""`mehas plot LOG [LOG...] [-o OUTDIR]`: the paper's figures (Qi et al., Figs 3-8) from run logs.

One log:       fig3_states.png, fig4_sync_errors.png, fig5_observer.png
Several logs:  the same three per log (named fig3_states_<log>.png, ...) and the overlays
               fig6_positions_overlay.png, fig7_velocities_overlay.png, fig8_pressures_overlay.png
Section 5 logs (every log with the 2-DOF arm load, two nodes), in addition (Figs 10-14):
               sec5_fig10_states<_log>.png, sec5_fig11_errors<_log>.png per log, and with several
               logs sec5_fig12_positions.png, sec5_fig13_velocities.png, sec5_fig14_pressures.png;
               sec5_sync_error.png (|x11 - x21| of every log on a log scale, goal 0.2 mm)

OUTDIR defaults to the first log's directory. The paths written are printed, one per line.
Exit 2 (one line on stderr) for a missing/unreadable file, a file that is not a mehas run log, or a
log without truth messages. docs/report.md lists the figures.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .logdata import RunData, RunLogError, load_run

FIGSIZE = (10.0, 7.0)
DPI = 100
MAX_NODE_PANELS = 4           # above this, all nodes share one panel
STATE_LABELS = [("$x_{i1}$ position [mm]", 1e3), ("$x_{i2}$ velocity [mm/s]", 1e3),
                ("$x_{i3} = A_p p_L$ [N]", 1.0)]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _node_colors(n: int):
    plt = _plt()
    if n <= 10:
        return [plt.get_cmap("tab10")(i) for i in range(n)]
    return [plt.get_cmap("viridis")(i / max(1, n - 1)) for i in range(n)]


def _title(run: RunData, what: str) -> str:
    tail = "" if run.complete else "  [INCOMPLETE run]"
    return f"{what}\n{run.label} — {run.path.name}{tail}"


def _legend(ax, n: int) -> None:
    if n <= 12:
        ax.legend(loc="best", fontsize=8, ncol=1 if n <= 4 else 2)


def _consensus_marker(run: RunData, axes) -> None:
    from .report import consensus_time, spread
    if run.K == 0:
        return
    tc = consensus_time(run.t, spread(run.x[:, :, 0]))
    if tc is None:
        return
    for k, ax in enumerate(axes):
        ax.axvline(tc, color="0.4", ls=":", lw=1.0, label=f"consensus {tc:.3f} s" if k == 0 else None)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)
    return path


# ------------------------------------------------------------------------------------------------
# single-run figures
# ------------------------------------------------------------------------------------------------
def fig3_states(run: RunData, path: Path) -> Path:
    plt = _plt()
    n, t = run.n_nodes, run.t
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=FIGSIZE, layout="constrained")
    cols = _node_colors(n)
    for s, (lab, scale) in enumerate(STATE_LABELS):
        for i in range(n):
            axes[s].plot(t, run.x[:, i, s] * scale, color=cols[i], lw=1.2, label=f"node {i + 1}")
        axes[s].set_ylabel(lab.replace("position", "pos.").replace("velocity", "vel."))
    for i in range(n):
        axes[3].plot(t, run.u[:, i], color=cols[i], lw=1.0, label=f"node {i + 1}")
    axes[3].set_ylabel("$u_i$ valve [V]")
    axes[3].set_xlabel("t [s]")
    _consensus_marker(run, axes[:1])
    for ax in axes:
        ax.grid(True, alpha=0.3)
    _legend(axes[0], n + 1)
    fig.suptitle(_title(run, "Fig. 3 — state responses: position, velocity, load force $A_p p_L$, "
                             "valve voltage"), fontsize=11)
    return _save(fig, path)


def fig4_sync_errors(run: RunData, path: Path) -> Path:
    plt = _plt()
    n, t = run.n_nodes, run.t
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=FIGSIZE, layout="constrained")
    units = ["mm", "mm/s", "N"]
    if n == 2:
        colors = ["red", "hotpink", "blue"]     # as the paper's Fig. 4
        for s, (_, scale) in enumerate(STATE_LABELS):
            axes[s].plot(t, (run.x[:, 0, s] - run.x[:, 1, s]) * scale, color=colors[s], lw=1.2,
                         label=f"$x_{{1{s + 1}}} - x_{{2{s + 1}}}$")
            axes[s].set_ylabel(f"$x_{{1{s + 1}}} - x_{{2{s + 1}}}$ [{units[s]}]")
            axes[s].legend(loc="best", fontsize=8)
        what = "Fig. 4 — synchronization errors $x_{1j} - x_{2j}$"
    else:
        cols = _node_colors(n)
        mean = run.x.mean(axis=1, keepdims=True)
        dev = run.x - mean
        names = ["position", "velocity", "force"]
        for s, (_, scale) in enumerate(STATE_LABELS):
            for i in range(n):
                axes[s].plot(t, dev[:, i, s] * scale, color=cols[i], lw=1.0, label=f"node {i + 1}")
            axes[s].set_ylabel(f"$x_{{i{s + 1}}} - \\bar{{x}}_{{{s + 1}}}$ [{units[s]}]\n({names[s]})")
        _legend(axes[0], n)
        what = f"Fig. 4 — synchronization errors: each node minus the mean of the {n} nodes"
    for ax in axes:
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(run, what), fontsize=11)
    return _save(fig, path)


def fig5_observer(run: RunData, path: Path) -> Path:
    plt = _plt()
    n, t = run.n_nodes, run.t
    cols = _node_colors(n)
    err = run.d - run.dhat                       # the paper's d~ = d - d^
    no_d = bool(np.all(np.isnan(run.d)))
    no_dhat = bool(np.all(np.isnan(run.dhat)))
    if n <= MAX_NODE_PANELS:
        fig, axes = plt.subplots(n, 2, sharex=True, figsize=FIGSIZE, layout="constrained", squeeze=False)
        for i in range(n):
            a, b = axes[i]
            a.plot(t, run.d[:, i], color="black", lw=1.6, label=f"$d_{{L{i + 1}}}$ true")
            a.plot(t, run.dhat[:, i], color=cols[i], lw=1.2, ls="--", label=f"$\\hat d_{{L{i + 1}}}$ estimate")
            a.set_ylabel(f"node {i + 1}\n[m/s$^2$]")
            a.legend(loc="best", fontsize=8)
            b.plot(t, err[:, i], color=cols[i], lw=1.2,
                   label=f"$\\tilde d_{{L{i + 1}}} = d_{{L{i + 1}}} - \\hat d_{{L{i + 1}}}$")
            b.axhline(0.0, color="0.6", lw=0.6)
            b.set_ylabel("[m/s$^2$]")
            b.legend(loc="best", fontsize=8)
        axes[0][0].set_title("disturbance and its estimate", fontsize=10)
        axes[0][1].set_title("estimation error", fontsize=10)
        bottom = axes[-1]
    else:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=FIGSIZE, layout="constrained")
        for i in range(n):
            axes[0].plot(t, run.d[:, i], color=cols[i], lw=1.4)
            axes[0].plot(t, run.dhat[:, i], color=cols[i], lw=1.0, ls="--")
            axes[1].plot(t, err[:, i], color=cols[i], lw=1.0, label=f"node {i + 1}")
        axes[0].plot([], [], color="k", lw=1.4, label="$d_{Li}$ true")
        axes[0].plot([], [], color="k", lw=1.0, ls="--", label="$\\hat d_{Li}$ estimate")
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_ylabel("$d_{Li}$, $\\hat d_{Li}$ [m/s$^2$]")
        axes[1].set_ylabel("$\\tilde d_{Li} = d_{Li} - \\hat d_{Li}$ [m/s$^2$]")
        _legend(axes[1], n)
        bottom = axes[-1:]
        axes = np.asarray(axes).reshape(-1, 1)
    for ax in np.ravel(axes):
        ax.grid(True, alpha=0.3)
    for ax in np.ravel(bottom):
        ax.set_xlabel("t [s]")
    notes = []
    if no_d:
        notes.append("true d unknown (no plant.theta in the scenario)")
    if no_dhat:
        notes.append("no estimate reported (observer off?)")
    what = "Fig. 5 — disturbance observer: $d_{Li} = -\\theta_3 F_{Li}$ vs $\\hat d_{Li}$"
    if notes:
        what += "  (" + "; ".join(notes) + ")"
    fig.suptitle(_title(run, what), fontsize=11)
    return _save(fig, path)


# ------------------------------------------------------------------------------------------------
# overlays (Figs 6-8)
# ------------------------------------------------------------------------------------------------
def unique_labels(runs: Sequence[RunData]) -> list[str]:
    labels = [r.label for r in runs]
    if len(set(labels)) != len(labels):
        labels = [f"{lab} ({r.path.name})" if labels.count(lab) > 1 else lab
                  for lab, r in zip(labels, runs)]
    if len(set(labels)) != len(labels):
        labels = [f"{lab} [{k + 1}]" for k, lab in enumerate(labels)]
    return labels


def fig_overlay(runs: Sequence[RunData], state: int, path: Path, what: str) -> Path:
    plt = _plt()
    lab, scale = STATE_LABELS[state]
    unit = ["mm", "mm/s", "N"][state]
    nmax = max(r.n_nodes for r in runs)
    per_node = nmax <= MAX_NODE_PANELS
    rows = (nmax if per_node else 1) + 1
    ratios = [1.0] * (rows - 1) + [0.8]
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=FIGSIZE, layout="constrained",
                             gridspec_kw={"height_ratios": ratios})
    colors = [plt.get_cmap("tab10")(k % 10) for k in range(len(runs))]
    styles = ["-", "--", ":", "-."]
    labels = unique_labels(runs)
    for k, (r, lbl) in enumerate(zip(runs, labels)):
        for i in range(r.n_nodes):
            if per_node:
                axes[i].plot(r.t, r.x[:, i, state] * scale, color=colors[k], lw=1.2, label=lbl)
            else:
                axes[0].plot(r.t, r.x[:, i, state] * scale, color=colors[k], lw=0.9,
                             ls=styles[i % len(styles)], label=lbl if i == 0 else None)
        axes[-1].plot(r.t, (r.x[:, :, state].max(axis=1) - r.x[:, :, state].min(axis=1)) * scale,
                      color=colors[k], lw=1.2, label=lbl)
    sym = ["x_{{{i}1}}", "x_{{{i}2}}", "x_{{{i}3}}"][state]
    if per_node:
        for i in range(nmax):
            axes[i].set_ylabel(f"node {i + 1}: ${sym.format(i=i + 1)}$ [{unit}]")
    else:
        axes[0].set_ylabel(f"${sym.format(i='i')}$ [{unit}]\n(line style = node)")
    axes[-1].set_ylabel(f"spread (max - min\nover nodes) [{unit}]")
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    if state == 2:
        aps = {float(((r.meta.get("scenario") or {}).get("plant") or {}).get("piston_area_m2", 0) or 0)
               for r in runs}
        if len(aps) == 1 and (ap := aps.pop()) > 0:       # the load pressure p_L = x3 / A_p
            for ax in axes[:-1]:
                sec = ax.secondary_yaxis("right", functions=(lambda f, ap=ap: f / ap / 1e5,
                                                             lambda p, ap=ap: p * ap * 1e5))
                sec.set_ylabel("$p_L$ [bar]")
    fig.suptitle(f"{what} — {len(runs)} runs", fontsize=11)
    return _save(fig, path)


# ------------------------------------------------------------------------------------------------
# Section 5 (the 2-DOF arm, Figs 10-14): added when every run has the arm load and two nodes
# ------------------------------------------------------------------------------------------------

def _overlays(runs: Sequence[RunData], outdir: Path, stems: Sequence[str], titles: Sequence[str]) -> list[Path]:
    """The three overlays (x_i1, x_i2, x_i3 of every run): file stems and title prefixes."""
    what = ("responses $x_{i1}$", "responses $x_{i2}$", "responses $x_{i3} = A_p p_L$")
    return [fig_overlay(runs, k, outdir / f"{stems[k]}.png", f"{titles[k]} {what[k]} compared") for k in range(3)]

def is_sec5(run: RunData) -> bool:
    scn = run.meta.get("scenario") or {}
    return isinstance(scn, dict) and (scn.get("load") or {}).get("kind") == "arm2dof" and run.n_nodes == 2


def _sec5_label(run: RunData) -> str:
    scn = run.meta.get("scenario") or {}
    obs = ((scn.get("control") or {}).get("observer")) or "?"
    return f"{run.label}, {obs} observer"


def fig10_sec5_states(run: RunData, path: Path) -> Path:
    """Fig. 10: positions, velocities, forces, valve voltages and the disturbance estimate."""
    plt = _plt()
    t = run.t
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(10.0, 9.0), layout="constrained")
    cols = _node_colors(2)
    names = ["upper arm (node 1)", "forearm (node 2)"]
    for s, (lab, scale) in enumerate(STATE_LABELS):
        for i in range(2):
            axes[s].plot(t, run.x[:, i, s] * scale, color=cols[i], lw=1.2, label=names[i])
        axes[s].set_ylabel(lab.replace("position", "pos.").replace("velocity", "vel."))
    for i in range(2):
        axes[3].plot(t, run.u[:, i] * 1e3, color=cols[i], lw=1.0)
        # the estimate only: it lives in the controller's model (theta_nominal), the truth's
        # d = -theta3 F_L in the plant's, so the two are not comparable with the arm's inertia
        axes[4].plot(t, run.dhat[:, i], color=cols[i], lw=1.0, label=f"$\\hat d_{i + 1}$")
    axes[3].set_ylabel("$u_i$ valve [mV]")
    axes[4].set_ylabel("$\\hat d_i$ [m/s$^2$]\n(controller's model)")
    axes[4].legend(loc="best", fontsize=8, ncol=2)
    axes[0].axhline(0.0, color="0.5", lw=0.6, ls=":")
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(_title(run, f"Fig. 10 — Section 5 state responses ({_sec5_label(run)}); x1 = 0 is the balance pose"),
                 fontsize=11)
    return _save(fig, path)


def fig11_sec5_errors(run: RunData, path: Path) -> Path:
    """Fig. 11: the state errors x1j - x2j, and |x11 - x21| on a log scale against 0.2 mm and 2 mm."""
    from .report import SEC5_GOAL_M, SEC5_SYNC_M
    plt = _plt()
    t = run.t
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(10.0, 8.0), layout="constrained")
    colors = ["red", "hotpink", "blue"]     # as the paper's Fig. 11
    units = ["mm", "mm/s", "N"]
    for s, (_, scale) in enumerate(STATE_LABELS):
        axes[s].plot(t, (run.x[:, 0, s] - run.x[:, 1, s]) * scale, color=colors[s], lw=1.1)
        axes[s].set_ylabel(f"$x_{{1{s + 1}}} - x_{{2{s + 1}}}$ [{units[s]}]")
        axes[s].axhline(0.0, color="0.6", lw=0.6)
    e = np.abs(run.x[:, 0, 0] - run.x[:, 1, 0]) * 1e3
    axes[3].semilogy(t, np.maximum(e, 1e-6), color="red", lw=1.0)
    axes[3].axhline(SEC5_GOAL_M * 1e3, color="green", ls="--", lw=1.0, label="goal 0.2 mm")
    axes[3].axhline(SEC5_SYNC_M * 1e3, color="0.3", ls=":", lw=1.0, label="paper: 2 mm")
    axes[3].set_ylabel("$|x_{11} - x_{21}|$ [mm]")
    axes[3].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(_title(run, f"Fig. 11 — Section 5 state errors ({_sec5_label(run)})"), fontsize=11)
    return _save(fig, path)


def fig_sec5_sync_overlay(runs: Sequence[RunData], path: Path) -> Path:
    """|x11 - x21| of every run on one log axis, with the 0.2 mm goal and the paper's 2 mm."""
    from .report import SEC5_GOAL_M, SEC5_SYNC_M
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=FIGSIZE, layout="constrained")
    colors = [plt.get_cmap("tab10")(k % 10) for k in range(len(runs))]
    for k, r in enumerate(runs):
        e = np.abs(r.x[:, 0, 0] - r.x[:, 1, 0]) * 1e3
        ax.semilogy(r.t, np.maximum(e, 1e-6), color=colors[k], lw=1.0, label=_sec5_label(r))
    ax.axhline(SEC5_GOAL_M * 1e3, color="green", ls="--", lw=1.2, label="goal 0.2 mm")
    ax.axhline(SEC5_SYNC_M * 1e3, color="0.3", ls=":", lw=1.2, label="paper: 2 mm")
    ax.set_ylabel("$|x_{11} - x_{21}|$ [mm]")
    ax.set_xlabel("t [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"Section 5 — synchronization error of every run (log scale) — {len(runs)} runs", fontsize=11)
    return _save(fig, path)


def plot_sec5(runs: Sequence[RunData], outdir: Path, suffixes: Sequence[str]) -> list[Path]:
    """Figs 10-11 per run, Figs 12-14 (positions, velocities, forces) and the sync error over all runs."""
    written: list[Path] = []
    for r, sfx in zip(runs, suffixes):
        written.append(fig10_sec5_states(r, outdir / f"sec5_fig10_states{sfx}.png"))
        written.append(fig11_sec5_errors(r, outdir / f"sec5_fig11_errors{sfx}.png"))
    if len(runs) > 1:
        written += _overlays(runs, outdir, ("sec5_fig12_positions", "sec5_fig13_velocities", "sec5_fig14_pressures"),
                             ("Fig. 12 — Section 5 position", "Fig. 13 — Section 5 velocity",
                              "Fig. 14 — Section 5 load force / pressure"))
    written.append(fig_sec5_sync_overlay(runs, outdir / "sec5_sync_error.png"))
    return written


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
def plot_runs(runs: Sequence[RunData], outdir: Path) -> list[Path]:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if len(runs) == 1:
        suffixes = [""]
    else:
        stems = [r.path.stem for r in runs]
        suffixes = [f"_{s}" if stems.count(s) == 1 else f"_{k + 1}_{s}" for k, s in enumerate(stems)]
    for r, sfx in zip(runs, suffixes):
        written.append(fig3_states(r, outdir / f"fig3_states{sfx}.png"))
        written.append(fig4_sync_errors(r, outdir / f"fig4_sync_errors{sfx}.png"))
        written.append(fig5_observer(r, outdir / f"fig5_observer{sfx}.png"))
    if len(runs) > 1:
        written += _overlays(runs, outdir, ("fig6_positions_overlay", "fig7_velocities_overlay", "fig8_pressures_overlay"),
                             ("Fig. 6 — position", "Fig. 7 — velocity", "Fig. 8 — load force / pressure"))
    if runs and all(is_sec5(r) for r in runs):
        written += plot_sec5(runs, outdir, suffixes)
    return written


def fig_delay_sweep(sweep_csv: Path, path: Path) -> Path:
    """Steady sync error against the link delay (`mehas delay-sweep`), diverged runs marked, with
    consensus_theory's margin as a vertical line (docs/bus.md, "Delays")."""
    from .delay_sweep import read_csv
    d = read_csv(sweep_csv)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ms = 1e3 * d["delay_s"]
    ok = d["diverged"] == 0
    ax.semilogy(ms, d["sync_error_m"], "-", color="0.6", lw=1)
    ax.semilogy(ms[ok], d["sync_error_m"][ok], "o", color="tab:blue", label="stable")
    ax.semilogy(ms[~ok], d["sync_error_m"][~ok], "x", color="tab:red", ms=8, label="diverged / not decaying")
    th = d.get("theory_margin_s")
    if th is not None and len(th) and np.isfinite(th[0]):
        ax.axvline(1e3 * th[0], color="k", ls="--", lw=1, label=f"theory margin {1e3 * th[0]:.1f} ms")
    ax.set_xlabel("link delay [ms]")
    ax.set_ylabel(r"steady sync error max$_{ij}|x_{i1}-x_{j1}|$ [m]")
    ax.set_title(f"sync error vs delay: {Path(sweep_csv).name}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _is_sweep_csv(p: str) -> bool:
    if not p.endswith(".csv"):
        return False
    try:
        with open(p, encoding="utf-8") as f:
            head = f.readline().strip().split(",")
    except (OSError, UnicodeDecodeError):
        return False
    return "delay_s" in head and "sync_error_m" in head


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _Parser(prog="mehas plot", description="The paper's figures (Figs 3-8) from mehas run logs.")
    ap.add_argument("logs", nargs="+", metavar="LOG", help="run logs written by `mehas run`, or sweep CSVs written by `mehas delay-sweep`")
    ap.add_argument("-o", "--outdir", type=Path, default=None,
                    help="output directory (default: the first log's directory)")
    try:
        args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        return int(exc.code or 0)
    if all(_is_sweep_csv(p) for p in args.logs):   # `mehas delay-sweep` output: sync error vs delay
        outdir = args.outdir if args.outdir is not None else Path(args.logs[0]).resolve().parent
        try:
            for p in args.logs:
                print(fig_delay_sweep(Path(p), outdir / (Path(p).stem + "_sync_vs_delay.png")))
        except (OSError, ValueError) as exc:
            print(f"mehas plot: {exc}", file=sys.stderr)
            return 2
        return 0
    runs = []
    for p in args.logs:
        try:
            r = load_run(p)
        except (RunLogError, ImportError) as exc:
            print(f"mehas plot: {exc}", file=sys.stderr)
            return 2
        if r.K == 0:
            print(f"mehas plot: {p}: no MEHAS_TRUTH messages to plot", file=sys.stderr)
            return 2
        runs.append(r)
    outdir = args.outdir if args.outdir is not None else (Path(args.logs[0]).resolve().parent)
    try:
        written = plot_runs(runs, outdir)
    except OSError as exc:
        print(f"mehas plot: {outdir}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for w in written:
        print(w)
    return 0


if __name__ == "__main__":
    sys.exit(main())
