"""Field validation shared by every config dataclass: one message format for every bad value.

Each check raises ``ValueError`` naming the field, its value and the allowed range, e.g.
``vehicle.mass_kg = -1.0 is out of range (0, inf)``; a bool is not a number (TOML's ``true``
where a number belongs is refused, not read as 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_BOOLS = (bool, np.bool_)


def shown(value: object) -> str:
    """A value as a message writes it: numpy's arrays and scalars as plain Python numbers and
    lists (``[nan, 10.0]``, not ``array([nan, 10.])`` or ``np.float64(nan)``), the rest as
    ``repr``."""
    return repr(_plain(value))


def _plain(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return type(value)(_plain(v) for v in value)
    return value


def allowed_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> str:
    """The interval as the messages write it: "[0, 10]", "(0, inf)"."""
    left = "(" if lo_open or lo == -math.inf else "["
    right = ")" if hi_open or hi == math.inf else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def check_number(
    name: str,
    value: object,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """The value as a float; refuse a bool, a non-number, a non-finite value, or one outside
    [lo, hi] (open ends where asked)."""
    allowed = allowed_range(lo, hi, lo_open=lo_open, hi_open=hi_open)
    if isinstance(value, _BOOLS):
        raise ValueError(f"{name} = {shown(value)} is not a number; allowed range {allowed}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {shown(value)} is not a number; allowed range {allowed}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {shown(value)} is not finite; allowed range {allowed}")
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        raise ValueError(f"{name} = {shown(value)} is out of range {allowed}")
    return v


def check_range(
    name: str,
    value: object,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """``check_number`` for a field that keeps its value as given."""
    check_number(name, value, lo, hi, lo_open=lo_open, hi_open=hi_open)


def check_positive(name: str, value: object) -> None:
    check_range(name, value, 0.0, math.inf, lo_open=True)


def check_int(name: str, value: object, lo: int, hi: int) -> int:
    """The value as an int in [lo, hi]; an integral float (10.0) is accepted, 10.5, NaN, a bool
    or a string are not."""
    if isinstance(value, _BOOLS) or not isinstance(value, int | np.integer):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} = {shown(value)} is not an integer in [{lo}, {hi}]")
    if value < lo or value > hi:
        raise ValueError(f"{name} = {shown(value)} is out of range [{lo}, {hi}]")
    return int(value)


def check_vector(
    name: str,
    value: Sequence[float] | object,
    length: int,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> tuple[float, ...]:
    """The value as a tuple of ``length`` finite numbers, each in [lo, hi]."""
    if isinstance(value, str | bytes):
        raise ValueError(f"{name} = {shown(value)} is not a vector of {length} numbers")
    try:
        items = list(value)  # type: ignore[call-overload]
    except TypeError:
        raise ValueError(f"{name} = {shown(value)} is not a vector of {length} numbers") from None
    if len(items) != length:
        raise ValueError(f"{name} = {shown(value)} must have {length} components, not {len(items)}")
    return tuple(check_number(f"{name}[{k}]", v, lo, hi, lo_open=lo_open, hi_open=hi_open)
                 for k, v in enumerate(items))
