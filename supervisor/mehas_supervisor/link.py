"""The supervisor's end of the field bus: one reader thread, node status tracking, the parameter
protocol (PARAM_REQ/PARAM_RSP with ack/nack and read-back), run commands, e-stop, the supervisor
heartbeat, and frame taps for logging.

Sessions: every Link picks a random session id (1..65535). Its first heartbeat goes out before
its first command, so the nodes restart their counter tracking for it and a second `mehas`
process is never filtered as "repeated". The heartbeat is not sent by a thread: the loop that
watches a run calls beat() (wait_nodes does too), so a hung supervisor stops the bench (nodes
fault after sup_timeout_ms, 500 ms by default, in ARMED and RUNNING)."""
from __future__ import annotations

import os
import queue
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import can

from . import canbus, protocol
from .params import key_of, parse_key


class LinkError(RuntimeError):
    """A protocol-level failure with a message fit for the user."""


class NodeFault(LinkError):
    """A node reported FAULT: .node and .fault (mehas_fault_t code) name it."""

    def __init__(self, node: int, fault: int, msg: str):
        super().__init__(msg)
        self.node, self.fault = node, fault


# How long to wait for a node's PARAM_RSP (per try). 0.5 s is ample on a real bus; very slow
# hosts (the emulated TCG micro-VM of the tests) set MEHAS_REPLY_TIMEOUT_S.
REPLY_TIMEOUT_S = float(os.environ.get("MEHAS_REPLY_TIMEOUT_S", "0.5"))


@dataclass
class NodeView:
    node: int
    last_status_t: float = 0.0
    state: int = -1
    fault: int = 0
    signals: dict = field(default_factory=dict)
    last_state_t: float = 0.0
    state_frames: int = 0
    z1_m: float = float("nan")


