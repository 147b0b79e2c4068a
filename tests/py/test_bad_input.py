"""Bad input, as a new user gives it, to every program that reads it.

- Every bad scenario (malformed TOML, unknown key, out-of-range value, wrong type, missing
  required table, missing file, a directory, an empty file, a binary file) to every scenario
  reader: mehas-sil (run and --check), mehas-node --scenario, mehas-emu --scenario, and the
  `mehas` subcommands design (with and without --synthesize), sim, run and bench up. Each must reject it with the C loader's
  message (`mehas-sil F --check` is the authority; a program may put its name in front),
  exactly one line on stderr, exit 2, no traceback.
- A bad bus spec to every subcommand (and C program) that takes --bus, a missing file to every
  one that reads a file, a file that is not a run log to those that read logs (plot, report):
  one line naming what is wrong, exit 2, no traceback.

Needs no SocketCAN and no micro-VM: the bus of the programs that open one is the UDP bus, and
every case is refused before a bus is opened or a process started. Run inside
tools/netns-run.sh like the rest of tests/py (a program that wrongly went on would multicast
only inside the private namespace). Nothing can hang: every subprocess has a timeout of
BASE_TIMEOUT_S x harness.time_scale() (each case is refused within about a second here; the
supervisor's imports take the most), and a bench a faulty `bench up` might have started is
taken down after the test.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import harness

REPO = harness.REPO_ROOT
BIN = harness.bin_dir()
VALID = REPO / "scenarios" / "paper_sec4.toml"
BASE_TIMEOUT_S = 30.0


def mehas_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("mehas")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "mehas_supervisor.cli"]


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(args, capture_output=True, text=True, cwd=cwd, stdin=subprocess.DEVNULL,
                              timeout=BASE_TIMEOUT_S * harness.time_scale())
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"{' '.join(args)}: still running after {exc.timeout:.0f} s (it must refuse the input at once)")


def one_line_exit_2(p: subprocess.CompletedProcess, what: str) -> str:
    """The single stderr line of a refusal; fails unless exit 2, one line, no traceback."""
    lines = p.stderr.strip().splitlines()
    assert "Traceback" not in p.stderr, f"{what}: traceback:\n{p.stderr}"
    assert p.returncode == 2, f"{what}: exit {p.returncode}, want 2; stderr:\n{p.stderr}"
    assert len(lines) == 1, f"{what}: {len(lines)} lines on stderr, want 1:\n{p.stderr}"
    return lines[0]


# ---- the bad scenarios -------------------------------------------------------------------------
def _edit(old: str, new: str):
    def make(path: Path) -> None:
        text = VALID.read_text(encoding="utf-8")
        assert old in text, old
        path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return make


def _drop_table(name: str):
    def make(path: Path) -> None:
        out, skip = [], False
        for line in VALID.read_text(encoding="utf-8").splitlines():
            if line.startswith("["):
                skip = line.strip() == f"[{name}]"
            if not skip:
                out.append(line)
        path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return make


def _append(extra: str):
    def make(path: Path) -> None:
        path.write_text(VALID.read_text(encoding="utf-8") + extra, encoding="utf-8")
    return make


def _mkdir(path: Path) -> None:
    path.mkdir()


BAD_SCENARIOS = {
    "malformed_toml": lambda p: p.write_text("[plant\ntheta = [1.0, 2.0\n", encoding="utf-8"),
    "unknown_key": _edit("[plant]\n", "[plant]\nmass_kg = 3.0\n"),
    "out_of_range": _edit("piston_area_m2 = 4.91e-4", "piston_area_m2 = -4.91e-4"),
    "wrong_type": _edit("supply_pressure_Pa = 4.0e6", 'supply_pressure_Pa = "4 MPa"'),
    "missing_table": _drop_table("topology"),
    "missing_file": lambda p: None,
    "directory": _mkdir,
    "empty_file": lambda p: p.write_bytes(b""),
    "binary_file": lambda p: p.write_bytes(bytes([0x7F, 0x45, 0x4C, 0x46, 2, 1, 1, 0]) + bytes(range(256))),
    # the [bus] table (docs/scenario.md)
    "bus_unknown_key": _append('\n[bus]\nkind = "classic"\nlatency_s = 0.001\n'),
    "bus_bad_kind": _append('\n[bus]\nkind = "can"\n'),
    "bus_bad_loss": _append('\n[bus]\nkind = "classic"\nloss = 1.5\n'),
    "bus_delay_rows": _append('\n[bus]\nkind = "classic"\ndelay_s = [[0.0, 0.001]]\n'),
    "bus_endless_burst": _append('\n[bus]\nkind = "classic"\nburst_enter = 0.1\nburst_exit = 0.0\n'),
    "bus_ideal_bitrate": _append('\n[bus]\nkind = "ideal"\nbitrate_bps = 5e5\n'),
}


def scenario_readers(f: str, tmp: Path) -> dict[str, tuple[list[str], str]]:
    """name -> (command line reading scenario f, the prefix it may put before the message)."""
    m = mehas_cmd()
    return {
        "mehas-sil --check": ([str(BIN / "mehas-sil"), f, "--check"], "mehas-sil: "),
        "mehas-sil": ([str(BIN / "mehas-sil"), f, "-o", str(tmp / "out.csv")], "mehas-sil: "),
        "mehas-node": ([str(BIN / "mehas-node"), "--bus", "udp", "--node", "1", "--scenario", f, "--quiet"],
                       "mehas-node: "),
        "mehas-emu": ([str(BIN / "mehas-emu"), "--bus", "udp", "--scenario", f, "--lockstep", "--lcm", "none",
                       "--quiet"], "mehas-emu: "),
        "mehas design": (m + ["design", f], "mehas design: "),
        "mehas design --synthesize": (m + ["design", f, "--synthesize"], "mehas design: "),
        "mehas sim": (m + ["sim", f, "--log", str(tmp / "sim.lcmlog")], "mehas sim: "),
        "mehas run": (m + ["run", f, "--bus", "udp", "--log", str(tmp / "run.lcmlog")], "mehas run: "),
        "mehas bench up": (m + ["bench", "up", f, "--bus", "udp", "--dir", str(tmp / "bench")], "mehas bench up: "),
        "mehas delay-sweep": (m + ["delay-sweep", f, "--delays", "0", "-o", str(tmp / "sweep.csv")],
                              "mehas delay-sweep: "),
    }


READERS = list(scenario_readers("F", Path("T")))


@pytest.fixture(scope="module")
def bad_scenarios(tmp_path_factory):
    """case -> (path, the C loader's message)."""
    d = tmp_path_factory.mktemp("bad")
    out = {}
    for case, make in BAD_SCENARIOS.items():
        path = d / f"{case}.toml"
        make(path)
        p = run([str(BIN / "mehas-sil"), str(path), "--check"], d)
        line = one_line_exit_2(p, f"mehas-sil --check ({case})")
        assert line.startswith("mehas-sil: "), line
        msg = line.removeprefix("mehas-sil: ")
        assert msg.startswith(f"{path}: ") and len(msg) > len(f"{path}: "), \
            f"{case}: the loader's message must name the file and the problem: {msg!r}"
        out[case] = (path, msg)
    return out


@pytest.fixture
def bench_guard(tmp_path):
    """Takes down a bench that a faulty `bench up` might have started in tmp_path/bench."""
    yield
    if (tmp_path / "bench").exists():
        subprocess.run(mehas_cmd() + ["bench", "down", "--dir", str(tmp_path / "bench")], capture_output=True,
                       timeout=BASE_TIMEOUT_S * harness.time_scale())


def test_loader_messages_name_the_problem(bad_scenarios):
    """The authority's own messages say what is wrong (not only that something is)."""
    want = {"malformed_toml": "line", "unknown_key": "mass_kg", "out_of_range": "piston_area_m2",
            "wrong_type": "supply_pressure_Pa", "missing_table": "topology", "missing_file": "no such file",
            "directory": "directory", "empty_file": "missing", "binary_file": "line",
            "bus_unknown_key": "bus.latency_s", "bus_bad_kind": "bus.kind", "bus_bad_loss": "bus.loss",
            "bus_delay_rows": "bus.delay_s", "bus_endless_burst": "bus.burst_exit", "bus_ideal_bitrate": "bus.bitrate_bps"}
    for case, (_, msg) in bad_scenarios.items():
        problem = msg.removeprefix(f"{bad_scenarios[case][0]}: ")
        assert want[case].lower() in problem.lower(), f"{case}: {msg}"


@pytest.mark.parametrize("reader", READERS)
@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
def test_every_reader_rejects_every_bad_scenario(case, reader, bad_scenarios, tmp_path, bench_guard):
    path, msg = bad_scenarios[case]
    args, prefix = scenario_readers(str(path), tmp_path)[reader]
    line = one_line_exit_2(run(args, tmp_path), f"{reader} ({case})")
    assert line == prefix + msg, f"{reader} ({case}):\n  got  {line!r}\n  want {prefix + msg!r}"
    assert not (tmp_path / "bench" / "state.json").exists(), f"{reader} ({case}) started a bench"


# ---- bad bus specs -----------------------------------------------------------------------------
BAD_BUSES = ["bogus", "udp:239.1.2", "socketcan:", "udp:239.255.0.1:99999"]


def bus_users(bus: str, tmp: Path) -> dict[str, list[str]]:
    m = mehas_cmd()
    return {
        "mehas gains": m + ["gains", "get", "--bus", bus, "--node", "1"],
        "mehas bench up": m + ["bench", "up", str(VALID), "--bus", bus, "--dir", str(tmp / "bench")],
        "mehas run": m + ["run", str(VALID), "--bus", bus, "--log", str(tmp / "run.lcmlog")],
        "mehas estop": m + ["estop", "--bus", bus],
        "mehas status": m + ["status", "--bus", bus],
        "mehas reset": m + ["reset", "--bus", bus],
        "mehas monitor": m + ["monitor", "--bus", bus, "--duration", "0.1"],
        "mehas-node": [str(BIN / "mehas-node"), "--bus", bus, "--node", "1", "--scenario", str(VALID), "--quiet"],
        "mehas-emu": [str(BIN / "mehas-emu"), "--bus", bus, "--scenario", str(VALID), "--lockstep", "--lcm", "none",
                      "--quiet"],
    }


@pytest.mark.parametrize("user", list(bus_users("B", Path("T"))))
@pytest.mark.parametrize("bus", BAD_BUSES)
def test_a_bad_bus_spec_is_one_line(user, bus, tmp_path, bench_guard):
    line = one_line_exit_2(run(bus_users(bus, tmp_path)[user], tmp_path), f"{user} --bus {bus}")
    assert "bus" in line.lower() and (bus in line or "--bus" in line), f"{user} --bus {bus}: {line}"
    assert not (tmp_path / "run.lcmlog").exists(), f"{user}: a log was created for a bad bus"
    assert not (tmp_path / "bench" / "state.json").exists(), f"{user}: a bench was started for a bad bus"


# ---- missing files and files that are not run logs ---------------------------------------------
def file_readers(f: str, tmp: Path) -> dict[str, list[str]]:
    m = mehas_cmd()
    return {
        "mehas plot": m + ["plot", f, "-o", str(tmp / "plots")],
        "mehas report": m + ["report", f],
        "mehas gains --params": m + ["gains", "set", "--bus", "udp", "--node", "1", "--params", f],
    }


NOT_LOGS = {
    "missing_file": lambda p: None,
    "directory": _mkdir,
    "empty_file": lambda p: p.write_bytes(b""),
    "scenario_file": lambda p: p.write_bytes(VALID.read_bytes()),
    "binary_file": lambda p: p.write_bytes(bytes(range(256)) * 4),
}


@pytest.mark.parametrize("reader", list(file_readers("F", Path("T"))))
@pytest.mark.parametrize("case", list(NOT_LOGS))
def test_a_bad_file_is_one_line(case, reader, tmp_path):
    path = tmp_path / f"{case}.lcmlog"
    NOT_LOGS[case](path)
    line = one_line_exit_2(run(file_readers(str(path), tmp_path)[reader], tmp_path), f"{reader} ({case})")
    assert str(path) in line or path.name in line, f"{reader} ({case}) does not name the file: {line}"
    line = line.replace(str(path), "FILE")
    if case == "missing_file":
        assert "no such file" in line.lower() or "not found" in line.lower(), line
    if case == "directory":
        assert "directory" in line.lower(), line
