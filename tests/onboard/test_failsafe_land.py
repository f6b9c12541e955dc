"""A commanded landing (the ground station's NAV_LAND) in the onboard's failsafe machine: down
where the UAV is at land_speed_m_s to land_altitude_m, and no way-point undoes it."""

import numpy as np
import pytest

from common.failsafe_params import FailsafeParams
from onboard.failsafe import FlightMode, GcsLossFailsafe


def test_a_commanded_landing_descends_in_place_and_is_not_resumed():
    p = FailsafeParams()
    fs = GcsLossFailsafe(p, cruise_altitude_m=10.0)
    fs.update(0.0)
    assert fs.land(np.array([12.0, -3.0]))
    assert fs.mode is FlightMode.LAND and fs.commanded
    assert np.array_equal(fs.hold_ne_m, [12.0, -3.0])
    assert not fs.land(np.array([0.0, 0.0]))  # once
    t = 0.0
    while t < 5.0 - 1e-9:
        t += 0.01
        fs.update(t)
    assert fs.altitude_ref_m == pytest.approx(10.0 - 5.0 * p.land_speed_m_s)
    assert not fs.resume() and fs.mode is FlightMode.LAND  # way-points do not undo it
    while not fs.landed:
        t += 0.01
        fs.update(t)
    assert fs.altitude_ref_m == pytest.approx(p.land_altitude_m)
    assert t == pytest.approx((10.0 - p.land_altitude_m) / p.land_speed_m_s, abs=0.02)


def test_a_landing_while_paused_keeps_the_slot_it_held():
    fs = GcsLossFailsafe(FailsafeParams(), cruise_altitude_m=10.0)
    assert fs.pause(np.array([4.0, 5.0]))
    assert fs.land(np.array([9.0, 9.0]))  # where it is now: it held at 4, 5
    assert np.array_equal(fs.hold_ne_m, [4.0, 5.0])
