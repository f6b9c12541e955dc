"""Static equilibria that are equilibria, and snapshots that restore exactly (issue 15, defect 3
and "Also")."""

from __future__ import annotations

import dataclasses
import functools
import math

import cvxpy as cp
import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from common.airframe import VehicleParams
from vehicle_sim import dynamics as dyn
from vehicle_sim.atmosphere import Atmosphere, AtmosphereConfig
from vehicle_sim.params import PayloadParams, WireParams, WorldConfig
from vehicle_sim.statics import RESIDUAL_TOL_N
from vehicle_sim.world import (
    InitialState,
    World,
    WorldState,
    equilibrium_hover,
    formation_initial_state,
    static_tensions,
    static_wire_tensions_n,
)


@functools.cache
def _still_air() -> Atmosphere:
    """Calm air, shared: a World only reads its atmosphere."""
    return Atmosphere(AtmosphereConfig(), duration_s=30.0, seed=0)


def _config(m: int, vehicle_kg: float = 1.4, payload_kg: float = 0.4,
            wire_m: float = 6.0) -> WorldConfig:
    return WorldConfig(n_uavs=m, vehicle=dataclasses.replace(VehicleParams(), mass_kg=vehicle_kg),
                       payload=PayloadParams(mass_kg=payload_kg), wires=WireParams(length_m=wire_m))


def _wire_matrix(init: InitialState) -> np.ndarray:
    """(3, M): unit vectors payload -> UAV as columns."""
    lvec = init.uav_position_ned_m - init.payload_position_ned_m
    return (lvec / np.linalg.norm(lvec, axis=1)[:, None]).T


def _best_nonnegative_residual_n(cfg: WorldConfig, init: InitialState) -> float:
    """The least net force any non-negative tensions leave on the payload, N: bounded least
    squares (BVLS), a solver the world's code does not use."""
    b = np.array([0.0, 0.0, -cfg.payload.mass_kg * cfg.gravity_m_s2])
    res = scipy.optimize.lsq_linear(_wire_matrix(init), b, bounds=(0.0, np.inf), method="bvls")
    return float(np.linalg.norm(res.fun))


def _least_norm_sq(cfg: WorldConfig, init: InitialState) -> float:
    """min |T|^2 over T >= 0 balancing the weight, by an interior-point QP (Clarabel)."""
    a = _wire_matrix(init)
    t = cp.Variable(cfg.n_uavs)
    b = np.array([0.0, 0.0, -cfg.payload.mass_kg * cfg.gravity_m_s2])
    prob = cp.Problem(cp.Minimize(cp.sum_squares(t)), [a @ t == b, t >= 0])
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value)


def _net_loads(world: World) -> tuple[np.ndarray, np.ndarray]:
    """At the world's current state: mass x acceleration (M + 1, 3) N of each UAV and (last
    row) the payload, and inertia x angular acceleration (M, 3) N m of each UAV, from the state
    derivative."""
    cfg = world.config
    m = cfg.n_uavs
    y = world.state_vector
    out = np.empty_like(y)
    air = world.atmosphere
    dyn.derivative(world.time_s, y, world._cmd, world._vp, world._ws, world.external_force_ned_n,
                   world._taut.copy(), air.table, air.scalars, out, np.empty(m),
                   np.empty(m, np.bool_), np.empty((m, 3)), np.empty(m))
    u = out[: dyn.UAV_STRIDE * m].reshape(m, dyn.UAV_STRIDE)
    force = np.vstack([cfg.vehicle.mass_kg * u[:, dyn.OFF_VEL : dyn.OFF_VEL + 3],
                       cfg.payload.mass_kg * out[-3:]])
    torque = np.asarray(cfg.vehicle.inertia_kg_m2) * u[:, dyn.OFF_RATE : dyn.OFF_RATE + 3]
    return force, torque


def _max_gap_rad(angles: np.ndarray) -> float:
    a = np.sort(np.mod(angles, 2 * math.pi))
    return float(np.max(np.diff(np.concatenate([a, [a[0] + 2 * math.pi]]))))


# an angle: anywhere, or on the pi/4 grid so that gaps of exactly pi (the boundary) come up
_ANGLE = st.one_of(st.floats(0.0, 2 * math.pi, exclude_max=True),
                   st.integers(0, 7).map(lambda k: k * math.pi / 4))


