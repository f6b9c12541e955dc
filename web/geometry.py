"""Meshes, colours and line helpers for the view; NED -> z-up only through common.frames."""

from __future__ import annotations

import math

import numpy as np

from common.frames import ned_to_enu, quat_ned_to_enu

__all__ = ["ned_to_enu", "quat_ned_to_enu", "quadrotor_mesh", "tension_colours",
           "polyline_segments", "circle_ne", "uav_colour", "TENSION_STOPS"]

# (fraction of the scale, RGB): slack wires are grey, then blue -> green -> yellow -> red
TENSION_STOPS = ((0.0, (40, 90, 230)), (0.4, (30, 190, 120)), (0.7, (250, 200, 20)),
                 (1.0, (230, 40, 30)))
SLACK_RGB = (150, 150, 150)

# Matplotlib's ten, orange last: the payload reference is orange, and UAV 2's way-points
# drawn in the same orange beside it read as one line
_PALETTE = ((31, 119, 180), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194),
            (127, 127, 127), (188, 189, 34), (23, 190, 207), (214, 39, 40), (255, 127, 14))


def uav_colour(uav_id: int) -> tuple[int, int, int]:
    """A distinct colour per UAV id (1..M), cycling over ten."""
    return _PALETTE[(uav_id - 1) % len(_PALETTE)]


def tension_colours(tension_n: np.ndarray, scale_max_n: float) -> np.ndarray:
    """(M, 3) uint8 colours of wire tensions on the scale [0, scale_max_n]; <= 0 is slack."""
    t = np.asarray(tension_n, dtype=float)
    x = np.clip(t / scale_max_n, 0.0, 1.0)
    xs = np.array([s[0] for s in TENSION_STOPS])
    rgb = np.array([s[1] for s in TENSION_STOPS], dtype=float)
    out = np.stack([np.interp(x, xs, rgb[:, c]) for c in range(3)], axis=-1)
    out[~(t > 0.0)] = SLACK_RGB  # slack or unknown (NaN)
    return out.astype(np.uint8)


def tension_scale_css() -> str:
    """A CSS linear-gradient of the tension colour scale."""
    stops = ", ".join(f"rgb{rgb} {100 * x:.0f}%" for x, rgb in TENSION_STOPS)
    return f"linear-gradient(to right, {stops})"


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(P, 3) points -> (P - 1, 2, 3) segments joining consecutive points (NaN rows dropped)."""
    p = np.asarray(points, dtype=float)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 2:
        return np.zeros((0, 2, 3))
    return np.stack([p[:-1], p[1:]], axis=1)


def circle_ne(centre_ne_m: np.ndarray, radius_m: float, n: int = 72) -> np.ndarray:
    """(n + 1, 2) closed circle in the NE plane."""
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.asarray(centre_ne_m)[None, :] + radius_m * np.column_stack([np.cos(a), np.sin(a)])


def _box(centre: np.ndarray, half: np.ndarray, yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """A box (8 vertices, 12 triangles) rotated by yaw about z."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    v = s * half
    c, sn = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    v = v @ rot.T + centre
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def _disc(centre: np.ndarray, radius: float, thickness: float,
          n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A flat cylinder (rotor disc) about z."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)])
    top = ring + [0.0, 0.0, thickness / 2]
    bot = ring - [0.0, 0.0, thickness / 2]
    v = np.vstack([top, bot, [[0, 0, thickness / 2]], [[0, 0, -thickness / 2]]]) + centre
    ct, cb = 2 * n, 2 * n + 1
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[ct, i, j], [cb, n + j, n + i], [i, n + i, n + j], [i, n + j, j]]
    return v, np.array(faces)


def quadrotor_mesh(radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of an X quadrotor in its body frame FLU (x forward, z up) that fits
    in a circle of ``radius_m``: a hub, four arms at +-45 deg and four rotor discs; a nose
    marker on +x shows the heading."""
    parts = []
    arm = 0.62 * radius_m
    rotor = 0.36 * radius_m
    parts.append(_box(np.zeros(3), np.array([0.18, 0.12, 0.05]) * radius_m, 0.0))
    parts.append(_box(np.array([0.22 * radius_m, 0.0, 0.0]),
                      np.array([0.08, 0.04, 0.04]) * radius_m, 0.0))
    for k in range(4):
        yaw = math.pi / 4 + k * math.pi / 2
        mid = np.array([math.cos(yaw), math.sin(yaw), 0.0]) * arm / 2
        parts.append(_box(mid, np.array([arm / 2, 0.03 * radius_m, 0.025 * radius_m]), yaw))
        tip = np.array([math.cos(yaw), math.sin(yaw), 0.0]) * arm + [0.0, 0.0, 0.04 * radius_m]
        parts.append(_disc(tip, rotor, 0.02 * radius_m))
    verts, faces, offset = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(verts).astype(np.float32), np.vstack(faces).astype(np.uint32)
