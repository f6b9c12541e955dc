"""Closed-form and conservation checks of the multibody physics (issue 2, items 1-5)."""

from __future__ import annotations

import math

import numpy as np
from conftest import derivatives_free_and_wired, dragless_config

from vehicle_sim import dynamics as dyn
from vehicle_sim.atmosphere import Atmosphere, AtmosphereConfig
from vehicle_sim.wires import udwadia_kalaba_forces, wire_constraint_rows
from vehicle_sim.world import (
    InitialState,
    World,
    equilibrium_hover,
    formation_initial_state,
    static_wire_tensions_n,
)


def _still_air():
    return Atmosphere(AtmosphereConfig(), duration_s=30.0, seed=0)


def test_compiled_derivative_matches_literal_udwadia_kalaba():
    """The accelerations the integrator uses equal free accelerations plus (8)'s forces / m."""
    rng = np.random.default_rng(3)
    cfg = dragless_config(4)
    world = World(cfg, formation_initial_state(cfg), atmosphere=_still_air())
    m = cfg.n_uavs
    for _ in range(50):
        y = world.state_vector
        # random velocities, rates and rotor speeds, attitude tilted at random
        for i in range(m):
            b = dyn.UAV_STRIDE * i
            y[b + 3 : b + 6] = rng.normal(size=3)
            q = rng.normal(size=4) * [1, 0.2, 0.2, 0.2] + [3, 0, 0, 0]
            y[b + 6 : b + 10] = q / np.linalg.norm(q)
            y[b + 10 : b + 13] = rng.normal(size=3) * 0.5
            y[b + 13 : b + 17] = rng.uniform(200, 900, size=4)
        y[-3:] = rng.normal(size=3) * 0.3
        cmd = rng.uniform(0, 1000, size=(m, 4))
        out_free, out, mu, act, lv = derivatives_free_and_wired(world, y, cmd)
        uav = y[: dyn.UAV_STRIDE * m].reshape(m, -1)
        a_uk, b_uk = wire_constraint_rows(uav[:, 0:3], uav[:, 3:6], y[-6:-3], y[-3:])
        free = np.concatenate([out_free[: dyn.UAV_STRIDE * m].reshape(m, -1)[:, 3:6].ravel(),
                               out_free[-3:]])
        masses = np.concatenate([np.full(3 * m, cfg.vehicle.mass_kg),
                                 np.full(3, cfg.payload.mass_kg)])
        forces = udwadia_kalaba_forces(masses, a_uk, b_uk, free)
        tension = -mu * np.linalg.norm(lv, axis=1)
        if np.all(act):  # every wire pulls: the bilateral (8) applies as written
            got = np.concatenate([out[: dyn.UAV_STRIDE * m].reshape(m, -1)[:, 3:6].ravel(),
                                  out[-3:]])
            np.testing.assert_allclose(got, free + forces / masses, rtol=0,
                                       atol=1e-9 * np.max(np.abs(free)))
        assert np.all(tension >= -1e-12)


def _spinning_formation(cfg, omega_rad_s: float, rng):
    """Wires horizontal, UAVs circling the payload in free fall, plus a small wobble."""
    m = cfg.n_uavs
    d = cfg.wires.length_m
    ang = 2 * np.pi * np.arange(1, m + 1) / m
    pos = np.stack([d * np.cos(ang), d * np.sin(ang), np.full(m, -50.0)], axis=1)
    vel = omega_rad_s * np.stack([-d * np.sin(ang), d * np.cos(ang), np.zeros(m)], axis=1)
    vel += rng.normal(size=(m, 3)) * 0.05
    load = np.array([0.0, 0.0, -50.0])
    # keep the wobble tangent to the constraints (no wire starts out stretching or shortening)
    a_uk, _ = wire_constraint_rows(pos, vel, load, np.zeros(3))
    inv_m = 1.0 / np.concatenate([np.full(3 * m, cfg.vehicle.mass_kg),
                                  np.full(3, cfg.payload.mass_kg)])
    q = np.concatenate([vel.ravel(), np.zeros(3)])
    q -= inv_m * (a_uk.T @ np.linalg.solve(a_uk @ (inv_m[:, None] * a_uk.T), a_uk @ q))
    vel, load_vel = q[: 3 * m].reshape(m, 3), q[3 * m :]
    return InitialState(uav_position_ned_m=pos, payload_position_ned_m=load,
                        uav_velocity_ned_m_s=vel, payload_velocity_ned_m_s=load_vel,
                        rotor_speed_rad_s=np.zeros((m, 4)))


