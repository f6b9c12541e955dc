"""Field validation shared by every config dataclass: one message format for every bad value.

Each check raises ``ValueError`` naming the field, its value and the allowed range, e.g.
``vehicle.mass_kg = -1.0 is out of range (0, inf)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def check_range(
    name: str,
    value: float,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Refuse a non-finite value, or one outside [lo, hi] (open ends where asked)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    left = "(" if lo_open or lo == -math.inf else "["
    right = ")" if hi_open or hi == math.inf else "]"
    allowed = f"{left}{lo:g}, {hi:g}{right}"
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r} is not finite; allowed range {allowed}")
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        raise ValueError(f"{name} = {value!r} is out of range {allowed}")


def check_positive(name: str, value: float) -> None:
    check_range(name, value, 0.0, math.inf, lo_open=True)


def check_vector(name: str, value: Sequence[float], length: int) -> None:
    """Refuse a value that is not a finite vector of ``length`` numbers."""
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a vector of {length} numbers") from None
    if len(items) != length:
        raise ValueError(f"{name} = {value!r} must have {length} components, not {len(items)}")
    for k, v in enumerate(items):
        if not math.isfinite(v):
            raise ValueError(f"{name}[{k}] = {v!r} is not finite")
