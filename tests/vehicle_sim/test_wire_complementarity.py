"""Wires that stay taut when they should and snaps that never push (issue 15, defects 1-2).

The references here are written independently of ``vehicle_sim.wires``: dense matrices, and the
snap's complementarity problem solved by trying every set of pulling wires (2^M of them).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from conftest import derivatives_free_and_wired, dragless_config

from vehicle_sim.atmosphere import Atmosphere, AtmosphereConfig
from vehicle_sim.params import WorldConfig
from vehicle_sim.wires import wire_constraint_rows
from vehicle_sim.world import InitialState, World


def _still_air(duration_s: float = 40.0) -> Atmosphere:
    return Atmosphere(AtmosphereConfig(), duration_s=duration_s, seed=0)


def _tangent(cfg: WorldConfig, pos, load, vel, load_vel):
    """Velocities with every wire's stretching rate removed (mass-weighted projection)."""
    m = cfg.n_uavs
    a_uk, _ = wire_constraint_rows(pos, vel, load, load_vel)
    inv_m = 1.0 / np.concatenate([np.full(3 * m, cfg.vehicle.mass_kg),
                                  np.full(3, cfg.payload.mass_kg)])
    q = np.concatenate([vel.ravel(), load_vel])
    q -= inv_m * (a_uk.T @ np.linalg.solve(a_uk @ (inv_m[:, None] * a_uk.T), a_uk @ q))
    return q[: 3 * m].reshape(m, 3), q[3 * m:]


def _energy_and_angular_momentum(cfg: WorldConfig, world: World) -> tuple[float, np.ndarray]:
    """Kinetic energy (J; g = 0 and the bodies' rates stay zero: the whole energy) and the
    angular momentum about the origin (kg m^2/s)."""
    s = world.state()
    m_u, m_l = cfg.vehicle.mass_kg, cfg.payload.mass_kg
    e = 0.5 * m_u * np.sum(s.uav_velocity_ned_m_s ** 2) + 0.5 * m_l * np.sum(
        s.payload_velocity_ned_m_s ** 2)
    h = m_u * np.cross(s.uav_position_ned_m, s.uav_velocity_ned_m_s).sum(0) + m_l * np.cross(
        s.payload_position_ned_m, s.payload_velocity_ned_m_s)
    return float(e), h


def _planar_spin_with_wobble(cfg: WorldConfig, omega_rad_s: float) -> InitialState:
    """Three UAVs circling the payload on horizontal wires, plus a 3 m/s wobble (kept tangent
    to the wires): the motion is no rigid rotation, the tensions vary along it."""
    m, d = cfg.n_uavs, cfg.wires.length_m
    ang = 2 * np.pi * np.arange(1, m + 1) / m
    pos = np.stack([d * np.cos(ang), d * np.sin(ang), np.full(m, -50.0)], axis=1)
    vel = omega_rad_s * np.stack([-d * np.sin(ang), d * np.cos(ang), np.zeros(m)], axis=1)
    vel += np.random.default_rng(1).normal(size=(m, 3)) * 3.0
    load = np.array([0.0, 0.0, -50.0])
    vel, load_vel = _tangent(cfg, pos, load, vel, np.zeros(3))
    return InitialState(uav_position_ned_m=pos, payload_position_ned_m=load,
                        uav_velocity_ned_m_s=vel, payload_velocity_ned_m_s=load_vel,
                        rotor_speed_rad_s=np.zeros((m, 4)))


def _tilted_rigid_spin(cfg: WorldConfig, omega_rad_s: float) -> InitialState:
    """Three UAVs at unequal places on the wire sphere above the payload, the whole set turning
    rigidly about a tilted axis through its centre of mass (unequal tensions, 3D motion; of the
    random such sets, one whose wires stay taut for 30 s at 1 and 4 kHz: many lose a wire
    for real, the slack time the same at both rates)."""
    rng = np.random.default_rng(5)
    m, d = cfg.n_uavs, cfg.wires.length_m
    u = rng.normal(size=(m, 3))
    u[:, 2] = -np.abs(u[:, 2]) * 0.5
    u /= np.linalg.norm(u, axis=1)[:, None]
    load = np.array([0.0, 0.0, -50.0])
    pos = load + d * u
    mass = np.array([cfg.vehicle.mass_kg] * m + [cfg.payload.mass_kg])
    p = np.vstack([pos, load])
    c = (mass[:, None] * p).sum(0) / mass.sum()
    axis = np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=3)
    v = omega_rad_s * np.cross(axis / np.linalg.norm(axis), p - c)
    return InitialState(uav_position_ned_m=pos, payload_position_ned_m=load,
                        uav_velocity_ned_m_s=v[:m], payload_velocity_ned_m_s=v[m],
                        rotor_speed_rad_s=np.zeros((m, 4)))


