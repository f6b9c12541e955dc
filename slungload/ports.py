"""Ports on the command line and on this host.

The argparse types of every port flag, so that a bad one is refused, naming the flag and what
is allowed, before anything starts: ``port_number`` (``sitl --port``: 1-65535),
``web_port_number`` (``web|replay --port``: 0 as well, any free port), ``port_offset``
(``--port-offset``: every shifted MAVLink port of the largest fleet still a port) and
``host_port`` (HOST:PORT addresses).

``check_fleet_ports``: the UDP ports a SITL fleet binds (and the web view's TCP port) are bound
here for a moment before the launcher starts anything, so that a second fleet on the host is
refused naming the port that is taken and a ``--port-offset`` (or ``--port``) that is free now,
rather than dying in a child with ``Address already in use``.
"""

from __future__ import annotations

import argparse
import socket
from dataclasses import dataclass

from mavlink_fleet import contract

PORT_MIN, PORT_MAX = 1, 65535
PORTS_TEXT = f"an integer in {PORT_MIN}-{PORT_MAX}"
MAX_UAVS = 64  # the world's limit (WorldConfig): --port-offset leaves room for this many
OFFSET_STEP = 100  # a suggested --port-offset is the first free one of current + k * this


def _int(text: str, allowed: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port: a port is {allowed}") from None


def port_number(text: str) -> int:
    """argparse type of a port that must be given (``sitl --port``): 1-65535."""
    value = _int(text, PORTS_TEXT)
    if not PORT_MIN <= value <= PORT_MAX:
        raise argparse.ArgumentTypeError(f"{value} is not a port: a port is {PORTS_TEXT}")
    return value


def web_port_number(text: str) -> int:
    """argparse type of a web server's port (``web|replay --port``): 1-65535, or 0 for any
    free port."""
    allowed = f"{PORTS_TEXT}, or 0 for any free port"
    value = _int(text, allowed)
    if not (value == 0 or PORT_MIN <= value <= PORT_MAX):
        raise argparse.ArgumentTypeError(f"{value} is not a port: a port is {allowed}")
    return value


def offset_range() -> tuple[int, int]:
    """The --port-offset values that keep every port of a MAX_UAVS fleet in 1-65535."""
    ports = contract.Ports().all(MAX_UAVS)
    return PORT_MIN - min(ports), PORT_MAX - max(ports)


def port_offset(text: str) -> int:
    """argparse type of ``--port-offset``: an integer that keeps every shifted port a port."""
    lo, hi = offset_range()
    ports = contract.Ports().all(MAX_UAVS)
    allowed = (f"an integer in [{lo}, {hi}] (the fleet's ports, {min(ports)}-{max(ports)} "
               f"for up to {MAX_UAVS} UAVs, shifted, must stay in {PORT_MIN}-{PORT_MAX})")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {allowed}") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"{value} is out of range: it must be {allowed}")
    return value


def host_port(text: str) -> str:
    """argparse type of a HOST:PORT address, with PORT in 1-65535; the text is kept as given
    (``contract.parse_addr`` reads it where it is used)."""
    try:
        contract.parse_addr(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


# -- the host's ports ----------------------------------------------------------------------------
def bind_error(port: int, *, host: str = contract.HOST, tcp: bool = False) -> OSError | None:
    """Why (host, port) cannot be bound now (UDP, or a TCP listener), or None if it can. The
    socket is closed at once; TCP with SO_REUSEADDR, as servers bind, so that a port in
    TIME_WAIT counts as free."""
    kind = socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, kind) as sock:
        if tcp:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            return exc
    return None


def fleet_udp_ports(ports: contract.Ports, n_uavs: int, *, web: bool,
                    standin: bool) -> dict[int, str]:
    """{port: who binds it} of a SITL fleet on this host."""
    out = {ports.physics: "the physics", ports.gcs: "the ground station"}
    out |= {ports.onboard(i): f"onboard {i}" for i in range(1, n_uavs + 1)}
    if web:
        out[ports.web] = "the web view's MAVLink listener"
    if standin:
        out |= {ports.standin(i): f"stand-in autopilot {i}" for i in range(1, n_uavs + 1)}
    return out


def free_offset(n_uavs: int, current: int, *, host: str = contract.HOST) -> int | None:
    """The first of current + k * OFFSET_STEP (k = 1, 2, ...) whose every port (``Ports.all``,
    those it only sends to as well) is free now; None if there is none in range."""
    hi = offset_range()[1]
    for offset in range(current + OFFSET_STEP, hi + 1, OFFSET_STEP):
        if all(bind_error(p, host=host) is None
               for p in contract.Ports.shifted(offset).all(n_uavs)):
            return offset
    return None


def free_tcp_port(port: int, *, host: str = contract.HOST, tries: int = 100) -> int | None:
    """The first TCP port after ``port`` that can be listened on now, None in ``tries``."""
    for p in range(port + 1, min(PORT_MAX, port + tries) + 1):
        if bind_error(p, host=host, tcp=True) is None:
            return p
    return None


class PortInUse(ValueError):
    """A port the fleet needs is taken; the message names it and what to give instead."""


@dataclass(frozen=True)
class FleetPorts:
    """What a SITL fleet binds: its MAVLink ports (``--port-offset``), the web page's TCP port
    (``--port``; None: --no-web), whether the physics runs stand-in autopilots."""

    offset: int
    n_uavs: int
    web_port: int | None
    standin: bool = False
    host: str = contract.HOST

    def check(self) -> None:
        """PortInUse naming the first port that cannot be bound, and a free alternative."""
        ports = contract.Ports.shifted(self.offset)
        udp = fleet_udp_ports(ports, self.n_uavs, web=self.web_port is not None,
                              standin=self.standin)
        for port, who in udp.items():
            if (err := bind_error(port, host=self.host)) is not None:
                raise PortInUse(self._udp_text(port, who, err))
        if self.web_port is not None and (
                err := bind_error(self.web_port, host=self.host, tcp=True)) is not None:
            raise PortInUse(self._tcp_text(err))

    def _udp_text(self, port: int, who: str, err: OSError) -> str:
        other = free_offset(self.n_uavs, self.offset, host=self.host)
        fix = (f"give this fleet --port-offset {other} (every port of it is free now)"
               if other is not None else "give this fleet another --port-offset")
        return (f"UDP port {port} on {self.host} ({who}, --port-offset {self.offset}) is taken: "
                f"{err.strerror}. Is another fleet running on this host? Stop it, or {fix}")

    def _tcp_text(self, err: OSError) -> str:
        other = free_tcp_port(self.web_port, host=self.host)
        fix = f"--port {other} (free now)" if other is not None else "another --port"
        return (f"TCP port {self.web_port} on {self.host} (the web view, --port) is taken: "
                f"{err.strerror}. Is another web view running? Give {fix}, or --no-web")
