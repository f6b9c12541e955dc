"""The reference planner's parameters (11)-(12), apart from the planner itself so that a mission
file can be read without the solvers (cvxpy, Clarabel): see groundstation.planner."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.validation import check_int, check_number, check_vector
from groundstation.obstacles import PAPER_EPSILON_POSITION_EXTENT_M

PAPER_X_POSITION_BOUNDS_M = (0.0, 110.0)
"""Position bounds of the paper's onboard state set X, per axis (north and east)."""

_PAPER_REGION_LO = PAPER_X_POSITION_BOUNDS_M[0] + PAPER_EPSILON_POSITION_EXTENT_M
_PAPER_REGION_HI = PAPER_X_POSITION_BOUNDS_M[1] - PAPER_EPSILON_POSITION_EXTENT_M


def frozen_ne(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """A read-only (2,) [north, east] array of finite numbers; else a ValueError naming
    ``planner.<name>``."""
    flat = np.ravel(value) if isinstance(value, np.ndarray) else value
    arr = np.array(check_vector(f"planner.{name}", flat, 2), dtype=float)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, kw_only=True, eq=False)
class PlannerParams:
    """Parameters of (11)-(12), validated on construction (paper Section 6 defaults).

    Fields:
        goal_ne_m: z_goal, the payload's goal [north, east] in metres.
        dt_s: Delta t, the planner's sampling time.
        horizon_n: N, the onboard MPC horizon; each step plans index t + N - 1.
        cruise_speed_m_s: V_cruise; the cruise disc (12a) has radius dt_s * cruise_speed_m_s.
            The paper leaves it open.
        gamma: weight of the step length in (11).
        t_weight: T = t_weight * I_2, weight of the distance to the goal; T > gamma I > 0.
        beta: trade-off of (11) between reaching the goal and keeping l at l_max, 0 < beta < 1.
        region_lo_ne_m, region_hi_ne_m: the box Z of (12b) for every UAV way-point, the position
            part of the onboard X_hat = X (-) epsilon. Default: the paper's X = [0, 110]^2 m shrunk
            by epsilon's position half-width of 0.41 m.
        n_edges: r, edges of each no-fly-zone polytope.
        goal_radius_m: the reference has arrived when its payload way-point is this close to
            the goal (used by `ReferencePlanner.at_goal` and `plan_path`).

    Smoothness (not in the paper; ``math.inf`` for both gives the paper's (12a) and (12c)):
        max_accel_m_s2: the cruise disc's radius is Delta t * min(V_cruise, v_prev + a Delta t,
            sqrt(2 a d_goal)), v_prev the speed of the last step and d_goal the distance of the
            previous way-point to the goal: the payload reference speeds up from rest and brakes
            into the goal at most at a, instead of jumping to V_cruise and stopping dead (the
            UAVs' tilt follows these accelerations).
        l_rate_max_m_s: |l(t+N-1) - l(t+N-2)| <= Delta t * l_rate_max_m_s (the formation grows
            or shrinks at most at this rate; the paper lets l jump across [l_min, l_max]).

    Escape from local minima (not in the paper; see the module docstring). False gives the
    paper's planner exactly.
        escape_local_minima: switch the escape on.
        escape_window_s, escape_min_progress_m: a stall is less than escape_min_progress_m of
            progress toward the goal over escape_window_s of way-points.
    """

    goal_ne_m: NDArray[np.float64]
    dt_s: float = 0.5
    horizon_n: int = 10
    cruise_speed_m_s: float = 2.0
    gamma: float = 1.0
    t_weight: float = 10.0
    beta: float = 1e-3
    region_lo_ne_m: NDArray[np.float64] = field(
        default_factory=lambda: np.array([_PAPER_REGION_LO, _PAPER_REGION_LO])
    )
    region_hi_ne_m: NDArray[np.float64] = field(
        default_factory=lambda: np.array([_PAPER_REGION_HI, _PAPER_REGION_HI])
    )
    n_edges: int = 16
    goal_radius_m: float = 0.1
    escape_local_minima: bool = True
    escape_window_s: float = 2.0
    escape_min_progress_m: float = 0.05
    max_accel_m_s2: float = 1.0
    l_rate_max_m_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("goal_ne_m", "region_lo_ne_m", "region_hi_ne_m"):
            object.__setattr__(self, name, frozen_ne(name, getattr(self, name)))
        positive = ("dt_s", "cruise_speed_m_s", "gamma", "goal_radius_m", "escape_window_s",
                    "t_weight")
        for name in positive:
            check_number(f"planner.{name}", getattr(self, name), 0.0, math.inf, lo_open=True)
        check_number("planner.escape_min_progress_m", self.escape_min_progress_m, 0.0)
        for name in ("max_accel_m_s2", "l_rate_max_m_s"):  # inf: off (the paper's constraint)
            value = getattr(self, name)
            if value != math.inf:
                check_number(f"planner.{name}", value, 0.0, math.inf, lo_open=True)
        check_number("planner.beta", self.beta, 0.0, 1.0, lo_open=True, hi_open=True)
        full_speed_progress = self.escape_window_s * self.cruise_speed_m_s
        if not self.escape_min_progress_m < full_speed_progress:
            raise ValueError(
                f"planner.escape_min_progress_m = {self.escape_min_progress_m!r} must be < "
                f"escape_window_s * cruise_speed_m_s = {full_speed_progress:.6g} (else every "
                "window is a stall)"
            )
        if not self.t_weight > self.gamma:
            raise ValueError(
                f"planner.t_weight = {self.t_weight!r} must be > planner.gamma = {self.gamma!r} "
                "(T > gamma I > 0)"
            )
        check_int("planner.horizon_n", self.horizon_n, 1, 10_000)
        check_int("planner.n_edges", self.n_edges, 3, 1_000)
        if not np.all(self.region_lo_ne_m < self.region_hi_ne_m):
            raise ValueError(
                f"planner.region_lo_ne_m = {self.region_lo_ne_m.tolist()} must be < "
                f"planner.region_hi_ne_m = {self.region_hi_ne_m.tolist()} on both axes"
            )

    @property
    def cruise_step_m(self) -> float:
        """d_cruise = Delta t V_cruise, the radius of the cruise disc (12a)."""
        return self.dt_s * self.cruise_speed_m_s


