"""Reference planner (11)-(12) and the stall detector, on the paper's obstacle mission."""

import dataclasses
import functools
import math

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.formation import FormationParams
from groundstation.obstacles import NoFlyZone, delta_from_tube
from groundstation.planner import PlannerParams, ReferencePlanner
from groundstation.progress import ProgressMonitor, find_stall

START, GOAL = (5.0, 5.0), (100.0, 100.0)
PAPER_ZONES = (
    NoFlyZone((40.0, 45.5), 5.0, name="zone 1"),
    NoFlyZone((40.0, 24.5), 5.0, name="zone 2"),
    NoFlyZone((70.0, 57.0), 5.0, name="zone 3"),
    NoFlyZone((70.0, 70.0), 5.0, name="zone 4"),
)
FORMATION = FormationParams(safety_distance_m=delta_from_tube(0.41, 0.001))
D_UAV, DELTA = FORMATION.uav_radius_m, FORMATION.safety_distance_m
TOL = 1e-6  # solver tolerance on every constraint


def paper_planner(beta: float, backend: str = "direct", **kwargs) -> ReferencePlanner:
    params = PlannerParams(goal_ne_m=GOAL, beta=beta, **kwargs)
    return ReferencePlanner(params, FORMATION, PAPER_ZONES, start_ne_m=START, backend=backend)


@functools.cache
def paper_run(beta: float, escape: bool = True) -> ReferencePlanner:
    """The planner after planning the paper mission alone (cached: it is deterministic)."""
    planner = paper_planner(beta, escape_local_minima=escape)
    planner.plan_path(400 if escape else 200)
    return planner


