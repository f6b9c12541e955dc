"""The inner loop (paper, section 3 and Figure 3; attitude and altitude after Mahony, Kumar and
Corke 2012, ref. [19]): velocity reference -> pitch/roll references -> torques and collective
thrust -> motor commands. Runs every dt_inner = 0.01 s.

Sign conventions (NED world, FRD body, ZYX Euler angles as in MAVLink): a positive pitch is
nose up, so a *negative* pitch accelerates the vehicle forward; a positive roll (right side
down) accelerates it to the right. In the heading frame (forward f, right r, yaw psi):

    a_f = -g tan(theta),    a_r = g tan(phi) / cos(theta)

Velocity loop: the two PIDs of the paper act on e = V_ref - V (north/east, rotated into the
heading frame) and give the horizontal acceleration a = a_ff + Kp e + Ki int(e) + Kd de/dt, which
the exact relations above turn into the pitch and roll references (for small angles this is the
paper's theta = PID(e_x), phi = PID(e_y) with gains divided by g). a_ff is the MPC's acceleration.
Altitude hold: a PID on the altitude error with a feed-forward of the vehicle's weight and its
share of the payload gives the collective thrust, divided by cos(phi) cos(theta).
Attitude: a PD on the SO(3) attitude error (e_R = vee(R_d^T R - R^T R_d) / 2) with
gyroscopic compensation gives the body torques. Mixer: the inverse of the quad-X allocation,
with saturation that sacrifices yaw first, then collective, never roll and pitch if avoidable.
Anti-windup: each integrator is clamped and frozen while its output saturates. The altitude
integrator leaks (time constant ``alt_integral_tau_s``), so that M vehicles holding one payload
on M > 3 wires share its weight like springs instead of fighting over it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from common.airframe import GRAVITY_M_S2, VehicleParams
from common.frames import quat_to_rotation
from common.validation import check_positive, check_range


@dataclass(frozen=True)
class InnerLoopParams:
    """Gains and limits of the inner loop (the paper leaves them open; tuned here)."""

    dt_s: float = 0.01  # Delta t_inner
    vel_kp_1_s: float = 2.5  # m/s^2 per m/s
    vel_ki_1_s2: float = 0.8
    vel_kd: float = 0.05  # m/s^2 per m/s^2
    vel_integral_limit_m_s2: float = 3.0
    max_tilt_deg: float = 30.0
    alt_kp_1_s2: float = 9.0
    alt_ki_1_s3: float = 2.0
    alt_kd_1_s: float = 6.0
    alt_integral_limit_m_s2: float = 3.0
    # The altitude integrator forgets with this time constant: a finite static stiffness
    # m (alt_kp + alt_ki tau), 29 m/s^2 per m here. With more wires than the payload's three
    # degrees of freedom the load sharing is statically indeterminate; M pure integrators
    # (infinitely stiff at DC) let it wander until wires go slack (issue 15: a calm six-UAV
    # slalom flew 20.5 s and 12.3 s on slack wires 1 and 5; with the leak, none).
    alt_integral_tau_s: float = 10.0
    att_kp_1_s2: float = 225.0  # (15 rad/s)^2: attitude natural frequency 15 rad/s
    att_kd_1_s: float = 30.0  # critically damped
    yaw_kp_1_s2: float = 16.0
    yaw_kd_1_s: float = 8.0
    payload_share_kg: float = 0.1  # m_l / M, the known part of the load carried by this UAV

    def __post_init__(self) -> None:
        check_range("inner.dt_s", self.dt_s, 1e-4, 0.1)
        for name in ("vel_kp_1_s", "alt_kp_1_s2", "alt_kd_1_s", "att_kp_1_s2", "att_kd_1_s",
                     "yaw_kp_1_s2", "yaw_kd_1_s"):
            check_positive(f"inner.{name}", getattr(self, name))
        for name in ("vel_ki_1_s2", "vel_kd", "alt_ki_1_s3", "vel_integral_limit_m_s2",
                     "alt_integral_limit_m_s2", "payload_share_kg"):
            check_range(f"inner.{name}", getattr(self, name), 0.0, 1e4)
        check_range("inner.max_tilt_deg", self.max_tilt_deg, 1.0, 60.0)
        check_range("inner.alt_integral_tau_s", self.alt_integral_tau_s, 10.0 * self.dt_s, 1e9)


@dataclass(frozen=True)
class VehicleMeasurement:
    """What the inner loop needs of the vehicle's state (NED, FRD)."""

    position_ned_m: np.ndarray  # (3,)
    velocity_ned_m_s: np.ndarray  # (3,)
    quat_wxyz: np.ndarray  # (4,)
    rate_frd_rad_s: np.ndarray  # (3,)


# Layout of the packed gain array read by the kernel.
(G_DT, G_VKP, G_VKI, G_VKD, G_VINT, G_TANMAX, G_AKP, G_AKI, G_AKD, G_AINT, G_RKP, G_RKD, G_YKP,
 G_YKD, G_MASS, G_G, G_FMAX, G_KF, G_WMAX, G_IXX, G_IYY, G_IZZ, G_AKEEP) = range(23)
