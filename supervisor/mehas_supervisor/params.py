"""Parameter ids and names: the core's (mehas_param_id_t, docs/core.md) and the node's
(docs/node.md). tests/py/test_supervisor.py checks this table against the C one."""
from __future__ import annotations

from pathlib import Path

MAX_NEIGHBOURS = 16

CORE = ["node_id", "period_us", "consensus_divider", "linearization", "observer",
        "theta1", "theta2", "theta3", "theta4", "theta5", "theta6",
        "supply_pressure_Pa", "piston_area_m2", "kp0", "kp1", "kp2", "kv0", "kv1", "kv2",
        "c", "qd", "md", "local_gain_per_s", "valve_limit_V", "sqrt_margin_Pa", "nbr_timeout_us",
        "nbr_id", "nbr_weight", "vel_est_bw_rad_s", "vel_est_zeta"]
INDEXED = {"nbr_id", "nbr_weight"}
NODE = {"heartbeat_period_ms": 64, "sup_timeout_ms": 65, "sensor_timeout_ms": 66, "lockstep_wait_ms": 67,
        "on_neighbour_loss": 68, "nv_status": 96}

IDS = {name: i for i, name in enumerate(CORE)}
IDS.update(NODE)
NAMES = {v: k for k, v in IDS.items()}


def parse_key(key: str) -> tuple[str, int, int]:
    """'theta1' -> ('theta1', id, 0); 'nbr_id[3]' -> ('nbr_id', id, 3). ValueError otherwise."""
    name, index = key, 0
    if "[" in key:
        if not key.endswith("]"):
            raise ValueError(f"{key}: bad index")
        name, _, ix = key[:-1].partition("[")
        if not ix.isdigit():
            raise ValueError(f"{key}: bad index")
        index = int(ix)
    if name not in IDS:
        raise ValueError(f"{name}: unknown parameter")
    if name in INDEXED:
        if not 0 <= index < MAX_NEIGHBOURS:
            raise ValueError(f"{key}: index must be 0..{MAX_NEIGHBOURS - 1}")
    elif "[" in key:
        raise ValueError(f"{key}: {name} is not indexed")
    return name, IDS[name], index


def key_of(pid: int, index: int) -> str:
    name = NAMES[pid]
    return f"{name}[{index}]" if name in INDEXED else name


def all_keys() -> list[tuple[str, int, int]]:
    out = []
    for name in CORE:
        if name in INDEXED:
            out += [(f"{name}[{k}]", IDS[name], k) for k in range(MAX_NEIGHBOURS)]
        else:
            out.append((name, IDS[name], 0))
    out += [(n, i, 0) for n, i in NODE.items()]
    return out


def read_file(path: str | Path) -> dict[str, float]:
    """A parameter file (docs/node.md) as {key: value}, in file order. ValueError with path:line."""
    out: dict[str, float] = {}
    for ln, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, eq, val = line.partition("=")
        if not eq:
            raise ValueError(f"{path}:{ln}: expected 'name = value'")
        key = key.strip()
        try:
            parse_key(key)
            out[key] = float(val)
        except ValueError as exc:
            raise ValueError(f"{path}:{ln}: {exc}") from None
    return out
