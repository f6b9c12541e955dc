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
- Wires: Udwadia-Kalaba (8), only pulling: ``wires.wire_lcp``.

Integrator: classical RK4 at the physics rate, then ``settle``: quaternions normalised; the taut
wires projected back to their length together (Gauss-Newton on (|L|^2 - d^2)/2 = 0) and held at
zero stretching rate together (both signs of the drift: stabilisation at position and velocity
level, mass-weighted through the same S as the multipliers); which wires are slack is decided by
complementarity, at acceleration level for the forces (a wire lets go when its tension would
turn negative) and at velocity level for a wire that snaps taut (one inelastic impulse problem
over every wire at its length: impulses only pull, nothing stretches afterwards, a wire left
separating goes slack). Impulses are equal and opposite along each wire, so momentum is kept,
and the projections are orthogonal in the kinetic-energy metric, so they never add energy.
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
from vehicle_sim.wires import (
    ROUNDING_REL,
    solve_wire_multipliers,
    stretch_residual,
    wire_lcp,
)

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
    if has_load:
        # every taut wire pulling is the answer almost always: one solve; the complementarity
        # problem (and its rounding scale) only when some wire would push
        solve_wire_multipliers(lvec, rhs, taut, m_uav, m_load, mu)
        pushing = False
        for i in range(n):
            active[i] = taut[i]
            pushing = pushing or (taut[i] and mu[i] > 0.0)
        if pushing:
            tol = ROUNDING_REL * _accel_rounding_scale(y, ydot, lvec) + 1e-300
            wire_lcp(lvec, rhs, taut, m_uav, m_load, mu, active, tol)
    else:
        for i in range(n):
            mu[i] = 0.0
            active[i] = False
    for i in range(n):
        b = UAV_STRIDE * i
        for c in range(3):
            f = mu[i] * lvec[i, c]
            ydot[b + 3 + c] += f / m_uav
            ydot[lo + 3 + c] -= f / m_load


@numba.njit(cache=True)
def _accel_rounding_scale(y: np.ndarray, ydot: np.ndarray, lvec: np.ndarray) -> float:
    """The largest (|v_i| + |v_l|)^2 + |L_i| (|a_i| + |a_l|) over the wires (m^2/s^2): the
    rounding scale of the acceleration-level rhs, whose differences carry the rounding of the
    bodies' own speeds and free accelerations however small the differences are."""
    n = lvec.shape[0]
    lo = UAV_STRIDE * n
    speed_l = math.sqrt(y[lo + 3] ** 2 + y[lo + 4] ** 2 + y[lo + 5] ** 2)
    accel_l = math.sqrt(ydot[lo + 3] ** 2 + ydot[lo + 4] ** 2 + ydot[lo + 5] ** 2)
    scale = 0.0
    for i in range(n):
        b = UAV_STRIDE * i
        sv = math.sqrt(y[b + 3] ** 2 + y[b + 4] ** 2 + y[b + 5] ** 2) + speed_l
        sa = math.sqrt(ydot[b + 3] ** 2 + ydot[b + 4] ** 2 + ydot[b + 5] ** 2) + accel_l
        ll = lvec[i, 0] ** 2 + lvec[i, 1] ** 2 + lvec[i, 2] ** 2
        scale = max(scale, sv * sv + math.sqrt(ll) * sa)
    return scale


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
def _stretch_rates(y: np.ndarray, lvec: np.ndarray, rates: np.ndarray) -> float:
    """L_i . dL_i/dt for every wire (m^2/s), and L_i into lvec; returns the largest
    |L_i| (|v_i| + |v_l|) (the rates' rounding scale, m^2/s: dL/dt = v_i - v_l carries the
    rounding of the bodies' own speeds, however small the difference is)."""
    n = rates.shape[0]
    lo = UAV_STRIDE * n
    scale = 0.0
    speed_l = math.sqrt(y[lo + 3] ** 2 + y[lo + 4] ** 2 + y[lo + 5] ** 2)
    for i in range(n):
        b = UAV_STRIDE * i
        s = 0.0
        ll = 0.0
        vv = 0.0
        for c in range(3):
            lvec[i, c] = y[b + c] - y[lo + c]
            s += lvec[i, c] * (y[b + 3 + c] - y[lo + 3 + c])
            ll += lvec[i, c] * lvec[i, c]
            vv += y[b + 3 + c] ** 2
        rates[i] = s
        scale = max(scale, math.sqrt(ll) * (math.sqrt(vv) + speed_l))
    return scale


