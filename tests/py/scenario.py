"""Scenario helpers for the mehas Python tests.

Builds scenario dictionaries in the mehas TOML layout (SI units), writes them as TOML with a
small self-contained writer (no third-party dependency), and provides the graph and gain
helpers shared by the oracle and the tests: ``laplacian``, ``lambda2``, ``kp_from_poles``.

The dictionaries mirror the file one to one: ``{"plant": {...}, "load": {...}, "topology":
{...}, "control": {...}, "initial": {...}, "run": {...}}``.  ``resolved_control`` applies the
documented defaults of the scenario format, so that the oracle is built from exactly the
parameters the binary is supposed to use.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

# --------------------------------------------------------------------------------------------
# The paper's case (Qi et al., Section 4), in SI units. See docs/sources.md §1.
# --------------------------------------------------------------------------------------------
PAPER_THETA = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]
PAPER_PS_PA = 4.0e6
PAPER_PR_PA = 2.0e5
PAPER_AP_M2 = 4.91e-4
PAPER_ADJACENCY = [[0.0, 1.0], [1.0, 0.0]]
KP1 = [-600.0, -250.0, -29.0]     # poles -10, -15, -4
KP2 = [-2400.0, -580.0, -43.0]    # poles -15, -20, -8
KP3 = [-5250.0, -1025.0, -60.0]   # poles -35, -15, -10
KP_POLES = {"Kp1": (-10.0, -15.0, -4.0), "Kp2": (-15.0, -20.0, -8.0), "Kp3": (-35.0, -15.0, -10.0)}
KP_SETS = {"Kp1": KP1, "Kp2": KP2, "Kp3": KP3}
PAPER_P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]
PAPER_C = 0.5
PAPER_QD = [10.0, 10.0]
PAPER_MD = [4.0, 4.0]
PAPER_X0 = [[0.03, 0.01, 100.0], [-0.02, -0.01, -100.0]]
PAPER_LOAD_AMPLITUDE_N = [0.5, 0.3]
PAPER_LOAD_OMEGA = 0.5 * math.pi

# Documented defaults of the scenario format (docs/scenario.md, config/scenario.h).
DEFAULT_QD = 10.0
DEFAULT_MD = 4.0
DEFAULT_OBSERVER = "local"
DEFAULT_LINEARIZATION = "predictive"
DEFAULT_VALVE_LIMIT_V = 10.0
DEFAULT_LOCAL_OBSERVER_GAIN = 50.0

# End stops wide enough never to be touched by the test trajectories (the paper's case
# overshoots to ~89 mm, docs/sources.md §1); tests that rely on the oracle also check this.
WIDE_END_STOPS_M = [-0.5, 0.5]


# --------------------------------------------------------------------------------------------
# Graph and gain helpers
# --------------------------------------------------------------------------------------------
def laplacian(adjacency: Sequence[Sequence[float]]) -> np.ndarray:
    """L = D - A for a weighted undirected graph (l_ii = sum_j a_ij, l_ij = -a_ij)."""
    a = np.asarray(adjacency, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError("adjacency must be square")
    return np.diag(a.sum(axis=1)) - a


def lambda2(adjacency: Sequence[Sequence[float]]) -> float:
    """Algebraic connectivity: second-smallest eigenvalue of the (symmetric) Laplacian."""
    ev = np.linalg.eigvalsh(laplacian(adjacency))
    return float(np.sort(ev)[1])


def kp_from_poles(poles: Iterable[float]) -> list[float]:
    """Kp = -(a0, a1, a2) for the characteristic polynomial s^3 + a2 s^2 + a1 s + a0 with the
    given roots (paper Remark 4, docs/sources.md §1)."""
    p = [float(x) for x in poles]
    if len(p) != 3:
        raise ValueError("need exactly three poles")
    coeffs = np.real(np.poly(p))  # [1, a2, a1, a0]
    a2, a1, a0 = coeffs[1], coeffs[2], coeffs[3]
    return [-float(a0), -float(a1), -float(a2)]


# --------------------------------------------------------------------------------------------
# Scenario builders
# --------------------------------------------------------------------------------------------
def make_scenario(
    *,
    adjacency: Sequence[Sequence[float]],
    x0: Sequence[Sequence[float]],
    Kp: Sequence[float] | None = KP1,
    poles: Sequence[float] | None = None,
    P: Sequence[Sequence[float]] = PAPER_P,
    c: float | None = None,
    observer: str | None = "paper",
    Qd: Sequence[float] | None = None,
    Md: Sequence[float] | None = None,
    rate_hz: float = 10000.0,
    consensus_rate_hz: float | None = None,
    linearization: str | None = "predictive",
    load_kind: str = "none",
    load_amplitude_N: Sequence[float] | None = None,
    load_omega_rad_s: float | None = None,
    duration_s: float = 3.0,
    theta: Sequence[float] = PAPER_THETA,
    supply_pressure_Pa: float = PAPER_PS_PA,
    return_pressure_Pa: float = PAPER_PR_PA,
    piston_area_m2: float = PAPER_AP_M2,
    end_stops_m: Sequence[float] | None = WIDE_END_STOPS_M,
    substeps: int | None = None,
    valve_limit_V: float | None = None,
    extra_control: Mapping[str, Any] | None = None,
) -> dict:
    """Build a scenario dictionary. Keys left as None are omitted from the file, so the
    binary's defaults apply (and ``resolved_control`` reproduces those defaults)."""
    n = len(x0)
    plant: dict[str, Any] = {
        "theta": [float(v) for v in theta],
        "supply_pressure_Pa": float(supply_pressure_Pa),
        "return_pressure_Pa": float(return_pressure_Pa),
        "piston_area_m2": float(piston_area_m2),
    }
    if valve_limit_V is not None:
        plant["valve_limit_V"] = float(valve_limit_V)
    if end_stops_m is not None:
        plant["end_stops_m"] = [float(v) for v in end_stops_m]
    if substeps is not None:
        plant["substeps"] = int(substeps)

    load: dict[str, Any] = {"kind": load_kind}
    if load_kind != "none":
        load["amplitude_N"] = [float(v) for v in (load_amplitude_N or [0.0] * n)]
        if load_kind == "sine":
            load["omega_rad_s"] = float(load_omega_rad_s if load_omega_rad_s is not None else 1.0)

    control: dict[str, Any] = {"rate_hz": float(rate_hz)}
    if consensus_rate_hz is not None:
        control["consensus_rate_hz"] = float(consensus_rate_hz)
    if poles is not None:
        control["poles"] = [float(v) for v in poles]
    elif Kp is not None:
        control["Kp"] = [float(v) for v in Kp]
    control["P"] = [[float(v) for v in row] for row in P]
    if c is not None:
        control["c"] = float(c)
    if observer is not None:
        control["observer"] = observer
    if Qd is not None:
        control["Qd"] = [float(v) for v in Qd]
    if Md is not None:
        control["Md"] = [float(v) for v in Md]
    if linearization is not None:
        control["linearization"] = linearization
    if extra_control:
        control.update(copy.deepcopy(dict(extra_control)))

    return {
        "plant": plant,
        "load": load,
        "topology": {"adjacency": [[float(v) for v in row] for row in adjacency]},
        "control": control,
        "initial": {"x": [[float(v) for v in row] for row in x0]},
        "run": {"duration_s": float(duration_s)},
    }


