"""Buses for the supervisor: the same bus specs as the C programs (docs/node.md), opened with
python-can (socketcan or udp_multicast). Only the field bus is the supervisor's."""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

import can

DEFAULT_GROUP = "239.74.163.2"
DEFAULT_PORT = 43113


class BusSpecError(ValueError):
    pass


@dataclass
class BusAddr:
    kind: str          # "socketcan" | "udp"
    name: str          # interface or group
    port: int = 0

    def spec(self) -> str:
        return f"socketcan:{self.name}" if self.kind == "socketcan" else f"udp:{self.name}:{self.port}"


def _udp(text: str, default_port: int) -> BusAddr:
    parts = text.split(":") if text else []
    group = parts[0] if parts and parts[0] else DEFAULT_GROUP
    port = default_port
    if len(parts) > 2:
        raise BusSpecError(f"udp address '{text}': expected GROUP[:PORT]")
    if len(parts) == 2:
        if not parts[1].isdigit() or not 0 < int(parts[1]) < 65536:
            raise BusSpecError(f"udp port '{parts[1]}': expected 1..65535")
        port = int(parts[1])
    try:
        ip = ipaddress.IPv4Address(group)
    except ValueError:
        raise BusSpecError(f"udp group '{group}': not an IPv4 address") from None
    if not ip.is_multicast:
        raise BusSpecError(f"udp group '{group}': not a multicast address (224.0.0.0/4)")
    return BusAddr("udp", group, port)


def parse(spec: str) -> tuple[BusAddr, BusAddr]:
    """(field, io) addresses of a bus spec, as mehas_bus_parse in C."""
    if not spec:
        raise BusSpecError("empty bus spec")
    field_s, _, rest = spec.partition(",")
    io_s = None
    if rest:
        if not rest.startswith("io=") or len(rest) == 3:
            raise BusSpecError(f"'{rest}': expected io=IOBUS")
        io_s = rest[3:]
    if field_s.startswith("socketcan:"):
        iface = field_s[len("socketcan:"):]
        if not iface or len(iface) > 15 or not re.fullmatch(r"[A-Za-z0-9_.-]+", iface):
            raise BusSpecError(f"socketcan interface '{iface}': 1..15 characters [A-Za-z0-9_.-]")
        field = BusAddr("socketcan", iface)
        if io_s is None:
            m = re.fullmatch(r"(.*?)(\d+)", iface)
            if not m:
                raise BusSpecError(f"socketcan:{iface}: no trailing number to derive the I/O bus; give io=IFACE")
            io = BusAddr("socketcan", f"{m.group(1)}{int(m.group(2)) + 1}")
        else:
            io = BusAddr("socketcan", io_s.removeprefix("socketcan:"))
    elif field_s == "udp" or field_s.startswith("udp:"):
        field = _udp(field_s[4:], DEFAULT_PORT)
        io = _udp(io_s.removeprefix("udp:"), field.port + 1) if io_s is not None else BusAddr("udp", field.name, field.port + 1)
    else:
        raise BusSpecError(f"'{field_s}': unknown transport (socketcan:IFACE | udp[:GROUP[:PORT]])")
    if (field.kind, field.name, field.port) == (io.kind, io.name, io.port):
        raise BusSpecError("the I/O bus must differ from the field bus")
    return field, io


RCVBUF = 8 << 20


def _grow_rcvbuf(sock) -> None:
    """A lockstep bench runs as fast as the C processes can: give the kernel room to queue
    frames while Python catches up (SO_RCVBUFFORCE as root, else up to rmem_max)."""
    import socket
    if sock is None:
        return
    for opt in (33, socket.SO_RCVBUF):  # 33 = SO_RCVBUFFORCE
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF)
            return
        except OSError:
            continue


def open_bus(addr: BusAddr) -> can.BusABC:
    """A python-can bus on the address. UDP uses TTL 0: nothing leaves the host."""
    if addr.kind == "socketcan":
        bus = can.Bus(interface="socketcan", channel=addr.name, receive_own_messages=False, fd=False)
        _grow_rcvbuf(getattr(bus, "socket", None))
        return bus
    bus = can.Bus(interface="udp_multicast", channel=addr.name, port=addr.port, hop_limit=0, fd=False)
    _grow_rcvbuf(getattr(getattr(bus, "_multicast", None), "_socket", None))
    return bus


def open_field(spec: str) -> can.BusABC:
    field, _ = parse(spec)
    return open_bus(field)
