"""Running ``mehas-sil`` and judging its output: binary lookup, a cached runner, the CSV
loader, the fidelity metric and the metric log that conftest.py prints at the end of a run.
"""
from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from scenario import to_toml

REPO_ROOT = Path(__file__).resolve().parents[2]
OUT_DIR = Path(__file__).resolve().parent / "out"
SIL_TIMEOUT_S = 300.0
NODE_COLUMNS = ("x1", "x2", "x3", "u", "dhat")


def bin_dir() -> Path:
    return Path(os.environ.get("MEHAS_BIN_DIR", str(REPO_ROOT / "build" / "bin")))


def sil_path() -> Path:
    return bin_dir() / "mehas-sil"


def expected_header(n_nodes: int) -> str:
    cols = ["t"]
    for i in range(1, n_nodes + 1):
        cols += [f"{c}_{i}" for c in NODE_COLUMNS]
    return ",".join(cols)


# --------------------------------------------------------------------------------------------
# Runner
# --------------------------------------------------------------------------------------------
@dataclass
class Proc:
    args: list[str]
    returncode: int
    stdout: str
    stderr: str

    def stderr_lines(self) -> list[str]:
        return self.stderr.splitlines()

    def describe(self) -> str:
        return (f"command: {' '.join(self.args)}\nexit code: {self.returncode}\n"
                f"stderr: {self.stderr!r}\nstdout (first 500 chars): {self.stdout[:500]!r}")


def require_binary() -> Path:
    """Fail the calling test (a FAILED, not an ERROR or a skip) when the binary is missing."""
    p = sil_path()
    if not p.is_file() or not os.access(p, os.X_OK):
        import pytest

        pytest.fail(
            f"mehas-sil not found or not executable at {p}. Build it first (make), or point "
            f"MEHAS_BIN_DIR at the directory that holds it.", pytrace=False)
    return p


def run_cli(args: Sequence[str], cwd: str | Path | None = None,
            timeout: float = SIL_TIMEOUT_S) -> Proc:
    """Run mehas-sil with raw arguments (no checks on the result)."""
    exe = str(require_binary())
    full = [exe] + [str(a) for a in args]
    cp = subprocess.run(full, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                        stdin=subprocess.DEVNULL)
    return Proc(full, cp.returncode, cp.stdout, cp.stderr)


@dataclass
class SilRun:
    header: list[str]
    data: np.ndarray            # (K, 1 + 5N) as written
    t: np.ndarray               # (K,)
    x: np.ndarray               # (K, N, 3)
    u: np.ndarray               # (K, N)
    dhat: np.ndarray            # (K, N)
    csv_path: Path
    proc: Proc
    wall_s: float = 0.0

    @property
    def n(self) -> int:
        return self.x.shape[1]

    @property
    def x1(self) -> np.ndarray:
        return self.x[:, :, 0]


def load_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    path = Path(path)
    with path.open("r", encoding="ascii") as fh:
        header_line = fh.readline().rstrip("\r\n")
    header = header_line.split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    if data.size and data.shape[1] != len(header):
        raise AssertionError(f"{path}: {data.shape[1]} data columns but {len(header)} in the header")
    return header, data


def split_columns(header: list[str], data: np.ndarray) -> tuple[np.ndarray, ...]:
    """Pick t, x (K,N,3), u, dhat by column name (the header test checks the order)."""
    if (len(header) - 1) % len(NODE_COLUMNS) != 0 or header[0] != "t":
        raise AssertionError(f"unexpected CSV header {header!r}")
    n = (len(header) - 1) // len(NODE_COLUMNS)
    idx = {name: k for k, name in enumerate(header)}
    try:
        t = data[:, idx["t"]]
        x = np.stack([np.stack([data[:, idx[f"x{r}_{i}"]] for r in (1, 2, 3)], axis=-1)
                      for i in range(1, n + 1)], axis=1)
        u = np.stack([data[:, idx[f"u_{i}"]] for i in range(1, n + 1)], axis=1)
        dhat = np.stack([data[:, idx[f"dhat_{i}"]] for i in range(1, n + 1)], axis=1)
    except KeyError as exc:
        raise AssertionError(f"CSV header {header!r} lacks column {exc}") from None
    return t, x, u, dhat


class SilRunner:
    """Runs mehas-sil on scenario dicts, caching results per (scenario text, arguments) for
    the whole session, so that tests sharing a run (e.g. predictive vs naive, Section 4
    metrics) do not repeat it."""

    def __init__(self, workdir: Path):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self._cache: dict[str, SilRun] = {}

    def run(self, scn: Mapping[str, Any], numeric: str | None = "float",
            duration_s: float | None = None, extra_args: Sequence[str] = ()) -> SilRun:
        import time

        text = to_toml(scn)
        args: list[str] = []
        if numeric is not None:
            args += ["--numeric", numeric]
        if duration_s is not None:
            args += ["--duration-s", repr(float(duration_s))]
        args += list(extra_args)
        key = hashlib.sha256((text + "\0" + "\0".join(args)).encode()).hexdigest()[:16]
        if key in self._cache:
            return self._cache[key]
        d = self.workdir / key
        d.mkdir(parents=True, exist_ok=True)
        scn_path = d / "scenario.toml"
        scn_path.write_text(text, encoding="utf-8")
        out = d / "out.csv"
        t0 = time.monotonic()
        proc = run_cli([str(scn_path)] + args + ["-o", str(out)], cwd=d)
        wall = time.monotonic() - t0
        if proc.returncode != 0:
            raise AssertionError(f"mehas-sil failed on a valid scenario ({scn_path}):\n"
                                 f"{proc.describe()}")
        if not out.is_file():
            raise AssertionError(f"mehas-sil exited 0 but wrote no {out}:\n{proc.describe()}")
        header, data = load_csv(out)
        t, x, u, dhat = split_columns(header, data)
        res = SilRun(header=header, data=data, t=t, x=x, u=u, dhat=dhat, csv_path=out,
                     proc=proc, wall_s=wall)
        self._cache[key] = res
        return res


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------
def initial_spread(scn: Mapping[str, Any]) -> float:
    x1 = [row[0] for row in scn["initial"]["x"]]
    return float(max(x1) - min(x1))


