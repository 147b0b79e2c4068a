"""`mehas bench up|down`: a local HIL bench (the emulator plus one mehas-node per node) as
background processes, with a state file so `down` finds them again."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

from . import scenario as S
from .link import Link, LinkError

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("MEHAS_BIN_DIR", REPO / "build" / "bin"))
DEFAULT_DIR = REPO / "out" / "bench"
DEFAULT_LCM = "udpm://239.255.76.67:7667?ttl=0"


def n_nodes(scenario: Path) -> int:
    """The scenario's node count, from the C loader (raises ScenarioError for a bad file)."""
    return int(S.check(scenario)["n_nodes"])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def _signal_groups(pids: list, sig: int) -> None:
    """Send sig to the process group of every pid still alive."""
    for pid in pids:
        if _alive(pid):
            try:
                os.killpg(pid, sig)
            except ProcessLookupError:
                pass


def down(state_dir: Path = DEFAULT_DIR, quiet: bool = False) -> int:
    state = Path(state_dir) / "bench.json"
    if not state.exists():
        if not quiet:
            print(f"bench down: no bench is up (no {state})")
        return 0
    info = json.loads(state.read_text())
    pids = [p for p in info.get("pids", {}).values()]
    _signal_groups(pids, signal.SIGTERM)
    t_end = time.monotonic() + 5
    while time.monotonic() < t_end and any(_alive(p) for p in pids):
        time.sleep(0.05)
    _signal_groups(pids, signal.SIGKILL)
    state.unlink()
    if not quiet:
        print(f"bench down: stopped {len(pids)} processes ({info.get('bus')})")
    return 0


def up(scenario: Path, bus: str, numeric: str | None = None, state_dir: Path = DEFAULT_DIR, lcm_url: str = DEFAULT_LCM,
       lcm_every: int = 10, timeout_s: float = 15.0, target: str = "linux",
       sup_timeout_ms: int | None = None) -> int:
    """target: linux (mehas-node processes) or qemu-m4f / qemu-m0 (the firmware images on QEMU,
    linked by mehas-slcan-link; they boot with default parameters: `mehas run` pushes the set).
    A scenario with a [bus] table: the emulator relays the neighbour states through the bus model
    and each mehas-node, given the scenario, takes them from the relay (linux target only)."""
    from . import pil
    if target != "linux" and target not in pil.TARGETS:
        raise SystemExit(f"mehas bench up: --target {target}: one of linux, {', '.join(pil.TARGETS)}")
    if target != "linux":
        img_numeric = pil.TARGETS[target].numeric
        if numeric is not None and numeric != img_numeric:
            raise SystemExit(f"mehas bench up: --numeric {numeric}: the {target} image carries the {img_numeric} core")
        numeric = img_numeric
    numeric = numeric or "float"
    scenario = Path(scenario).resolve()
    state_dir = Path(state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    if (state_dir / "bench.json").exists():
        down(state_dir, quiet=True)
    for b in ("mehas-node", "mehas-emu"):
        if not (BIN / b).exists():
            raise SystemExit(f"mehas bench: {BIN / b} is missing: run make")
    resolved = S.check(scenario)
    n = int(resolved["n_nodes"])
    if resolved.get("bus") is not None and target != "linux":
        # the relay of the [bus] model (docs/bus.md, "The bus on the bench") is in mehas-node only:
        # a target image would hear its neighbours directly and the model would be silently bypassed
        raise SystemExit(f"mehas bench up: --target {target}: the scenario's [bus] table needs the linux nodes "
                         f"(the target images take neighbour states from the field bus directly)")
    pids = {}
    procs = []
    log = open(state_dir / "emu.log", "w")
    truth_dir = state_dir / "truth"   # every period's truth, one LCM log per run (truthlog.py)
    truth_dir.mkdir(exist_ok=True)
    emu = subprocess.Popen([str(BIN / "mehas-emu"), "--bus", bus, "--scenario", str(scenario), "--lockstep",
                            "--wait-start", "--serve", "--lcm", lcm_url, "--lcm-every", str(lcm_every),
                            "--truth-log", str(truth_dir.resolve())],
                           stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    pids["emulator"] = emu.pid
    procs.append(emu)
    for i in range(1, n + 1 if target == "linux" else 1):
        lg = open(state_dir / f"node{i}.log", "w")
        p = subprocess.Popen([str(BIN / "mehas-node"), "--bus", bus, "--node", str(i), "--numeric", numeric,
                              "--scenario", str(scenario),
                              *([] if sup_timeout_ms is None else ["--sup-timeout-ms", str(sup_timeout_ms)])],
                             stdout=lg, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        pids[f"node{i}"] = p.pid
        procs.append(p)
    if target != "linux":
        try:
            nodes = pil.PilNodes(target, n, bus, state_dir).start()
        except (pil.PilError, OSError) as exc:
            emu.terminate()
            raise SystemExit(f"mehas bench up: {exc}") from None
        pids.update(nodes.pids())
        procs += ([nodes.link] if nodes.link is not None else []) + nodes.qemus
    (state_dir / "bench.json").write_text(json.dumps({"bus": bus, "scenario": str(scenario), "numeric": numeric,
                                                      "target": target,
                                                      "n_nodes": n, "pids": pids, "lcm": lcm_url,
                                                      "lcm_every": lcm_every, "truth_dir": str(truth_dir.resolve()),
                                                      "started": time.time()}, indent=1))
    try:
        with Link(bus) as link:
            link.wait_nodes(range(1, n + 1), lambda v: v.state == 1, "every node IDLE", timeout_s)
    except (LinkError, OSError) as exc:
        dead = [name for name, p in zip(pids, procs) if p.poll() is not None]
        down(state_dir, quiet=True)
        msg = f"mehas bench up: {exc}"
        if dead:
            msg += f"; exited early: {', '.join(dead)} (logs in {state_dir})"
        raise SystemExit(msg) from None
    what = f"{n} nodes ({numeric})" if target == "linux" else f"{n} {target} nodes ({pil.TARGETS[target].cpu} image, {numeric})"
    print(f"bench up: emulator + {what} on {bus}; every node is IDLE; logs and state in {state_dir}")
    return 0
