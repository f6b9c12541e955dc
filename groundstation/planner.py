"""Reference planner of the ground station: the receding-horizon problem (11)-(12).

Every Delta t the planner computes one new payload way-point z_load and UAV-payload distance l for
the time index t + N - 1 (paper Section 4) by solving

    min  beta (gamma ||z_load - z_prev||^2 + ||z_load - z_goal||_T^2) + (1 - beta) (l - l_bar)^2   (11)
    s.t. ||z_load - z_prev|| <= Delta t V_cruise                        (12a, a second-order cone)
         lo <= z_load + l [cos alpha_i, sin alpha_i] <= hi, i = 1..M    (12b, Z is a box)
         l_min <= l <= l_max                                            (12c)
         n_ih . (z_load + l [cos alpha_i, sin alpha_i]) >= b_ih          (14)-(15), active edges

where z_prev is the previous payload way-point, l_bar = l_max, T = t_weight I_2, and (n_ih, b_ih)
is the active edge of zone h for UAV i, chosen from UAV i's previous way-point. The problem is
solved by Clarabel at every step. ``backend="direct"`` (default) writes Clarabel's data itself
(three variables z_load, l; the cost's P and q, the rows of (12b), (12c), (14) and the cone of
(12a)); ``backend="cvxpy"`` states the same problem once with cvxpy Parameters (DPP) and calls
``problem.solve``. Solving the same step, they agree to within Clarabel's default tolerance
(0.77 mm at worst over the paper mission, test_planner.py); the direct one takes 0.40 ms a step
(median) instead of 1.7 ms (``slungload bench control``, planner_step_ms).

The first N - 1 way-points are the start. The planner depends only on its own previous
way-points, never on the measured vehicle state, so the reference path is deterministic. A step
that is infeasible, or that the solver fails on, repeats the previous way-point and is counted in
`held_steps`; `step()` does not raise.

Escape from local minima (an addition to the paper, on by default, off with
`escape_local_minima=False`). (11)-(12) is a one-step greedy descent. Seen from the payload, a
zone is the union of M discs (one per UAV, around c_h - l u_i; `obstacles.payload_discs`), and
for M = 4 at alpha_i = i pi / 2 the union has notches facing the diagonals, where the greedy step
cannot lower the cost. The paper mission's start-goal line is the diagonal: the literal planner
(r = 16, both beta = 1e-3 and 1e-5) settles in the south-west notch of zone 1, at about
[36.5, 36.5] m, and never reaches the goal. With the escape on, when the payload way-points make
less than escape_min_progress_m of progress toward the goal over escape_window_s, and a zone lies
on the straight way to the goal, the planner detours around that zone's cluster (the zones whose
discs overlap it), like a tangent-bug: the z_goal Parameter of (11) is replaced by a point at the
goal's distance along the tangent ray that grazes the cluster on the side needing the smaller
turn from the goal's bearing, recomputed every step, until the straight way to the goal is clear
of the cluster. Only z_goal changes: every way-point still meets (12a)-(12c) and the active
half-planes. The side rule, not the weights, then decides which way round a cluster the payload
goes, and the formation still shrinks (beta) to pass where the discs leave a gap.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from common.validation import check_number
from groundstation.formation import FormationParams
from groundstation.obstacles import (
    NoFlyZone,
    ZonePolytope,
    active_half_planes,
    payload_discs,
    zone_polytopes,
)
from groundstation.planner_params import PlannerParams, frozen_ne
from groundstation.progress import ProgressMonitor

ACCEPT_TOLERANCE_M = 1e-6
"""A solver answer is used only if it meets every constraint of (12) to within this (metres)."""


@dataclass(frozen=True, eq=False)
class PlannerStep:
    """One planned way-point, for the time index `index` (time `index * dt_s`).

    Fields:
        index: way-point index k; the first N - 1 (k = 0..N-2) are the start.
        time_s: k * dt_s.
        load_ne_m: (2,) payload way-point z_load.
        l_m: planar UAV-payload distance l.
        uav_ne_m: (M, 2) UAV way-points by (9).
        status: "start" (initial buffer), "optimal" (solved) or "held" (infeasible or solver
            failure: the previous way-point repeated).
        solve_time_s: wall time of the step (parameter update and solve); 0 for "start".
        solver_status: cvxpy's status string, or the solver error, for diagnosis.
        escaping: the step was planned toward an escape point, not the goal.
    """

    index: int
    time_s: float
    load_ne_m: NDArray[np.float64]
    l_m: float
    uav_ne_m: NDArray[np.float64]
    status: Literal["start", "optimal", "held"]
    solve_time_s: float
    solver_status: str
    escaping: bool = False


@dataclass(frozen=True, eq=False)
class _Escape:
    """A detour around a cluster of no-fly zones: which zones (H,) and the side (+1: the
    detour turns to larger bearings than the goal's, clockwise on a north-up map; -1: smaller)."""

    zones: NDArray[np.bool_]
    side: int


def _blocks(
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Which discs (centres (..., 2), radii (...)) the segment start-end passes through."""
    seg = end - start
    s = np.clip((centres - start) @ seg / max(float(seg @ seg), 1e-12), 0.0, 1.0)
    closest = start + s[..., None] * seg
    return np.linalg.norm(centres - closest, axis=-1) < radii


def _cluster(
    seed: NDArray[np.bool_], centres: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Zones (H,) connected to the seed zones through overlapping discs (centres (H, M, 2))."""
    gap = np.linalg.norm(centres[:, :, None, None] - centres[None, None], axis=-1)
    touch = (gap < radii[:, :, None, None] + radii[None, None]).any(axis=(1, 3))
    cluster = seed.copy()
    while True:
        grown = cluster | touch[cluster].any(axis=0)
        if np.array_equal(grown, cluster):
            return cluster
        cluster = grown


def _angular_extent(
    at: NDArray[np.float64],
    goal_bearing: float,
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
) -> tuple[float, float]:
    """(lowest, highest) bearing relative to goal_bearing that the discs (P, 2), (P,) cover
    as seen from `at`, in radians."""
    rel = centres - at
    dist = np.linalg.norm(rel, axis=1)
    offset = (np.arctan2(rel[:, 1], rel[:, 0]) - goal_bearing + math.pi) % (2 * math.pi) - math.pi
    half = np.arcsin(np.clip(radii / np.maximum(dist, 1e-12), 0.0, 1.0))
    return float(np.min(offset - half)), float(np.max(offset + half))


PLANNER_BACKENDS = ("direct", "cvxpy")

# Clarabel's status names -> cvxpy's (the ones PlannerStep.solver_status reports)
_CLARABEL_STATUS = {
    "Solved": cp.OPTIMAL,
    "AlmostSolved": cp.OPTIMAL_INACCURATE,
    "PrimalInfeasible": cp.INFEASIBLE,
    "AlmostPrimalInfeasible": cp.INFEASIBLE_INACCURATE,
    "DualInfeasible": cp.UNBOUNDED,
    "AlmostDualInfeasible": cp.UNBOUNDED_INACCURATE,
}


@dataclass(frozen=True, eq=False)
class _StepData:
    """What one step of (11)-(12) depends on: z_prev (2,), l_prev, the cruise radius of (12a),
    z_goal (2,) of (11), and the active half-planes (14), rows i * H + h: normals (R, 2),
    n_ih . u_i (R,), offsets (R,)."""

    z_prev: NDArray[np.float64]
    l_prev: float
    step_radius: float
    goal: NDArray[np.float64]
    normals: NDArray[np.float64]
    normal_dot_dir: NDArray[np.float64]
    offsets: NDArray[np.float64]


class ReferencePlanner:
    """The receding-horizon reference planner (11)-(12) for one mission.

    Args:
        params: planner parameters (goal, weights, Z, ...).
        formation: formation geometry.
        zones: the no-fly zones.
        start_ne_m: the payload's start [north, east] in metres.
        start_l_m: the start UAV-payload distance; None means l_max.
        backend: "direct" (Clarabel's data written here) or "cvxpy" (the same problem stated
            with cvxpy Parameters); see the module docstring.
    """

    def __init__(
        self,
        params: PlannerParams,
        formation: FormationParams,
        zones: Sequence[NoFlyZone] = (),
        *,
        start_ne_m: ArrayLike,
        start_l_m: float | None = None,
        backend: str = "direct",
    ) -> None:
        if backend not in PLANNER_BACKENDS:
            raise ValueError(f"planner backend = {backend!r} is not one of {PLANNER_BACKENDS}")
        self.backend = backend
        self.params = params
        self.formation = formation
        self.zones = tuple(zones)
        self.polytopes: tuple[ZonePolytope, ...] = zone_polytopes(
            self.zones, formation, n_edges=params.n_edges
        )
        self._directions = formation.directions_ne
        if backend == "cvxpy":
            self._build_problem()
        else:
            self._build_direct()
        self.reset(start_ne_m, start_l_m=start_l_m)

    def _build_direct(self) -> None:
        """The parts of Clarabel's data (min 1/2 x'Px + q'x, A x + s = b, s in K, x = [z, l])
        that never change: P, the l part of q, the rows of (12b), (12c), the l-rate bound and
        the cone (12a), and the settings."""
        p, f = self.params, self.formation
        w_z, w_l = 2.0 * p.beta * (p.gamma + p.t_weight), 2.0 * (1.0 - p.beta)
        self._p_upper = sp.csc_matrix(np.diag([w_z, w_z, w_l]))
        self._q_l = -w_l * f.l_max_m
        rows, rhs = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], [f.l_max_m, -f.l_min_m]  # (12c)
        for u in self._directions:  # (12b): lo <= z + l u <= hi, as A x <= b rows
            for j in range(2):
                e = np.zeros(3)
                e[j], e[2] = 1.0, u[j]
                rows += [-e, e]
                rhs += [-p.region_lo_ne_m[j], p.region_hi_ne_m[j]]
        self._fixed_rows, self._fixed_rhs = np.array(rows), np.array(rhs)
        # |l - l_prev| <= dt l_rate_max (its right-hand side moves with l_prev)
        finite_rate = math.isfinite(p.l_rate_max_m_s)
        self._rate_rows = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])[:2 if finite_rate else 0]
        # (12a): s = (r, z_prev - z) in the second-order cone, i.e. ||z - z_prev|| <= r
        self._cone_rows = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        self._clarabel_settings = clarabel.DefaultSettings()
        self._clarabel_settings.verbose = False

    def _build_problem(self) -> None:
        p, f = self.params, self.formation
        n_rows = f.n_uavs * len(self.polytopes)
        self._z = cp.Variable(2, name="z_load")
        self._l = cp.Variable(name="l")
        self._z_prev = cp.Parameter(2, name="z_load_prev")
        self._goal = cp.Parameter(2, name="z_goal")
        self._step_radius = cp.Parameter(nonneg=True, name="step_radius",
                                         value=p.cruise_step_m)
        self._l_prev = cp.Parameter(name="l_prev", value=f.l_max_m)
        cost = p.beta * (
            p.gamma * cp.sum_squares(self._z - self._z_prev)
            + p.t_weight * cp.sum_squares(self._z - self._goal)
        ) + (1.0 - p.beta) * cp.square(self._l - f.l_max_m)
        constraints = [
            cp.norm(self._z - self._z_prev, 2) <= self._step_radius,  # (12a)
            self._l >= f.l_min_m,  # (12c)
            self._l <= f.l_max_m,
        ]
        if math.isfinite(p.l_rate_max_m_s):
            dl = p.dt_s * p.l_rate_max_m_s
            constraints += [self._l <= self._l_prev + dl, self._l >= self._l_prev - dl]
        for u in self._directions:  # (12b), UAV way-points by (10)
            z_uav = self._z + self._l * u
            constraints += [z_uav >= p.region_lo_ne_m, z_uav <= p.region_hi_ne_m]
        if n_rows:
            # Row i * H + h: n_ih . z_load + (n_ih . u_i) l >= b_ih, the active edge of zone h
            # for UAV i (14)-(15). (n_ih . u_i) is its own Parameter so the product with l is DPP.
            self._normals = cp.Parameter((n_rows, 2), name="edge_normals")
            self._normal_dot_dir = cp.Parameter(n_rows, name="edge_normals_dot_directions")
            self._offsets = cp.Parameter(n_rows, name="edge_offsets")
            constraints.append(
                self._normals @ self._z + cp.multiply(self._normal_dot_dir, self._l)
                >= self._offsets
            )
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def reset(
        self,
        start_ne_m: ArrayLike,
        *,
        start_l_m: float | None = None,
        goal_ne_m: ArrayLike | None = None,
    ) -> None:
        """Restart the receding horizon from a new start (and optionally a new goal).

        The problem is not rebuilt. Clears the way-point history, `held_steps` and any escape.
        """
        p = self.params
        start = frozen_ne("start_ne_m", start_ne_m)
        l0 = (self.formation.l_max_m if start_l_m is None
              else check_number("planner.start_l_m", start_l_m))
        self._goal_ne = p.goal_ne_m if goal_ne_m is None else frozen_ne("goal_ne_m", goal_ne_m)
        self.held_steps = 0
        self._steps: list[PlannerStep] = []
        self._rest_from(0, start, l0)

    def _rest_from(self, index: int, start: NDArray[np.float64], l0: float) -> None:
        """Way-points index .. index + N - 2 at rest at start (the history from index on
        replaced), the next step from there; the stall monitor and any escape start afresh."""
        p = self.params
        uav = self.formation.uav_waypoints_ne(start, l0)
        self._steps = [st for st in self._steps if st.index < index] + [
            PlannerStep(k, k * p.dt_s, start, l0, uav, "start", 0.0, "start")
            for k in range(index, index + p.horizon_n - 1)
        ]
        # The way-point that the next step starts from: index + N - 2 (the start if N = 1).
        self._last_load, self._last_l = start, l0
        self._last_index = index + p.horizon_n - 2
        self._prev2_load = start
        self._progress = ProgressMonitor(
            self._goal_ne,
            window_s=p.escape_window_s,
            min_progress_m=p.escape_min_progress_m,
            goal_radius_m=p.goal_radius_m,
        )
        self._stalled = False
        self._escape: _Escape | None = None

    def restart_at(self, index: int, start_ne_m: ArrayLike, *, start_l_m: float,
                   goal_ne_m: ArrayLike | None = None) -> None:
        """Go on from a standstill at start_ne_m: way-points index .. index + N - 2 all there
        (as the initial buffer at the start), the next step plans index + N - 1; the history
        before index is kept, after it replaced. After a pause the onboards' MPCs then see the
        reference at rest with its moving off ahead in their window, as at the mission's start,
        not one already at cruise speed (that lagged 0.8-1.0 m behind). ``goal_ne_m``: a new
        goal from there on (a return to launch: the start), around the same zones."""
        if goal_ne_m is not None:
            self._goal_ne = frozen_ne("goal_ne_m", goal_ne_m)
        self._rest_from(index, frozen_ne("start_ne_m", start_ne_m),
                        check_number("planner.start_l_m", start_l_m))

    @property
    def goal_ne_m(self) -> NDArray[np.float64]:
        return self._goal_ne

    @property
    def last_load_ne_m(self) -> NDArray[np.float64]:
        """The latest payload way-point (the start before the first step)."""
        return self._last_load

    @property
    def last_l_m(self) -> float:
        return self._last_l

    @property
    def escaping(self) -> bool:
        """The planner is detouring around a cluster of zones out of a local minimum."""
        return self._escape is not None

    def nearest_plannable_ne(self, point_ne_m: ArrayLike) -> NDArray[np.float64]:
        """The payload position nearest ``point_ne_m`` whose formation at l_max keeps every UAV
        in the box Z of (12b): where the reference can arrive (the cost (11) holds l at l_max
        once the payload is clear of the zones). A mission's start may lie outside it (its
        formation starts at start_l_m, or on Z's edge), and a planner sent back there would
        stop short of it."""
        p, l_max = self.params, self.formation.l_max_m
        lo = p.region_lo_ne_m - l_max * self._directions.min(axis=0)
        hi = p.region_hi_ne_m - l_max * self._directions.max(axis=0)
        return np.clip(frozen_ne("point_ne_m", point_ne_m), lo, np.maximum(lo, hi))

    @property
    def at_goal(self) -> bool:
        """The latest payload way-point is within goal_radius_m of the goal."""
        distance = float(np.linalg.norm(self._last_load - self._goal_ne))
        return distance <= self.params.goal_radius_m

    @property
    def waypoints(self) -> tuple[PlannerStep, ...]:
        """Every way-point so far, from index 0: the initial buffer, then one per step."""
        return tuple(self._steps)

    def initial_buffer(self) -> tuple[PlannerStep, ...]:
        """The N - 1 start way-points (indices 0..N-2), all at the start."""
        return tuple(self._steps[: self.params.horizon_n - 1])

    def step(self) -> PlannerStep:
        """Plan the way-point for the next index t + N - 1; hold the previous one if infeasible."""
        t0 = time.perf_counter()
        z_prev, l_prev = self._last_load, self._last_l
        normals = np.zeros((0, 2))
        normal_dot_dir = offsets = np.zeros(0)
        if self.polytopes:
            prev_uav = self.formation.uav_waypoints_ne(z_prev, l_prev)
            n_ih, b_ih = active_half_planes(self.polytopes, prev_uav)
            normals = n_ih.reshape(-1, 2)
            normal_dot_dir = np.einsum("mhj,mj->mh", n_ih, self._directions).ravel()
            offsets = b_ih.ravel()
        data = _StepData(np.array(z_prev, dtype=float), float(l_prev),
                         self._cruise_radius(z_prev), self._step_goal(z_prev, l_prev),
                         normals, normal_dot_dir, offsets)
        try:
            solver_status, z, l_m = self._solve(data)
            load, l_m = self._accepted_solution(data, solver_status, z, l_m)
        except Exception as exc:  # noqa: BLE001 - a solver failure holds the way-point
            solver_status = f"solver error: {exc}"
            load, l_m = None, math.nan
        if load is None:
            status: Literal["optimal", "held"] = "held"
            load, l_m = z_prev, l_prev
            self.held_steps += 1
        else:
            status = "optimal"
            load.flags.writeable = False
        self._last_index += 1
        self._prev2_load = self._last_load
        self._last_load, self._last_l = load, l_m
        t_s = self._last_index * self.params.dt_s
        self._stalled = self._progress.update(t_s, load).stalled
        result = PlannerStep(
            self._last_index,
            t_s,
            load,
            l_m,
            self.formation.uav_waypoints_ne(load, l_m),
            status,
            time.perf_counter() - t0,
            solver_status,
            self._escape is not None,
        )
        self._steps.append(result)
        return result

    def _step_goal(self, z_prev: NDArray[np.float64], l_prev: float) -> NDArray[np.float64]:
        """The z_goal of (11) for this step: the goal, or a point on a detour's tangent ray."""
        p = self.params
        goal = np.array(self._goal_ne)
        to_goal = goal - z_prev
        distance = float(np.linalg.norm(to_goal))
        if (
            not p.escape_local_minima
            or distance <= p.goal_radius_m
            or (self._escape is None and not self._stalled)
        ):
            return goal
        centres, radius = payload_discs(self.polytopes, self.formation, l_prev)
        radii = np.broadcast_to(radius[:, None], centres.shape[:2])
        if self._escape is None:
            seed = _blocks(z_prev, goal, centres, radii).any(axis=1)
            if not seed.any():  # stalled, but not behind a zone (held, or at the edge of Z)
                return goal
            zones = _cluster(seed, centres, radii)
        else:
            zones = self._escape.zones
        c, r = centres[zones].reshape(-1, 2), radii[zones].ravel()
        if self._escape is not None and not _blocks(z_prev, goal, c, r).any():
            self._escape = None  # the way to the goal is clear of the cluster: back to (11)
            self._progress.reset()
            return goal
        goal_bearing = math.atan2(to_goal[1], to_goal[0])
        low, high = _angular_extent(z_prev, goal_bearing, c, r)
        if self._escape is None:
            self._escape = _Escape(zones, 1 if high <= -low else -1)
        turn = goal_bearing + (high if self._escape.side > 0 else low)
        return z_prev + distance * np.array([math.cos(turn), math.sin(turn)])

    def _solve(self, d: _StepData) -> tuple[str, NDArray[np.float64] | None, float]:
        """(status, z_load, l) of (11)-(12) for this step's data; status as cvxpy names it."""
        return self._solve_cvxpy(d) if self.backend == "cvxpy" else self._solve_direct(d)

    def _solve_cvxpy(self, d: _StepData) -> tuple[str, NDArray[np.float64] | None, float]:
        self._z_prev.value = d.z_prev
        self._l_prev.value = d.l_prev
        self._step_radius.value = d.step_radius
        self._goal.value = d.goal
        if self.polytopes:
            self._normals.value = d.normals
            self._normal_dot_dir.value = d.normal_dot_dir
            self._offsets.value = d.offsets
        self.problem.solve(solver=cp.CLARABEL)
        z, l_m = self._z.value, self._l.value
        return (str(self.problem.status), None if z is None else np.array(z, dtype=float),
                math.nan if l_m is None else float(l_m))

    def _solve_direct(self, d: _StepData) -> tuple[str, NDArray[np.float64] | None, float]:
        p = self.params
        # q moves with z_prev and the goal (constants of the cost dropped)
        q = np.array([*(-2.0 * p.beta * (p.gamma * d.z_prev + p.t_weight * d.goal)), self._q_l])
        dl = p.dt_s * p.l_rate_max_m_s
        rate_rhs = np.array([d.l_prev + dl, dl - d.l_prev])[:len(self._rate_rows)]
        # (14): n . z + (n . u) l >= b
        half_rows = -np.column_stack([d.normals, d.normal_dot_dir])
        a = np.vstack([self._fixed_rows, self._rate_rows, half_rows, self._cone_rows])
        b = np.concatenate([self._fixed_rhs, rate_rhs, -d.offsets, [d.step_radius, *d.z_prev]])
        cones = [clarabel.NonnegativeConeT(len(a) - 3), clarabel.SecondOrderConeT(3)]
        solver = clarabel.DefaultSolver(self._p_upper, q, sp.csc_matrix(a), b, cones,
                                        self._clarabel_settings)
        sol = solver.solve()
        status = _CLARABEL_STATUS.get(str(sol.status), str(sol.status).lower())
        x = np.asarray(sol.x, dtype=float)
        return status, x[:2].copy(), float(x[2])

    def _accepted_solution(
        self, d: _StepData, status: str, z: NDArray[np.float64] | None, l_m: float
    ) -> tuple[NDArray[np.float64] | None, float]:
        """The solver's (z_load, l) if it is optimal and meets (12) to ACCEPT_TOLERANCE_M."""
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or z is None:
            return None, math.nan
        p, f, tol = self.params, self.formation, ACCEPT_TOLERANCE_M
        if not (np.all(np.isfinite(z)) and math.isfinite(l_m)):
            return None, math.nan
        uav = f.uav_waypoints_ne(z, l_m)
        dl = p.dt_s * p.l_rate_max_m_s
        ok = (
            np.linalg.norm(z - d.z_prev) <= d.step_radius + tol
            and f.l_min_m - tol <= l_m <= f.l_max_m + tol
            and abs(l_m - d.l_prev) <= dl + tol
            and np.all(uav >= p.region_lo_ne_m - tol)
            and np.all(uav <= p.region_hi_ne_m + tol)
        )
        if ok and len(d.offsets):
            rows = d.normals @ z + d.normal_dot_dir * l_m
            ok = bool(np.all(rows >= d.offsets - tol))
        return (z, l_m) if ok else (None, math.nan)

    def _cruise_radius(self, z_prev: NDArray[np.float64]) -> float:
        """Radius of the cruise disc (12a) for this step (see PlannerParams, smoothness)."""
        p = self.params
        a = p.max_accel_m_s2
        if not math.isfinite(a):
            return p.cruise_step_m
        v_prev = float(np.linalg.norm(z_prev - self._prev2_load)) / p.dt_s
        d_goal = float(np.linalg.norm(z_prev - self._goal_ne))
        speed = min(p.cruise_speed_m_s, v_prev + a * p.dt_s, math.sqrt(2.0 * a * d_goal))
        return p.dt_s * max(speed, 0.0)

    def plan_path(self, max_steps: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Step until the reference reaches the goal or max_steps more steps were taken.

        Returns the payload path (K, 2) and l (K,) of every way-point from index 0, the initial
        buffer included, so path[k] is the reference at time k * dt_s.
        """
        for _ in range(int(max_steps)):
            if self.at_goal:
                break
            self.step()
        return (
            np.array([s.load_ne_m for s in self._steps]),
            np.array([s.l_m for s in self._steps]),
        )
