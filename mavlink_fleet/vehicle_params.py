"""The parameters a ground station (QGroundControl, MAVSDK, MAVProxy) reads and sets on the
simulated vehicles, over the MAVLink parameter protocol (PARAM_REQUEST_LIST / _READ / _SET,
answered by PARAM_VALUE with index and count), all REAL32:

    system   name          what                                           range
    100.1    TURB_W20      Von Karman turbulence W20 (m/s)                0 .. 30
    i.1      FS_CMD_TMO    free-running: stale commands before the        0.02 .. 10
                           failsafe takes a UAV (s)
             FS_HOLD_S     the failsafe's hold before it descends (s)    0 .. 600
             FS_LAND_SPD   its descent speed (m/s)                        0.05 .. 3
             FS_LAND_ALT   the altitude it descends to (m)                0 .. 300

The FS_* parameters are the physics' failsafe (common.failsafe_params), one for the whole
fleet: setting one on any UAV sets it for every UAV (each then reports the new value). A set
outside the range, or of a name not in the table, is refused: the answer is PARAM_VALUE with the
value unchanged (as ArduPilot and PX4 answer a refused set) and the reason goes to the log.
No sockets, no I/O: ``ParamTable`` reads and writes through the getters and setters it is given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None  # None: read-only
    lo: float
    hi: float


class ParamTable:
    """One system's parameters in a fixed order (their index in PARAM_VALUE)."""

    def __init__(self, params: list[Param]) -> None:
        self.params = list(params)
        self._by_name = {p.name: p for p in self.params}

    def __len__(self) -> int:
        return len(self.params)

    def find(self, name: str | None, index: int | None) -> tuple[int, Param] | None:
        """The parameter asked for by name (if given, non-empty) or else by index."""
        if name:
            p = self._by_name.get(name)
            return None if p is None else (self.params.index(p), p)
        if index is not None and 0 <= index < len(self.params):
            return index, self.params[index]
        return None

    def set(self, name: str, value: float) -> tuple[int, Param] | str:
        """Set ``name`` to ``value``: (index, param) when done, else why not (a sentence)."""
        found = self.find(name, None)
        if found is None:
            return f"no parameter {name!r} (known: {', '.join(self._by_name)})"
        k, p = found
        if p.set is None:
            return f"{name} is read-only"
        if not (isinstance(value, int | float) and math.isfinite(value)
                and p.lo <= value <= p.hi):
            return f"{name} = {value!r} is out of range [{p.lo:g}, {p.hi:g}]"
        try:
            p.set(float(value))
        except ValueError as exc:
            return f"{name} = {value!r}: {exc}"
        return k, p


def param_name(raw) -> str | None:
    """A PARAM_* message's param_id as str (up to its first NUL), None when it is no text."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    if not isinstance(raw, str):
        return None
    name = raw.split("\x00", 1)[0]
    return name if name.isprintable() and len(name) <= 16 else None