G_SIZE = 23


def allocation_inverse(vehicle: VehicleParams) -> np.ndarray:
    """Inverse of the quad-X allocation: rotor thrusts (4,) = inv @ [T, tau_x, tau_y, tau_z]."""
    a = vehicle.arm_length_m / math.sqrt(2.0)
    km = vehicle.torque_ratio_m
    # rows: collective thrust, roll, pitch, yaw torque; columns: rotors 1..4 (PX4 quad-X)
    alloc = np.array([[1.0, 1.0, 1.0, 1.0], [-a, a, a, -a], [a, -a, a, -a],
                      [km, km, -km, -km]])
    return np.linalg.inv(alloc)


@numba.njit(cache=True)
def inner_kernel(g, alloc_inv, pos, vel, quat, rate, v_ref, a_ff, alt_ref, yaw_ref,
                 vel_int, alt_int, prev_err, has_prev, saturated, cmd):
    """One inner step for n vehicles (row i of every array); integrator states updated in place.

    pos, vel (n, 3) NED; quat (n, 4) wxyz; rate (n, 3) FRD; v_ref, a_ff (n, 2) NE; alt_ref,
    yaw_ref (n,); vel_int (n, 2), alt_int (n,), prev_err (n, 2), has_prev (n,) bool;
    saturated (n,) int counters; cmd (n, 4) written: normalised rotor commands.
    """
    n = pos.shape[0]
    dt = g[G_DT]
    grav = g[G_G]
    rot = np.empty((3, 3))
    rd = np.empty((3, 3))
    for i in range(n):
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        quat_to_rotation(qw, qx, qy, qz, rot)
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(min(max(2.0 * (qw * qy - qz * qx), -1.0), 1.0))
        # velocity PIDs -> horizontal acceleration
        en = v_ref[i, 0] - vel[i, 0]
        ee = v_ref[i, 1] - vel[i, 1]
        dn = (en - prev_err[i, 0]) / dt if has_prev[i] else 0.0
        de = (ee - prev_err[i, 1]) / dt if has_prev[i] else 0.0
        prev_err[i, 0] = en
        prev_err[i, 1] = ee
        has_prev[i] = True
        an = a_ff[i, 0] + g[G_VKP] * en + g[G_VKD] * dn + vel_int[i, 0]
        ae = a_ff[i, 1] + g[G_VKP] * ee + g[G_VKD] * de + vel_int[i, 1]
        a_lim = grav * g[G_TANMAX]
        norm = math.sqrt(an * an + ae * ae)
        if norm > a_lim:
            an *= a_lim / norm
            ae *= a_lim / norm
        else:  # conditional integration (anti-windup)
            lim = g[G_VINT]
            vel_int[i, 0] = min(max(vel_int[i, 0] + g[G_VKI] * en * dt, -lim), lim)
            vel_int[i, 1] = min(max(vel_int[i, 1] + g[G_VKI] * ee * dt, -lim), lim)
        # heading frame -> pitch and roll references
        c, s = math.cos(yaw_ref[i]), math.sin(yaw_ref[i])
        a_fwd = c * an + s * ae
        a_right = -s * an + c * ae
        pitch_ref = -math.atan2(a_fwd, grav)
        roll_ref = math.atan2(a_right * math.cos(pitch_ref), grav)
        # altitude hold -> collective thrust
        e_alt = alt_ref[i] + pos[i, 2]
        climb = -vel[i, 2]
        az = g[G_AKP] * e_alt - g[G_AKD] * climb + alt_int[i]
        tilt_cos = max(math.cos(roll) * math.cos(pitch), 0.5)
        thrust = g[G_MASS] * (grav + az) / tilt_cos
        if 0.0 < thrust < 4.0 * g[G_FMAX]:
            lim = g[G_AINT]
            alt_int[i] = min(max(alt_int[i] * g[G_AKEEP] + g[G_AKI] * e_alt * dt, -lim), lim)
        # attitude PD on SO(3): e_R = vee(R_d^T R - R^T R_d) / 2
        cr, sr = math.cos(roll_ref / 2), math.sin(roll_ref / 2)
        cp, sp = math.cos(pitch_ref / 2), math.sin(pitch_ref / 2)
        cy, sy = math.cos(yaw_ref[i] / 2), math.sin(yaw_ref[i] / 2)
        quat_to_rotation(cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, rd)
        m21 = 0.0
        m02 = 0.0
        m10 = 0.0
        for k in range(3):
            m21 += rd[k, 2] * rot[k, 1] - rot[k, 2] * rd[k, 1]
            m02 += rd[k, 0] * rot[k, 2] - rot[k, 0] * rd[k, 2]
            m10 += rd[k, 1] * rot[k, 0] - rot[k, 1] * rd[k, 0]
        ex, ey, ez = 0.5 * m21, 0.5 * m02, 0.5 * m10
        wx, wy, wz = rate[i, 0], rate[i, 1], rate[i, 2]
        ixx, iyy, izz = g[G_IXX], g[G_IYY], g[G_IZZ]
        tx = ixx * (-g[G_RKP] * ex - g[G_RKD] * wx) + (wy * izz * wz - wz * iyy * wy)
        ty = iyy * (-g[G_RKP] * ey - g[G_RKD] * wy) + (wz * ixx * wx - wx * izz * wz)
        tz = izz * (-g[G_YKP] * ez - g[G_YKD] * wz) + (wx * iyy * wy - wy * ixx * wx)
        # mixer: keep roll/pitch, shift the collective to fit them, yaw gets what is left
        f_max = g[G_FMAX]
        f_rp = np.empty(4)
        f_yaw = np.empty(4)
        lo = 1e300
        hi = -1e300
        for k in range(4):
            f_rp[k] = alloc_inv[k, 1] * tx + alloc_inv[k, 2] * ty
            f_yaw[k] = alloc_inv[k, 3] * tz
            lo = min(lo, f_rp[k])
            hi = max(hi, f_rp[k])
        sat = False
        if hi - lo > f_max:
            scale_rp = f_max / (hi - lo)
            for k in range(4):
                f_rp[k] *= scale_rp
            lo *= scale_rp
            hi *= scale_rp
            sat = True
        want = thrust / 4.0
        collective = min(max(want, -lo), f_max - hi)
        if collective != want:
            sat = True
        scale = 1.0
        for k in range(4):
            f_k = f_rp[k] + collective
            f_rp[k] = f_k
            if f_yaw[k] > 0.0:
                scale = min(scale, (f_max - f_k) / f_yaw[k])
            elif f_yaw[k] < 0.0:
                scale = min(scale, -f_k / f_yaw[k])
        scale = max(scale, 0.0)
        if scale < 1.0:
            sat = True
        if sat:
            saturated[i] += 1
        for k in range(4):
            f_k = min(max(f_rp[k] + scale * f_yaw[k], 0.0), f_max)
            cmd[i, k] = math.sqrt(f_k / g[G_KF]) / g[G_WMAX]


