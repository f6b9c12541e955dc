"""The run's event log: one JSON object a line (``events.jsonl`` in the run folder), appended
and flushed as each event happens, so that a crash loses none and a launcher can follow it.

Each line has ``event`` (a name), ``wall_unix_s`` (the host's clock, s since the epoch) and
``sim_s`` (simulation time, s, or null before the clock runs), plus the event's own fields:

    process_state  process ("physics", "onboard 3"), state ("boot", "standby", "active")
    waiting        for: what the mission start still waits for (list of process names)
    fleet_ready    n_uavs; every process compiled and bound
    first_waypoint time_s: the mission clock's way-point 0 (simulation time)
    progress       t_s (mission time), goal_distance_m, e_m (E now, (27)), speed (sim s per
                   wall s since the last progress line)
    mission_over   completed, reason (null when completed), t_s

and the launcher's (``slungload sitl``, appended to the same file):

    process_exit   process, pid, exit_code (or null), signal ("SIGKILL", or null), text
                   ("killed by SIGKILL"), last_lines (its log's), t_s (mission time, or null):
                   a process that died unexpectedly
    interrupted    by, t_s: the launcher was stopped by a signal
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path


def _clean(value):
    """JSON-safe: NaN/inf as null, numpy scalars as Python numbers."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return _clean(value.item())
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class EventLog:
    """Appends events to ``path`` (None: events are only kept in ``events``)."""

    def __init__(self, path: Path | None, *, clock=time.time) -> None:
        self.path = None if path is None else Path(path)
        self._clock = clock
        self._f = None if self.path is None else open(self.path, "a")  # noqa: SIM115
        self.events: list[dict] = []

    def write(self, event: str, *, sim_s: float | None = None, **fields) -> dict:
        doc = {"event": event, "wall_unix_s": round(self._clock(), 3),
               "sim_s": None if sim_s is None else _clean(round(float(sim_s), 3))}
        doc.update({k: _clean(v) for k, v in fields.items()})
        self.events.append(doc)
        if self._f is not None:
            self._f.write(json.dumps(doc) + "\n")
            self._f.flush()
        return doc

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


class EventTail:
    """Follows an event log another process appends to: ``new()`` gives the events written
    since the last call (whole lines only; a half-written last line waits for its end)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._offset = 0
        self._partial = b""

    def new(self) -> Iterator[dict]:
        try:
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                data = f.read()
        except OSError:
            return
        self._offset += len(data)
        data = self._partial + data
        *lines, self._partial = data.split(b"\n")
        for line in lines:
            try:
                yield json.loads(line)
            except ValueError:
                continue  # not ours to crash on: a line that is not an event is skipped


def names_text(names: list[str]) -> str:
    """Process names in few words: ["physics", "onboard 1", "onboard 2", "onboard 3",
    "onboard 7"] -> "physics, onboards 1-3, 7"."""
    ids = sorted(int(n.split()[1]) for n in names if n.startswith("onboard "))
    others = [n for n in names if not n.startswith("onboard ")]
    runs: list[str] = []
    for i in ids:
        if runs and runs[-1][1] == i - 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs]
    if parts:
        others.append(("onboard " if len(ids) == 1 else "onboards ") + ", ".join(parts))
    return ", ".join(others)
