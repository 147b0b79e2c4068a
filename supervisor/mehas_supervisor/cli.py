"""The `mehas` command (docs/supervisor.md).

    mehas design SCENARIO.toml [--json] [--synthesize] [-o OUTDIR]
    mehas gains set  --bus BUS --node ID (--params FILE | NAME=VALUE ...)
    mehas gains get  --bus BUS --node ID [NAME ...]
    mehas gains save --bus BUS --node ID
    mehas bench up SCENARIO --bus BUS [--numeric float|fixed] [--target linux|qemu-m4f|qemu-m0] | mehas bench down
    mehas run SCENARIO --bus BUS --log FILE.lcmlog [--bench-dir D] [--csv FILE]
    mehas estop --bus BUS [--node N] [--within-ms 100]
    mehas status --bus BUS [--json]
    mehas reset --bus BUS [--node N]
    mehas plot LOG [LOG ...] [-o OUTDIR]
    mehas report LOG [--json]
    mehas monitor --bus BUS
    mehas sim SCENARIO [--numeric float|fixed] [--log FILE]
    mehas delay-sweep SCENARIO --delays 0,0.05,... [-o sweep.csv]   (SIL, docs/bus.md)
"""
from __future__ import annotations

import argparse
import os
import sys
import time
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
                try:
                    from_file = P.read_file(a.params)
                except OSError as exc:
                    raise ValueError(f"{a.params}: cannot open: {exc.strerror or exc}") from None
                except UnicodeDecodeError:
                    raise ValueError(f"{a.params}: not a parameter file (not text)") from None
                if not from_file:
                    raise ValueError(f"{a.params}: no parameters in the file (docs/node.md, 'name = value' lines)")
                values.update(from_file)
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


def _scenario_error(path: str) -> str:
    """'' when the scenario is valid, else the C loader's one-line message (every scenario reader
    validates through it: mehas-sil, mehas-node, mehas-emu and these subcommands)."""
    from .scenario import ScenarioError, check
    try:
        check(Path(path))
    except ScenarioError as exc:
        return str(exc)
    return ""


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
    ap.add_argument("--sup-timeout-ms", type=int, default=os.environ.get("MEHAS_SUP_TIMEOUT_MS"),
                    help="the nodes' supervisor-heartbeat timeout (default: the node's, 500; or $MEHAS_SUP_TIMEOUT_MS)")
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
    err = _scenario_error(a.scenario)
    if err:
        print(f"mehas bench up: {err}", file=sys.stderr)
        return 2
    return bench.up(Path(a.scenario), a.bus, a.numeric, Path(a.dir), a.lcm, lcm_every=a.lcm_every, target=a.target,
                    sup_timeout_ms=None if a.sup_timeout_ms is None else int(a.sup_timeout_ms))


def _run(argv: list[str]) -> int:
    from . import runner
    ap = argparse.ArgumentParser(prog="mehas run", description="run a synchronized experiment on the bench and log it")
    ap.add_argument("scenario")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--log", required=True, help="LCM log to write")
    ap.add_argument("--run-id", type=int)
    ap.add_argument("--lcm", default=runner.DEFAULT_LCM)
    ap.add_argument("--sup-timeout-ms", type=int, default=int(os.environ.get("MEHAS_SUP_TIMEOUT_MS", "500")),
                    help="nodes stop if the supervisor falls silent this long (default 500, or $MEHAS_SUP_TIMEOUT_MS)")
    ap.add_argument("--no-push", action="store_true", help="do not push the scenario's parameters first")
    ap.add_argument("--bench-dir", help="state folder of a local `mehas bench up` (default $MEHAS_BENCH_DIR or out/bench): its "
                    "emulator's every-period truth is merged into the log")
    ap.add_argument("--csv", help="also write the truth as CSV (SIL columns, one row per control period; every period "
                                  "comes from a local emulated bench's truth log, else from what was heard live)")
    a = ap.parse_args(argv)
    # runner.run validates the scenario through the C loader (one line, exit 2)
    return runner.run(Path(a.scenario), a.bus, Path(a.log), a.run_id, a.lcm, a.sup_timeout_ms, push=not a.no_push,
                      bench_dir=Path(a.bench_dir) if a.bench_dir else None, csv_path=Path(a.csv) if a.csv else None)


