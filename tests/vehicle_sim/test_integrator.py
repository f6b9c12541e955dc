"""Determinism and step-size convergence of the integrator (issue 2, item 7), bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.airframe import VehicleParams
from vehicle_sim.atmosphere import Atmosphere, AtmosphereConfig, GustConfig, TurbulenceConfig
from vehicle_sim.params import PayloadParams, WireParams, WorldConfig
from vehicle_sim.world import World, equilibrium_hover, formation_initial_state

AIR = AtmosphereConfig(
    mean_wind_ned_m_s=(1.0, 0.5, 0.0),
    turbulence=TurbulenceConfig(w20_m_s=5.0),
    gust=GustConfig(amplitude_ned_m_s=(1.0, 1.0, 0.0), start_s=2.0, length_m=10.0),
)


def _open_loop_run(rate_hz: float, seconds: float = 10.0, seed: int = 11) -> World:
    """Hover commands plus a small differential sinusoid (roll and pitch), turbulence on."""
    cfg = WorldConfig(physics_rate_hz=rate_hz)
    init = equilibrium_hover(cfg, formation_initial_state(cfg, radius_m=5.0))
    world = World(cfg, init, atmosphere=Atmosphere(AIR, duration_s=seconds + 1, seed=seed))
    hover = init.rotor_speed_rad_s / cfg.vehicle.rotor_speed_max_rad_s
    pattern = np.array([1.0, -1.0, 1.0, -1.0])  # front-right/rear-left vs the others: roll
    for k in range(int(round(seconds / 0.01))):
        t = k * 0.01
        cmd = hover + 0.004 * math.sin(2 * math.pi * 0.5 * t) * pattern[None, :]
        world.step(cmd, 0.01)
    return world


def test_same_seed_same_trajectory_bitwise():
    a = _open_loop_run(1000.0, seconds=3.0)
    b = _open_loop_run(1000.0, seconds=3.0)
    assert np.array_equal(a.state_vector, b.state_vector)
    c = _open_loop_run(1000.0, seconds=3.0, seed=12)
    assert not np.array_equal(a.state_vector, c.state_vector)


def test_halving_the_step_changes_the_state_by_under_a_millimetre():
    coarse = _open_loop_run(1000.0).state()
    fine = _open_loop_run(2000.0).state()
    # the run must have been disturbed for this to mean anything
    assert np.max(np.abs(coarse.payload_velocity_ned_m_s)) > 0.05
    assert np.all(coarse.wire_taut) and np.all(fine.wire_taut)
    dp = np.max(np.abs(coarse.uav_position_ned_m - fine.uav_position_ned_m))
    dl = np.max(np.abs(coarse.payload_position_ned_m - fine.payload_position_ned_m))
    print(f"step halving after 10 s: UAV {dp * 1e3:.4f} mm, payload {dl * 1e3:.4f} mm")
    assert dp < 1e-3 and dl < 1e-3


def test_bad_motor_commands_are_clamped_and_counted_never_propagated():
    cfg = WorldConfig()
    init = equilibrium_hover(cfg, formation_initial_state(cfg))
    world = World(cfg, init)
    cmd = init.rotor_speed_rad_s / cfg.vehicle.rotor_speed_max_rad_s
    bad = cmd.copy()
    bad[0, 0] = np.nan
    bad[1, 2] = np.inf
    bad[2, 1] = -3.0
    bad[3, 3] = 7.0
    world.step(bad, 0.01)
    assert world.bad_commands == 4
    s = world.state()
    assert np.all(np.isfinite(world.state_vector))
    assert np.all(s.rotor_speed_rad_s <= cfg.vehicle.rotor_speed_max_rad_s)
    assert np.all(s.rotor_speed_rad_s >= 0.0)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: VehicleParams(mass_kg=-1.0), "vehicle.mass_kg"),
        (lambda: VehicleParams(mass_kg=float("nan")), "vehicle.mass_kg"),
        (lambda: VehicleParams(inertia_kg_m2=(0.1, 0.0, 0.1)), "vehicle.inertia_kg_m2[1]"),
        (lambda: VehicleParams(arm_length_m=0.5), "vehicle.arm_length_m"),
        (lambda: PayloadParams(mass_kg=0.0), "payload.mass_kg"),
        (lambda: WireParams(length_m=float("inf")), "wires.length_m"),
        (lambda: WorldConfig(n_uavs=0), "world.n_uavs"),
        (lambda: WorldConfig(physics_rate_hz=50.0), "world.physics_rate_hz"),
    ],
)
def test_non_physical_config_is_refused_naming_the_field(build, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        build()


def test_initial_state_with_overlong_wire_is_refused():
    cfg = WorldConfig()
    init = formation_initial_state(cfg)
    moved = dataclasses.replace(init, payload_position_ned_m=init.payload_position_ned_m + 1.0)
    with pytest.raises(ValueError, match="wire"):
        World(cfg, moved)