def crossings_east(path: np.ndarray, north: float) -> list[float]:
    """East coordinates where the path crosses the line north = `north` going north."""
    out = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        if a[0] < north <= b[0]:
            s = (north - a[0]) / (b[0] - a[0])
            out.append(float(a[1] + s * (b[1] - a[1])))
    return out


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from point c to the segments a-b (arrays (..., 2))."""
    ab = b - a
    s = np.clip(((c - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + s[..., None] * ab - c, axis=-1)


# ---------------------------------------------------------------- structure of the problem


def test_problem_is_dpp_built_once_with_a_cone_for_the_cruise_disc():
    planner = paper_planner(1e-3, backend="cvxpy")
    problem = planner.problem
    assert problem.is_dpp()
    assert problem.is_dcp(dpp=True)
    data, _, _ = problem.get_problem_data(cp.CLARABEL)
    assert 3 in list(data["dims"].soc)  # ||z - z_prev|| <= r: a 3-dimensional second-order cone
    for _ in range(5):
        planner.step()
    assert planner.problem is problem


def test_receding_horizon_indices():
    planner = paper_planner(1e-3)
    buffer = planner.initial_buffer()
    n = planner.params.horizon_n
    assert [w.index for w in buffer] == list(range(n - 1))
    assert all(w.status == "start" for w in buffer)
    assert all(np.array_equal(w.load_ne_m, START) and w.l_m == FORMATION.l_max_m for w in buffer)
    first = planner.step()
    assert first.index == n - 1 and first.time_s == pytest.approx((n - 1) * 0.5)
    assert first.status == "optimal"
    # from rest the payload reference speeds up at max_accel: first step a dt^2 = 0.25 m
    assert np.linalg.norm(first.load_ne_m - np.asarray(START)) == pytest.approx(0.25, abs=TOL)
    # the paper's planner (no acceleration limit) jumps to the cruise speed at once
    paper = ReferencePlanner(dataclasses.replace(planner.params, max_accel_m_s2=math.inf),
                             FORMATION, (), start_ne_m=START)
    jump = paper.step()
    assert np.linalg.norm(jump.load_ne_m - np.asarray(START)) == pytest.approx(1.0, abs=TOL)


def test_a_restart_goes_on_from_rest_as_a_fresh_start_from_there_would():
    """restart_at(k, P): indices stay continuous, k .. k+N-2 rest at P (the onboards' window
    starts at rest, as at the mission start), and the steps after are a fresh planner's from P,
    shifted by k: from rest at max_accel again."""
    planner = paper_planner(1e-3)
    n = planner.params.horizon_n
    for _ in range(30):
        planner.step()
    k, p, l_m = 25, np.array([17.3, 16.1]), 4.2
    planner.restart_at(k, p, start_l_m=l_m)
    history = planner.waypoints
    assert [w.index for w in history] == list(range(k + n - 1))
    assert all(np.array_equal(w.load_ne_m, p) and w.l_m == l_m and w.status == "start"
               for w in history[k:])
    fresh = ReferencePlanner(planner.params, FORMATION, PAPER_ZONES, start_ne_m=p,
                             start_l_m=l_m)
    for j in range(12):
        a, b = planner.step(), fresh.step()
        assert a.index == k + b.index and a.time_s == pytest.approx(k * 0.5 + b.time_s)
        assert np.allclose(a.load_ne_m, b.load_ne_m, atol=1e-9) and a.l_m == pytest.approx(b.l_m)
        if j == 0:
            assert np.linalg.norm(a.load_ne_m - p) == pytest.approx(0.25, abs=TOL)


def test_a_return_to_launch_plans_back_to_the_start_around_the_zones():
    """restart_at(k, P, goal=start) from beyond the zones (a return to launch): the reference
    goes back to the start, arriving within the goal radius, every UAV's way-point clear of
    every zone's safety ring (14)-(15), as the planner's way out was."""
    planner = paper_planner(1e-3)
    for _ in range(110):  # past zones 1-2 (north 40): the way back passes them again
        planner.step()
    here = planner.last_load_ne_m.copy()
    assert here[0] > 50.0
    k = planner.waypoints[-1].index + 1
    home = planner.nearest_plannable_ne(START)  # the start, as near as Z lets it be at l_max
    lo = planner.params.region_lo_ne_m
    assert np.all(home >= START) and np.linalg.norm(home - START) < 1.0
    assert (FORMATION.uav_waypoints_ne(home, FORMATION.l_max_m) >= lo - 1e-9).all()
    planner.restart_at(k, here, start_l_m=planner.last_l_m, goal_ne_m=home)
    assert np.array_equal(planner.goal_ne_m, home)
    for _ in range(300):
        planner.step()
        if planner.at_goal:
            break
    back = planner.waypoints[k:]
    assert planner.at_goal
    assert np.linalg.norm(back[-1].load_ne_m - home) <= planner.params.goal_radius_m
    for w in back:
        for zone in PAPER_ZONES:
            gap = np.linalg.norm(w.uav_ne_m - np.asarray(zone.centre_ne_m), axis=1)
            assert gap.min() >= zone.radius_m + D_UAV + DELTA - 1e-3, (w.index, zone.name)


def test_reference_accelerates_and_brakes_within_the_limit():
    planner = paper_planner(1e-3)
    path, l_m = planner.plan_path(400)
    dt, a_max = planner.params.dt_s, planner.params.max_accel_m_s2
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / dt
    assert planner.at_goal
    assert np.all(np.diff(speed) <= a_max * dt + 1e-6)  # speeding up: at most a
    assert speed[-1] < 1.0  # it brakes into the goal rather than stopping dead from 2 m/s
    assert np.all(np.abs(np.diff(l_m)) <= planner.params.l_rate_max_m_s * dt + 1e-6)


# ---------------------------------------------------------------- next to a zone (done-when 1)

ZONE = NoFlyZone((50.0, 50.0), 5.0)


@functools.cache
def near_zone_planner() -> ReferencePlanner:
    # the paper's (12a)/(12c): full cruise steps from rest, so one step can reach a zone
    params = PlannerParams(goal_ne_m=(90.0, 90.0), max_accel_m_s2=math.inf,
                           l_rate_max_m_s=math.inf)
    return ReferencePlanner(params, FORMATION, [ZONE], start_ne_m=(10.0, 10.0))


def check_step(planner: ReferencePlanner, before, after) -> None:
    """The facts every planned step must satisfy, from the previous way-point `before`."""
    poly = planner.polytopes[0]
    c, d = ZONE.centre_ne_m, poly.inflated_radius_m
    assert after.status == "optimal", after.solver_status
    assert np.linalg.norm(after.load_ne_m - before.load_ne_m) <= 1.0 + TOL
    assert FORMATION.l_min_m - TOL <= after.l_m <= FORMATION.l_max_m + TOL
    for prev_uav, new_uav in zip(before.uav_ne_m, after.uav_ne_m, strict=True):
        a, b = poly.half_plane(poly.active_edge(prev_uav))
        assert a @ new_uav - b >= -TOL  # the active half-plane of (15)
        assert np.linalg.norm(new_uav - c) >= d - TOL  # hence outside the true circle (14)


@settings(max_examples=60, deadline=None)
@given(
    bearing=st.floats(0.0, 2 * math.pi),
    gap_m=st.floats(0.01, 3.0),
    heading_deg=st.floats(-60.0, 60.0),
    l0=st.floats(3.0, 5.0),
)
def test_next_waypoints_next_to_a_zone_stay_outside(bearing, gap_m, heading_deg, l0):
    planner = near_zone_planner()
    poly = planner.polytopes[0]
    out = np.array([math.cos(bearing), math.sin(bearing)])
    # The UAV nearest the zone starts gap_m outside the polytope's vertex circle ...
    start = ZONE.centre_ne_m + (poly.vertex_radius_m + l0 + gap_m) * out
    # ... and the goal lies 40 m away, toward the zone (within +-60 degrees of head-on).
    psi = bearing + math.pi + math.radians(heading_deg)
    goal = start + 40.0 * np.array([math.cos(psi), math.sin(psi)])
    planner.reset(start, start_l_m=l0, goal_ne_m=goal)
    before = planner.waypoints[-1]
    for _ in range(8):
        after = planner.step()
        check_step(planner, before, after)
        before = after


def test_head_on_the_active_edge_binds():
    planner = near_zone_planner()
    poly = planner.polytopes[0]
    l0, gap = 5.0, 0.3
    start = ZONE.centre_ne_m - np.array([poly.inflated_radius_m + l0 + gap, 0.0])
    goal = ZONE.centre_ne_m + np.array([40.0, 0.0])  # straight through the zone
    planner.reset(start, start_l_m=l0, goal_ne_m=goal)
    free = ReferencePlanner(
        planner.params, FORMATION, [], start_ne_m=start, start_l_m=l0
    )  # the same problem without the zone
    free.reset(start, start_l_m=l0, goal_ne_m=goal)
    north = 3  # alpha_4 = 2 pi: UAV 4 leads
    free_uav = free.step().uav_ne_m[north]
    assert np.linalg.norm(free_uav - ZONE.centre_ne_m) < poly.inflated_radius_m  # would enter
    before = planner.waypoints[-1]
    after = planner.step()
    check_step(planner, before, after)
    a, b = poly.half_plane(poly.active_edge(before.uav_ne_m[north]))
    assert a @ after.uav_ne_m[north] - b == pytest.approx(0.0, abs=1e-5)  # on the edge


# ---------------------------------------------------------------- the paper mission (Figure 7)


def test_paper_path_reaches_the_goal_safely():
    planner = paper_run(1e-3)
    steps = planner.waypoints
    path = np.array([w.load_ne_m for w in steps])
    l_m = np.array([w.l_m for w in steps])
    uav = np.array([w.uav_ne_m for w in steps])
    solve_ms = [1e3 * w.solve_time_s for w in steps if w.status != "start"]
    n_steps = len(solve_ms)
    straight_s = math.dist(START, GOAL) / planner.params.cruise_speed_m_s
    print(
        f"\nbeta=1e-3: {n_steps} steps = {n_steps * 0.5:.1f} s to the goal (straight line "
        f"{straight_s:.1f} s), crosses north=40 at east {crossings_east(path, 40.0)}, "
        f"l in [{l_m.min():.2f}, {l_m.max():.2f}] m, escape steps "
        f"{sum(w.escaping for w in steps)}; planner step median {np.median(solve_ms):.2f} ms, "
        f"max {max(solve_ms):.2f} ms"
    )
    assert planner.at_goal and planner.held_steps == 0
    assert n_steps * planner.params.dt_s <= straight_s + 15.0
    assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) <= 1.0 + TOL)
    assert np.all((l_m >= FORMATION.l_min_m - TOL) & (l_m <= FORMATION.l_max_m + TOL))
    # (12b) for every planned way-point. (The paper's start, [5, 5] m with l = 5 m, puts two UAVs
    # on the edge of X, 0.41 m outside Z; the first planned way-point is back inside.)
    planned = uav[planner.params.horizon_n - 1 :]
    assert np.all(planned >= planner.params.region_lo_ne_m - TOL)
    assert np.all(planned <= planner.params.region_hi_ne_m + TOL)
    for zone in PAPER_ZONES:
        c, r = zone.centre_ne_m, zone.radius_m
        # Every UAV way-point, and the straight leg between two of them, stays out of the circle
        # of radius d = R + d_UAV + delta, so the UAV disc stays out of R + delta.
        assert np.linalg.norm(uav - c, axis=-1).min() >= r + D_UAV + DELTA - TOL
        assert segment_distance(uav[:-1], uav[1:], c).min() >= r + D_UAV + DELTA - TOL
        # The payload and the wires (payload-UAV, in the plane) stay out of the zone itself.
        wires = segment_distance(np.repeat(path[:, None], 4, axis=1), uav, c)
        assert wires.min() >= r
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    separation = min(np.linalg.norm(uav[:, i] - uav[:, j], axis=1).min() for i, j in pairs)
    assert separation >= 2 * D_UAV
    assert separation >= FORMATION.min_uav_distance_m(FORMATION.l_min_m) - TOL
    # Between zones 1 and 2, as in the paper's Figure 7.
    (east,) = crossings_east(path, 40.0)
    assert 24.5 + 5.0 < east < 45.5 - 5.0


def test_beta_changes_the_path():
    a = np.array([w.load_ne_m for w in paper_run(1e-3).waypoints])
    b = np.array([w.load_ne_m for w in paper_run(1e-5).waypoints])
    gap = np.linalg.norm(a[:, None] - b[None], axis=-1)
    hausdorff = max(gap.min(axis=1).max(), gap.min(axis=0).max())
    east_a, east_b = crossings_east(a, 40.0), crossings_east(b, 40.0)
    l_b = np.array([w.l_m for w in paper_run(1e-5).waypoints])
    print(
        f"\nbeta=1e-3 crosses north=40 at east {east_a}, beta=1e-5 at {east_b}; "
        f"Hausdorff distance {hausdorff:.1f} m; beta=1e-5: {len(b) - 9} steps, "
        f"l >= {l_b.min():.2f} m"
    )
    assert paper_run(1e-5).at_goal
    assert hausdorff > 10.0
    # beta = 1e-5 keeps l near l_max = 5: the formation does not fit between zones 1 and 2
    # (that needs l < 4.8) and goes round zone 1 on its east side.
    assert l_b.min() > 4.7  # l stays near l_max (it dips only as fast as l_rate_max allows)
    assert len(east_b) == 1 and east_b[0] > 45.5 + 5.0


def test_reference_path_is_deterministic():
    again = paper_planner(1e-3)
    path, _ = again.plan_path(400)
    np.testing.assert_array_equal(path, [w.load_ne_m for w in paper_run(1e-3).waypoints])


def test_literal_planner_stalls_and_the_detector_says_when():
    literal = paper_run(1e-3, escape=False)
    path = np.array([w.load_ne_m for w in literal.waypoints])
    times = np.array([w.time_s for w in literal.waypoints])
    report = find_stall(times, path, GOAL, window_s=10.0, min_progress_m=0.5, goal_radius_m=0.5)
    print(
        f"\nliteral (11)-(12), beta=1e-3: stalled from t={report.first_stall_s} s at "
        f"{np.round(path[-1], 2).tolist()}, {report.distance_to_goal_m:.1f} m from the goal"
    )
    assert not literal.at_goal and report.stalled
    # It stalls in front of zone 1 and the stall began when the reference stopped moving.
    assert np.linalg.norm(path[-1] - PAPER_ZONES[0].centre_ne_m) < 12.0
    moving = np.linalg.norm(np.diff(path, axis=0), axis=1) > 0.05
    stopped_s = times[1:][moving][-1]
    assert abs(report.first_stall_s - stopped_s) <= 1.0
    # With the escape the same detector finds no stall on the way to the goal.
    ok = paper_run(1e-3).waypoints
    ok_report = find_stall(
        [w.time_s for w in ok],
        [w.load_ne_m for w in ok],
        GOAL,
        window_s=10.0,
        min_progress_m=0.5,
        goal_radius_m=0.5,
    )
    assert ok_report.first_stall_s is None


# ---------------------------------------------------------------- infeasible steps are held


def test_formation_that_cannot_fit_in_z_is_held():
    params = PlannerParams(goal_ne_m=(4.0, 4.0), region_lo_ne_m=(0, 0), region_hi_ne_m=(5, 5))
    planner = ReferencePlanner(params, FORMATION, [], start_ne_m=(2.5, 2.5), start_l_m=3.0)
    steps = [planner.step() for _ in range(4)]  # 2 l >= 6 m never fits in a 5 m box
    assert planner.held_steps == 4
    assert [s.status for s in steps] == ["held"] * 4
    assert all(np.array_equal(s.load_ne_m, (2.5, 2.5)) and s.l_m == 3.0 for s in steps)
    assert steps[-1].index == planner.params.horizon_n - 1 + 3
    assert "infeasible" in steps[0].solver_status


def test_uav_inside_a_zone_beyond_the_cruise_disc_is_held():
    planner = near_zone_planner()
    c = ZONE.centre_ne_m
    # UAV 1 (east of the payload) starts 2 m from the zone's centre, 3.7 m inside its
    # polytope: more than one step (1 m, and l by at most 2 m) can undo. Goal: the centre.
    start = c - np.array([0.0, FORMATION.l_max_m + 2.0])
    planner.reset(start, goal_ne_m=c)
    held = [planner.step() for _ in range(3)]
    assert planner.held_steps == 3 and all(s.status == "held" for s in held)
    assert all(np.array_equal(s.load_ne_m, start) for s in held)
    # Back to a feasible start: the same planner plans again and the count starts over.
    planner.reset((10.0, 10.0), goal_ne_m=(20.0, 20.0))
    assert planner.step().status == "optimal" and planner.held_steps == 0


@pytest.mark.parametrize("backend", ["direct", "cvxpy"])
def test_solver_failure_is_held(monkeypatch, backend):
    planner = paper_planner(1e-3, backend=backend)
    planner.step()

    def fail(*args, **kwargs):
        raise RuntimeError("Clarabel failed (simulated)")

    if backend == "cvxpy":
        monkeypatch.setattr(planner.problem, "solve", fail)
    else:
        monkeypatch.setattr("groundstation.planner.clarabel.DefaultSolver", fail)
    before = planner.waypoints[-1]
    step = planner.step()
    assert step.status == "held" and planner.held_steps == 1
    assert step.solver_status.startswith("solver error")
    np.testing.assert_array_equal(step.load_ne_m, before.load_ne_m)


def test_direct_and_cvxpy_backends_solve_each_step_alike():
    """Every step of the paper mission, solved by both backends from the same data: the same
    status and the same way-point to within 2 mm (Clarabel's default tolerances leave ~1 mm in
    l here, for either backend: both differ from a 1e-12-tolerance solve by 0.7-0.8 mm)."""
    cvx = paper_planner(1e-3, backend="cvxpy")
    direct = paper_planner(1e-3)
    solve, worst = cvx._solve, []

    def both(data):
        ours, theirs = direct._solve(data), solve(data)
        assert ours[0] == theirs[0] == "optimal"
        worst.append(max(np.abs(ours[1] - theirs[1]).max(), abs(ours[2] - theirs[2])))
        return theirs

    cvx._solve = both
    cvx.plan_path(400)
    print(f"direct vs cvxpy: {len(worst)} steps, worst difference {max(worst) * 1e3:.3f} mm")
    assert cvx.at_goal and len(worst) > 100
    assert max(worst) < 2e-3


# ---------------------------------------------------------------- parameter validation


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"beta": 1.0}, r"^planner\.beta = 1\.0 is out of range \(0, 1\)$"),
        ({"beta": 0.0}, r"^planner\.beta = 0\.0 is out of range \(0, 1\)$"),
        ({"beta": float("nan")}, r"^planner\.beta = nan is not finite; allowed range \(0, 1\)$"),
        ({"dt_s": float("nan")}, r"^planner\.dt_s = nan is not finite; allowed range \(0, inf\)$"),
        ({"cruise_speed_m_s": -2.0}, r"^planner\.cruise_speed_m_s = -2\.0 is out of range \(0, inf\)$"),
        ({"gamma": 0.0}, r"^planner\.gamma = 0\.0 is out of range \(0, inf\)$"),
        ({"t_weight": 1.0}, r"^planner\.t_weight = 1\.0 must be > planner\.gamma = 1\.0"),
        ({"n_edges": 2}, r"^planner\.n_edges = 2 is out of range \[3, 1000\]$"),
        ({"horizon_n": 0}, r"^planner\.horizon_n = 0 is out of range \[1, 10000\]$"),
        ({"goal_ne_m": (1.0, float("nan"))}, r"^planner\.goal_ne_m\[1\] = nan is not finite"),
        (
            {"region_lo_ne_m": (120.0, 0.0)},
            r"^planner\.region_lo_ne_m = \[120\.0, 0\.0\] must be < planner\.region_hi",
        ),
        ({"escape_min_progress_m": 4.0}, r"^planner\.escape_min_progress_m = 4\.0 must be <"),
        ({"beta": True}, r"^planner\.beta = True is not a number; allowed range \(0, 1\)$"),
        ({"goal_ne_m": "north"}, r"^planner\.goal_ne_m = 'north' is not a vector of 2 numbers$"),
    ],
)
def test_bad_planner_params_name_the_field(kwargs, message):
    kwargs.setdefault("goal_ne_m", GOAL)
    with pytest.raises(ValueError, match=message):
        PlannerParams(**kwargs)


def test_bad_formation_fails_before_any_planning():
    with pytest.raises(ValueError, match=r"formation\.l_max_m = 6\.0 must be < formation\.wire"):
        FormationParams(l_max_m=6.0, wire_length_m=6.0)
    with pytest.raises(ValueError, match=r"zone 1 .* radius_m"):
        ReferencePlanner(
            PlannerParams(goal_ne_m=GOAL),
            FORMATION,
            [NoFlyZone((40.0, 45.5), 1.0, name="zone 1")],  # d = 1.71 < l_max / 2
            start_ne_m=START,
        )


# ---------------------------------------------------------------- progress (stall) detector


def synthetic(distance: np.ndarray) -> np.ndarray:
    """Way-points south of the goal at the given distances from it."""
    return np.asarray(GOAL) - distance[:, None] * np.array([[1.0, 0.0]])


def run_monitor(times, points):
    """Reports of a 10 s / 0.5 m monitor (goal radius 0.5 m) after each way-point."""
    monitor = ProgressMonitor(GOAL, window_s=10.0, min_progress_m=0.5, goal_radius_m=0.5)
    return [monitor.update(t, z) for t, z in zip(times, points, strict=True)]


def test_stall_is_detected_at_the_right_time():
    t = np.arange(0.0, 80.0, 0.5)
    distance = np.where(t < 30.0, 100.0 - 2.0 * t, 40.0)  # 2 m/s, then stuck from t = 30 s
    reports = run_monitor(t, synthetic(distance))
    first = next(r for r in reports if r.stalled)
    assert first.time_s == pytest.approx(40.0)  # one window (10 s) after it stopped
    assert first.stalled_since_s == pytest.approx(30.0)
    assert all(not r.stalled for r in reports if r.time_s < 40.0)
    assert reports[-1].stalled and reports[-1].first_stall_s == pytest.approx(30.0)


def test_steady_approach_and_arrival_are_not_stalls():
    t = np.arange(0.0, 120.0, 0.5)
    slow = np.maximum(100.0 - 0.1 * t, 0.0)  # 1 m per 10 s window: slow, not stalled
    assert not any(r.stalled for r in run_monitor(t, synthetic(slow)))
    arrive = np.maximum(100.0 - 2.0 * t, 0.2)  # reaches the goal radius and waits there
    reports = run_monitor(t, synthetic(arrive))
    assert not any(r.stalled for r in reports)
    assert reports[-1].distance_to_goal_m == pytest.approx(0.2)


def test_stall_that_clears_stays_on_record():
    t = np.arange(0.0, 100.0, 0.5)
    distance = np.where(t < 20.0, 90.0 - t, np.where(t < 50.0, 70.0, 70.0 - (t - 50.0)))
    reports = run_monitor(t, synthetic(distance))
    assert any(r.stalled for r in reports)
    assert not reports[-1].stalled and reports[-1].stalled_since_s is None
    assert reports[-1].first_stall_s == pytest.approx(20.0)


def test_progress_monitor_rejects_bad_input():
    with pytest.raises(ValueError, match=r"progress\.window_s = 0\.0 is out of range \(0, inf\)"):
        ProgressMonitor(GOAL, window_s=0.0, min_progress_m=0.5, goal_radius_m=0.5)
    with pytest.raises(ValueError, match=r"progress\.min_progress_m = nan"):
        ProgressMonitor(GOAL, window_s=1.0, min_progress_m=float("nan"), goal_radius_m=0.5)
    monitor = ProgressMonitor(GOAL, window_s=1.0, min_progress_m=0.5, goal_radius_m=0.5)
    monitor.update(2.0, START)
    with pytest.raises(ValueError, match=r"time_s = 1\.0 is before"):
        monitor.update(1.0, START)
