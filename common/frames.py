"""The one place for frame conventions and conversions.

World frame: NED (x north, y east, z down), as MAVLink's LOCAL_NED. Body frame: FRD (x forward,
y right, z down). Attitude: unit quaternion ``quat_wxyz`` rotating body vectors into NED
(v_ned = R(q) v_body). Euler angles are ZYX (yaw, pitch, roll) as in MAVLink's ATTITUDE:
positive pitch is nose up, so a negative pitch accelerates the vehicle forward.
The browser view (viser) uses a z-up frame; ``ned_to_enu`` is the only conversion to it.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def quat_to_rotation(w: float, x: float, y: float, z: float, out: np.ndarray) -> None:
    """Write the body-to-NED rotation matrix of a unit quaternion into out (3, 3)."""
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


def rotation_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Body-to-NED rotation matrix (3, 3) of a unit quaternion (4,)."""
    out = np.empty((3, 3))
    q = np.asarray(quat_wxyz, dtype=float)
    quat_to_rotation(q[0], q[1], q[2], q[3], out)
    return out


@numba.njit(cache=True)
def ned_to_body(quat_wxyz: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Vectors (n, 3) in NED into each body's FRD frame, for unit quaternions (n, 4)."""
    out = np.empty_like(v_ned)
    r = np.empty((3, 3))
    for i in range(v_ned.shape[0]):
        quat_to_rotation(quat_wxyz[i, 0], quat_wxyz[i, 1], quat_wxyz[i, 2], quat_wxyz[i, 3], r)
        for j in range(3):
            out[i, j] = r[0, j] * v_ned[i, 0] + r[1, j] * v_ned[i, 1] + r[2, j] * v_ned[i, 2]
    return out


@numba.njit(cache=True)
def odometry_to_ned(values: np.ndarray) -> np.ndarray:
    """A vehicle state as ODOMETRY carries it, (13,) = position NED, quaternion, velocity in
    FRD, body rates FRD, into (13,) = position NED, velocity NED, unit quaternion (the wire's
    float32 quaternion re-normalised), body rates: one compiled call per received state."""
    w, x, y, z = values[3], values[4], values[5], values[6]
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    r = np.empty((3, 3))
    quat_to_rotation(w, x, y, z, r)
    out = np.empty(13)
    out[0:3] = values[0:3]
    for i in range(3):
        out[3 + i] = r[i, 0] * values[7] + r[i, 1] * values[8] + r[i, 2] * values[9]
    out[6], out[7], out[8], out[9] = w, x, y, z
    out[10:13] = values[10:13]
    return out


def euler_from_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) in radians, ZYX convention, of quaternions (..., 4)."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def tilt_rad(quat_wxyz: np.ndarray) -> np.ndarray:
    """Angle between body z and NED z (the vehicle's tilt) of quaternions (..., 4)."""
    q = np.asarray(quat_wxyz, dtype=float)
    r22 = 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)
    return np.arccos(np.clip(r22, -1.0, 1.0))


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """NED vectors (..., 3) to ENU (x east, y north, z up), for z-up viewers."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def quat_ned_to_enu(quat_wxyz: np.ndarray) -> np.ndarray:
    """Body(FRD)-to-NED quaternion to a body(FLU)-to-ENU quaternion, for z-up viewers."""
    # R_enu_flu = T R_ned_frd T_b with T = [[0,1,0],[1,0,0],[0,0,-1]], T_b = diag(1,-1,-1).
    r = rotation_matrix(quat_wxyz)
    t = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    tb = np.diag([1.0, -1.0, -1.0])
    m = t @ r @ tb
    return _quat_from_matrix(m)


def _quat_from_matrix(m: np.ndarray) -> np.ndarray:
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out / np.linalg.norm(out)