@numba.njit(cache=True)
def _apply_impulses(y: np.ndarray, wires: np.ndarray, m_uav: float, m_load: float,
                    lvec: np.ndarray, mu: np.ndarray) -> None:
    """Velocity changes mu_i L_i / m_i on UAV i and -mu_i L_i / m_l on the payload."""
    n = wires.shape[0]
    lo = UAV_STRIDE * n
    for i in range(n):
        if wires[i]:
            b = UAV_STRIDE * i
            for c in range(3):
                y[b + 3 + c] += mu[i] * lvec[i, c] / m_uav
                y[lo + 3 + c] -= mu[i] * lvec[i, c] / m_load


@numba.njit(cache=True)
def hold_velocities(y: np.ndarray, taut: np.ndarray, m_uav: float, m_load: float,
                    lvec: np.ndarray, rhs: np.ndarray, mu: np.ndarray) -> None:
    """Velocity-level stabilisation of the taut wires: the mass-weighted projection onto
    L_i . dL_i/dt = 0 for all of them together (S mu = -rate). Between snaps a taut wire's rate
    is integration error of either sign; removing only the stretching part (as this code once
    did) lets the shortening part grow until a wire under 150 N reads as slack. The projection
    is orthogonal in the kinetic-energy metric, so it never adds energy; the impulses are equal
    and opposite along each wire, so momentum is kept."""
    _stretch_rates(y, lvec, rhs)
    for i in range(rhs.shape[0]):
        rhs[i] = -rhs[i]
    solve_wire_multipliers(lvec, rhs, taut, m_uav, m_load, mu)
    _apply_impulses(y, taut, m_uav, m_load, lvec, mu)