def _nodes_heard(link, listen_s: float) -> list[int]:
    """Node ids whose STATUS arrived within the last listen_s seconds (listening that long)."""
    time.sleep(listen_s)
    now = time.monotonic()
    return sorted(n for n, v in link.nodes.items() if now - v.last_status_t <= listen_s + 0.05)


def _estop(argv: list[str]) -> int:
    from . import protocol
    from .link import Link, LinkError
    ap = argparse.ArgumentParser(prog="mehas estop", description="emergency stop: every node (or one) to FAULT, valve safe")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--node", type=int, default=0, help="one node (default: every node on the bus)")
    ap.add_argument("--within-ms", type=float, default=100.0,
                    help="each addressed node must report FAULT (e-stop) this soon (default 100)")
    ap.add_argument("--listen-s", type=float, default=0.35,
                    help="how long to listen for the bus's nodes after the burst (default 0.35: 3 heartbeat periods)")
    ap.add_argument("--reason", type=int, default=1, help="reason code carried by the frame (0..255, default 1)")
    ap.add_argument("--burst", type=int, default=3, help="copies sent (default 3)")
    a = ap.parse_args(argv)
    if not 0 <= a.node <= 127 or not 0 <= a.reason <= 255 or a.burst < 1 or a.within_ms <= 0:
        print("mehas estop: --node 0..127, --reason 0..255, --burst >= 1, --within-ms > 0", file=sys.stderr)
        return 2
    confirmed: dict[int, float] = {}

    def tap(m, d):
        if d.ok and d.kind == "STATUS" and d.node > 0 and d.node not in confirmed:
            if int(d.signals["state"]) == protocol.NODE_STATE["FAULT"] and int(d.signals["fault"]) == protocol.FAULT_ESTOP:
                confirmed[d.node] = time.monotonic()

    try:
        with Link(a.bus) as link:
            link.add_tap(tap)
            t0 = link.estop(a.reason, a.node, a.burst)
            heard = _nodes_heard(link, max(a.listen_s, a.within_ms / 1000.0))
    except (LinkError, OSError, can_error()) as exc:
        print(f"mehas estop: {exc}", file=sys.stderr)
        return 1
    want = [a.node] if a.node else sorted(set(heard) | set(confirmed))
    if not want:
        print(f"mehas estop: ESTOP sent, but no node answered on {a.bus} within {a.listen_s:g} s", file=sys.stderr)
        return 1
    bad = []
    for n in want:
        if n in confirmed and (confirmed[n] - t0) * 1000.0 <= a.within_ms:
            print(f"node {n}: FAULT (e-stop), confirmed {1000.0 * (confirmed[n] - t0):.1f} ms after the first ESTOP frame")
        elif n in confirmed:
            bad.append(f"node {n} confirmed only after {1000.0 * (confirmed[n] - t0):.1f} ms")
        else:
            bad.append(f"node {n} did not report FAULT (e-stop)"
                       + ("" if n in heard else " and sent no heartbeat"))
    if bad:
        print(f"mehas estop: not every node stopped within {a.within_ms:g} ms: " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


def can_error():
    import can
    return can.CanError


def _status(argv: list[str]) -> int:
    import json
    from . import protocol
    from .link import Link, LinkError
    ap = argparse.ArgumentParser(prog="mehas status", description="each node's state, last fault and error counters")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--json", action="store_true", help="a JSON list of objects (node, state, fault, ...)")
    ap.add_argument("--listen-s", type=float, default=0.35, help="how long to listen for heartbeats (default 0.35)")
    a = ap.parse_args(argv)
    try:
        with Link(a.bus) as link:
            heard = _nodes_heard(link, a.listen_s)
            views = {n: link.nodes[n] for n in heard}
    except (LinkError, OSError, can_error()) as exc:
        print(f"mehas status: {exc}", file=sys.stderr)
        return 1
    if not views:
        print(f"mehas status: no node heartbeat on {a.bus} within {a.listen_s:g} s", file=sys.stderr)
        return 1
    rows = []
    for n, v in sorted(views.items()):
        sg = v.signals
        rows.append({"node": n, "state": protocol.STATE_NAMES.get(v.state, str(v.state)),
                     "fault": protocol.fault_name(v.fault) if v.state == protocol.NODE_STATE["FAULT"] else "none", "fault_code": int(v.fault),
                     "crc_errors": int(sg.get("crc_errors", 0)), "counter_errors": int(sg.get("counter_errors", 0)),
                     "other_drops": int(sg.get("other_drops", 0)), "n_active": int(sg.get("n_active", 0)),
                     "n_stale": int(sg.get("n_stale", 0)), "numeric": "fixed" if sg.get("numeric") else "float",
                     "nv_fallback": bool(sg.get("nv_fallback", 0))})
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        print(f"{'node':>4} {'state':<8} {'fault':<26} {'crc':>4} {'ctr':>4} {'drop':>4} {'nbrs':>5} {'stale':>5} "
              f"numeric params")
        for r in rows:
            print(f"{r['node']:>4} {r['state']:<8} {r['fault']:<26} {r['crc_errors']:>4} {r['counter_errors']:>4} "
                  f"{r['other_drops']:>4} {r['n_active']:>5} {r['n_stale']:>5} {r['numeric']:<7} "
                  f"{'not stored (see nv_status)' if r['nv_fallback'] else 'stored'}")
    return 0


def _reset(argv: list[str]) -> int:
    from . import protocol
    from .link import Link, LinkError
    ap = argparse.ArgumentParser(prog="mehas reset", description="clear the faults of every node (or one): FAULT -> IDLE")
    ap.add_argument("--bus", required=True)
    ap.add_argument("--node", type=int, default=0, help="one node (default: every node on the bus)")
    ap.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for IDLE (default 2)")
    ap.add_argument("--listen-s", type=float, default=0.35, help="how long to listen for the bus's nodes first")
    a = ap.parse_args(argv)
    if not 0 <= a.node <= 127:
        print("mehas reset: --node: 1..127", file=sys.stderr)
        return 2
    try:
        with Link(a.bus) as link:
            nodes = [a.node] if a.node else _nodes_heard(link, a.listen_s)
            if not nodes:
                print(f"mehas reset: no node heartbeat on {a.bus} within {a.listen_s:g} s", file=sys.stderr)
                return 1
            link.run_cmd("RESET_FAULT", 0, target=a.node)
            try:
                link.wait_nodes(nodes, lambda v: v.state == protocol.NODE_STATE["IDLE"], "IDLE after RESET_FAULT", a.timeout, fail_on_fault=False)
            except LinkError:
                bad = []
                for n in nodes:
                    v = link.nodes.get(n)
                    if v is None or not link.present(n):
                        bad.append(f"node {n} is absent")
                    elif v.state == protocol.NODE_STATE["FAULT"]:
                        bus_faults = (protocol.FAULT["BUS_OFF"], protocol.FAULT["TX_BLOCKED"])
                        hint = " (a bus fault clears only once the bus is back)" if v.fault in bus_faults else ""
                        bad.append(f"node {n} is still in FAULT ({protocol.fault_name(v.fault)}){hint}")
                    elif v.state != protocol.NODE_STATE["IDLE"]:
                        bad.append(f"node {n} is {protocol.STATE_NAMES.get(v.state, '?')} (RESET_FAULT clears only FAULT)")
                print("mehas reset: " + "; ".join(bad), file=sys.stderr)
                return 1
            for n in nodes:
                print(f"node {n}: IDLE")
    except (LinkError, OSError, can_error()) as exc:
        print(f"mehas reset: {exc}", file=sys.stderr)
        return 1
    return 0


COMMANDS = {
    "design": lambda argv: __import__("mehas_supervisor.design", fromlist=["main"]).main(argv),
    "gains": _gains,
    "bench": _bench,
    "run": _run,
    "estop": _estop,
    "status": _status,
    "reset": _reset,
    "plot": lambda argv: __import__("mehas_supervisor.plot", fromlist=["main"]).main(argv),
    "report": lambda argv: __import__("mehas_supervisor.report", fromlist=["main"]).main(argv),
    "monitor": lambda argv: __import__("mehas_supervisor.monitor", fromlist=["main"]).main(argv),
    "sim": lambda argv: __import__("mehas_supervisor.sim", fromlist=["main"]).main(argv),
    "delay-sweep": lambda argv: __import__("mehas_supervisor.delay_sweep", fromlist=["main"]).main(argv),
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