def paper_scenario(
    *,
    Kp: Sequence[float] = KP1,
    observer: str = "paper",
    load: bool = False,
    **kw: Any,
) -> dict:
    """The paper's two-node case. ``load=True`` adds the Section 4 sine loads."""
    args: dict[str, Any] = dict(
        adjacency=PAPER_ADJACENCY,
        x0=PAPER_X0,
        Kp=Kp,
        P=PAPER_P,
        c=PAPER_C,
        observer=observer,
        Qd=PAPER_QD,
        Md=PAPER_MD,
    )
    if load:
        args.update(load_kind="sine", load_amplitude_N=PAPER_LOAD_AMPLITUDE_N,
                    load_omega_rad_s=PAPER_LOAD_OMEGA)
    args.update(kw)
    return make_scenario(**args)


# A weighted 4-node graph: ring 0-1-2-3-0 with unequal weights plus the chord 0-2.
WEIGHTED4_ADJACENCY = [
    [0.0, 1.0, 0.6, 0.5],
    [1.0, 0.0, 2.0, 0.0],
    [0.6, 2.0, 0.0, 1.5],
    [0.5, 0.0, 1.5, 0.0],
]
# "Random-ish but fixed" initial states [m, m/s, N] (hand-picked once, no RNG at test time).
WEIGHTED4_X0 = [
    [0.025, 0.004, 60.0],
    [-0.018, -0.012, -40.0],
    [0.007, 0.020, 15.0],
    [-0.031, 0.006, -75.0],
]


