"""The onboard N-long way-point buffer of the receding scheme (paper, section 4).

Every Delta t the ground station sends the one new way-point for t + (N-1) Delta t, stamped with
its target time. The buffer keeps way-points by their step index k = round(time / Delta t), so a
late packet fills its own slot, a duplicate replaces nothing, and one older than the buffer's
start is dropped (counted). A slot that never arrived is filled by holding the last known
way-point before it (the vehicle then brakes toward it rather than guessing a path).
"""

from __future__ import annotations

import math

import numpy as np


class WaypointBuffer:
    """Way-points (planar NE, metres) keyed by their target step."""

    def __init__(self, horizon: int, dt_s: float) -> None:
        if horizon < 2:
            raise ValueError(f"horizon = {horizon} is out of range [2, inf)")
        self.horizon = horizon
        self.dt_s = dt_s
        self._points: dict[int, np.ndarray] = {}
        self._start = 0
        self.stale = 0
        self.duplicates = 0
        self.missing = 0

    def step_of(self, time_s: float) -> int:
        return int(math.floor(time_s / self.dt_s + 0.5))

    def put(self, time_s: float, ne_m: np.ndarray) -> bool:
        """Store a way-point for target time time_s; False if it was stale or a duplicate."""
        k = self.step_of(time_s)
        point = np.asarray(ne_m, dtype=float).reshape(2)
        if not np.all(np.isfinite(point)):
            self.stale += 1
            return False
        if k < self._start:
            self.stale += 1
            return False
        if k in self._points:
            self.duplicates += 1
            return False
        self._points[k] = point.copy()
        return True

    def fill(self, start_time_s: float, points_ne_m: np.ndarray) -> None:
        """Preload consecutive way-points from start_time_s (the first N-1 of a mission)."""
        k0 = self.step_of(start_time_s)
        for j, p in enumerate(np.asarray(points_ne_m, dtype=float)):
            self._points.setdefault(k0 + j, p.copy())

    def clear(self) -> None:
        """Forget every way-point (a paused mission goes on under a new clock)."""
        self._points.clear()
        self._start = 0

    @property
    def first_time_s(self) -> float:
        """Target time of the earliest way-point held."""
        return min(self._points) * self.dt_s

    def has(self, step: int) -> bool:
        return step in self._points

    @property
    def empty(self) -> bool:
        return not self._points

    def window(self, time_s: float) -> np.ndarray:
        """The N way-points for time_s, time_s + dt, ... (N, 2). A slot that has not arrived
        holds the newest way-point before it (counted in ``missing``); the buffer forgets the
        way-points before time_s but the newest of them, which is held if nothing newer came."""
        k0 = self.step_of(time_s)
        self._start = k0
        if not self._points:
            raise LookupError("the way-point buffer is empty (no way-point ever arrived)")
        old = [k for k in self._points if k < k0]
        keep = max(old) if old and not any(k >= k0 for k in self._points) else None
        for k in old:
            if k != keep:
                del self._points[k]
        out = np.empty((self.horizon, 2))
        newest_before = max((k for k in self._points if k <= k0), default=None)
        last = self._points[newest_before if newest_before is not None else min(self._points)]
        for j in range(self.horizon):
            p = self._points.get(k0 + j)
            if p is None:
                self.missing += 1
                p = last
            out[j] = p
            last = p
        return out
