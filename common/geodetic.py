"""The mission's geodetic frame: where NED (0, 0, 0) is on the Earth, and the conversions
between the mission's local NED metres and WGS-84 latitude, longitude, altitude.

NED here is the tangent plane at the origin (pymap3d's ``geodetic2ned`` / ``ned2geodetic``,
WGS-84 ellipsoid): exact for the local frame an autopilot's EKF uses, not a flat-earth
approximation. Altitudes: ``alt_amsl_m`` of the origin is above mean sea level as MAVLink's
``alt`` fields are; the conversions treat it as the ellipsoid height (the geoid separation,
tens of metres, is a constant offset over a mission's few hundred metres and cancels between
two positions converted through the same origin).

The default origin is PX4's SITL home (Zurich, 47.397742 N, 8.545594 E, 488 m), so that a
QGroundControl map opens where PX4 users expect their simulated vehicles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

from common.validation import check_range


@dataclass(frozen=True)
class GeodeticOrigin:
    """The mission frame's origin (NED 0, 0, 0) on WGS-84."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def __post_init__(self) -> None:
        check_range("origin.lat_deg", self.lat_deg, -89.0, 89.0)  # NED is singular at a pole
        check_range("origin.lon_deg", self.lon_deg, -180.0, 180.0)
        check_range("origin.alt_amsl_m", self.alt_amsl_m, -500.0, 9000.0)

    def to_geodetic(self, ned_m) -> tuple[float, float, float]:
        """NED metres (3,) from the origin -> (lat deg, lon deg, alt m AMSL)."""
        n, e, d = (float(x) for x in np.asarray(ned_m, dtype=float).reshape(3))
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, self.lat_deg, self.lon_deg,
                                             self.alt_amsl_m)
        return float(lat), float(lon), float(alt)

    def to_geodetic_many(self, ned_m: np.ndarray) -> np.ndarray:
        """NED metres (N, 3) -> (N, 3) of (lat deg, lon deg, alt m AMSL): one pymap3d call for
        all (a call costs ~0.1-0.3 ms whatever N: per vehicle and message it was the physics'
        largest cost at M = 32)."""
        ned = np.asarray(ned_m, dtype=float).reshape(-1, 3)
        lat, lon, alt = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], self.lat_deg,
                                             self.lon_deg, self.alt_amsl_m)
        return np.column_stack([lat, lon, alt])

    def to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> np.ndarray:
        """(lat deg, lon deg, alt m AMSL) -> NED metres (3,) from the origin."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_amsl_m, self.lat_deg,
                                       self.lon_deg, self.alt_amsl_m)
        return np.array([float(n), float(e), float(d)])

    def offset_to(self, other: GeodeticOrigin) -> np.ndarray:
        """Where ``other``'s NED origin is in this frame (m, (3,)): the shift from a frame with
        origin ``other`` (an autopilot's EKF origin) to this one: p_here = p_other + offset."""
        return self.to_ned(other.lat_deg, other.lon_deg, other.alt_amsl_m)