class Link:
    def __init__(self, spec: str):
        self.spec = spec
        self.field_addr, self.io_addr = canbus.parse(spec)
        # Load the DBC before the reader starts: parsing it takes 30 ms here but over a second
        # under emulation, and a reader that loads it on its first frame is deaf for that long.
        protocol.database()
        self.bus = canbus.open_bus(self.field_addr)
        self.nodes: dict[int, NodeView] = {}
        self._rsp: dict[int, queue.Queue] = {}
        self._ctr: dict[int, protocol.Counter] = {}
        self._taps: list[Callable[[can.Message, protocol.Decoded], None]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.rx_frames = 0
        self.rx_bad = {"crc": 0, "dlc": 0, "counter": 0, "unknown": 0}
        self.session_id = random.SystemRandom().randrange(1, 65536)
        self._hb_run_id = 0
        self._hb_state = 0
        self._hb_period_s = 0.05
        self._hb_last = 0.0
        self._announced = False
        self._reader = threading.Thread(target=self._read_loop, name="mehas-link", daemon=True)
        self._reader.start()

    # ---- plumbing -------------------------------------------------------------------------
    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2)
        self.bus.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.close()

    def add_tap(self, fn: Callable[[can.Message, protocol.Decoded], None]) -> None:
        with self._lock:
            self._taps.append(fn)

    def remove_tap(self, fn) -> None:
        with self._lock:
            if fn in self._taps:
                self._taps.remove(fn)

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.bus.recv(timeout=0.05)
            except can.CanError:
                time.sleep(0.01)
                continue
            if m is None:
                continue
            d = protocol.decode(m)
            self.rx_frames += 1
            if not d.ok:
                self.rx_bad[d.reason] = self.rx_bad.get(d.reason, 0) + 1
            now = time.monotonic()
            if d.ok and d.kind == "STATUS" and d.node > 0:
                v = self.nodes.setdefault(d.node, NodeView(d.node))
                v.last_status_t, v.state, v.fault, v.signals = now, d.signals["state"], d.signals["fault"], d.signals
            elif d.ok and d.kind == "STATE":
                v = self.nodes.setdefault(d.node, NodeView(d.node))
                v.last_state_t, v.z1_m = now, d.signals["z1"]
                v.state_frames += 1
            elif d.ok and d.kind == "PARAM_RSP":
                self._rsp.setdefault(d.node, queue.Queue()).put(d)
            with self._lock:
                taps = list(self._taps)
            for fn in taps:
                fn(m, d)

    def send(self, kind: str, node: int, **signals) -> None:
        if kind in ("RUN_CMD", "PARAM_REQ") and not self._announced:
            self.heartbeat()  # the session first: the nodes reset their counter tracking for it
        fid = protocol.can_id("STATUS" if kind == "SUP_HEARTBEAT" else kind, node)
        with self._lock:
            ctr = self._ctr.setdefault(fid, protocol.Counter())
            msg = protocol.encode("STATUS" if kind == "SUP_HEARTBEAT" else kind, node, ctr.next(), **signals)
        self.bus.send(msg)

    # ---- presence -------------------------------------------------------------------------
    def present(self, node: int, within_s: float = 1.0) -> bool:
        v = self.nodes.get(node)
        return v is not None and time.monotonic() - v.last_status_t < within_s

    def wait_nodes(self, nodes: Iterable[int], pred: Callable[[NodeView], bool], what: str,
                   timeout_s: float = 3.0, fail_on_fault: bool = True) -> None:
        """Waits until pred holds for every node (from its heartbeats); a node in FAULT ends the
        wait at once with the reason, unless fail_on_fault is False."""
        nodes = list(nodes)
        t_end = time.monotonic() + timeout_s
        while True:
            bad = [n for n in nodes if not (self.present(n, 1.0) and pred(self.nodes[n]))]
            if not bad:
                return
            faulted = [n for n in nodes if self.present(n) and self.nodes[n].state == 4]
            if faulted and fail_on_fault:
                n = faulted[0]
                raise NodeFault(n, self.nodes[n].fault,
                                f"node {n} is in FAULT ({protocol.fault_name(self.nodes[n].fault)}) "
                                f"while waiting for {what}")
            self.beat()
            if time.monotonic() > t_end:
                parts = []
                for n in bad:
                    if not self.present(n, 1.0):
                        parts.append(f"node {n} is absent (no heartbeat on {self.field_addr.spec()})")
                    else:
                        parts.append(f"node {n} is {protocol.STATE_NAMES.get(self.nodes[n].state, '?')}")
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}: " + "; ".join(parts))
            time.sleep(0.02)

    # ---- parameters -----------------------------------------------------------------------
    def _param(self, node: int, op: int, pid: int = 0, index: int = 0, value_bits: int = 0,
               timeout_s: float = REPLY_TIMEOUT_S, tries: int = 3) -> protocol.Decoded:
        q = self._rsp.setdefault(node, queue.Queue())
        for _ in range(tries):
            while not q.empty():
                q.get_nowait()
            self.send("PARAM_REQ", node, op=op, param_id=pid, param_index=index, value=protocol.bits_f32(value_bits))
            t_end = time.monotonic() + timeout_s
            while time.monotonic() < t_end:
                try:
                    d = q.get(timeout=max(t_end - time.monotonic(), 0.001))
                except queue.Empty:
                    break
                if d.signals["op"] == op and (op in (protocol.OP["SAVE"], protocol.OP["RESTORE"], protocol.OP["DEFAULTS"])
                                              or d.signals["param_id"] == pid):
                    return d
        raise LinkError(f"node {node} does not answer: no PARAM_RSP within {timeout_s:g} s ({tries} tries)"
                        + ("" if self.present(node) else f"; no heartbeat from node {node} either (is it on {self.field_addr.spec()}?)"))

    def _check(self, node: int, d: protocol.Decoded, what: str) -> None:
        st = d.signals["status"]
        if st != 0:
            extra = ""
            if st == -6:
                v = self.nodes.get(node)
                state = protocol.STATE_NAMES.get(v.state, "?") if v else "?"
                extra = f" (the node is {state}; parameters can be set only in IDLE)"
            raise LinkError(f"node {node} refused {what}: {protocol.ERR_NAMES.get(st, 'error')} ({st}){extra}")

    def write(self, node: int, key: str, value: float) -> float:
        """WRITE, then READ back: returns the stored value; raises LinkError on nack or mismatch."""
        name, pid, index = parse_key(key)
        bits = protocol.f32_bits(value)
        d = self._param(node, protocol.OP["WRITE"], pid, index, bits)
        self._check(node, d, f"{key} = {value:g}")
        r = self._param(node, protocol.OP["READ"], pid, index)
        self._check(node, r, f"reading back {key}")
        got = protocol.f32_bits(r.signals["value"])
        if got != bits:
            raise LinkError(f"node {node}: read-back of {key} gave {protocol.bits_f32(got):.9g}, wrote {value:.9g}")
        return protocol.bits_f32(got)

    def read(self, node: int, key: str) -> float:
        name, pid, index = parse_key(key)
        d = self._param(node, protocol.OP["READ"], pid, index)
        self._check(node, d, f"reading {key}")
        return float(d.signals["value"])

    def save(self, node: int) -> None:
        self._check(node, self._param(node, protocol.OP["SAVE"]), "SAVE")

    # ---- run control ----------------------------------------------------------------------
    def run_cmd(self, cmd: str, run_id: int, t0_tick: int = 0, target: int = 0) -> None:
        if cmd == "ARM":
            self.supervise(run_id)  # the nodes count only heartbeats for the run they armed
        self.send("RUN_CMD", target, cmd=protocol.CMD[cmd], run_id=run_id, t0_tick=t0_tick)

    def estop(self, reason: int = 1, node: int = 0, burst: int = 3, gap_s: float = 0.002) -> float:
        """ESTOP to every node (node 0) or one node, as a burst of `burst` copies `gap_s` apart
        (a node acts on any copy with a good CRC, whatever its counter). Returns the monotonic
        time of the first copy."""
        t0 = time.monotonic()
        for i in range(max(burst, 1)):
            try:
                self.send("ESTOP", node, reason=reason)
            except can.CanError:
                if i == burst - 1:
                    raise
            if i + 1 < burst:
                time.sleep(gap_s)
        return t0

    # ---- supervision ----------------------------------------------------------------------
    def supervise(self, run_id: int, period_s: float = 0.05) -> None:
        """From now on beat() sends heartbeats for run_id (sup_state running) every period_s."""
        self._hb_run_id, self._hb_state, self._hb_period_s = run_id & 0xFFFF, 1, period_s

    def unsupervise(self) -> None:
        """beat() sends nothing from now on (the run is over; or, in a test, a hung supervisor)."""
        self._hb_state = 0

    def heartbeat(self) -> None:
        """One supervisor heartbeat now (session id, run id, state)."""
        self._announced = True
        self._hb_last = time.monotonic()
        try:
            self.send("SUP_HEARTBEAT", 0, run_id=self._hb_run_id, sup_state=self._hb_state,
                      session_id=self.session_id)
        except can.CanError:
            pass

    def beat(self) -> None:
        """Sends the heartbeat when one is due. The loop that watches a run calls this."""
        if self._hb_state and time.monotonic() - self._hb_last >= self._hb_period_s:
            self.heartbeat()


def keys_for_push(values: dict[str, float]) -> list[tuple[str, float]]:
    """The parameters `mehas run` / `gains set` push, node_id excluded (the node owns it)."""
    return [(k, v) for k, v in values.items() if not k.startswith("node_id")]


__all__ = ["Link", "LinkError", "NodeFault", "keys_for_push", "key_of"]
