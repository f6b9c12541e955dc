"""Formation geometry of the slung-load system: equations (9), (10) and the bounds (13a)-(13b).

The M UAVs fly at one altitude around the horizontal projection of the payload. UAV i sits at
the planar distance l from the payload, in the fixed direction alpha_i (paper Figure 2):

    z_i = z_load + l [cos alpha_i, sin alpha_i]                                      (9)
        = [[1, 0, cos alpha_i], [0, 1, sin alpha_i]] @ [z_load; l]                  (10)

Coordinates are the horizontal NED plane: index 0 is north, index 1 is east (the paper's
[x_E, y_E]), in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.validation import check_number
from groundstation.obstacles import PAPER_SAFETY_DISTANCE_M


def _require_positive(name: str, value: float) -> None:
    check_number(f"formation.{name}", value, 0.0, math.inf, lo_open=True)


@dataclass(frozen=True)
class FormationParams:
    """Geometry of the formation, validated on construction (paper Section 6 defaults).

    Fields:
        n_uavs: number of multicopters M (>= 2).
        uav_radius_m: d_UAV, radius of the circle around one multicopter.
        wire_length_m: d_wire, length of each wire; the paper leaves it open (default 6 m).
        l_min_m: lower bound of the planar UAV-payload distance l (12c), must satisfy (13a).
        l_max_m: upper bound of l (12c), also the preferred distance l-bar of the cost (11),
            must satisfy (13b).
        safety_distance_m: delta, the bound on the UAV position uncertainty of the onboard tube
            MPC (see `groundstation.obstacles.delta_from_tube`).
        angles_rad: alpha_1..alpha_M. None means the evenly spaced formation alpha_i = 2 pi i / M,
            i = 1..M (i pi / 2 for M = 4, as in the paper).

    (13a) is checked in the form that holds for any angles: the closest pair of UAVs is
    2 l sin(g / 2) apart, g being the smallest angular gap between neighbours, and it must exceed
    2 (d_UAV + delta) at l = l_min. For even spacing g = 2 pi / M and this is the paper's
    l_min > (d_UAV + delta) / sin(pi / M).
    """

    n_uavs: int = 4
    uav_radius_m: float = 0.3
    wire_length_m: float = 6.0
    l_min_m: float = 3.0
    l_max_m: float = 5.0
    safety_distance_m: float = PAPER_SAFETY_DISTANCE_M
    angles_rad: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.n_uavs, bool) or not isinstance(self.n_uavs, (int, np.integer)):
            raise ValueError(f"formation.n_uavs = {self.n_uavs!r} must be an integer >= 2")
        if self.n_uavs < 2:
            raise ValueError(f"formation.n_uavs = {self.n_uavs!r} must be an integer >= 2")
        _require_positive("uav_radius_m", self.uav_radius_m)
        _require_positive("wire_length_m", self.wire_length_m)
        _require_positive("l_min_m", self.l_min_m)
        _require_positive("l_max_m", self.l_max_m)
        check_number("formation.safety_distance_m", self.safety_distance_m, 0.0)
        if self.angles_rad is None:
            angles = tuple(2.0 * math.pi * i / self.n_uavs for i in range(1, self.n_uavs + 1))
            object.__setattr__(self, "angles_rad", angles)
        else:
            angles = tuple(float(a) for a in self.angles_rad)
            if len(angles) != self.n_uavs or not all(math.isfinite(a) for a in angles):
                raise ValueError(
                    f"formation.angles_rad = {self.angles_rad!r} must hold n_uavs = "
                    f"{self.n_uavs} finite angles"
                )
            object.__setattr__(self, "angles_rad", angles)
        gap = self.min_angular_gap_rad
        if gap < 1e-9:
            raise ValueError(
                f"formation.angles_rad = {self.angles_rad!r} must be distinct modulo 2 pi"
            )
        l_min_bound = (self.uav_radius_m + self.safety_distance_m) / math.sin(gap / 2.0)
        if not self.l_min_m > l_min_bound:
            raise ValueError(
                f"formation.l_min_m = {self.l_min_m!r} must be > (uav_radius_m + "
                f"safety_distance_m) / sin(gap / 2) = ({self.uav_radius_m!r} + "
                f"{self.safety_distance_m!r}) / sin({gap / 2:.6g}) = {l_min_bound:.6g} (13a)"
            )
        if not self.l_min_m <= self.l_max_m:
            raise ValueError(
                f"formation.l_min_m = {self.l_min_m!r} must be <= formation.l_max_m = "
                f"{self.l_max_m!r} (12c)"
            )
        if not self.l_max_m < self.wire_length_m:
            raise ValueError(
                f"formation.l_max_m = {self.l_max_m!r} must be < formation.wire_length_m = "
                f"{self.wire_length_m!r} (13b)"
            )

    @property
    def min_angular_gap_rad(self) -> float:
        """Smallest angle between two neighbouring UAV directions alpha_i (<= 2 pi / M <= pi)."""
        return float(self._angular_gaps_rad().min())

    @property
    def max_angular_gap_rad(self) -> float:
        """Largest angle between two neighbouring UAV directions alpha_i (>= 2 pi / M); above
        pi every UAV is on one side of the payload, which then cannot hang at rest below the
        formation's centre."""
        return float(self._angular_gaps_rad().max())

    def _angular_gaps_rad(self) -> NDArray[np.float64]:
        """(M,) angles between neighbouring UAV directions, going round once (sum 2 pi)."""
        a = np.sort(np.mod(np.asarray(self.angles_rad, dtype=float), 2.0 * math.pi))
        return np.diff(np.concatenate([a, [a[0] + 2.0 * math.pi]]))

    @property
    def directions_ne(self) -> NDArray[np.float64]:
        """(M, 2) unit vectors [cos alpha_i, sin alpha_i] from the payload to UAV i."""
        a = np.asarray(self.angles_rad, dtype=float)
        return np.column_stack([np.cos(a), np.sin(a)])

    def waypoint_matrices(self) -> NDArray[np.float64]:
        """(M, 2, 3) matrices of (10): z_i = matrices[i] @ [z_load_n, z_load_e, l]."""
        m = np.zeros((self.n_uavs, 2, 3))
        m[:, 0, 0] = 1.0
        m[:, 1, 1] = 1.0
        m[:, :, 2] = self.directions_ne
        return m

    def uav_waypoints_ne(self, z_load_ne: ArrayLike, l_m: float) -> NDArray[np.float64]:
        """(M, 2) UAV way-points for the payload way-point z_load_ne and distance l_m, by (9)."""
        z = np.asarray(z_load_ne, dtype=float).reshape(2)
        return z[None, :] + float(l_m) * self.directions_ne

    def min_uav_distance_m(self, l_m: float) -> float:
        """Smallest distance between two UAVs of the formation at l: 2 l sin(gap / 2).

        For the evenly spaced formation this is 2 l sin(pi / M).
        """
        return 2.0 * float(l_m) * math.sin(self.min_angular_gap_rad / 2.0)