@pytest.mark.parametrize("build", [_planar_spin_with_wobble, _tilted_rigid_spin])
def test_fast_spin_keeps_every_wire_taut_and_conserves_energy_and_momentum(build):
    """10 rad/s, g = 0, no thrust, no drag, 30 s at the default 1 kHz (issue 15: with only the
    stretching drift corrected, these lost 0.2-1.3 % of their energy to 56-156 false slack
    flips; a spin of 10 rad/s elsewhere lost 37 %)."""
    cfg = dataclasses.replace(dragless_config(3), gravity_m_s2=0.0)
    assert cfg.physics_rate_hz == 1000.0
    world = World(cfg, build(cfg, 10.0), atmosphere=_still_air())
    assert np.all(world.state().wire_taut)
    e0, h0 = _energy_and_angular_momentum(cfg, world)
    zero = np.zeros((3, 4))
    max_de = max_dh = 0.0
    min_tension = np.inf
    for _ in range(300):  # 30 s in 0.1 s chunks
        world.step_rotor_speeds(zero, 100)
        e, h = _energy_and_angular_momentum(cfg, world)
        max_de = max(max_de, abs(e - e0) / e0)
        max_dh = max(max_dh, float(np.linalg.norm(h - h0) / np.linalg.norm(h0)))
        min_tension = min(min_tension, float(world.wire_tension_n.min()))
    s = world.state()
    print(f"{build.__name__}: 30 s at 10 rad/s: energy drift {max_de:.2e}, angular momentum "
          f"{max_dh:.2e} (relative), least tension {min_tension:.1f} N, slack time "
          f"{s.slack_time_s.max()} s")
    assert world.time_s == 30.0
    # slack time accumulates at every physics step a wire is slack: 0 means never
    assert np.all(s.slack_time_s == 0.0) and np.all(s.wire_taut)
    assert min_tension > 0.0
    assert max_de < 1e-6
    assert max_dh < 1e-6
    assert float(np.max(np.abs(s.wire_length_m - cfg.wires.length_m))) < 1e-9


def _enumerated_lcp(s: np.ndarray, rate: np.ndarray, tol: float) -> list[np.ndarray]:
    """Every lam (M,) of lam >= 0, rate - s lam <= 0, complementary, found by trying each set P
    of pulling wires (rate_P = s_PP lam_P); at least one exists since s is positive definite."""
    m = rate.shape[0]
    found = []
    for k in range(m + 1):
        for pulling in itertools.combinations(range(m), k):
            p = list(pulling)
            lam = np.zeros(m)
            if p:
                lam[p] = np.linalg.solve(s[np.ix_(p, p)], rate[p])
            if np.all(lam >= -tol) and np.all(rate - s @ lam <= tol):
                found.append(lam)
    assert found, "no complementary solution (S is positive definite: impossible)"
    return found


def _reference_snap(cfg: WorldConfig, pos, load, vel, load_vel):
    """The inelastic snap by enumeration: among all sets P of pulling wires, the one whose
    impulses (rate_P + S_PP lam_P = 0) are all >= 0 and leave no other wire stretching.
    Returns the impulses lam (M,) (N s per metre of wire vector: the impulse on UAV i is
    -lam_i L_i), the velocities after, and whether holding every wire at its length (one
    bilateral solve) would have made some wire push."""
    m = cfg.n_uavs
    a_uk, _ = wire_constraint_rows(pos, vel, load, load_vel)
    inv_m = 1.0 / np.concatenate([np.full(3 * m, cfg.vehicle.mass_kg),
                                  np.full(3, cfg.payload.mass_kg)])
    q = np.concatenate([vel.ravel(), load_vel])
    rate = a_uk @ q
    s = a_uk @ (inv_m[:, None] * a_uk.T)
    tol = 1e-12 * np.abs(s).max() * max(1.0, np.abs(rate).max())
    found = _enumerated_lcp(s, rate, tol)
    lam = found[0]
    for other in found[1:]:  # degenerate sets give the same solution
        np.testing.assert_allclose(other, lam, atol=1e-9)
    q_after = q - inv_m * (a_uk.T @ lam)
    bilateral_pushes = bool(np.any(np.linalg.solve(s, rate) < -tol))
    return lam, q_after[: 3 * m].reshape(m, 3), q_after[3 * m:], bilateral_pushes


