"""Formation geometry (9)-(10) and its bounds (13a)-(13b)."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from groundstation.formation import FormationParams

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_paper_defaults():
    f = FormationParams()
    assert f.n_uavs == 4
    np.testing.assert_allclose(f.angles_rad, [i * math.pi / 2 for i in range(1, 5)])
    # alpha_4 = 2 pi puts UAV 4 due north of the payload, alpha_1 = pi / 2 due east.
    np.testing.assert_allclose(f.uav_waypoints_ne([10.0, 20.0], 4.0)[[0, 3]], [[10, 24], [14, 20]])
    assert f.l_max_m < f.wire_length_m
    assert f.safety_distance_m == pytest.approx(0.41 + 0.001 * math.sqrt(2))


@settings(deadline=None)  # a busy host is slow: no time limit per example
@given(
    n=st.integers(2, 9),
    z=st.tuples(finite, finite),
    l_m=st.floats(0.0, 50.0),
)
def test_waypoints_by_9_equal_the_matrix_of_10(n, z, l_m):
    f = FormationParams(n_uavs=n, l_min_m=10.0, l_max_m=20.0, wire_length_m=25.0)
    by_9 = f.uav_waypoints_ne(z, l_m)
    stacked = np.array([z[0], z[1], l_m])
    by_10 = np.array([m @ stacked for m in f.waypoint_matrices()])
    np.testing.assert_allclose(by_9, by_10, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(by_9 - np.asarray(z), axis=1), l_m, atol=1e-9)


@settings(deadline=None)  # a busy host is slow: no time limit per example
@given(
    angles=st.lists(st.floats(0.0, 2 * math.pi), min_size=2, max_size=7),
    l_m=st.floats(0.1, 30.0),
)
def test_min_uav_distance_matches_brute_force(angles, l_m):
    a = np.sort(np.mod(angles, 2 * math.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2 * math.pi]]))
    assume(gaps.min() > 0.3)  # keeps (13a) satisfiable with l_min = 10
    f = FormationParams(
        n_uavs=len(angles),
        angles_rad=tuple(angles),
        l_min_m=10.0,
        l_max_m=20.0,
        wire_length_m=25.0,
    )
    pts = f.uav_waypoints_ne([3.0, -4.0], l_m)
    brute = min(np.linalg.norm(p - q) for p, q in itertools.combinations(pts, 2))
    assert f.min_uav_distance_m(l_m) == pytest.approx(brute, rel=1e-9)


def test_even_formation_min_distance_is_2_l_sin_pi_over_m():
    for m in range(2, 9):
        f = FormationParams(n_uavs=m, l_min_m=10.0, l_max_m=20.0, wire_length_m=25.0)
        assert f.min_uav_distance_m(3.0) == pytest.approx(2 * 3.0 * math.sin(math.pi / m))


def test_13a_is_a_strict_bound_and_names_the_field():
    bound = (0.3 + 0.5) / math.sin(math.pi / 4)  # (d_UAV + delta) / sin(pi / M)
    FormationParams(safety_distance_m=0.5, l_min_m=bound + 1e-9)
    with pytest.raises(ValueError, match=r"formation\.l_min_m = .* must be > .*\(13a\)"):
        FormationParams(safety_distance_m=0.5, l_min_m=bound)
    # At l_min the closest pair is then 2 (d_UAV + delta) apart: the bound is what (13a) says.
    f = FormationParams(safety_distance_m=0.5, l_min_m=bound + 1e-9)
    assert f.min_uav_distance_m(f.l_min_m) == pytest.approx(2 * (0.3 + 0.5))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"l_max_m": 6.0},
            r"^formation\.l_max_m = 6\.0 must be < formation\.wire_length_m = 6\.0 \(13b\)$",
        ),
        ({"l_max_m": 7.0}, r"formation\.l_max_m = 7\.0 must be < formation\.wire_length_m"),
        ({"uav_radius_m": -0.3}, r"formation\.uav_radius_m = -0\.3 is out of range \(0, inf\)"),
        ({"wire_length_m": float("nan")}, r"formation\.wire_length_m = nan is not finite"),
        ({"l_min_m": float("inf")}, r"formation\.l_min_m = inf is not finite"),
        ({"safety_distance_m": -0.1}, r"formation\.safety_distance_m = -0\.1 is out of range \[0, inf\)"),
        (
            {"l_min_m": 4.5, "l_max_m": 4.0},
            r"formation\.l_min_m = 4\.5 must be <= formation\.l_max_m",
        ),
        ({"n_uavs": 1}, r"formation\.n_uavs = 1 must be an integer >= 2"),
        ({"n_uavs": 4.0}, r"formation\.n_uavs = 4\.0 must be an integer"),
        ({"angles_rad": (0.0, 1.0, 2.0)}, r"formation\.angles_rad = .* must hold n_uavs = 4"),
        ({"angles_rad": (0.0, 2 * math.pi, 1.0, 2.0)}, r"formation\.angles_rad = .* distinct"),
    ],
)
def test_bad_params_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FormationParams(**kwargs)