def _energy_momentum(cfg, s):
    m_u, m_l, g = cfg.vehicle.mass_kg, cfg.payload.mass_kg, cfg.gravity_m_s2
    ke = 0.5 * m_u * np.sum(s.uav_velocity_ned_m_s**2) + 0.5 * m_l * np.sum(
        s.payload_velocity_ned_m_s**2)
    # z is down: potential energy m g h = -m g z
    pe = -g * (m_u * np.sum(s.uav_position_ned_m[:, 2]) + m_l * s.payload_position_ned_m[2])
    pos = np.vstack([s.uav_position_ned_m, s.payload_position_ned_m])
    vel = np.vstack([s.uav_velocity_ned_m_s, s.payload_velocity_ned_m_s])
    mass = np.array([m_u] * cfg.n_uavs + [m_l])
    c = (mass[:, None] * pos).sum(0) / mass.sum()
    vc = (mass[:, None] * vel).sum(0) / mass.sum()
    ang = (mass[:, None] * np.cross(pos - c, vel - vc)).sum(0)
    return ke + pe, ang


def test_spinning_free_fall_conserves_energy_and_angular_momentum():
    cfg = dragless_config(4)
    rng = np.random.default_rng(7)
    init = _spinning_formation(cfg, 1.0, rng)
    world = World(cfg, init, atmosphere=_still_air())
    s0 = world.state()
    e0, h0 = _energy_momentum(cfg, s0)
    # the spin's kinetic energy (in the centre-of-mass frame)
    mass = np.array([cfg.vehicle.mass_kg] * 4 + [cfg.payload.mass_kg])
    vel = np.vstack([s0.uav_velocity_ned_m_s, s0.payload_velocity_ned_m_s])
    vc = (mass[:, None] * vel).sum(0) / mass.sum()
    ke_spin = 0.5 * np.sum(mass[:, None] * (vel - vc) ** 2)
    max_len_err = max_de = max_dh = 0.0
    zero = np.zeros((4, 4))
    for _ in range(200):  # 20 s in 0.1 s chunks
        world.step_rotor_speeds(zero, 100)
        s = world.state()
        e, h = _energy_momentum(cfg, s)
        assert np.all(s.wire_taut), "a wire went slack during the spin"
        assert np.all(s.wire_tension_n > 0)
        assert abs(e - e0) <= 1e-6 * ke_spin, (world.time_s, e - e0, ke_spin)
        assert np.linalg.norm(h - h0) <= 1e-6 * np.linalg.norm(h0)
        max_len_err = max(max_len_err, float(np.max(np.abs(s.wire_length_m - 6.0))))
        max_de = max(max_de, abs(e - e0) / ke_spin)
        max_dh = max(max_dh, float(np.linalg.norm(h - h0) / np.linalg.norm(h0)))
    print(f"spin 20 s: energy drift {max_de:.2e} of the spin's KE, angular momentum "
          f"{max_dh:.2e} relative, wire length error {max_len_err:.2e} m")
    assert max_len_err < 1e-6
    assert world.time_s == 20.0


def test_static_hover_tensions_equal_closed_form():
    cfg = dragless_config(4)
    init = equilibrium_hover(cfg, formation_initial_state(cfg, radius_m=5.0, altitude_m=10.0))
    world = World(cfg, init, atmosphere=_still_air())
    d, l = cfg.wires.length_m, 5.0
    h = math.sqrt(d * d - l * l)
    closed = cfg.payload.mass_kg * cfg.gravity_m_s2 * d / (4 * h)
    np.testing.assert_allclose(static_wire_tensions_n(cfg, init), closed, rtol=1e-12)
    for _ in range(10):  # 1 s of hover: nothing moves, tensions stay
        world.step(init.rotor_speed_rad_s / cfg.vehicle.rotor_speed_max_rad_s, 0.1)
        s = world.state()
        np.testing.assert_allclose(s.wire_tension_n, closed, rtol=1e-6)
        assert np.max(np.abs(s.uav_position_ned_m - init.uav_position_ned_m)) < 1e-6


