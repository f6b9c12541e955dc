"""Where the camera stands (viser's z-up ENU frame, metres): framing the formation (the UAVs and
the payload) so that it fills a share of the canvas, and the overview of the whole mission.

A perspective camera of vertical field of view ``fov`` on a canvas of ``aspect`` = width /
height sees, at distance d, a width of 2 d tan(hfov / 2), tan(hfov / 2) = aspect tan(fov / 2).
A sphere of radius r then spans at most 2 r / (2 d tan(hfov / 2)) of the canvas width.
"""

from __future__ import annotations

import math

import numpy as np

from web.geometry import ned_to_enu

# From the target towards the camera: from the south-south-west, 35 degrees up. High enough that
# a ring of UAVs seen from it is an ellipse half as tall as wide (their labels stay apart), low
# enough that the payload hangs visibly below them.
VIEW_ELEVATION_RAD = math.radians(35.0)
VIEW_AZIMUTH_RAD = math.radians(-112.0)  # from east, counter-clockwise: south-south-west
# the sphere around the formation's box spans this share of the canvas width; the formation
# itself, narrower than that sphere seen from any side, spans about 40 % of it
FRAME_WIDTH_SHARE = 0.55
MIN_FRAME_RADIUS_M = 3.0  # never closer than for a sphere this big (one UAV, a collapsed ring)
# the view's vertical field of view: narrower than viser's 75 degrees, whose perspective
# stretches a formation framed from close by
FOV_RAD = math.radians(55.0)
DEFAULT_ASPECT = 0.9  # the canvas between the two docked panels at 1600 x 1000


def view_direction_enu() -> np.ndarray:
    """Unit vector from the target towards the camera."""
    c = math.cos(VIEW_ELEVATION_RAD)
    return np.array([c * math.cos(VIEW_AZIMUTH_RAD), c * math.sin(VIEW_AZIMUTH_RAD),
                     math.sin(VIEW_ELEVATION_RAD)])


def bounding_sphere_enu(points_enu: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius (m) of the sphere around the box of the finite rows of ``points_enu``
    (the UAVs and the payload); raises ValueError if no row is finite."""
    p = np.asarray(points_enu, dtype=float).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) == 0:
        raise ValueError("no finite point to frame")
    lo, hi = p.min(axis=0), p.max(axis=0)
    return (lo + hi) / 2.0, float(np.linalg.norm(hi - lo) / 2.0)


def framing_distance_m(radius_m: float, fov_rad: float = FOV_RAD,
                       aspect: float = DEFAULT_ASPECT,
                       width_share: float = FRAME_WIDTH_SHARE) -> float:
    """Distance from the sphere's centre at which a sphere of ``radius_m`` spans
    ``width_share`` of the canvas width (and no more than that share of its height)."""
    if not (0.0 < width_share <= 1.0) or not (0.0 < fov_rad < math.pi) or aspect <= 0.0:
        raise ValueError(f"framing: width_share {width_share}, fov {fov_rad} rad, "
                         f"aspect {aspect}")
    r = max(radius_m, MIN_FRAME_RADIUS_M)
    tan_v = math.tan(fov_rad / 2.0)
    return r / (width_share * min(tan_v * aspect, tan_v))


def framing_pose_enu(points_enu: np.ndarray, fov_rad: float = FOV_RAD,
                     aspect: float = DEFAULT_ASPECT) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) framing ``points_enu`` from the view direction."""
    centre, radius = bounding_sphere_enu(points_enu)
    d = framing_distance_m(radius, fov_rad, aspect)
    return centre + d * view_direction_enu(), centre


def expected_formation_enu(start_ne_m: np.ndarray, directions_ne: np.ndarray, l_m: float,
                           altitude_m: float, wire_length_m: float) -> np.ndarray:
    """(M + 1, 3) where the UAVs (at the flight altitude, z_i = z_load + l u_i of (9)) and the
    payload (hanging below their centre) stand at the start: framed before any telemetry."""
    start = np.asarray(start_ne_m, dtype=float)
    ne = start + l_m * np.asarray(directions_ne, dtype=float)
    hang = math.sqrt(max(wire_length_m ** 2 - l_m ** 2, 0.0))
    uavs = np.column_stack([ne, np.full(len(ne), -altitude_m)])
    payload = [*start, -altitude_m + hang]
    return ned_to_enu(np.vstack([uavs, payload]))
