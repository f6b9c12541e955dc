"""Where the payload's way-points come from: the planner (11)-(12), or a given trajectory.

Both give the way-point of index k (target time k Delta t) as (payload NE, l) and the per-UAV
way-points by (9)/(10). The ground station streams index k + N - 1 at time k Delta t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.formation import FormationParams
from groundstation.planner import ReferencePlanner
from groundstation.trajectory import CircleTrajectory


@dataclass(frozen=True)
class Waypoint:
    """Way-point of index k: the payload's planar target and every UAV's, at time k Delta t."""

    index: int
    time_s: float
    load_ne_m: np.ndarray  # (2,)
    l_m: float
    uav_ne_m: np.ndarray  # (M, 2)
    held: bool = False  # the planner could not solve this step and held the previous one


class PlannerSource:
    """Way-points from the receding-horizon planner: deterministic, from its own history."""

    def __init__(self, planner: ReferencePlanner) -> None:
        self.planner = planner
        self.dt_s = planner.params.dt_s
        self._points = [self._wrap(s) for s in planner.initial_buffer()]

    @staticmethod
    def _wrap(step) -> Waypoint:
        return Waypoint(step.index, step.time_s, np.asarray(step.load_ne_m), float(step.l_m),
                        np.asarray(step.uav_ne_m), step.status == "held")

    def initial(self) -> list[Waypoint]:
        return list(self._points)

    def next(self) -> Waypoint:
        """Plan the next index (one call per Delta t)."""
        wp = self._wrap(self.planner.step())
        self._points.append(wp)
        return wp

    def at(self, index: int) -> Waypoint:
        return self._points[min(index, len(self._points) - 1)]

    can_retarget = True  # a new goal mid-flight (a return to launch): planned around the zones

    def restart_at(self, index: int, load_ne_m: np.ndarray, l_m: float,
                   goal_ne_m: np.ndarray | None = None) -> None:
        """From index on, at rest at load_ne_m for N - 1 way-points, then planned on from
        there (``ReferencePlanner.restart_at``), to ``goal_ne_m`` if given; the next
        ``next()`` is index + N - 1."""
        self.planner.restart_at(index, load_ne_m, start_l_m=l_m, goal_ne_m=goal_ne_m)
        n = self.planner.params.horizon_n
        self._points = self._points[:index] + [self._wrap(st) for st in
                                               self.planner.waypoints[index:index + n - 1]]

    @property
    def goal_ne_m(self) -> np.ndarray:
        return self.planner.goal_ne_m

    def reference_done(self, index: int) -> bool:
        """The reference for this index has reached the goal."""
        wp = self.at(index)
        return bool(np.linalg.norm(wp.load_ne_m - self.goal_ne_m)
                    <= self.planner.params.goal_radius_m)

    @property
    def held_steps(self) -> int:
        return self.planner.held_steps


class TrajectorySource:
    """Way-points sampled from a given payload trajectory, formation at fixed l."""

    def __init__(self, trajectory: CircleTrajectory, formation: FormationParams, *,
                 dt_s: float, horizon_n: int) -> None:
        self.trajectory = trajectory
        self.formation = formation
        self.dt_s = dt_s
        self.horizon_n = horizon_n
        self._next = horizon_n - 1
        self.held_steps = 0

    def _make(self, k: int) -> Waypoint:
        load = self.trajectory.position_ne_m(k * self.dt_s)
        l_m = self.trajectory.l_m
        return Waypoint(k, k * self.dt_s, load, l_m, self.formation.uav_waypoints_ne(load, l_m))

    def initial(self) -> list[Waypoint]:
        return [self._make(k) for k in range(self.horizon_n - 1)]

    def next(self) -> Waypoint:
        wp = self._make(self._next)
        self._next += 1
        return wp

    def at(self, index: int) -> Waypoint:
        return self._make(index)

    can_retarget = False  # a given path in time: no other goal

    def restart_at(self, index: int, load_ne_m: np.ndarray, l_m: float,
                   goal_ne_m: np.ndarray | None = None) -> None:
        """A trajectory is a function of time: it goes on where it is at index (no rest);
        the next ``next()`` is index + N - 1. It has no other goal (``goal_ne_m`` must be
        None)."""
        if goal_ne_m is not None:
            raise ValueError("a trajectory mission has no planner to take a new goal")
        self._next = index + self.horizon_n - 1

    @property
    def goal_ne_m(self) -> np.ndarray:
        return self.trajectory.end_ne_m

    def reference_done(self, index: int) -> bool:
        return index * self.dt_s >= self.trajectory.duration_s