class InnerLoopBank:
    """The inner loop of n vehicles, run by one compiled kernel (n = 1 on board; n = M in the
    in-process runner, so both run the same code)."""

    def __init__(self, params: InnerLoopParams, vehicle: VehicleParams, n: int = 1, *,
                 gravity_m_s2: float = GRAVITY_M_S2) -> None:
        self.params = params
        self.vehicle = vehicle
        self.n = n
        g = np.zeros(G_SIZE)
        g[G_DT] = params.dt_s
        g[G_VKP], g[G_VKI], g[G_VKD] = params.vel_kp_1_s, params.vel_ki_1_s2, params.vel_kd
        g[G_VINT] = params.vel_integral_limit_m_s2
        g[G_TANMAX] = math.tan(math.radians(params.max_tilt_deg))
        g[G_AKP], g[G_AKI], g[G_AKD] = params.alt_kp_1_s2, params.alt_ki_1_s3, params.alt_kd_1_s
        g[G_AINT] = params.alt_integral_limit_m_s2
        g[G_AKEEP] = math.exp(-params.dt_s / params.alt_integral_tau_s)  # per step
        g[G_RKP], g[G_RKD] = params.att_kp_1_s2, params.att_kd_1_s
        g[G_YKP], g[G_YKD] = params.yaw_kp_1_s2, params.yaw_kd_1_s
        g[G_MASS] = vehicle.mass_kg + params.payload_share_kg
        g[G_G] = gravity_m_s2
        g[G_FMAX] = vehicle.thrust_coefficient_n_s2 * vehicle.rotor_speed_max_rad_s**2
        g[G_KF] = vehicle.thrust_coefficient_n_s2
        g[G_WMAX] = vehicle.rotor_speed_max_rad_s
        g[G_IXX], g[G_IYY], g[G_IZZ] = vehicle.inertia_kg_m2
        self._g = g
        self._alloc_inv = allocation_inverse(vehicle)
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.vel_int = np.zeros((n, 2))
        self.alt_int = np.zeros(n)
        self._prev_err = np.zeros((n, 2))
        self._has_prev = np.zeros(n, dtype=np.bool_)
        self.saturated = np.zeros(n, dtype=np.int64)
        self._cmd = np.zeros((n, 4))

    def step(self, pos, vel, quat, rate, v_ref, a_ff, alt_ref, yaw_ref) -> np.ndarray:
        """Normalised motor commands (n, 4) for the next dt_inner (arrays as in inner_kernel)."""
        inner_kernel(self._g, self._alloc_inv, pos, vel, quat, rate, v_ref, a_ff, alt_ref,
                     yaw_ref, self.vel_int, self.alt_int, self._prev_err, self._has_prev,
                     self.saturated, self._cmd)
        return self._cmd


