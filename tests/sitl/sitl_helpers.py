"""Helpers of the SITL tests: a free port offset, and waits on a condition with a deadline."""

from __future__ import annotations

import json
import os
import random
import socket
import time
from pathlib import Path

from mavlink_fleet import contract


def free_offset(n_uavs: int = 4, lo: int = 100, hi: int = 400) -> int:
    """A ``--port-offset`` whose every UDP port of a fleet of ``n_uavs`` (mavlink_fleet.contract:
    physics, ground station, onboards, the forward and web ports, the stand-in autopilots) is
    free on 127.0.0.1 right now, so that a test fleet does not meet another test run's fleet
    on this (shared) host."""
    offsets = list(range(lo, hi))
    random.shuffle(offsets)
    for off in offsets:
        ports = contract.Ports.shifted(off).all(n_uavs)
        socks = []
        try:
            for port in ports:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return off
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port offset")


def wait_until(condition, timeout_s: float, what, *, poll_s: float = 0.1):
    """Poll ``condition()`` until it returns something truthy (returned) or ``timeout_s``
    passes: AssertionError saying ``what`` (a text, or a function giving it then)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if result := condition():
            return result
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what() if callable(what) else what} (waited {timeout_s} s)")
        time.sleep(poll_s)


def events(run_dir: Path) -> list[dict]:
    """The ground station's event log of a run so far (events.jsonl; whole lines only)."""
    path = Path(run_dir) / "events.jsonl"
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue  # the last line, half written
    return out


def alive(pid: int) -> bool:
    """The process exists and is not a zombie (exited, not yet reaped by its parent)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # after "pid (comm)"
    except OSError:
        return False
