"""Worlds for the physics tests."""

from __future__ import annotations

import dataclasses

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
