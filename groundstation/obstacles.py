"""No-fly zones and their linearisation, equations (14)-(15), after Farina et al. 2015 (ref. [13]).

A UAV way-point z must keep ||z - c|| >= d = R_obs + d_UAV + delta from the centre c of every
circular no-fly zone (14). That set is not convex, so each zone is replaced by a regular polytope
of r edges circumscribing the circle of radius d. Edge k has the outward unit normal
n_k = [cos(2 pi k / r), sin(2 pi k / r)] and the half-plane outside it is

    n_k . z >= b_k,   b_k = n_k . c + d.

rho_k(z) = n_k . z - b_k is the signed distance of z from the line of edge k (15), positive
outside. At each planner step the active edge for a UAV is the one whose half-plane its previous
way-point lies in furthest, k* = argmax_k rho_k(z_prev); only that half-plane constrains the new
way-point. A point in any edge's half-plane is outside the polytope and so outside the circle of
radius d: the linearisation is conservative. If z_prev is outside the polytope, rho_k*(z_prev) >= 0,
so staying put satisfies the new constraint and the obstacle constraints stay feasible.

All UAVs share d_UAV and delta, so one polytope per zone serves every UAV; only the active edge is
per UAV and zone. Coordinates: horizontal NED, [north, east] in metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.validation import check_int, check_number, check_vector

if TYPE_CHECKING:
    from groundstation.formation import FormationParams


def delta_from_tube(position_extent_m: float, delta_z_half_width_m: float) -> float:
    """Safety distance delta of (14) from the onboard tube MPC, in metres.

    Derivation. The onboard tube MPC (paper Section 5) keeps the true state x = x_hat + e with
    the error e in the robust positively invariant set epsilon, and constrains the nominal
    position z_hat to stay within Delta_z = C^2(h) (the square of half-width h) of the reference
    way-point z_ref. Hence the true UAV position is

        p = z_ref + (z_hat - z_ref) + Pi e,   z_hat - z_ref in Delta_z,  e in epsilon,

    with Pi the projection on the two position components. The UAV disc of radius d_UAV stays
    out of a zone (centre c, radius R) for every such p if ||p - c|| >= R + d_UAV, and by the
    triangle inequality that holds whenever ||z_ref - c|| >= R + d_UAV + delta with

        delta >= max ||w + e_p||  over w in Delta_z, e_p in Pi epsilon
              <= max ||w|| + max ||e_p|| = sqrt(2) h + r_eps.

    Both sets are symmetric and axis aligned here (a square and, for decoupled north/east error
    dynamics, a box or a disc), so the maximisers can point the same way and the bound is the
    exact support in the worst direction. The function returns r_eps + sqrt(2) h.

    Args:
        position_extent_m: r_eps = max over epsilon of the Euclidean norm of the position part
            of the error. If epsilon's position projection is only known as a box of half-width
            b per axis, its Euclidean extent is b sqrt(2); pass that.
        delta_z_half_width_m: h, half-width of the square Delta_z = C^2(h).
    """
    for name, value in (
        ("position_extent_m", position_extent_m),
        ("delta_z_half_width_m", delta_z_half_width_m),
    ):
        check_number(f"delta_from_tube: {name}", value, 0.0)
    return float(position_extent_m) + math.sqrt(2.0) * float(delta_z_half_width_m)


PAPER_EPSILON_POSITION_EXTENT_M = 0.41
"""Position extent of epsilon for the paper's W = C^4(0.01), as given by the onboard team, used
here as the Euclidean radius r_eps. DESIGN.md calls 0.41 m the per-axis half-width of a box outer
approximation; if so, r_eps = 0.41 sqrt(2) = 0.58 m and delta = 0.58 m. (The box Z of the planner,
X shrunk by 0.41 m per axis, is right under either reading.)"""
PAPER_DELTA_Z_HALF_WIDTH_M = 0.001
"""Half-width of the paper's Delta_z = C^2(0.001)."""
PAPER_SAFETY_DISTANCE_M = delta_from_tube(
    PAPER_EPSILON_POSITION_EXTENT_M, PAPER_DELTA_Z_HALF_WIDTH_M
)
"""delta for the paper's tube, ~0.4114 m."""


@dataclass(frozen=True, eq=False)
class NoFlyZone:
    """A circular no-fly zone: centre [north, east] in metres and radius R_obs in metres."""

    centre_ne_m: NDArray[np.float64]
    radius_m: float
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "no-fly zone"
        given = self.centre_ne_m
        flat = np.ravel(given) if isinstance(given, np.ndarray) else given
        centre = np.array(check_vector(f"{label}.centre_ne_m", flat, 2), dtype=float)
        centre.flags.writeable = False
        object.__setattr__(self, "centre_ne_m", centre)
        radius = check_number(f"{label}.radius_m", self.radius_m, 0.0, math.inf, lo_open=True)
        object.__setattr__(self, "radius_m", radius)


