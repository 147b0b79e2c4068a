"""The `mehas` command (docs/supervisor.md).

    mehas design SCENARIO.toml [--json] [--synthesize] [-o OUTDIR]
    mehas gains set  --bus BUS --node ID (--params FILE | NAME=VALUE ...)
    mehas gains get  --bus BUS --node ID [NAME ...]
    mehas gains save --bus BUS --node ID
    mehas bench up SCENARIO --bus BUS [--numeric float|fixed] | mehas bench down
    mehas run SCENARIO --bus BUS --log FILE.lcmlog
    mehas plot LOG [LOG ...] [-o OUTDIR]
    mehas report LOG [--json]
    mehas monitor --bus BUS
    mehas sim SCENARIO [--numeric float|fixed] [--log FILE]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


def _gains(argv: list[str]) -> int:
    from . import params as P
    from .link import Link, LinkError
    ap = argparse.ArgumentParser(prog="mehas gains", description="set, read or save a node's parameters over CAN")
    ap.add_argument("action", choices=["set", "get", "save"])
    ap.add_argument("--bus", required=True)
    ap.add_argument("--node", type=int, required=True)
    ap.add_argument("--params", help="set: a parameter file (docs/node.md), e.g. written by mehas design -o")
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node's heartbeat (default 5)")
    ap.add_argument("items", nargs="*", help="set: NAME=VALUE ...; get: NAME ... (default: all)")
    a = ap.parse_intermixed_args(argv)
    if not 1 <= a.node <= 127:
        print("mehas gains: --node: 1..127", file=sys.stderr)
        return 2
    try:
        if a.action == "set":
            values: dict[str, float] = {}
            if a.params:
                values.update(P.read_file(a.params))
            for it in a.items:
                k, eq, v = it.partition("=")
                if not eq:
                    raise ValueError(f"{it}: expected NAME=VALUE")
                P.parse_key(k)
                values[k] = float(v)
            if not values:
                raise ValueError("nothing to set: give --params FILE or NAME=VALUE")
            todo = [(k, v) for k, v in values.items() if not k.startswith("node_id")]
        elif a.action == "get":
            keys = a.items or [k for k, _, _ in P.all_keys()]
            for k in keys:
                P.parse_key(k)
    except (ValueError, OSError) as exc:
        print(f"mehas gains: {exc}", file=sys.stderr)
        return 2
    try:
        with Link(a.bus) as link:
            link.wait_nodes([a.node], lambda v: True, f"node {a.node}'s heartbeat", a.timeout)
            if a.action == "set":
                for k, v in todo:
                    got = link.write(a.node, k, v)
                    print(f"node {a.node}: {k} = {got:.9g} (acknowledged, read back)")
            elif a.action == "get":
                for k in keys:
                    print(f"{k} = {link.read(a.node, k):.9g}")
            else:
                link.save(a.node)
                print(f"node {a.node}: parameters saved")
    except LinkError as exc:
        print(f"mehas gains: {exc}", file=sys.stderr)
        return 1
    return 0


def _bench(argv: list[str]) -> int:
    from . import bench
    ap = argparse.ArgumentParser(prog="mehas bench", description="start or stop a local HIL bench")
    ap.add_argument("action", choices=["up", "down"])
    ap.add_argument("scenario", nargs="?")
    ap.add_argument("--bus", default="udp")
    ap.add_argument("--numeric", choices=["float", "fixed"], default=None,
                    help="core build of the Linux nodes (default float; a QEMU target's image fixes it)")
    ap.add_argument("--target", default="linux", choices=["linux", "qemu-m4f", "qemu-m0"],
                    help="the nodes: mehas-node processes (linux, default) or the firmware images on QEMU")
    ap.add_argument("--lcm-every", type=int, default=10, help="truth over LCM every N periods (1 for run --csv)")
    ap.add_argument("--dir", default=str(bench.DEFAULT_DIR), help="logs and state file (default out/bench)")
    ap.add_argument("--lcm", default=bench.DEFAULT_LCM)
    a = ap.parse_args(argv)
    if a.action == "down":
        return bench.down(Path(a.dir))
    if not a.scenario:
        print("mehas bench up: SCENARIO is required", file=sys.stderr)
        return 2
    if a.lcm_every < 1:
        print("mehas bench up: --lcm-every: a positive integer", file=sys.stderr)
        return 2
    img = {"qemu-m4f": "float", "qemu-m0": "fixed"}.get(a.target)
    if img and a.numeric and a.numeric != img:
        print(f"mehas bench up: --numeric {a.numeric}: the {a.target} image carries the {img} core", file=sys.stderr)
        return 2
    return bench.up(Path(a.scenario), a.bus, a.numeric, Path(a.dir), a.lcm, lcm_every=a.lcm_every, target=a.target)


def _run(argv: list[str]) -> int:
    from . import runner
    ap = argparse.ArgumentParser(prog="mehas run", description="run a synchronized experiment on the bench and log it")
    ap.add_argument("scenario")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--log", required=True, help="LCM log to write")
    ap.add_argument("--run-id", type=int)
    ap.add_argument("--lcm", default=runner.DEFAULT_LCM)
    ap.add_argument("--sup-timeout-ms", type=int, default=500, help="nodes stop if the supervisor falls silent this long")
    ap.add_argument("--no-push", action="store_true", help="do not push the scenario's parameters first")
    ap.add_argument("--bench-dir", help="state folder of a local `mehas bench up` (default $MEHAS_BENCH_DIR or out/bench): its "
                    "emulator's every-period truth is merged into the log")
    ap.add_argument("--csv", help="also write the truth as CSV (SIL columns, one row per control period; every period "
                                  "comes from a local emulated bench's truth log, else from what was heard live)")
    a = ap.parse_args(argv)
    if not Path(a.scenario).is_file():
        print(f"mehas run: {a.scenario}: no such file", file=sys.stderr)
        return 2
    return runner.run(Path(a.scenario), a.bus, Path(a.log), a.run_id, a.lcm, a.sup_timeout_ms, push=not a.no_push,
                      bench_dir=Path(a.bench_dir) if a.bench_dir else None, csv_path=Path(a.csv) if a.csv else None)


COMMANDS = {
    "design": lambda argv: __import__("mehas_supervisor.design", fromlist=["main"]).main(argv),
    "gains": _gains,
    "bench": _bench,
    "run": _run,
    "plot": lambda argv: __import__("mehas_supervisor.plot", fromlist=["main"]).main(argv),
    "report": lambda argv: __import__("mehas_supervisor.report", fromlist=["main"]).main(argv),
    "monitor": lambda argv: __import__("mehas_supervisor.monitor", fromlist=["main"]).main(argv),
    "sim": lambda argv: __import__("mehas_supervisor.sim", fromlist=["main"]).main(argv),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"mehas {__version__}")
        return 0
    cmd = COMMANDS.get(argv[0])
    if cmd is None:
        print(f"mehas: unknown command '{argv[0]}' (one of: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2
    from .canbus import BusSpecError
    from .scenario import ScenarioError
    try:
        return int(cmd(argv[1:]) or 0)
    except ScenarioError as exc:   # the C loader's one line: file, key, problem
        print(f"mehas {argv[0]}: {exc}", file=sys.stderr)
        return 2
    except BusSpecError as exc:
        print(f"mehas {argv[0]}: --bus: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
            return 1
        return int(exc.code or 0)


if __name__ == "__main__":
    sys.exit(main())