@st.composite
def _formations(draw):
    m = draw(st.integers(1, 8))
    angles = np.array(draw(st.lists(_ANGLE, min_size=m, max_size=m)))
    wire_m = draw(st.floats(0.5, 20.0))
    # radius in [0, d); beyond 0.999 d the wires lie flat and the tensions grow as 1/h
    radius_m = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.999))) * wire_m
    vehicle_kg = draw(st.floats(0.2, 20.0))
    payload_kg = draw(st.floats(0.01, 20.0))
    return _config(m, vehicle_kg, payload_kg, wire_m), angles, radius_m


@settings(max_examples=300, deadline=None)
@given(_formations())
def test_accepted_formations_hover_and_refused_ones_have_no_equilibrium(formation):
    cfg, angles, radius_m = formation
    start = formation_initial_state(cfg, radius_m=radius_m, angles_rad=angles)
    best_n = _best_nonnegative_residual_n(cfg, start)
    try:
        hover = equilibrium_hover(cfg, start)
    except ValueError as exc:
        assert "convex hull" in str(exc) and "stays unbalanced" in str(exc)
        assert best_n > RESIDUAL_TOL_N, (best_n, str(exc))
        accepted = False
    else:
        world = World(cfg, hover, atmosphere=_still_air())
        force, torque = _net_loads(world)
        assert np.max(np.linalg.norm(force, axis=1)) < 1e-9, force
        assert np.max(np.abs(torque)) < 1e-9, torque
        tension = static_wire_tensions_n(cfg, start)
        assert np.all(tension >= 0.0) and np.all(world.state().wire_tension_n >= 0.0)
        # the least-norm non-negative tensions, not merely some (where the QP's own constraint
        # tolerance, ~1e-9 N, is well below the horizontal forces, ~m_l g r / d)
        if radius_m == 0.0 or radius_m > 1e-6 * cfg.wires.length_m:
            assert tension @ tension <= _least_norm_sq(cfg, start) * (1 + 1e-6) + 1e-9
        accepted = True
    # the geometry says the same, away from its boundary: the payload hangs under the
    # formation's centre, inside the UAVs' convex hull iff no gap between them exceeds pi
    gap = _max_gap_rad(angles)
    if radius_m == 0.0:
        assert accepted
    elif radius_m > 1e-3 * cfg.wires.length_m and abs(gap - math.pi) > 1e-3:
        assert accepted == (gap < math.pi), (gap, best_n)


def test_symmetric_formation_keeps_the_closed_form_and_balances_to_rounding():
    cfg = _config(4)
    start = formation_initial_state(cfg, radius_m=5.0)
    sol = static_tensions(cfg, start)
    d, h = cfg.wires.length_m, math.sqrt(cfg.wires.length_m**2 - 25.0)
    closed = cfg.payload.mass_kg * cfg.gravity_m_s2 * d / (4 * h)
    np.testing.assert_allclose(sol.tension_n, closed, rtol=1e-12)
    assert sol.residual_n < 1e-14
    print(f"symmetric M = 4: T = {sol.tension_n[0]:.6f} N, residual {sol.residual_n:.2e} N")


def test_lopsided_formation_whose_least_squares_pushes_gets_least_norm_pulls():
    """Five UAVs unevenly round the payload (largest gap 3.0 rad): the least-squares tensions
    have a push (-0.47 N on wire 1), a non-negative equilibrium exists, and the one returned is
    the least-norm one."""
    cfg = _config(5)
    angles = np.array([0.5, 1.6, 2.1, 5.1, 6.0])
    start = formation_initial_state(cfg, radius_m=5.0, angles_rad=angles)
    a = _wire_matrix(start)
    b = np.array([0.0, 0.0, -cfg.payload.mass_kg * cfg.gravity_m_s2])
    t_ls = np.linalg.lstsq(a, b, rcond=None)[0]
    assert t_ls.min() < -0.1  # the case the non-negative solve is for
    sol = static_tensions(cfg, start)
    assert np.all(sol.tension_n >= 0.0) and np.sum(sol.tension_n == 0.0) >= 1
    assert sol.residual_n < 1e-13
    least = _least_norm_sq(cfg, start)
    assert sol.tension_n @ sol.tension_n <= least * (1 + 1e-7)
    world = World(cfg, equilibrium_hover(cfg, start), atmosphere=_still_air())
    force, _ = _net_loads(world)
    assert np.max(np.linalg.norm(force, axis=1)) < 1e-12
    print(f"lopsided M = 5: least squares {np.round(t_ls, 4)} N, non-negative "
          f"{np.round(sol.tension_n, 4)} N, residual {sol.residual_n:.2e} N, "
          f"max |m a| {np.max(np.linalg.norm(force, axis=1)):.2e} N")


