"""Physical parameters of the world: vehicles, payload, wires, integrator.

The paper fixes m = 1.4 kg, d_UAV = 0.3 m, m_l = 0.4 kg (section 6). Everything else is ours and
is chosen for a 1.4 kg quadrotor of that size, taken from the 3DR Iris as modelled in PX4's
SITL Gazebo models (``iris.sdf``: mass 1.5 kg, Ixx = Iyy = 0.029125, Izz = 0.055225 kg m^2,
motor constant 5.84e-6 N/(rad/s)^2, moment constant 0.06 m, max rotor speed 1100 rad/s, motor
time constant 0.0125 s up), with the inertia scaled by mass. The drag areas are order-of-magnitude
figures for a small quadrotor (C_d A ~ 0.03-0.06 m^2) and a compact 0.4 kg payload.

The arrays these dataclasses pack into (``pack()``) are what the compiled kernels read; the index
constants below are their only layout definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.airframe import GRAVITY_M_S2, VehicleParams
from common.validation import check_positive, check_range


@dataclass(frozen=True)
class PayloadParams:
    """The point-mass payload of (5)."""

    mass_kg: float = 0.4
    drag_area_m2: float = 0.01

    def __post_init__(self) -> None:
        check_positive("payload.mass_kg", self.mass_kg)
        check_range("payload.drag_area_m2", self.drag_area_m2, 0.0, 10.0)


@dataclass(frozen=True)
class WireParams:
    """Inextensible massless wires from each UAV's CoG to the payload's (paper, section 2)."""

    length_m: float = 6.0  # d_wire; the paper leaves it open, it must exceed l_max = 5 m (13b)
    max_tension_n: float = 30.0  # limit used by the mission-completion check

    def __post_init__(self) -> None:
        check_range("wires.length_m", self.length_m, 0.1, 100.0)
        check_positive("wires.max_tension_n", self.max_tension_n)


@dataclass(frozen=True)
class WorldConfig:
    """Everything the physics needs besides the atmosphere."""

    n_uavs: int = 4
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    payload: PayloadParams = field(default_factory=PayloadParams)
    wires: WireParams = field(default_factory=WireParams)
    physics_rate_hz: float = 1000.0
    gravity_m_s2: float = GRAVITY_M_S2
    has_payload: bool = True  # False: UAVs alone (no wires); the payload's state stays frozen

    def __post_init__(self) -> None:
        if not isinstance(self.n_uavs, int) or isinstance(self.n_uavs, bool):
            raise ValueError(f"world.n_uavs = {self.n_uavs!r} must be an integer in [1, 64]")
        check_range("world.n_uavs", self.n_uavs, 1, 64)
        check_range("world.physics_rate_hz", self.physics_rate_hz, 100.0, 100000.0)
        check_range("world.gravity_m_s2", self.gravity_m_s2, 0.0, 100.0)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.physics_rate_hz

    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed that carries the vehicle plus an equal share of the payload, level."""
        share = self.payload.mass_kg / self.n_uavs if self.has_payload else 0.0
        weight = (self.vehicle.mass_kg + share) * self.gravity_m_s2
        return math.sqrt(weight / (4.0 * self.vehicle.thrust_coefficient_n_s2))

    def hover_motor_commands(self) -> np.ndarray:
        """(M, 4) normalised motor commands of that rotor speed (World.step's input)."""
        return np.full((self.n_uavs, 4),
                       self.hover_rotor_speed_rad_s() / self.vehicle.rotor_speed_max_rad_s)
