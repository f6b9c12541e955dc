"""How an outer step's MPC went, one code for the solver, the wire, the metrics and the view."""

from __future__ import annotations

import enum


class MpcStatus(enum.IntEnum):
    """The MPC step's outcome; the value is its code on the wire (NAMED_VALUE_FLOAT "mpc_stat")
    and in the run's series.

    OPTIMAL: (21)-(22) solved as stated. SOFT: only the softened problem (22) solved (a
    constraint violated at a penalty). FALLBACK: neither solved; the auxiliary law
    u = u~ + K (x - x~) was applied."""

    OPTIMAL = 0
    SOFT = 1
    FALLBACK = 2

    @classmethod
    def from_code(cls, code: float) -> MpcStatus | None:
        """The status of a wire code, or None for a number that is not one."""
        try:
            return cls(int(code)) if float(code).is_integer() else None
        except (ValueError, OverflowError):
            return None