def test_snaps_never_push_never_add_energy_and_match_the_complementarity_solution():
    """3,000 geometries, M = 2-6: wires at their length, one snapping (stretching at 1-6 m/s),
    each other wire at random already taut (no stretching rate), stretching too or
    separating. Through ``World.reset``, the routine every step's snap uses."""
    rng = np.random.default_rng(15)
    worlds = {m: World(WorldConfig(n_uavs=m), _initial_at_rest(WorldConfig(n_uavs=m)),
                       atmosphere=_still_air(5.0)) for m in range(2, 7)}
    worst_diff = 0.0
    worst_gain = -np.inf
    most_lost = 0.0
    n_pushing_before = n_separating = n_cases = 0
    for _ in range(3000):
        m = int(rng.integers(2, 7))
        world = worlds[m]
        cfg = world.config
        d = cfg.wires.length_m
        u = rng.normal(size=(m, 3))
        u[:, 2] = -np.abs(u[:, 2]) - 0.2  # UAVs above the payload
        u /= np.linalg.norm(u, axis=1)[:, None]
        load = np.array([0.0, 0.0, -20.0])
        pos = load + d * u
        vel = rng.normal(size=(m, 3)) * 2.0
        load_vel = rng.normal(size=3) * 1.0
        # the taut ones: no stretching rate; then the snapping one gets its rate
        taut = rng.random(m) < 0.6
        snapping = int(rng.integers(m))
        taut[snapping] = False
        if taut.any():
            sub = dataclasses.replace(cfg, n_uavs=int(taut.sum()))
            v_t, load_vel = _tangent(sub, pos[taut], load, vel[taut], load_vel)
            vel[taut] = v_t
        rel = vel[snapping] - load_vel
        vel[snapping] += u[snapping] * (rng.uniform(1.0, 6.0) - u[snapping] @ rel)
        lam_ref, vel_ref, load_vel_ref, pushes = _reference_snap(cfg, pos, load, vel, load_vel)
        n_pushing_before += int(pushes)
        init = InitialState(uav_position_ned_m=pos, payload_position_ned_m=load,
                            uav_velocity_ned_m_s=vel, payload_velocity_ned_m_s=load_vel)
        m_u, m_l = cfg.vehicle.mass_kg, cfg.payload.mass_kg
        e_before = 0.5 * m_u * np.sum(vel ** 2) + 0.5 * m_l * np.sum(load_vel ** 2)
        p_before = m_u * vel.sum(0) + m_l * load_vel
        world.reset(init)
        s = world.state()
        v_after, lv_after = s.uav_velocity_ned_m_s, s.payload_velocity_ned_m_s
        # the impulse on each UAV is along its wire, toward the payload (a pull), or zero
        impulse = m_u * (v_after - vel)
        lvec = pos - load
        along = -np.einsum("ij,ij->i", impulse, lvec) / np.einsum("ij,ij->i", lvec, lvec)
        np.testing.assert_allclose(impulse, -along[:, None] * lvec, atol=1e-9)
        assert np.all(along >= -1e-12), ("a wire pushed", along)
        e_after = 0.5 * m_u * np.sum(v_after ** 2) + 0.5 * m_l * np.sum(lv_after ** 2)
        assert e_after <= e_before * (1 + 1e-12), (e_before, e_after)
        np.testing.assert_allclose(m_u * v_after.sum(0) + m_l * lv_after, p_before, atol=1e-9)
        diff = max(float(np.abs(v_after - vel_ref).max()), float(np.abs(lv_after - load_vel_ref).max()))
        assert diff < 1e-9, diff
        np.testing.assert_allclose(along, lam_ref, atol=1e-9)
        # after the snap no wire stretches, and the wires with no impulse are slack exactly
        # when they separate
        rate = np.einsum("ij,ij->i", lvec, v_after - lv_after)
        assert np.all(rate <= 1e-9)
        n_separating += int(np.sum(rate < -1e-9))
        worst_diff = max(worst_diff, diff)
        worst_gain = max(worst_gain, (e_after - e_before) / e_before)
        most_lost = min(most_lost, (e_after - e_before) / e_before)
        n_cases += 1
    print(f"{n_cases} snaps: worst velocity difference from the enumerated solution "
          f"{worst_diff:.1e} m/s, relative energy change from {most_lost:.2f} to {worst_gain:.1e}, "
          f"{n_pushing_before} where holding every wire at length would push, {n_separating} "
          f"wires separating after")
    assert n_pushing_before > 100  # the cases a bilateral (or one-at-a-time) snap gets wrong


