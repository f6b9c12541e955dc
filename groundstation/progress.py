"""Progress of the payload reference toward its goal: detection of a stall (a local minimum).

The reference planner is a one-step greedy descent on (11): next to a no-fly zone it can settle in
a point where the cost cannot decrease any more although the goal is not reached (between two
zones, or in the notch that the formation's UAVs make around one zone). `ProgressMonitor` watches
the distance of the payload way-points to the goal over a sliding time window: if it fell by less
than `min_progress_m` over the last `window_s` while the reference is farther than
`goal_radius_m` from the goal, the reference is stalled. The stall started at the beginning of the
window in which it was first seen; the mission runner reports it as "planner stalled in a local
minimum at t=..s". No I/O; the same code runs in-process and in the ground-station process.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.validation import check_number, check_vector


@dataclass(frozen=True)
class ProgressReport:
    """The monitor's verdict after one way-point.

    Fields:
        time_s: time of the way-point.
        distance_to_goal_m: its distance to the goal.
        stalled: no progress over the last window, and not at the goal.
        stalled_since_s: start of the current stall (None when not stalled).
        first_stall_s: start of the first stall seen so far (None if none yet); it stays set after
            the reference moves again, so a stall that cleared is still on record.
    """

    time_s: float
    distance_to_goal_m: float
    stalled: bool
    stalled_since_s: float | None
    first_stall_s: float | None


class ProgressMonitor:
    """Sliding-window stall detector on the distance of way-points to the goal.

    Args:
        goal_ne_m: the goal [north, east] in metres.
        window_s: length of the window, in seconds of way-point time (> 0).
        min_progress_m: the distance to the goal must fall by at least this much per window
            (>= 0).
        goal_radius_m: within this distance of the goal the reference is at the goal, never
            stalled (>= 0).
    """

    def __init__(
        self,
        goal_ne_m: ArrayLike,
        *,
        window_s: float,
        min_progress_m: float,
        goal_radius_m: float,
    ) -> None:
        flat = np.ravel(goal_ne_m) if isinstance(goal_ne_m, np.ndarray) else goal_ne_m
        goal = np.array(check_vector("progress.goal_ne_m", flat, 2), dtype=float)
        check_number("progress.window_s", window_s, 0.0, math.inf, lo_open=True)
        check_number("progress.min_progress_m", min_progress_m, 0.0)
        check_number("progress.goal_radius_m", goal_radius_m, 0.0)
        self.goal_ne_m = goal
        self.window_s = float(window_s)
        self.min_progress_m = float(min_progress_m)
        self.goal_radius_m = float(goal_radius_m)
        self.reset()

    def reset(self) -> None:
        """Forget the history (e.g. after the reference was moved on purpose)."""
        self._history: deque[tuple[float, float]] = deque()
        self._stalled_since: float | None = None
        self._first_stall: float | None = None

    def update(self, time_s: float, load_ne_m: ArrayLike) -> ProgressReport:
        """Add the way-point for time_s (non-decreasing) and return the verdict."""
        distance = float(np.linalg.norm(np.asarray(load_ne_m, dtype=float) - self.goal_ne_m))
        if self._history and time_s < self._history[-1][0]:
            raise ValueError(
                f"progress: time_s = {time_s!r} is before the previous way-point's "
                f"{self._history[-1][0]!r}"
            )
        self._history.append((float(time_s), distance))
        # Keep the newest sample at least window_s old: the window's reference point.
        while len(self._history) >= 2 and self._history[1][0] <= time_s - self.window_s:
            self._history.popleft()
        t_ref, d_ref = self._history[0]
        full_window = t_ref <= time_s - self.window_s
        stalled = (
            full_window and distance > self.goal_radius_m and d_ref - distance < self.min_progress_m
        )
        if stalled:
            if self._stalled_since is None:
                self._stalled_since = t_ref
            if self._first_stall is None:
                self._first_stall = self._stalled_since
        else:
            self._stalled_since = None
        return ProgressReport(
            float(time_s), distance, stalled, self._stalled_since, self._first_stall
        )


def find_stall(
    times_s: Sequence[float] | np.ndarray,
    load_ne_m: ArrayLike,
    goal_ne_m: ArrayLike,
    *,
    window_s: float,
    min_progress_m: float,
    goal_radius_m: float,
) -> ProgressReport:
    """Run a ProgressMonitor over a whole reference path (K,) times and (K, 2) way-points.

    Returns the report after the last way-point; its first_stall_s tells whether, and from when,
    the path ever stalled.
    """
    monitor = ProgressMonitor(
        goal_ne_m, window_s=window_s, min_progress_m=min_progress_m, goal_radius_m=goal_radius_m
    )
    points = np.asarray(load_ne_m, dtype=float).reshape(-1, 2)
    if len(points) != len(times_s) or len(points) == 0:
        raise ValueError(
            f"progress: {len(times_s)} times and {len(points)} way-points must match and be > 0"
        )
    reports = [monitor.update(float(t), z) for t, z in zip(times_s, points, strict=True)]
    return reports[-1]
