"""The airframe: one X-quadrotor's physical parameters, shared by the physics (vehicle_sim) and
the flight control (onboard's inner loop), and the packed array the compiled kernels read.

The paper fixes m = 1.4 kg, d_UAV = 0.3 m (section 6). Everything else is ours and is chosen for
a 1.4 kg quadrotor of that size, taken from the 3DR Iris as modelled in PX4's SITL Gazebo models
(``iris.sdf``: mass 1.5 kg, Ixx = Iyy = 0.029125, Izz = 0.055225 kg m^2, motor constant
5.84e-6 N/(rad/s)^2, moment constant 0.06 m, max rotor speed 1100 rad/s, motor time constant
0.0125 s up), with the inertia scaled by mass. The drag area is an order-of-magnitude figure for
a small quadrotor (C_d A ~ 0.03-0.06 m^2). The index constants below are the packed array's only
layout definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.validation import check_positive, check_range

GRAVITY_M_S2 = 9.80665

# Layout of the packed vehicle parameter array (float64) read by vehicle_sim.dynamics.
VP_MASS, VP_IXX, VP_IYY, VP_IZZ, VP_ARM, VP_KF, VP_KM, VP_TAU_MOTOR = range(8)
VP_OMEGA_MAX, VP_CDA, VP_LIN_DRAG, VP_ROT_DAMP = range(8, 12)
VP_SIZE = 12


@dataclass(frozen=True)
class VehicleParams:
    """One X-quadrotor (all M are identical, as in the paper).

    Body frame FRD (x forward, y right, z down); the body-to-NED rotation is a unit quaternion
    (w, x, y, z). Rotor order and spin follow PX4's quad-X: 1 front-right CCW, 2 rear-left CCW,
    3 front-left CW, 4 rear-right CW (seen from above). Thrust of rotor k is kf * w_k^2 along
    -z_body; its reaction torque is +/- km_m * thrust about z_body (+ for CCW rotors).
    """

    mass_kg: float = 1.4
    radius_m: float = 0.3  # d_UAV: radius of the circle around the vehicle (paper, section 4)
    inertia_kg_m2: tuple[float, float, float] = (0.02718, 0.02718, 0.05154)  # Iris scaled 1.4/1.5
    arm_length_m: float = 0.18  # centre to rotor hub; hub + 8" prop (0.10 m) < d_UAV
    thrust_coefficient_n_s2: float = 5.84e-6  # kf, N/(rad/s)^2
    torque_ratio_m: float = 0.06  # km: reaction torque per newton of thrust
    motor_time_constant_s: float = 0.0125
    rotor_speed_max_rad_s: float = 1100.0
    drag_area_m2: float = 0.04  # C_d * A for quadratic drag on the air-relative velocity
    linear_drag_n_s_m: float = 0.1  # rotor (induced/blade-flapping) drag, proportional to airspeed
    rotational_damping_n_m_s: float = 0.002  # aerodynamic moment per rad/s relative to the air

    def __post_init__(self) -> None:
        check_positive("vehicle.mass_kg", self.mass_kg)
        check_positive("vehicle.radius_m", self.radius_m)
        if len(self.inertia_kg_m2) != 3:
            raise ValueError(f"vehicle.inertia_kg_m2 = {self.inertia_kg_m2!r} needs 3 values")
        for k, v in enumerate(self.inertia_kg_m2):
            check_positive(f"vehicle.inertia_kg_m2[{k}]", v)
        check_range("vehicle.arm_length_m", self.arm_length_m, 0.0, self.radius_m, lo_open=True)
        check_positive("vehicle.thrust_coefficient_n_s2", self.thrust_coefficient_n_s2)
        check_range("vehicle.torque_ratio_m", self.torque_ratio_m, 0.0, 1.0)
        check_range("vehicle.motor_time_constant_s", self.motor_time_constant_s, 1e-4, 1.0)
        check_positive("vehicle.rotor_speed_max_rad_s", self.rotor_speed_max_rad_s)
        check_range("vehicle.drag_area_m2", self.drag_area_m2, 0.0, 10.0)
        check_range("vehicle.linear_drag_n_s_m", self.linear_drag_n_s_m, 0.0, 100.0)
        check_range("vehicle.rotational_damping_n_m_s", self.rotational_damping_n_m_s, 0.0, 10.0)

    @property
    def max_thrust_n(self) -> float:
        """Total thrust with all four rotors at full speed."""
        return 4.0 * self.thrust_coefficient_n_s2 * self.rotor_speed_max_rad_s**2

    def pack(self) -> np.ndarray:
        vp = np.zeros(VP_SIZE)
        vp[VP_MASS] = self.mass_kg
        vp[VP_IXX], vp[VP_IYY], vp[VP_IZZ] = self.inertia_kg_m2
        vp[VP_ARM] = self.arm_length_m
        vp[VP_KF] = self.thrust_coefficient_n_s2
        vp[VP_KM] = self.torque_ratio_m
        vp[VP_TAU_MOTOR] = self.motor_time_constant_s
        vp[VP_OMEGA_MAX] = self.rotor_speed_max_rad_s
        vp[VP_CDA] = self.drag_area_m2
        vp[VP_LIN_DRAG] = self.linear_drag_n_s_m
        vp[VP_ROT_DAMP] = self.rotational_damping_n_m_s
        return vp
