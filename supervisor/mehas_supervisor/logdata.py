"""Load a mehas run log (written by `mehas run`) into numpy arrays for `mehas plot` / `mehas report`.

A run log is an LCM log (lcmlog.py). Channels used here:

- ``MEHAS_RUN_META`` (run_meta_t): first message; a second copy with ``end_utime`` set at the end.
- ``MEHAS_TRUTH`` (truth_t): the plant's true state, every period or every N-th.
- ``MEHAS_STATUS`` (status_t), ``MEHAS_FAULT`` (fault_t), ``MEHAS_RUN_STATS`` (run_stats_t, last).

The raw CAN frames (``MEHAS_CAN_FIELD``), ``MEHAS_NODE_STATE``, ``MEHAS_IO`` and ``MEHAS_PARAMS`` are
only counted, never decoded (they can be hundreds of thousands of events).

A log cut off mid-run (the supervisor killed) loads up to its last complete event; the run is then
marked incomplete (``RunData.complete`` is False: no final meta with ``end_utime`` or no
``MEHAS_RUN_STATS``).
"""
from __future__ import annotations

import json
import os
import struct
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

DECODED = {"MEHAS_RUN_META", "MEHAS_TRUTH", "MEHAS_STATUS", "MEHAS_FAULT", "MEHAS_RUN_STATS"}

NODE_STATES = {0: "BOOT", 1: "IDLE", 2: "ARMED", 3: "RUNNING", 4: "FAULT"}
STATUS_FAULTS = {0: "none", 1: "supervisor heartbeat lost", 2: "sensor timeout", 3: "e-stop",
                 4: "core error", 5: "configure rejected", 6: "I/O timeout", -1: "supervisor-side"}


class RunLogError(Exception):
    """The file is missing, unreadable or not a mehas run log. str() is one line."""


def lcm_to_dict(msg: Any) -> dict[str, Any]:
    """An lcm-gen message as a plain dict (lists for arrays, bytes kept as bytes)."""
    out: dict[str, Any] = {}
    for name in msg.__slots__:
        v = getattr(msg, name)
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, list):
            v = [list(e) if isinstance(e, (list, tuple)) else e for e in v]
        out[name] = v
    return out


def kp_of_scenario(scenario: dict | None) -> list[float] | None:
    """Kp of a scenario dict: control.Kp, or from control.poles (s^3 + a2 s^2 + a1 s + a0 = prod(s - p),
    Kp = -(a0, a1, a2)), else None."""
    if not isinstance(scenario, dict):
        return None
    ctl = scenario.get("control")
    if not isinstance(ctl, dict):
        return None
    try:
        if "Kp" in ctl:
            return [float(v) for v in ctl["Kp"]]
        if "poles" in ctl:
            a = np.real(np.poly([float(p) for p in ctl["poles"]]))   # [1, a2, a1, a0]
            return [float(-a[3]), float(-a[2]), float(-a[1])]
    except (TypeError, ValueError):
        return None
    return None


@dataclass
class RunData:
    path: Path
    n_nodes: int
    t: np.ndarray            # (K,) truth t_s [s]
    tick: np.ndarray         # (K,) control period index
    utime: np.ndarray        # (K,) truth publication time [us]
    x: np.ndarray            # (K, N, 3): x1 [m], x2 [m/s], x3 [N]
    u: np.ndarray            # (K, N) valve command [V]
    dhat: np.ndarray         # (K, N) disturbance estimate [m/s^2]
    load_N: np.ndarray       # (K, N) true external load F_L [N]
    node_state: np.ndarray   # (K, N) node state reported with u_k
    d: np.ndarray            # (K, N) true disturbance d = -theta3 * F_L [m/s^2] (NaN without theta)
    meta: dict[str, Any]     # last run_meta_t (the end copy if present) + scenario, theta, rate, design
    meta_first: dict[str, Any]
    has_end_meta: bool       # a MEHAS_RUN_META with end_utime != 0 was found
    stats: dict[str, Any] | None
    faults: list[dict[str, Any]]
    statuses: list[dict[str, Any]]
    channel_counts: dict[str, int]
    notes: list[str] = field(default_factory=list)   # what was odd about the log

    @property
    def complete(self) -> bool:
        return self.has_end_meta and self.stats is not None

    @property
    def run_id(self) -> int:
        return int(self.meta.get("run_id", 0))

    @property
    def K(self) -> int:
        return int(self.t.size)

    @property
    def kp(self) -> list[float] | None:
        kp = kp_of_scenario(self.meta.get("scenario"))
        if kp is None and isinstance(self.meta.get("design"), dict):
            v = self.meta["design"].get("Kp")
            try:
                kp = [float(e) for e in v] if v is not None else None
            except (TypeError, ValueError):
                kp = None
        return kp

    @property
    def label(self) -> str:
        """Short label: the scenario's Kp and the run id (file name when neither is known)."""
        parts = []
        kp = self.kp
        if kp is not None:
            parts.append("Kp = [" + ", ".join(f"{v:g}" for v in kp) + "]")
        if self.run_id:
            parts.append(f"run {self.run_id}")
        return ", ".join(parts) if parts else self.path.name


def _check_file(path: Path) -> None:
    if not path.exists():
        raise RunLogError(f"{path}: no such file")
    if path.is_dir():
        raise RunLogError(f"{path}: is a directory, not a run log")
    if not os.access(path, os.R_OK):
        raise RunLogError(f"{path}: cannot read: permission denied")
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise RunLogError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if len(head) < 4 or int.from_bytes(head, "big") != 0xEDA1DA01:
        raise RunLogError(f"{path}: not a mehas run log (not an LCM log file)")


