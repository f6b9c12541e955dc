"""When a mission is over, the same rule for the in-process runner and the ground station.

At each outer sample k (time t, payload planar position p) the judge says whether to go on:
- finished: the reference has reached its end (goal / end of the trajectory) and the payload is
  within the goal radius, or the settle time after the reference's end has passed;
- stalled: the payload reference has stopped approaching the goal while not at it (a local
  minimum of the planner between zones), over the completion's stall window;
- time limit.
"""

from __future__ import annotations

import numpy as np

from groundstation.progress import ProgressMonitor
from slungload.mission import Mission


class MissionJudge:
    def __init__(self, mission: Mission, source) -> None:
        self.mission = mission
        self.source = source
        self._monitor = None
        self._done_since: float | None = None
        self.finished = False
        self.stall_reason: str | None = None
        self.retarget()

    def retarget(self) -> None:
        """The source's goal changed (a return to launch): progress is judged towards it
        from now on, and its end is awaited afresh."""
        c, planner = self.mission.completion, self.mission.planner
        if planner is not None:
            self._monitor = ProgressMonitor(self.source.goal_ne_m, window_s=c.stall_window_s,
                                            min_progress_m=c.stall_min_progress_m,
                                            goal_radius_m=planner.goal_radius_m)
        self._done_since = None

    def over(self, k: int, t: float, payload_ne_m: np.ndarray) -> bool:
        """True when the mission ends at this outer sample (see the module docstring)."""
        if self._monitor is not None:
            report = self._monitor.update(t, self.source.at(k).load_ne_m)
            if report.stalled:
                self.stall_reason = (f"planner stalled in a local minimum at "
                                     f"t={report.stalled_since_s:.1f} s, "
                                     f"{report.distance_to_goal_m:.1f} m from the goal")
                return True
        if self.source.reference_done(k):
            self._done_since = t if self._done_since is None else self._done_since
            dist = float(np.linalg.norm(payload_ne_m - self.source.goal_ne_m))
            if dist <= self.mission.completion.goal_radius_m or t - self._done_since >= self.mission.completion.settle_s:
                self.finished = True
                return True
        return t >= self.mission.completion.time_limit_s - 1e-9
