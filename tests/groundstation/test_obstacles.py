"""No-fly-zone linearisation (14)-(15) and the safety distance from the onboard tube."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.formation import FormationParams
from groundstation.obstacles import (
    NoFlyZone,
    ZonePolytope,
    active_half_planes,
    delta_from_tube,
    payload_discs,
    zone_polytopes,
)

ZONE = NoFlyZone((40.0, 45.5), 5.0)
FORMATION = FormationParams()
D = 5.0 + FORMATION.uav_radius_m + FORMATION.safety_distance_m


@pytest.mark.parametrize("r", [3, 4, 8, 16, 33])
def test_polytope_circumscribes_the_circle_of_radius_d(r):
    (poly,) = zone_polytopes([ZONE], FORMATION, n_edges=r)
    assert poly.inflated_radius_m == pytest.approx(D)
    np.testing.assert_allclose(np.linalg.norm(poly.normals_ne, axis=1), 1.0)
    # Every edge line is tangent to the circle: the centre is d inside each half-plane.
    np.testing.assert_allclose(poly.signed_distances_m(ZONE.centre_ne_m), -D)
    # Consecutive edges meet at the vertices, d / cos(pi / r) from the centre.
    for k in range(r):
        a = np.array([poly.normals_ne[k], poly.normals_ne[(k + 1) % r]])
        b = np.array([poly.offsets_m[k], poly.offsets_m[(k + 1) % r]])
        vertex = np.linalg.solve(a, b)
        assert np.linalg.norm(vertex - ZONE.centre_ne_m) == pytest.approx(poly.vertex_radius_m)
    assert poly.vertex_radius_m == pytest.approx(D / math.cos(math.pi / r))


@settings(deadline=None)  # a busy host is slow: no time limit per example
@given(
    bearing=st.floats(0.0, 2 * math.pi),
    radius=st.floats(0.0, 30.0),
    r=st.integers(3, 40),
)
def test_outside_any_half_plane_means_outside_the_circle(bearing, radius, r):
    poly = ZonePolytope.around(ZONE, D, n_edges=r)
    z = ZONE.centre_ne_m + radius * np.array([math.cos(bearing), math.sin(bearing)])
    rho = poly.signed_distances_m(z)
    if rho.max() >= 0.0:
        assert np.linalg.norm(z - ZONE.centre_ne_m) >= D - 1e-9
    if radius <= D:  # the whole disc of radius d is inside the polytope
        assert rho.max() <= 1e-9


@settings(deadline=None)  # a busy host is slow: no time limit per example
@given(bearing=st.floats(0.0, 2 * math.pi), r=st.integers(3, 40))
def test_active_edge_is_the_furthest_half_plane(bearing, r):
    poly = ZonePolytope.around(ZONE, D, n_edges=r)
    # Far away, the furthest half-plane is the edge whose normal is nearest the bearing.
    z = ZONE.centre_ne_m + 1e4 * np.array([math.cos(bearing), math.sin(bearing)])
    k = poly.active_edge(z)
    gap = abs((bearing - 2 * math.pi * k / r + math.pi) % (2 * math.pi) - math.pi)
    assert gap <= math.pi / r + 1e-6
    a, b = poly.half_plane(k)
    assert a @ z - b == pytest.approx(poly.signed_distances_m(z).max())
    assert a @ z - b >= 0.0


def test_active_half_planes_per_uav_and_zone():
    zones = [ZONE, NoFlyZone((40.0, 24.5), 5.0), NoFlyZone((70.0, 70.0), 5.0)]
    polys = zone_polytopes(zones, FORMATION, n_edges=16)
    uav = FORMATION.uav_waypoints_ne([36.0, 36.0], 4.5)
    normals, offsets = active_half_planes(polys, uav)
    assert normals.shape == (4, 3, 2) and offsets.shape == (4, 3)
    for i, h in itertools.product(range(4), range(3)):
        a, b = polys[h].half_plane(polys[h].active_edge(uav[i]))
        np.testing.assert_array_equal(normals[i, h], a)
        assert offsets[i, h] == b


@settings(deadline=None)  # a busy host is slow: no time limit per example
@given(
    z=st.tuples(st.floats(20.0, 60.0), st.floats(25.0, 65.0)),
    l_m=st.floats(3.0, 5.0),
)
def test_payload_discs_are_where_some_uav_enters_a_circumcircle(z, l_m):
    (poly,) = zone_polytopes([ZONE], FORMATION, n_edges=16)
    centres, radii = payload_discs([poly], FORMATION, l_m)
    payload_inside = np.linalg.norm(centres[0] - np.asarray(z), axis=1) < radii[0]
    uav = FORMATION.uav_waypoints_ne(z, l_m)
    uav_inside = np.linalg.norm(uav - ZONE.centre_ne_m, axis=1) < poly.vertex_radius_m
    np.testing.assert_array_equal(payload_inside, uav_inside)


def test_wires_vs_zones_condition_names_the_zone():
    small = NoFlyZone((10.0, 10.0), 1.5, name="zone 3")  # d = 1.5 + 0.71 < l_max / 2 = 2.5
    with pytest.raises(ValueError, match=r"^zone 3 .* must be > formation\.l_max_m / 2 = 2\.5"):
        zone_polytopes([ZONE, small], FORMATION)
    unnamed = NoFlyZone((10.0, 10.0), 1.5)
    with pytest.raises(ValueError, match=r"^no_fly_zones\[1\] \(centre \[10\.0, 10\.0\]"):
        zone_polytopes([ZONE, unnamed], FORMATION)
    zone_polytopes([NoFlyZone((10.0, 10.0), 1.8)], FORMATION)  # d = 2.51 > 2.5


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (((0.0, 0.0), -1.0), r"radius_m = -1\.0 is out of range \(0, inf\)"),
        (((0.0, 0.0), 0.0), r"radius_m = 0\.0 is out of range \(0, inf\)"),
        (((0.0, 0.0), float("nan")), r"radius_m = nan is not finite"),
        (((0.0, float("nan")), 1.0), r"centre_ne_m\[1\] = nan is not finite"),
        (((0.0, 1.0, 2.0), 1.0), r"centre_ne_m = .* must have 2 components, not 3"),
    ],
)
def test_bad_zone_names_the_field(args, message):
    with pytest.raises(ValueError, match=message):
        NoFlyZone(*args)


def test_bad_edge_count():
    with pytest.raises(ValueError, match=r"n_edges = 2 is out of range \[3, 1000\]"):
        zone_polytopes([ZONE], FORMATION, n_edges=2)


def test_delta_from_tube_is_the_exact_worst_case_offset():
    r_eps, h = 0.41, 0.001
    delta = delta_from_tube(r_eps, h)
    assert delta == pytest.approx(0.41 + 0.001 * math.sqrt(2))
    # The true position is way-point + w + e_p, w in the square C^2(h), e_p in the disc r_eps.
    rng = np.random.default_rng(0)
    w = rng.uniform(-h, h, size=(20000, 2))
    angle = rng.uniform(0, 2 * math.pi, 20000)
    e = r_eps * np.sqrt(rng.uniform(0, 1, 20000))[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    assert np.linalg.norm(w + e, axis=1).max() <= delta
    # ... and the bound is reached: a corner of the square plus the aligned point of the disc.
    corner = np.array([h, h])
    worst = corner + r_eps * corner / np.linalg.norm(corner)
    assert np.linalg.norm(worst) == pytest.approx(delta, rel=1e-12)


@pytest.mark.parametrize("bad", [(-0.1, 0.001), (0.41, float("nan")), (float("inf"), 0.0)])
def test_delta_from_tube_rejects_bad_input(bad):
    with pytest.raises(ValueError, match=r"delta_from_tube: (position_extent_m|delta_z_half)"):
        delta_from_tube(*bad)
