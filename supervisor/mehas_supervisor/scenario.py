"""Scenario files, as the C loader sees them.

The C loader (sim/sil/scenario.c) is the one authority on what a valid scenario is and on every
value derived from it: defaults, Kp from poles, lambda2, c, Kv, and each node's core parameter
set, checked through both core builds' parameter path and configure. Python asks it
(`mehas-sil SCENARIO --check --json`) instead of parsing TOML itself, so every program that
reads a scenario accepts the same files and rejects a bad one with the same one-line message:
`<file>: <key>: <problem>`.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("MEHAS_BIN_DIR", REPO / "build" / "bin"))


class ScenarioError(ValueError):
    """A scenario the C loader rejects: str() is its one line, `<file>: <key>: <problem>`."""


def check(path: str | os.PathLike, P: Sequence[Sequence[float]] | None = None) -> dict:
    """The resolved scenario (docs/scenario.md, "Resolved form") of the file at path, from the C
    loader. With P, control.P is replaced (and Kv with it) before the parameter sets are checked.
    Raises ScenarioError for a bad file (or a missing one), RuntimeError when mehas-sil is missing."""
    exe = BIN / "mehas-sil"
    if not exe.exists():
        raise RuntimeError(f"{exe} is missing: run make")
    p = Path(path)  # a missing file, a directory, ...: the loader's message too, no check of our own
    args = [str(exe), str(p), "--check", "--json"]
    if P is not None:
        args += ["--P", ",".join(repr(float(v)) for row in P for v in row)]
    cp = subprocess.run(args, capture_output=True, text=True)
    if cp.returncode == 2:
        line = (cp.stderr.strip().splitlines() or ["invalid scenario"])[-1]
        raise ScenarioError(line.removeprefix("mehas-sil: "))
    if cp.returncode != 0:
        raise RuntimeError(f"mehas-sil --check failed ({cp.returncode}): {cp.stderr.strip()}")
    return json.loads(cp.stdout)


def check_text(text: str, name: str = "scenario", P: Sequence[Sequence[float]] | None = None) -> dict:
    """check() for a scenario held in memory; messages name it `name`."""
    with tempfile.TemporaryDirectory(prefix="mehas-scn-") as d:
        tmp = Path(d) / "scenario.toml"
        tmp.write_text(text, encoding="utf-8")
        try:
            res = check(tmp, P)
        except ScenarioError as exc:
            raise ScenarioError(str(exc).replace(str(tmp), name)) from None
    res["scenario"] = name
    return res


def with_placeholder_P(text: str) -> str:
    """The scenario text with an identity control.P added when it has none (for a design that
    synthesizes P: the rest of the file is checked by the loader, then P is replaced)."""
    import re
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^\s*\[\s*control\s*\]\s*(#.*)?$", line):
            lines.insert(i + 1, "P = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]")
            return "\n".join(lines) + "\n"
    return text


# --------------------------------------------------------------------------------------------
# A tiny TOML writer (enough for scenario files; round-trip checked against tomli in tests)
# --------------------------------------------------------------------------------------------
TABLE_ORDER = ("plant", "load", "topology", "control", "initial", "run")


def _toml_key(k: str) -> str:
    if k and all(ch.isalnum() or ch in "_-" for ch in k):
        return k
    return _toml_str(k)


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append("\\u%04x" % ord(ch))
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        r = repr(f)
        if "e" not in r and "." not in r:
            r += ".0"
        return r
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as a TOML value")


def to_toml(scn: Mapping[str, Any]) -> str:
    """Serialize a two-level scenario dict: top-level scalars first, then one [table] per
    dict value (known tables in the canonical order, unknown ones after)."""
    lines: list[str] = []
    for k, v in scn.items():
        if not isinstance(v, Mapping):
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    names = [t for t in TABLE_ORDER if t in scn] + [
        t for t in scn if t not in TABLE_ORDER and isinstance(scn[t], Mapping)]
    for name in names:
        table = scn[name]
        if not isinstance(table, Mapping):
            continue
        if lines:
            lines.append("")
        lines.append(f"[{_toml_key(name)}]")
        for k, v in table.items():
            if isinstance(v, Mapping):
                raise TypeError("nested tables are not used by the scenario format")
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