def load_run(path: str | Path) -> RunData:
    """Read a run log. Raises RunLogError (one-line message) for a missing or unreadable file or one
    that is not a mehas run log (not an LCM log, or no MEHAS_RUN_META message)."""
    from .lcmlog import read_log

    path = Path(path)
    _check_file(path)
    notes: list[str] = []
    metas: list[dict] = []
    truths: list[Any] = []
    statuses: list[dict] = []
    faults: list[dict] = []
    stats_msgs: list[dict] = []
    counts: dict[str, int] = {}

    # read_log decodes only the channels asked for; _count_undecoded counts the rest.
    try:
        for ch, utime, msg in read_log(path, channels=DECODED):
            counts[ch] = counts.get(ch, 0) + 1
            if ch == "MEHAS_TRUTH":
                truths.append(msg)
            elif ch == "MEHAS_RUN_META":
                d = lcm_to_dict(msg)
                d["log_utime"] = utime
                metas.append(d)
            elif ch == "MEHAS_STATUS":
                statuses.append(lcm_to_dict(msg))
            elif ch == "MEHAS_FAULT":
                faults.append(lcm_to_dict(msg))
            elif ch == "MEHAS_RUN_STATS":
                stats_msgs.append(lcm_to_dict(msg))
    except (ValueError, KeyError, IndexError, struct.error, UnicodeDecodeError, OSError) as exc:
        # a message that does not decode (wrong type fingerprint, short data): keep what came before
        if not metas:
            raise RunLogError(f"{path}: not a mehas run log ({exc})") from exc
        notes.append(f"log reading stopped early: {exc}")

    if not metas:
        seen = ", ".join(sorted(counts)) or "no LCM events"
        raise RunLogError(f"{path}: not a mehas run log (no MEHAS_RUN_META message; {seen})")
    _count_undecoded(path, counts)

    meta_first = metas[0]
    end_metas = [m for m in metas if m.get("end_utime", 0)]
    meta = dict(end_metas[-1] if end_metas else metas[-1])
    run_id = int(meta.get("run_id", 0))

    # scenario, theta, rate, design
    scenario = None
    try:
        scenario = tomllib.loads(meta.get("scenario_toml") or "")
        if not scenario:
            scenario = None
            notes.append("run meta carries no scenario text")
    except tomllib.TOMLDecodeError as exc:
        notes.append(f"scenario text in the run meta does not parse: {exc}")
    theta = None
    if scenario is not None:
        try:
            theta = [float(v) for v in scenario["plant"]["theta"]]
            if len(theta) != 6:
                raise ValueError
        except (KeyError, TypeError, ValueError):
            theta = None
            notes.append("scenario has no usable plant.theta: the true disturbance is unknown")
    design = None
    if meta.get("design_json"):
        try:
            design = json.loads(meta["design_json"])
        except ValueError:
            notes.append("run meta design_json does not parse")
    meta["scenario"] = scenario
    meta["theta"] = theta
    meta["rate"] = float(meta.get("rate_hz") or 0.0)
    meta["design"] = design

    # truth: this run's messages only, right node count, in tick order, no duplicates
    n = int(meta.get("n_nodes") or 0) or (int(truths[0].n_nodes) if truths else 0)
    if truths and run_id:
        mine = [m for m in truths if m.run_id == run_id % 65536]     # the emulator's id is 16-bit
        if mine and len(mine) != len(truths):
            notes.append(f"{len(truths) - len(mine)} truth messages of other runs ignored")
            truths = mine
        elif not mine:
            notes.append(f"truth messages carry run_id {truths[0].run_id}, not {run_id}: used anyway")
    good = [m for m in truths if m.n_nodes == n]
    if len(good) != len(truths):
        notes.append(f"{len(truths) - len(good)} truth messages with n_nodes != {n} ignored")
    good.sort(key=lambda m: m.tick)
    uniq = []
    for m in good:
        if uniq and m.tick == uniq[-1].tick:
            continue
        uniq.append(m)
    if len(uniq) != len(good):
        notes.append(f"{len(good) - len(uniq)} duplicate truth ticks ignored")
    K = len(uniq)

    def arr(attr: str, dtype=float) -> np.ndarray:
        if K == 0:
            return np.zeros((0, n), dtype=dtype)
        return np.asarray([getattr(m, attr) for m in uniq], dtype=dtype).reshape(K, n)

    x = np.stack([arr("x1_m"), arr("x2_m_s"), arr("x3_N")], axis=2) if K else np.zeros((0, n, 3))
    load = arr("load_N")
    d = -theta[2] * load if theta is not None else np.full_like(load, np.nan)
    if K == 0:
        notes.append("no MEHAS_TRUTH messages in the log")

    stats = stats_msgs[-1] if stats_msgs else None
    faults.sort(key=lambda f: f.get("utime", 0))
    return RunData(
        path=path, n_nodes=n,
        t=np.asarray([m.t_s for m in uniq], dtype=float),
        tick=np.asarray([m.tick for m in uniq], dtype=np.int64),
        utime=np.asarray([m.utime for m in uniq], dtype=np.int64),
        x=x, u=arr("u_V"), dhat=arr("dhat_m_s2"), load_N=load, node_state=arr("node_state", int), d=d,
        meta=meta, meta_first=meta_first, has_end_meta=bool(end_metas), stats=stats,
        faults=faults, statuses=statuses, channel_counts=counts, notes=notes)


def _count_undecoded(path: Path, counts: dict[str, int]) -> None:
    """Count the events of the channels not decoded (CAN frames, node states, ...), without decoding."""
    import lcm

    log = lcm.EventLog(str(path), "r")
    try:
        for ev in log:
            if ev.channel not in DECODED:
                counts[ev.channel] = counts.get(ev.channel, 0) + 1
    finally:
        log.close()
