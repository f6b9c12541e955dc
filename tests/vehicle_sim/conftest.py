"""Worlds for the physics tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from common.airframe import VehicleParams
from vehicle_sim.params import PayloadParams, WorldConfig


def dragless_config(n_uavs: int = 4, **vehicle_overrides: float) -> WorldConfig:
    """A world with every aerodynamic force off (drag, damping), for conservation tests."""
    vehicle = dataclasses.replace(
        VehicleParams(),
        drag_area_m2=0.0,
        linear_drag_n_s_m=0.0,
        rotational_damping_n_m_s=0.0,
        **vehicle_overrides,
    )
    return WorldConfig(n_uavs=n_uavs, vehicle=vehicle, payload=PayloadParams(drag_area_m2=0.0))


def derivatives_free_and_wired(world, y: np.ndarray, rotor_cmd: np.ndarray):
    """dy/dt of state y with no wire (free) and with every wire a candidate (wired), and the
    latter's multipliers mu (M,), pulling set (M,) and wire vectors (M, 3)."""
    from vehicle_sim import dynamics as dyn

    m = world.config.n_uavs
    air = world.atmosphere
    out_free, out = np.empty_like(y), np.empty_like(y)
    mu, act = np.empty(m), np.empty(m, dtype=np.bool_)
    lv, rhs = np.empty((m, 3)), np.empty(m)
    args = (rotor_cmd, world._vp, world._ws, np.zeros((m, 3)))
    dyn.derivative(0.0, y, *args, np.zeros(m, np.bool_), air.table, air.scalars,
                   out_free, mu, act, lv, rhs)
    dyn.derivative(0.0, y, *args, np.ones(m, np.bool_), air.table, air.scalars,
                   out, mu, act, lv, rhs)
    return out_free, out, mu, act, lv
