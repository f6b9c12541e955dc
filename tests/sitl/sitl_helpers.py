"""Helpers of the SITL tests: a free port offset, and waits on a condition with a deadline."""

from __future__ import annotations

import json
import os
from pathlib import Path

from mavlink_fleet import transport


def free_offset(n_uavs: int = 4, lo: int = 100, hi: int = 400) -> int:
    """A ``--port-offset`` whose every UDP port of a fleet of ``n_uavs`` is free on 127.0.0.1
    right now, so that a test fleet does not meet another test run's fleet on this host."""
    return transport.free_port_offset(n_uavs, lo, hi)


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