def test_one_uav_off_centre_is_refused_with_the_weight_across_its_wire():
    """One wire can only take the weight's component along it: the rest, m_l g r / d across
    the wire, is what stays unbalanced."""
    cfg = _config(1)
    start = formation_initial_state(cfg, radius_m=5.0)
    sol = static_tensions(cfg, start)
    weight = np.array([0.0, 0.0, cfg.payload.mass_kg * cfg.gravity_m_s2])
    lhat = _wire_matrix(start)[:, 0]
    across = weight - (weight @ lhat) * lhat
    np.testing.assert_allclose(sol.residual_ned_n, across, rtol=0, atol=1e-12)
    assert sol.residual_n == pytest.approx(weight[2] * 5.0 / 6.0, rel=1e-12)
    with pytest.raises(ValueError, match=r"3\.269 N stays unbalanced.*convex hull"):
        equilibrium_hover(cfg, start)
    print(f"M = 1, r = 5 m: residual {sol.residual_n:.4f} N, net force "
          f"{np.round(sol.residual_ned_n, 4)} N NED")


def test_one_uav_straight_above_hovers_with_the_whole_weight():
    cfg = _config(1)
    start = formation_initial_state(cfg, radius_m=0.0)
    tension = static_wire_tensions_n(cfg, start)
    assert tension[0] == pytest.approx(cfg.payload.mass_kg * cfg.gravity_m_s2, rel=1e-15)
    force, _ = _net_loads(World(cfg, equilibrium_hover(cfg, start), atmosphere=_still_air()))
    assert np.max(np.linalg.norm(force, axis=1)) < 1e-12


def test_one_sided_formation_is_refused_naming_the_pushing_wire():
    cfg = _config(3)
    start = formation_initial_state(cfg, radius_m=5.0, angles_rad=np.array([0.0, 0.8, 1.6]))
    sol = static_tensions(cfg, start)
    assert np.all(sol.tension_n >= 0.0) and sol.residual_n > 1.0
    assert _best_nonnegative_residual_n(cfg, start) == pytest.approx(sol.residual_n, rel=1e-9)
    with pytest.raises(ValueError, match=r"wire 2 to push \(-16\.3 N\).*convex hull"):
        equilibrium_hover(cfg, start)
    print(f"one-sided (0, 0.8, 1.6): residual {sol.residual_n:.4f} N with T = "
          f"{np.round(sol.tension_n, 4)} N")


def test_a_slack_wire_carries_nothing_in_the_statics():
    """A wire shorter than its length cannot pull: with it, three UAVs 120 degrees apart
    balance the payload; without it (UAV 2 1 m closer) the other two cannot."""
    cfg = _config(3)
    start = formation_initial_state(cfg, radius_m=5.0)
    assert static_tensions(cfg, start).is_equilibrium
    pos = start.uav_position_ned_m.copy()
    pos[1] += (start.payload_position_ned_m - pos[1]) / 6.0
    slack = dataclasses.replace(start, uav_position_ned_m=pos)
    sol = static_tensions(cfg, slack)
    assert sol.tension_n[1] == 0.0 and not sol.is_equilibrium
    with pytest.raises(ValueError, match=r"wires \[2\] are shorter"):
        static_wire_tensions_n(cfg, slack)


# -- snapshots ----------------------------------------------------------------------------------
def _assert_states_bitwise_equal(a: WorldState, b: WorldState) -> None:
    for f in dataclasses.fields(WorldState):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), (f.name, x - y if x.dtype != bool else (x, y))
        else:
            assert x == y, (f.name, x, y)


def _manoeuvre() -> tuple[World, np.ndarray]:
    """Four UAVs in hover, about to get differential thrust on UAVs 2 and 3 (they will roll,
    pitch and yaw: commands (M, 4) returned) while UAV 1 is pushed toward the payload (its wire
    goes slack)."""
    cfg = WorldConfig()
    init = equilibrium_hover(cfg, formation_initial_state(cfg, radius_m=5.0))
    world = World(cfg, init, atmosphere=_still_air())
    lv = init.uav_position_ned_m[0] - init.payload_position_ned_m
    world.external_force_ned_n[0] = -8.0 * lv / np.linalg.norm(lv)
    cmd = init.rotor_speed_rad_s / cfg.vehicle.rotor_speed_max_rad_s
    cmd[1] *= [1.01, 1.01, 0.99, 0.99]
    cmd[2] *= [1.02, 0.98, 1.0, 1.0]
    return world, cmd


