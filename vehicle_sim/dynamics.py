"""Compiled equations of motion of the M-UAV slung-load system and its fixed-step integrator.

State vector y (float64), per UAV i (stride ``UAV_STRIDE``): position NED (3), velocity NED (3),
attitude quaternion body->NED wxyz (4), body rates FRD (3), rotor speeds (4); then the payload's
position and velocity NED (6). Equations:

- UAV translation: m a = R_BE [0, 0, -sum kf w_k^2] + m g e_z + drag(v - v_wind) + tau_w  (1), (3)
  (NED velocities are integrated; (1) in body velocities is the same motion, see wires.py).
- UAV rotation: I dOmega/dt = -Omega x I Omega + nu_p + nu_a  (2), with nu_p from the X-quad
  geometry and rotor reaction torques, and nu_a = -D (Omega - Omega_air) the aerodynamic
  damping relative to the air's rotation (the turbulence's p, q, r, taken in NED-aligned axes and
  rotated into the body). The wires attach at the CoG, so they exert no moment (paper, 2.1).
  Attitude: dq/dt = q (x) [0, Omega] / 2, the quaternion form of (4), renormalised every step.
- Rotors: first-order lag dw_k/dt = (w_cmd_k - w_k) / tau_motor.
- Payload: m_l a_l = m_l g e_z + drag + tau_l  (5).
- Wires: Udwadia-Kalaba (8) via ``wires.unilateral_multipliers``.

Integrator: classical RK4 at the physics rate; after each step the quaternions are normalised and
the taut wires are projected back to their length (positions by Gauss-Newton on
(|L|^2 - d^2)/2 = 0, then stretching velocities L.Ldot > 0 removed by pulling impulses), both
mass-weighted through the same matrix S as the multipliers. A taut wire that shortens, or whose
tension would be negative, goes slack. For a wire that just became taut that velocity projection *is* the
inelastic impulse of an inextensible wire: the impulses are equal and opposite along L, so the
joined bodies' total momentum is conserved.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from common.airframe import (
    VP_ARM,
    VP_CDA,
    VP_IXX,
    VP_IYY,
    VP_IZZ,
    VP_KF,
    VP_KM,
    VP_LIN_DRAG,
    VP_MASS,
    VP_ROT_DAMP,
    VP_TAU_MOTOR,
)
from common.frames import quat_to_rotation
from vehicle_sim.atmosphere import air_at
from vehicle_sim.wires import solve_wire_multipliers, unilateral_multipliers

UAV_STRIDE = 17
OFF_POS, OFF_VEL, OFF_QUAT, OFF_RATE, OFF_ROTOR = 0, 3, 6, 10, 13

# Layout of the packed world scalars.
WS_LOAD_MASS, WS_LOAD_CDA, WS_WIRE_LEN, WS_GRAVITY, WS_RHO, WS_HAS_LOAD = range(6)
WS_SIZE = 6

# PX4 quad-X rotor positions (unit arm, body FRD) and spin (+1: CCW seen from above).
_ROTOR_X = np.array([1.0, -1.0, 1.0, -1.0]) / math.sqrt(2.0)
_ROTOR_Y = np.array([1.0, -1.0, -1.0, 1.0]) / math.sqrt(2.0)
_ROTOR_SPIN = np.array([1.0, 1.0, -1.0, -1.0])


def state_size(n_uavs: int) -> int:
    return UAV_STRIDE * n_uavs + 6


@numba.njit(cache=True)
def derivative(
    t: float,
    y: np.ndarray,
    rotor_cmd: np.ndarray,
    vp: np.ndarray,
    ws: np.ndarray,
    ext_force: np.ndarray,
    taut: np.ndarray,
    air_table: np.ndarray,
    air_scalars: np.ndarray,
    ydot: np.ndarray,
    mu: np.ndarray,
    active: np.ndarray,
    lvec: np.ndarray,
    rhs: np.ndarray,
) -> None:
    """dy/dt into ydot; wire multipliers into mu (M,), the wires kept in ``active`` (M,).

    rotor_cmd (M, 4) commanded rotor speeds rad/s; ext_force (M, 3) N, NED, on each UAV (a test
    rig's hand; zero in flight); taut (M,) wires at full length; lvec (M, 3), rhs (M,) scratch.
    """
    m_uav = vp[VP_MASS]
    ixx, iyy, izz = vp[VP_IXX], vp[VP_IYY], vp[VP_IZZ]
    arm = vp[VP_ARM]
    kf, km, tau_m = vp[VP_KF], vp[VP_KM], vp[VP_TAU_MOTOR]
    cda, lin_drag, rot_damp = vp[VP_CDA], vp[VP_LIN_DRAG], vp[VP_ROT_DAMP]
    m_load, cda_load = ws[WS_LOAD_MASS], ws[WS_LOAD_CDA]
    g, rho = ws[WS_GRAVITY], ws[WS_RHO]
    n = rotor_cmd.shape[0]
    rot = np.empty((3, 3))
    air = np.empty(6)
    lo = UAV_STRIDE * n
    # payload free acceleration
    air_at(air_table, air_scalars, t, y[lo], y[lo + 1], y[lo + 2], air)
    vrx, vry, vrz = y[lo + 3] - air[0], y[lo + 4] - air[1], y[lo + 5] - air[2]
    sp = math.sqrt(vrx * vrx + vry * vry + vrz * vrz)
    kq = 0.5 * rho * cda_load * sp / m_load
    has_load = ws[WS_HAS_LOAD] > 0.5
    ydot[lo] = y[lo + 3]
    ydot[lo + 1] = y[lo + 4]
    ydot[lo + 2] = y[lo + 5]
    ydot[lo + 3] = -kq * vrx
    ydot[lo + 4] = -kq * vry
    ydot[lo + 5] = g - kq * vrz
    if not has_load:  # no payload: its state is frozen and no wire acts
        for c in range(6):
            ydot[lo + c] = 0.0
    for i in range(n):
        b = UAV_STRIDE * i
        qw, qx, qy, qz = y[b + 6], y[b + 7], y[b + 8], y[b + 9]
        wx, wy, wz = y[b + 10], y[b + 11], y[b + 12]
        quat_to_rotation(qw, qx, qy, qz, rot)
        air_at(air_table, air_scalars, t, y[b], y[b + 1], y[b + 2], air)
        # rotors: thrust and torques
        thrust = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        for k in range(4):
            w_k = y[b + 13 + k]
            f_k = kf * w_k * w_k
            thrust += f_k
            tx -= _ROTOR_Y[k] * arm * f_k
            ty += _ROTOR_X[k] * arm * f_k
            tz += _ROTOR_SPIN[k] * km * f_k
            ydot[b + 13 + k] = (rotor_cmd[i, k] - w_k) / tau_m
        # aerodynamic damping relative to the air's rotation (air rates rotated into the body)
        pa = rot[0, 0] * air[3] + rot[1, 0] * air[4] + rot[2, 0] * air[5]
        qa = rot[0, 1] * air[3] + rot[1, 1] * air[4] + rot[2, 1] * air[5]
        ra = rot[0, 2] * air[3] + rot[1, 2] * air[4] + rot[2, 2] * air[5]
        tx -= rot_damp * (wx - pa)
        ty -= rot_damp * (wy - qa)
        tz -= rot_damp * (wz - ra)
        ydot[b + 10] = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
        ydot[b + 11] = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
        ydot[b + 12] = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
        ydot[b + 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
        ydot[b + 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
        ydot[b + 8] = 0.5 * (qw * wy - qx * wz + qz * wx)
        ydot[b + 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
        # translation
        vx, vy, vz = y[b + 3], y[b + 4], y[b + 5]
        vrx, vry, vrz = vx - air[0], vy - air[1], vz - air[2]
        sp = math.sqrt(vrx * vrx + vry * vry + vrz * vrz)
        kd = (0.5 * rho * cda * sp + lin_drag) / m_uav
        ydot[b] = vx
        ydot[b + 1] = vy
        ydot[b + 2] = vz
        ydot[b + 3] = -thrust * rot[0, 2] / m_uav - kd * vrx + ext_force[i, 0] / m_uav
        ydot[b + 4] = -thrust * rot[1, 2] / m_uav - kd * vry + ext_force[i, 1] / m_uav
        ydot[b + 5] = -thrust * rot[2, 2] / m_uav + g - kd * vrz + ext_force[i, 2] / m_uav
        # wire i: L, and b_uk - A_uk a_free for its row of (7)
        for c in range(3):
            lvec[i, c] = y[b + c] - y[lo + c]
        dlx, dly, dlz = vx - y[lo + 3], vy - y[lo + 4], vz - y[lo + 5]
        rhs[i] = -(dlx * dlx + dly * dly + dlz * dlz) - (
            lvec[i, 0] * (ydot[b + 3] - ydot[lo + 3])
            + lvec[i, 1] * (ydot[b + 4] - ydot[lo + 4])
            + lvec[i, 2] * (ydot[b + 5] - ydot[lo + 5])
        )
        active[i] = taut[i] and has_load
    unilateral_multipliers(lvec, rhs, active, m_uav, m_load, mu)
    for i in range(n):
        b = UAV_STRIDE * i
        for c in range(3):
            f = mu[i] * lvec[i, c]
            ydot[b + 3 + c] += f / m_uav
            ydot[lo + 3 + c] -= f / m_load


@numba.njit(cache=True)
def project_positions(y: np.ndarray, taut: np.ndarray, m_uav: float, m_load: float, d: float,
                      lvec: np.ndarray, rhs: np.ndarray, mu: np.ndarray) -> None:
    """Put the taut wires back to length d: Gauss-Newton on g_i = (|L_i|^2 - d^2)/2 = 0 with
    the mass-weighted pseudo-inverse of its Jacobian (the same S as the multipliers)."""
    n = taut.shape[0]
    lo = UAV_STRIDE * n
    for _ in range(3):
        for i in range(n):
            b = UAV_STRIDE * i
            s = 0.0
            for c in range(3):
                lvec[i, c] = y[b + c] - y[lo + c]
                s += lvec[i, c] * lvec[i, c]
            rhs[i] = -0.5 * (s - d * d)
        solve_wire_multipliers(lvec, rhs, taut, m_uav, m_load, mu)
        for i in range(n):
            if taut[i]:
                b = UAV_STRIDE * i
                for c in range(3):
                    y[b + c] += mu[i] * lvec[i, c] / m_uav
                    y[lo + c] -= mu[i] * lvec[i, c] / m_load


@numba.njit(cache=True)
def _stretch_rates(y: np.ndarray, lvec: np.ndarray, rates: np.ndarray) -> None:
    """L_i . dL_i/dt for every wire (m^2/s), and L_i into lvec."""
    n = rates.shape[0]
    lo = UAV_STRIDE * n
    for i in range(n):
        b = UAV_STRIDE * i
        s = 0.0
        for c in range(3):
            lvec[i, c] = y[b + c] - y[lo + c]
            s += lvec[i, c] * (y[b + 3 + c] - y[lo + 3 + c])
        rates[i] = s


@numba.njit(cache=True)
def project_velocities(y: np.ndarray, taut: np.ndarray, m_uav: float, m_load: float,
                       tol: float, lvec: np.ndarray, rhs: np.ndarray, mu: np.ndarray,
                       pulling: np.ndarray) -> None:
    """Remove the stretching velocity of the taut wires by pulling impulses (an inextensible
    wire's inelastic jerk); a taut wire that is shortening (rate < -tol) is marked slack.

    The impulses are mu_i L_i on UAV i and -mu_i L_i on the payload: equal and opposite, so
    momentum is conserved. Wires are added to the impulse set while any still stretches.
    """
    n = taut.shape[0]
    lo = UAV_STRIDE * n
    for i in range(n):
        pulling[i] = False
    for _ in range(n + 1):
        _stretch_rates(y, lvec, rhs)
        added = False
        for i in range(n):
            if taut[i] and not pulling[i] and rhs[i] > tol:
                pulling[i] = True
                added = True
        if not added:
            break
        for i in range(n):
            rhs[i] = -rhs[i]
        solve_wire_multipliers(lvec, rhs, pulling, m_uav, m_load, mu)
        for i in range(n):
            if pulling[i]:
                b = UAV_STRIDE * i
                for c in range(3):
                    y[b + 3 + c] += mu[i] * lvec[i, c] / m_uav
                    y[lo + 3 + c] -= mu[i] * lvec[i, c] / m_load
    _stretch_rates(y, lvec, rhs)
    for i in range(n):
        if taut[i] and not pulling[i] and rhs[i] < -tol:
            taut[i] = False


@numba.njit(cache=True)
def clamp_commands(cmd: np.ndarray, rotor_speed_max: float, rotor_cmd: np.ndarray) -> int:
    """Normalised motor commands cmd (M, 4) into rotor-speed commands rotor_cmd (M, 4), rad/s,
    in place: clipped to [0, 1]; a non-finite one leaves its rotor's previous command. Returns
    how many were out of range or non-finite. (Compiled: the numpy expression of the same
    costs a fifth of a 10 ms physics step.)"""
    bad = 0
    for i in range(cmd.shape[0]):
        for j in range(cmd.shape[1]):
            c = cmd[i, j]
            if not np.isfinite(c):
                bad += 1
                continue
            if c < 0.0 or c > 1.0:
                bad += 1
            rotor_cmd[i, j] = min(max(c, 0.0), 1.0) * rotor_speed_max
    return bad


@numba.njit(cache=True)
def all_finite(y: np.ndarray) -> bool:
    for v in y:
        if not np.isfinite(v):
            return False
    return True


@numba.njit(cache=True)
def advance(
    y: np.ndarray,
    t0: float,
    dt: float,
    n_steps: int,
    rotor_cmd: np.ndarray,
    vp: np.ndarray,
    ws: np.ndarray,
    ext_force: np.ndarray,
    taut: np.ndarray,
    slack_time: np.ndarray,
    tension: np.ndarray,
    air_table: np.ndarray,
    air_scalars: np.ndarray,
) -> float:
    """Integrate n_steps RK4 steps of dt from t0 in place; returns the new time.

    taut (M,) bool and slack_time (M,) s are updated; tension (M,) N is the tension at the end.
    A slack wire that reaches its length becomes taut (with its impulse, by projection); a taut
    wire whose tension would turn negative goes slack.
    """
    n = rotor_cmd.shape[0]
    size = y.shape[0]
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    tmp = np.empty(size)
    mu = np.empty(n)
    active = np.empty(n, dtype=np.bool_)
    lvec = np.empty((n, 3))
    rhs = np.empty(n)
    t = t0
    for step in range(n_steps):
        derivative(t, y, rotor_cmd, vp, ws, ext_force, taut, air_table, air_scalars,
                   k1, mu, active, lvec, rhs)
        for j in range(size):
            tmp[j] = y[j] + 0.5 * dt * k1[j]
        derivative(t + 0.5 * dt, tmp, rotor_cmd, vp, ws, ext_force, taut, air_table,
                   air_scalars, k2, mu, active, lvec, rhs)
        for j in range(size):
            tmp[j] = y[j] + 0.5 * dt * k2[j]
        derivative(t + 0.5 * dt, tmp, rotor_cmd, vp, ws, ext_force, taut, air_table,
                   air_scalars, k3, mu, active, lvec, rhs)
        for j in range(size):
            tmp[j] = y[j] + dt * k3[j]
        derivative(t + dt, tmp, rotor_cmd, vp, ws, ext_force, taut, air_table, air_scalars,
                   k4, mu, active, lvec, rhs)
        for j in range(size):
            y[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        t = t0 + (step + 1) * dt
        settle(y, t, dt, rotor_cmd, vp, ws, ext_force, taut, slack_time, tension,
               air_table, air_scalars, tmp, mu, active, lvec, rhs)
    return t


@numba.njit(cache=True)
def settle(
    y: np.ndarray,
    t: float,
    dt: float,
    rotor_cmd: np.ndarray,
    vp: np.ndarray,
    ws: np.ndarray,
    ext_force: np.ndarray,
    taut: np.ndarray,
    slack_time: np.ndarray,
    tension: np.ndarray,
    air_table: np.ndarray,
    air_scalars: np.ndarray,
    scratch: np.ndarray,
    mu: np.ndarray,
    active: np.ndarray,
    lvec: np.ndarray,
    rhs: np.ndarray,
) -> None:
    """End of a step at time t: normalise quaternions, make wires that reached their length
    taut, project the taut wires, compute tensions, let wires that would push go slack, and
    add dt to the slack time of each slack wire."""
    n = taut.shape[0]
    lo = UAV_STRIDE * n
    d = ws[WS_WIRE_LEN]
    for i in range(n):
        b = UAV_STRIDE * i + OFF_QUAT
        qn = math.sqrt(y[b] ** 2 + y[b + 1] ** 2 + y[b + 2] ** 2 + y[b + 3] ** 2)
        for c in range(4):
            y[b + c] /= qn
        if not taut[i] and ws[WS_HAS_LOAD] > 0.5:
            s = 0.0
            for c in range(3):
                s += (y[UAV_STRIDE * i + c] - y[lo + c]) ** 2
            if s >= d * d:
                taut[i] = True
    project_positions(y, taut, vp[VP_MASS], ws[WS_LOAD_MASS], d, lvec, rhs, mu)
    # |rate| below 1e-9 d^2 per second is integration noise, not a wire going slack
    project_velocities(y, taut, vp[VP_MASS], ws[WS_LOAD_MASS], 1e-9 * d * d, lvec, rhs, mu,
                       active)
    derivative(t, y, rotor_cmd, vp, ws, ext_force, taut, air_table, air_scalars,
               scratch, mu, active, lvec, rhs)
    for i in range(n):
        if taut[i] and not active[i]:
            taut[i] = False
        if taut[i]:
            tension[i] = -mu[i] * math.sqrt(lvec[i, 0] ** 2 + lvec[i, 1] ** 2 + lvec[i, 2] ** 2)
        else:
            tension[i] = 0.0
            slack_time[i] += dt


@numba.njit(cache=True)
def settle_now(y, t, rotor_cmd, vp, ws, ext_force, taut, slack_time, tension, air_table,
               air_scalars):
    """``settle`` with its own scratch space and no slack time added (for a reset)."""
    n = taut.shape[0]
    settle(y, t, 0.0, rotor_cmd, vp, ws, ext_force, taut, slack_time, tension, air_table,
           air_scalars, np.empty(y.shape[0]), np.empty(n), np.empty(n, dtype=np.bool_),
           np.empty((n, 3)), np.empty(n))
