"""Given payload trajectories (no planner): the Klausen et al. 2015 circle (ref. [10]).

The payload moves on a circle of radius R, its speed rising smoothly from 0 to V_max, held,
then falling smoothly back to 0 (paper, section 6, Figure 6). The speed ramps are 1-cosine
(continuous acceleration), so the way-points are dynamically consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.validation import check_positive, check_range, check_vector


@dataclass(frozen=True)
class CircleTrajectory:
    """Payload on a circle: centre NE (m), radius (m), peak speed (m/s), ramp and cruise times."""

    centre_ne_m: tuple[float, float] = (50.0, 50.0)
    radius_m: float = 10.0
    max_speed_m_s: float = 3.0
    accelerate_s: float = 15.0
    cruise_s: float = 20.0
    decelerate_s: float = 15.0
    start_angle_rad: float = 0.0
    l_m: float = 4.0  # fixed UAV-payload planar distance of the formation

    def __post_init__(self) -> None:
        check_vector("trajectory.centre_ne_m", self.centre_ne_m, 2)
        check_positive("trajectory.radius_m", self.radius_m)
        check_range("trajectory.max_speed_m_s", self.max_speed_m_s, 0.0, 20.0, lo_open=True)
        check_range("trajectory.accelerate_s", self.accelerate_s, 0.5, 1e4)
        check_range("trajectory.cruise_s", self.cruise_s, 0.0, 1e4)
        check_range("trajectory.decelerate_s", self.decelerate_s, 0.5, 1e4)
        check_range("trajectory.start_angle_rad", self.start_angle_rad, -10.0, 10.0)
        check_positive("trajectory.l_m", self.l_m)

    @property
    def duration_s(self) -> float:
        return self.accelerate_s + self.cruise_s + self.decelerate_s

    def arc_length_m(self, t_s: float) -> float:
        """Distance travelled along the circle at time t_s (closed form of the speed profile)."""
        v, ta, tc, td = self.max_speed_m_s, self.accelerate_s, self.cruise_s, self.decelerate_s
        t = min(max(t_s, 0.0), self.duration_s)
        if t <= ta:  # v(t) = v/2 (1 - cos(pi t / ta))
            return 0.5 * v * (t - ta / math.pi * math.sin(math.pi * t / ta))
        s = 0.5 * v * ta
        if t <= ta + tc:
            return s + v * (t - ta)
        s += v * tc
        u = t - ta - tc  # v(u) = v/2 (1 + cos(pi u / td))
        return s + 0.5 * v * (u + td / math.pi * math.sin(math.pi * u / td))

    def position_ne_m(self, t_s: float) -> np.ndarray:
        ang = self.start_angle_rad + self.arc_length_m(t_s) / self.radius_m
        c = np.asarray(self.centre_ne_m, dtype=float)
        return c + self.radius_m * np.array([math.cos(ang), math.sin(ang)])

    @property
    def end_ne_m(self) -> np.ndarray:
        return self.position_ne_m(self.duration_s)