def weighted4_scenario(**kw: Any) -> dict:
    """Weighted 4-node case. ``c`` is left to the binary's default (1/lambda2) and Qd/Md are
    per node and unequal, so those paths are exercised too."""
    args: dict[str, Any] = dict(
        adjacency=WEIGHTED4_ADJACENCY,
        x0=WEIGHTED4_X0,
        Kp=KP1,
        P=PAPER_P,
        c=None,
        observer="paper",
        Qd=[10.0, 8.0, 12.0, 10.0],
        Md=[4.0, 5.0, 4.0, 3.0],
    )
    args.update(kw)
    return make_scenario(**args)


SCENARIOS = {"paper2": paper_scenario, "weighted4": weighted4_scenario}
RATE_HZ = 10000.0


def fidelity_scenario(name: str, observer: str, consensus_rate_hz: float,
                      linearization: str = "predictive") -> dict:
    """The F_L = 0, 10 kHz, 3 s scenario shared by the fidelity and naive-linearization tests
    (same text, so the session cache reuses runs)."""
    return SCENARIOS[name](observer=observer, rate_hz=RATE_HZ,
                           consensus_rate_hz=consensus_rate_hz, linearization=linearization,
                           duration_s=3.0, load_kind="none")


def resolved_control(scn: Mapping[str, Any]) -> dict:
    """The controller parameters the binary must use for ``scn``, with defaults applied."""
    ctl = scn["control"]
    adj = scn["topology"]["adjacency"]
    n = len(adj)
    if "Kp" in ctl:
        kp = [float(v) for v in ctl["Kp"]]
    else:
        kp = kp_from_poles(ctl["poles"])
    out = {
        "Kp": kp,
        "P": np.asarray(ctl["P"], dtype=float),
        "c": float(ctl["c"]) if "c" in ctl else 1.0 / lambda2(adj),
        "observer": ctl.get("observer", DEFAULT_OBSERVER),
        "Qd": [float(v) for v in ctl.get("Qd", [DEFAULT_QD] * n)],
        "Md": [float(v) for v in ctl.get("Md", [DEFAULT_MD] * n)],
        "rate_hz": float(ctl["rate_hz"]),
        "consensus_rate_hz": float(ctl.get("consensus_rate_hz", ctl["rate_hz"])),
        "linearization": ctl.get("linearization", DEFAULT_LINEARIZATION),
        "local_observer_gain_per_s": float(ctl.get("local_observer_gain_per_s",
                                                   DEFAULT_LOCAL_OBSERVER_GAIN)),
    }
    return out


# --------------------------------------------------------------------------------------------
# The TOML writer lives in the supervisor (mehas_supervisor.scenario), one copy for both
# --------------------------------------------------------------------------------------------
import sys as _sys  # noqa: E402

_sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "supervisor"))
from mehas_supervisor.scenario import TABLE_ORDER, to_toml  # noqa: E402,F401


def write_scenario(path: str | Path, scn: Mapping[str, Any]) -> Path:
    path = Path(path)
    path.write_text(to_toml(scn), encoding="utf-8")
    return path