@numba.njit(cache=True)
def snap_impulses(y: np.ndarray, taut: np.ndarray, m_uav: float, m_load: float,
                  lvec: np.ndarray, rhs: np.ndarray, mu: np.ndarray,
                  pulling: np.ndarray) -> None:
    """The inelastic jerk of wires snapping taut: one velocity-level complementarity problem
    over every wire at its length (``wire_lcp`` with rhs = -L.Ldot): impulses pull only
    (mu_i <= 0), no wire stretches afterwards, and a wire with no impulse has a shortening (or
    zero) rate. A wire left separating (rate < -tolerance of rounding) is marked slack.

    Solving all wires in one problem matters: built one wire at a time, the impulse on an
    already taut wire could come out pushing (issue 15). mu (M,) holds the impulses' multipliers
    afterwards (the impulse on UAV i is mu_i L_i, N s; -mu_i |L_i| is its magnitude).
    """
    n = taut.shape[0]
    tol = ROUNDING_REL * _stretch_rates(y, lvec, rhs) + 1e-300
    for i in range(n):
        rhs[i] = -rhs[i]
    wire_lcp(lvec, rhs, taut, m_uav, m_load, mu, pulling, tol)
    _apply_impulses(y, pulling, m_uav, m_load, lvec, mu)
    for i in range(n):
        if taut[i] and not pulling[i]:
            # rate after the impulses: e_i of the problem (rhs = -rate before)
            if stretch_residual(lvec, rhs, mu, i, m_uav, m_load) < -tol:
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
    Each step ends in ``settle``, whose last derivative (at the settled state, the same
    commands, wires and time) is the next step's first RK4 stage: 5 evaluations per step.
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
    reached = np.empty(n, dtype=np.bool_)
    held = np.empty(n, dtype=np.bool_)
    lvec = np.empty((n, 3))
    rhs = np.empty(n)
    t = t0
    if n_steps > 0:
        derivative(t, y, rotor_cmd, vp, ws, ext_force, taut, air_table, air_scalars,
                   k1, mu, active, lvec, rhs)
    for step in range(n_steps):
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
               air_table, air_scalars, False, k1, mu, active, reached, held, lvec, rhs)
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
    every_wire_snaps: bool,
    ydot: np.ndarray,
    mu: np.ndarray,
    active: np.ndarray,
    reached: np.ndarray,
    held: np.ndarray,
    lvec: np.ndarray,
    rhs: np.ndarray,
) -> None:
    """End of a step at time t: the wires' complementarity at every level, and stabilisation.

    1. Quaternions normalised; a slack wire that reached its length joins the taut set.
    2. Positions: the taut wires projected back to their length together.
    3. Forces: a taut wire whose tension would turn negative goes slack (acceleration-level
       complementarity, ``wire_lcp``, as the step's last RK4 stage found it: ``active`` on
       entry) -- decided before step 4, so the drift correction never holds a wire that is
       letting go.
    4. Velocities: the wires that stayed taut are held at zero stretching rate (``hold_velocities``,
       drift only); then, if any wire reached its length (or ``every_wire_snaps``: a reset, whose
       velocities may be anything), one velocity-level complementarity problem over every wire
       at length gives the snap impulses (``snap_impulses``), leaving separating wires slack.
    5. Forces again at the settled state: wires that would push go slack; the tensions; dt added
       to each slack wire's slack time. ydot holds dy/dt there (the next step's first stage).
    """
    n = taut.shape[0]
    lo = UAV_STRIDE * n
    d = ws[WS_WIRE_LEN]
    m_uav, m_load = vp[VP_MASS], ws[WS_LOAD_MASS]
    has_load = ws[WS_HAS_LOAD] > 0.5
    snapping = every_wire_snaps and has_load
    for i in range(n):
        b = UAV_STRIDE * i + OFF_QUAT
        qn = math.sqrt(y[b] ** 2 + y[b + 1] ** 2 + y[b + 2] ** 2 + y[b + 3] ** 2)
        for c in range(4):
            y[b + c] /= qn
        reached[i] = every_wire_snaps and taut[i]
        if not taut[i] and has_load:
            s = 0.0
            for c in range(3):
                s += (y[UAV_STRIDE * i + c] - y[lo + c]) ** 2
            if s >= d * d:
                taut[i] = True
                reached[i] = True
                snapping = True
    project_positions(y, taut, m_uav, m_load, d, lvec, rhs, mu)
    if not every_wire_snaps:
        # the wires taut before this step (a wire that just reached its length has no force
        # yet: its impulse decides); those whose tension the step's last stage (at t, from
        # y + dt k3) found negative let go
        for i in range(n):
            held[i] = taut[i] and not reached[i]
            if held[i] and not active[i]:
                held[i] = False
                taut[i] = False
        hold_velocities(y, held, m_uav, m_load, lvec, rhs, mu)
    if snapping:
        snap_impulses(y, taut, m_uav, m_load, lvec, rhs, mu, active)
    derivative(t, y, rotor_cmd, vp, ws, ext_force, taut, air_table, air_scalars,
               ydot, mu, active, lvec, rhs)
    for i in range(n):
        if taut[i] and not active[i]:
            taut[i] = False
        if taut[i]:
            # a wire at zero tension may come out at -1e-15 N by rounding (within wire_lcp's
            # tolerance): it carries nothing, not a push
            tension[i] = max(0.0, -mu[i] * math.sqrt(lvec[i, 0] ** 2 + lvec[i, 1] ** 2
                                                     + lvec[i, 2] ** 2))
        else:
            tension[i] = 0.0
            slack_time[i] += dt


@numba.njit(cache=True)
def settle_now(y, t, rotor_cmd, vp, ws, ext_force, taut, slack_time, tension, air_table,
               air_scalars):
    """``settle`` of a state set from outside (a reset): every wire at its length takes part in
    the snap problem, its own scratch space, no slack time added."""
    n = taut.shape[0]
    settle(y, t, 0.0, rotor_cmd, vp, ws, ext_force, taut, slack_time, tension, air_table,
           air_scalars, True, np.empty(y.shape[0]), np.empty(n), np.empty(n, dtype=np.bool_),
           np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_), np.empty((n, 3)),
           np.empty(n))