@dataclass(frozen=True, eq=False)
class ZonePolytope:
    """The regular r-gon circumscribing the circle of radius d around one no-fly zone.

    Fields:
        zone: the no-fly zone.
        inflated_radius_m: d = R_obs + d_UAV + delta, the radius of the inscribed circle.
        normals_ne: (r, 2) outward unit normals n_k of the edges.
        offsets_m: (r,) b_k; the half-plane outside edge k is n_k . z >= b_k.
    """

    zone: NoFlyZone
    inflated_radius_m: float
    normals_ne: NDArray[np.float64]
    offsets_m: NDArray[np.float64]

    @classmethod
    def around(cls, zone: NoFlyZone, inflated_radius_m: float, *, n_edges: int) -> ZonePolytope:
        """Circumscribe the circle (zone.centre_ne_m, inflated_radius_m) with n_edges edges."""
        n_edges = check_int("n_edges", n_edges, 3, 1_000)
        theta = 2.0 * math.pi * np.arange(n_edges) / n_edges
        normals = np.column_stack([np.cos(theta), np.sin(theta)])
        offsets = normals @ zone.centre_ne_m + inflated_radius_m
        normals.flags.writeable = False
        offsets.flags.writeable = False
        return cls(zone, float(inflated_radius_m), normals, offsets)

    @property
    def n_edges(self) -> int:
        return int(self.normals_ne.shape[0])

    @property
    def vertex_radius_m(self) -> float:
        """Distance from the centre to a vertex: d / cos(pi / r)."""
        return self.inflated_radius_m / math.cos(math.pi / self.n_edges)

    def signed_distances_m(self, z_ne_m: ArrayLike) -> NDArray[np.float64]:
        """rho_k(z) of (15) for every edge k; z is (2,) -> (r,) or (P, 2) -> (P, r)."""
        z = np.asarray(z_ne_m, dtype=float)
        return z @ self.normals_ne.T - self.offsets_m

    def active_edge(self, previous_waypoint_ne_m: ArrayLike) -> int:
        """Index of the edge whose half-plane the previous way-point lies in furthest."""
        return int(np.argmax(self.signed_distances_m(previous_waypoint_ne_m)))

    def half_plane(self, edge: int) -> tuple[NDArray[np.float64], float]:
        """(a, b) of edge `edge`: the outside half-plane is a . z >= b, with |a| = 1."""
        return self.normals_ne[edge], float(self.offsets_m[edge])


def zone_polytopes(
    zones: Sequence[NoFlyZone], formation: FormationParams, *, n_edges: int = 16
) -> tuple[ZonePolytope, ...]:
    """One circumscribing polytope per zone, with d = R_obs + d_UAV + delta (14).

    Raises ValueError naming the zone if d <= l_max / 2: the paper's condition that keeps the
    wires clear of the zones.
    """
    margin = formation.uav_radius_m + formation.safety_distance_m
    polytopes = []
    for h, zone in enumerate(zones):
        d = zone.radius_m + margin
        if not d > formation.l_max_m / 2.0:
            label = zone.name or f"no_fly_zones[{h}]"
            raise ValueError(
                f"{label} (centre {zone.centre_ne_m.tolist()}, radius_m = {zone.radius_m!r}): "
                f"d = radius_m + uav_radius_m + safety_distance_m = {d:.6g} m must be > "
                f"formation.l_max_m / 2 = {formation.l_max_m / 2.0:.6g} m (wires vs zones)"
            )
        polytopes.append(ZonePolytope.around(zone, d, n_edges=n_edges))
    return tuple(polytopes)


def active_half_planes(
    polytopes: Sequence[ZonePolytope], previous_uav_ne_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Active half-planes for every UAV and zone from the previous UAV way-points (M, 2).

    Returns (normals (M, H, 2), offsets (M, H)): UAV i must satisfy
    normals[i, h] . z_i >= offsets[i, h] for every zone h.
    """
    prev = np.asarray(previous_uav_ne_m, dtype=float).reshape(-1, 2)
    normals = np.zeros((prev.shape[0], len(polytopes), 2))
    offsets = np.zeros((prev.shape[0], len(polytopes)))
    for h, poly in enumerate(polytopes):
        k = np.argmax(poly.signed_distances_m(prev), axis=1)
        normals[:, h] = poly.normals_ne[k]
        offsets[:, h] = poly.offsets_m[k]
    return normals, offsets


def payload_discs(
    polytopes: Sequence[ZonePolytope], formation: FormationParams, l_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The no-fly zones as seen by the payload way-point of a formation at distance l.

    UAV i is at z_load + l u_i, so it stays outside the circle circumscribing zone h's polytope
    (radius d_h / cos(pi / r)) when z_load stays outside the disc of that radius around
    c_h - l u_i. Returns centres (H, M, 2) and radii (H,). The union of a zone's M discs is the
    region the payload way-point cannot enter (conservatively); its notches are where the greedy
    planner can stall.
    """
    centres = np.array([poly.zone.centre_ne_m for poly in polytopes]).reshape(-1, 1, 2)
    centres = centres - float(l_m) * formation.directions_ne[None, :, :]
    radii = np.array([poly.vertex_radius_m for poly in polytopes])
    return centres, radii