def test_small_angle_pendulum_period():
    # one UAV held in place: huge mass, its weight cancelled by the rig's force
    cfg = dragless_config(1, mass_kg=1e9)
    d = cfg.wires.length_m
    theta0 = 0.03
    uav = np.array([[0.0, 0.0, -20.0]])
    load = uav[0] + d * np.array([math.sin(theta0), 0.0, math.cos(theta0)])
    init = InitialState(uav_position_ned_m=uav, payload_position_ned_m=load,
                        rotor_speed_rad_s=np.zeros((1, 4)))
    world = World(cfg, init, atmosphere=_still_air())
    world.external_force_ned_n[0] = [0.0, 0.0, -cfg.vehicle.mass_kg * cfg.gravity_m_s2]
    xs, ts = [], []
    zero = np.zeros((1, 4))
    for _ in range(20000):  # 20 s
        world.step_rotor_speeds(zero, 1)
        xs.append(world.state().payload_position_ned_m[0])
        ts.append(world.time_s)
    xs, ts = np.array(xs), np.array(ts)
    # downward zero crossings, linearly interpolated
    idx = np.nonzero((xs[:-1] > 0) & (xs[1:] <= 0))[0]
    tc = ts[idx] + xs[idx] / (xs[idx] - xs[idx + 1]) * (ts[idx + 1] - ts[idx])
    period = np.mean(np.diff(tc))
    expected = 2 * math.pi * math.sqrt(d / cfg.gravity_m_s2)
    print(f"pendulum period {period:.5f} s vs 2 pi sqrt(d/g) = {expected:.5f} s "
          f"({(period / expected - 1) * 100:+.3f} %)")
    assert len(tc) >= 3
    assert abs(period / expected - 1) < 0.005, (period, expected)


def test_slack_wire_and_momentum_conserving_retaut():
    cfg = dragless_config(1)
    cfg = type(cfg)(n_uavs=1, vehicle=cfg.vehicle, payload=cfg.payload, gravity_m_s2=0.0)
    d = cfg.wires.length_m
    # UAV flying toward and past the payload: the wire goes slack, then taut on the far side
    init = InitialState(
        uav_position_ned_m=np.array([[d, 0.0, 0.0]]),
        payload_position_ned_m=np.zeros(3),
        uav_velocity_ned_m_s=np.array([[-3.0, 0.5, 0.2]]),
        rotor_speed_rad_s=np.zeros((1, 4)),
    )
    world = World(cfg, init, atmosphere=_still_air())
    m_u, m_l = cfg.vehicle.mass_kg, cfg.payload.mass_kg

    def momentum(s):
        return m_u * s.uav_velocity_ned_m_s[0] + m_l * s.payload_velocity_ned_m_s

    p0 = momentum(world.state())
    states = []
    zero = np.zeros((1, 4))
    for _ in range(6000):
        world.step_rotor_speeds(zero, 1)
        states.append(world.state())
    taut = np.array([s.wire_taut[0] for s in states])
    tension = np.array([s.wire_tension_n[0] for s in states])
    assert not taut[10], "the wire should be slack while the UAV closes in"
    assert np.all(tension >= 0.0)
    assert np.all(tension[~taut] == 0.0)
    assert states[-1].slack_time_s[0] > 1.0
    # it became taut again: the jerk conserved momentum and left no stretching velocity
    k = int(np.argmax(taut[10:])) + 10
    assert taut[k] and not taut[k - 1]
    s = states[k]
    for st_ in states:
        np.testing.assert_allclose(momentum(st_), p0, rtol=0, atol=1e-12 * np.linalg.norm(p0))
    lv = s.uav_position_ned_m[0] - s.payload_position_ned_m
    dv = s.uav_velocity_ned_m_s[0] - s.payload_velocity_ned_m_s
    assert abs(lv @ dv) < 1e-9
    assert abs(np.linalg.norm(lv) - d) < 1e-9
    # the payload was yanked into motion by the wire
    assert np.linalg.norm(s.payload_velocity_ned_m_s) > 0.1


def test_wire_goes_slack_when_uav_pushed_toward_payload_in_hover():
    cfg = dragless_config(4)
    init = equilibrium_hover(cfg, formation_initial_state(cfg, radius_m=5.0))
    world = World(cfg, init, atmosphere=_still_air())
    lv = init.uav_position_ned_m[0] - init.payload_position_ned_m
    world.external_force_ned_n[0] = -8.0 * lv / np.linalg.norm(lv)
    cmd = init.rotor_speed_rad_s / cfg.vehicle.rotor_speed_max_rad_s
    tensions = []
    for _ in range(50):
        world.step(cmd, 0.01)
        tensions.append(world.state().wire_tension_n.copy())
    s = world.state()
    assert not s.wire_taut[0]
    assert s.slack_time_s[0] > 0.1
    assert np.min(tensions) >= 0.0
    assert np.all(s.wire_taut[1:])