def check_time_column(t: np.ndarray, rate_hz: float, rel_tol: float = 1e-3) -> None:
    """t_k must be k / rate_hz (to within rel_tol of one period)."""
    T = 1.0 / rate_hz
    k = np.arange(t.size)
    dev = np.abs(t - k * T)
    assert dev.size == 0 or dev.max() <= rel_tol * T, (
        f"time column is not t_k = k/rate_hz: worst deviation {dev.max():.3e} s "
        f"at row {int(dev.argmax())} (period {T:.3e} s)")


@dataclass
class Fidelity:
    value: float          # max_{t<=t_max, i} |x1_i - oracle| / spread
    worst_t: float
    worst_node: int       # 1-based
    spread_m: float
    max_dev_m: float
    extra: dict = field(default_factory=dict)


def fidelity(scn: Mapping[str, Any], run: SilRun, t_max: float = 3.0) -> Fidelity:
    """The fidelity metric (max |x1 - x1_oracle| over the initial spread), against the exact oracle (``oracle.py``)."""
    from oracle import LinearOracle, assert_oracle_valid

    ctl_rate = float(scn["control"]["rate_hz"])
    check_time_column(run.t, ctl_rate)
    mask = run.t <= t_max + 1e-9
    t = run.t[mask]
    assert t.size >= 2, "no rows within the fidelity horizon"
    orc = LinearOracle.from_scenario(scn)
    # Evaluate on the nominal grid k/rate (check_time_column guarantees the CSV is on it).
    grid = np.arange(t.size) / ctl_rate
    ref = orc.simulate(scn["initial"]["x"], grid)
    assert_oracle_valid(scn, ref)
    dev = np.abs(run.x1[mask] - ref.x1)
    spread = initial_spread(scn)
    k, i = np.unravel_index(int(np.argmax(dev)), dev.shape)
    extra = {
        "max_dev_x2_rel": float(np.abs(run.x[mask][:, :, 1] - ref.x[:, :, 1]).max()
                                / max(np.abs(ref.x[:, :, 1]).max(), 1e-300)),
        "max_dev_x3_rel": float(np.abs(run.x[mask][:, :, 2] - ref.x[:, :, 2]).max()
                                / max(np.abs(ref.x[:, :, 2]).max(), 1e-300)),
    }
    if orc.observer == "paper":
        extra["max_dev_dhat_rel"] = float(np.abs(run.dhat[mask] - ref.dhat).max()
                                          / max(np.abs(ref.dhat).max(), 1e-300))
    return Fidelity(value=float(dev.max() / spread), worst_t=float(t[k]), worst_node=int(i) + 1,
                    spread_m=spread, max_dev_m=float(dev.max()), extra=extra)


def sync_error(run: SilRun, i: int = 0, j: int = 1) -> np.ndarray:
    return np.abs(run.x1[:, i] - run.x1[:, j])


def consensus_time(t: np.ndarray, err: np.ndarray, frac: float = 0.05) -> float:
    """First time after which err stays below frac * err[0]; inf if it never settles."""
    thr = frac * err[0]
    above = np.nonzero(err >= thr)[0]
    if above.size == 0:
        return float(t[0])
    k = int(above[-1]) + 1
    return float(t[k]) if k < t.size else math.inf


# --------------------------------------------------------------------------------------------
# Metric log (printed by conftest.pytest_terminal_summary, written to tests/py/out/)
# --------------------------------------------------------------------------------------------
METRICS: list[dict[str, Any]] = []


def record(test_id: str, name: str, value: float, unit: str = "", note: str = "") -> None:
    METRICS.append({"test": test_id, "metric": name, "value": value, "unit": unit,
                    "note": note})


def fmt_value(v: Any) -> str:
    if isinstance(v, float):
        if math.isinf(v) or math.isnan(v):
            return str(v)
        return f"{v:.6g}"
    return str(v)


_TIME_SCALE: float | None = None


def time_scale() -> float:
    """How many times slower than the reference machine this one runs now (>= 1): the factor
    every wall-clock limit in the tests is multiplied by. $MEHAS_TIME_SCALE when set (the
    micro-VM's guest measures its own), else measured once per session by tools/timescale.py."""
    global _TIME_SCALE
    if _TIME_SCALE is None:
        env = os.environ.get("MEHAS_TIME_SCALE")
        if env:
            _TIME_SCALE = max(1.0, float(env))
        else:
            sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
            import timescale
            _TIME_SCALE = timescale.measure()[0]
            os.environ["MEHAS_TIME_SCALE"] = f"{_TIME_SCALE:.2f}"  # child processes inherit it
    return _TIME_SCALE