def _initial_at_rest(cfg: WorldConfig) -> InitialState:
    m, d = cfg.n_uavs, cfg.wires.length_m
    ang = 2 * np.pi * np.arange(1, m + 1) / m
    pos = np.stack([5.0 * np.cos(ang), 5.0 * np.sin(ang), np.full(m, -20.0)], axis=1)
    return InitialState(uav_position_ned_m=pos,
                        payload_position_ned_m=np.array([0.0, 0.0, -20.0 + np.sqrt(d * d - 25.0)]))


def test_wire_forces_are_the_acceleration_level_complementarity_solution():
    """Random states (M = 2-6, random velocities, tilts and rotor speeds, so that some wires
    would have to push): the compiled derivative's wire forces equal the enumerated solution
    of the acceleration-level problem (tensions >= 0, no wire's length accelerating outward,
    complementary)."""
    from vehicle_sim import dynamics as dyn

    rng = np.random.default_rng(4)
    worlds = {m: World(dragless_config(m), _initial_at_rest(dragless_config(m)),
                       atmosphere=_still_air(5.0)) for m in range(2, 7)}
    n_some_slack = 0
    for _ in range(400):
        m = int(rng.integers(2, 7))
        world = worlds[m]
        cfg = world.config
        y = world.state_vector
        for i in range(m):
            b = dyn.UAV_STRIDE * i
            y[b + 3: b + 6] = rng.normal(size=3)
            q = rng.normal(size=4) * [1, 0.4, 0.4, 0.4] + [2, 0, 0, 0]
            y[b + 6: b + 10] = q / np.linalg.norm(q)
            y[b + 13: b + 17] = rng.uniform(0, 1000, size=4)
        y[-3:] = rng.normal(size=3)
        out_free, out, mu, act, _ = derivatives_free_and_wired(world, y,
                                                                np.full((m, 4), 500.0))
        uav = y[: dyn.UAV_STRIDE * m].reshape(m, -1)
        a_uk, b_uk = wire_constraint_rows(uav[:, 0:3], uav[:, 3:6], y[-6:-3], y[-3:])
        free = np.concatenate([out_free[: dyn.UAV_STRIDE * m].reshape(m, -1)[:, 3:6].ravel(),
                               out_free[-3:]])
        inv_m = 1.0 / np.concatenate([np.full(3 * m, cfg.vehicle.mass_kg),
                                      np.full(3, cfg.payload.mass_kg)])
        s = a_uk @ (inv_m[:, None] * a_uk.T)
        q = b_uk - a_uk @ free  # stretching acceleration with no wire force is -q
        tol = 1e-10 * np.abs(s).max() * max(1.0, np.abs(q).max())
        # mu = -lam of the problem with rate -q: pulls lam >= 0, s mu - q <= 0
        ref = -_enumerated_lcp(s, -q, tol)[0]
        np.testing.assert_allclose(mu, ref, atol=1e-9 * max(1.0, np.abs(ref).max()))
        assert np.all(mu <= 1e-12)
        n_some_slack += int(not np.all(act))
        got = np.concatenate([out[: dyn.UAV_STRIDE * m].reshape(m, -1)[:, 3:6].ravel(), out[-3:]])
        np.testing.assert_allclose(got, free + inv_m * (a_uk.T @ mu), atol=1e-9 * np.abs(free).max())
    print(f"400 states: {n_some_slack} with some wire slack by complementarity")
    assert n_some_slack > 50