def test_state_round_trips_through_reset_bitwise_and_steps_on_identically():
    first, cmd = _manoeuvre()
    cfg = first.config
    second = World(cfg, formation_initial_state(cfg), atmosphere=_still_air())
    # restored at every 10 ms of the manoeuvre: settling a state again moves its positions by
    # ~1e-16 m at some instants and not at others, so one instant would prove little
    for _ in range(30):
        first.step(cmd, 0.01)
        second.reset(InitialState.of(first.state()))
        _assert_states_bitwise_equal(second.state(), first.state())
    s1 = first.state()
    # what makes the round trip mean something: turning bodies and a slack wire
    assert np.max(np.abs(s1.uav_rate_frd_rad_s)) > 0.1
    assert not s1.wire_taut[0] and s1.slack_time_s[0] > 0.2 and np.all(s1.wire_taut[1:])
    # 1 s more of the same commands in still air, the push let go: UAV 1's tilted thrust
    # takes it back out and its wire snaps taut again
    first.external_force_ned_n[:] = 0.0
    taut_1 = []
    for _ in range(100):
        first.step(cmd, 0.01)
        second.step(cmd, 0.01)
        _assert_states_bitwise_equal(second.state(), first.state())
        taut_1.append(bool(first.state().wire_taut[0]))
    s2 = first.state()
    assert np.max(np.abs(s2.uav_position_ned_m - s1.uav_position_ned_m)) > 0.1  # it moved
    assert any(taut_1), "wire 1 never snapped taut: the snap path went untested"
    print(f"round trip at t = {s1.time_s} s (rates up to "
          f"{np.max(np.abs(s1.uav_rate_frd_rad_s)):.3f} rad/s, wire 1 slack "
          f"{s1.slack_time_s[0]:.3f} s), then 1 s on: bitwise equal at 100 checks; wire 1 "
          f"first taut again at t = {s1.time_s + 0.01 * (taut_1.index(True) + 1):.2f} s")


def test_body_rates_of_an_initial_state_are_kept():
    cfg = WorldConfig(n_uavs=2)
    init = equilibrium_hover(cfg, formation_initial_state(cfg, radius_m=3.0))
    rate = np.array([[0.5, -0.25, 2.0], [0.0, 1.0, -3.0]])
    world = World(cfg, dataclasses.replace(init, uav_rate_frd_rad_s=rate),
                  atmosphere=_still_air())
    assert world.state().uav_rate_frd_rad_s.tobytes() == rate.tobytes()


def test_inconsistent_snapshots_are_refused():
    world, cmd = _manoeuvre()
    world.step(cmd, 0.3)
    snap = InitialState.of(world.state())
    with pytest.raises(ValueError, match="give both or neither"):
        world.reset(dataclasses.replace(snap, wire_tension_n=None))
    taut = snap.wire_taut.copy()
    taut[0] = True  # wire 1 is slack, shorter than its length
    with pytest.raises(ValueError, match="wire 1 is marked taut"):
        world.reset(dataclasses.replace(snap, wire_taut=taut))
    with pytest.raises(ValueError, match="whole number of physics steps"):
        world.reset(dataclasses.replace(snap, time_s=snap.time_s + 1e-4))


@pytest.mark.parametrize("eps_rad", np.linspace(-1e-8, 1e-8, 41))
def test_least_norm_tensions_where_three_uavs_share_a_bearing_opposite_a_fourth(eps_rad):
    """A case hypothesis found (a fresh clone's suite, this stop): seven UAVs 1.8 mm from the
    payload's vertical on 9 m wires, three at one bearing and one all but opposite them. The
    Newton iteration found the pulling wires but its gradient, in the scaled form, stood at a
    rounding floor above its tolerance: it gave up (at 3 of these 41 bearings), and the
    tensions fell back to nnls's, an equilibrium but not the least-norm one (|T|^2 432.8
    instead of 288.5 N^2)."""
    cfg = _config(7, 1.0, 3.0, 9.0)
    angles = np.array([3 * math.pi / 4] * 3 + [3.55889717, 5.1875, 5.18057733, 7 * math.pi / 4])
    angles[:3] += eps_rad
    start = formation_initial_state(cfg, radius_m=0.0018, angles_rad=angles)
    tension = static_wire_tensions_n(cfg, start)
    assert np.all(tension >= 0.0)
    assert _best_nonnegative_residual_n(cfg, start) <= RESIDUAL_TOL_N
    assert tension @ tension <= _least_norm_sq(cfg, start) * (1 + 1e-6) + 1e-9
    assert tension[:3] == pytest.approx([tension[0]] * 3, rel=1e-9)  # one bearing, one share
