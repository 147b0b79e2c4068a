"""Shared fixtures for the mehas Python tests.

- ``sil_bin``: path of build/bin/mehas-sil (or $MEHAS_BIN_DIR/mehas-sil). Tests that need it
  FAIL (not skip, not error) when it is missing: the check runs when the test calls it.
- ``sil``: a session-wide ``harness.SilRunner`` (runs the binary, caches results, loads the
  CSV with numpy).
- ``metric``: records a measured number; all numbers are printed in a "mehas metrics" section
  at the end of every pytest run (no -s needed) and written to tests/py/out/metrics.csv.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness  # noqa: E402


def pytest_configure(config):
    config.addinivalue_line("markers", "sil: needs the mehas-sil binary (fails if missing)")
    config.addinivalue_line("markers", "transport: exercises the bus transport itself (run again inside the "
                                       "micro-VM on SocketCAN vcan)")


def pytest_report_header(config):
    return f"mehas time scale: {harness.time_scale():.2f} (wall-clock limits are multiplied by it; tools/timescale.py)"


@pytest.fixture
def sil_bin() -> Path:
    """The binary's path. Not checked here: harness.run_cli checks it inside the test body,
    so a missing binary makes each SIL test FAIL (reported as FAILED, not ERROR or SKIP)."""
    return harness.sil_path()


@pytest.fixture(scope="session")
def _sil_runner(tmp_path_factory) -> harness.SilRunner:
    return harness.SilRunner(tmp_path_factory.mktemp("sil_runs"))


@pytest.fixture
def sil(_sil_runner) -> harness.SilRunner:
    """Session-wide cached runner; every run() checks for the binary first."""
    return _sil_runner


@pytest.fixture
def metric(request):
    """metric(name, value, unit="", note="") -> records and prints one measured number."""
    test_id = request.node.nodeid.split("::", 1)[-1]

    def _record(name: str, value, unit: str = "", note: str = ""):
        harness.record(test_id, name, value, unit, note)
        request.node.user_properties.append((name, value))
        print(f"[metric] {test_id}: {name} = {harness.fmt_value(value)} {unit} {note}".rstrip())
        return value

    return _record


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not harness.METRICS:
        return
    tr = terminalreporter
    tr.section("mehas metrics")
    width = max(len(m["test"]) for m in harness.METRICS)
    for m in harness.METRICS:
        tr.write_line(f"{m['test']:<{width}}  {m['metric']} = {harness.fmt_value(m['value'])}"
                      f" {m['unit']} {m['note']}".rstrip())
    try:
        harness.OUT_DIR.mkdir(parents=True, exist_ok=True)
        path = harness.OUT_DIR / "metrics.csv"
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=["test", "metric", "value", "unit", "note"])
            w.writeheader()
            for m in harness.METRICS:
                w.writerow({**m, "value": harness.fmt_value(m["value"])})
        tr.write_line(f"(also written to {path})")
    except OSError as exc:  # reporting must never break the run
        tr.write_line(f"(could not write metrics file: {exc})")
