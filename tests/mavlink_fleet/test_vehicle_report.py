"""A simulated vehicle's reports to a ground station (mavlink_fleet.vehicle_report), the
mission's geodetic frame (common.geodetic) and the battery (vehicle_sim.battery): closed-form
values, round trips, the rates SET_MESSAGE_INTERVAL sets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geodetic import GeodeticOrigin
from mavlink_fleet import vehicle_report as vr
from mavlink_fleet.contract import mavlink
from vehicle_sim.battery import Batteries, BatteryParams


def test_the_origin_maps_ned_to_the_map_and_back():
    origin = GeodeticOrigin()
    lat, lon, alt = origin.to_geodetic([0.0, 0.0, 0.0])
    assert (lat, lon, alt) == pytest.approx((origin.lat_deg, origin.lon_deg, origin.alt_amsl_m))
    # 1 km north is an arc of 1 km on the meridian at the origin's height h: the angle is
    # 1 km / (M + h), M = a (1 - e^2) / (1 - e^2 sin^2 phi)^1.5 the WGS-84 meridian radius of
    # curvature (6,367.5 km at 47.4 deg)
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(origin.lat_deg)
    m_radius = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5 + origin.alt_amsl_m
    lat1, _, _ = origin.to_geodetic([1000.0, 0.0, 0.0])
    assert math.radians(lat1 - origin.lat_deg) * m_radius == pytest.approx(1000.0, abs=0.01)
    for ned in ([100.0, 100.0, -10.0], [-250.0, 40.0, 3.0], [5.0, 5.0, -10.0]):
        back = origin.to_ned(*origin.to_geodetic(ned))
        assert np.allclose(back, ned, atol=1e-6)
    # another origin 30 m east and 2 m higher: its (0, 0, 0) is (0, 30, -2) here
    lat2, lon2, alt2 = origin.to_geodetic([0.0, 30.0, -2.0])
    assert np.allclose(origin.offset_to(GeodeticOrigin(lat2, lon2, alt2)), [0, 30, -2],
                       atol=1e-6)
    with pytest.raises(ValueError, match="origin.lat_deg"):
        GeodeticOrigin(lat_deg=90.0)


def test_the_battery_draws_hover_power_and_sags():
    p = BatteryParams()
    packs = Batteries(p, 2)
    assert packs.voltage_v[0] == pytest.approx(4 * 4.2)
    thrust = np.full((2, 4), 1.5 * 9.81 / 4)
    disk = math.pi * p.prop_radius_m ** 2
    want = 4 * thrust[0, 0] ** 1.5 / math.sqrt(2 * 1.225 * disk) / p.efficiency
    assert packs.power_w(thrust)[0] == pytest.approx(want)
    for _ in range(60):
        packs.draw(thrust, 1.0)
    r = packs.reading(0)
    assert r.voltage_v * r.current_a == pytest.approx(want, rel=1e-9)  # P = V I, after the sag
    assert r.consumed_mah == pytest.approx(sum([r.current_a] * 60) / 3.6, rel=0.01)
    assert 0.9 < r.remaining_frac < 1.0 and r.voltage_v < 4 * 4.2
    packs.draw(np.zeros((2, 4)), 1.0)
    assert packs.current_a[0] == 0.0


def test_rates_follow_set_message_interval():
    rates = vr.ReportRates()
    due = [n for k in range(101) for n in rates.due(k * 0.01)]  # 1 s at 100 Hz
    assert due.count("GLOBAL_POSITION_INT") == 11 and due.count("SYS_STATUS") == 2
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert rates.set_interval(gpi, 500_000) == mavlink.MAV_RESULT_ACCEPTED
    due = [n for k in range(100) for n in rates.due(2.0 + k * 0.01)]
    assert due.count("GLOBAL_POSITION_INT") == 2
    assert rates.set_interval(gpi, -1) == mavlink.MAV_RESULT_ACCEPTED
    assert "GLOBAL_POSITION_INT" not in [n for k in range(100) for n in rates.due(3 + k * 0.01)]
    assert rates.set_interval(gpi, 0) == mavlink.MAV_RESULT_ACCEPTED  # the default again
    assert rates.interval_s["GLOBAL_POSITION_INT"] == pytest.approx(0.1)
    assert rates.set_interval(gpi, 1) == mavlink.MAV_RESULT_ACCEPTED  # capped at 50 Hz
    assert rates.interval_s["GLOBAL_POSITION_INT"] == pytest.approx(0.02)
    assert rates.set_interval(mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 1e5) \
        == mavlink.MAV_RESULT_UNSUPPORTED
    assert rates.set_interval(gpi, math.nan) == mavlink.MAV_RESULT_DENIED
    assert rates.set_interval(gpi, -5) == mavlink.MAV_RESULT_DENIED
    assert rates.set_interval(math.inf, 1e5) == mavlink.MAV_RESULT_UNSUPPORTED


def test_a_fleets_reports_are_staggered_over_each_interval():
    """Vehicle i of M starts its grids i / M of each interval late: a 1 Hz report of 16 UAVs
    is due for one UAV per 1/16 s, not for all 16 in one telemetry instant; each still goes
    at its rate."""
    m = 16
    fleet = [vr.ReportRates(i / m) for i in range(m)]
    per_instant = []
    counts = [0] * m
    for k in range(200):  # 4 s of 50 Hz telemetry instants
        due = [("SYS_STATUS" in r.due(k * 0.02)) for r in fleet]
        per_instant.append(sum(due))
        counts = [c + d for c, d in zip(counts, due, strict=True)]
    assert max(per_instant) <= 2
    assert all(c in (4, 5) for c in counts), counts  # 1 Hz each over 4 s
    # the fast ones stay aligned: GLOBAL_POSITION_INT of all 16 at the same 10 Hz instants
    fleet = [vr.ReportRates(i / m) for i in range(m)]
    per_instant = [sum("GLOBAL_POSITION_INT" in r.due(k * 0.02) for r in fleet)
                   for k in range(100)]  # 2 s
    assert set(per_instant) == {0, m} and per_instant.count(m) == 20


def test_reports_decode_to_the_vehicle_state():
    origin = GeodeticOrigin()
    mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    yaw = math.radians(30.0)
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    s = vr.VehicleSample(12.34, np.array([40.0, -20.0, -10.0]), np.array([1.0, 1.0, -0.5]), q,
                         np.zeros(3), 16.1, 12.0, 0.9, 500.0, 0.55)
    phase = vr.VehiclePhase(True, vr.MODE_OFFBOARD, mavlink.MAV_STATE_ACTIVE,
                            mavlink.MAV_LANDED_STATE_IN_AIR)
    home = np.array([5.0, 5.0, 0.0])
    rx = mavlink.MAVLink(None)

    def roundtrip(name):
        (msg,) = rx.parse_buffer(vr.encode(mav, name, s, phase, origin, home).pack(mav))
        return msg

    g = roundtrip("GLOBAL_POSITION_INT")
    ned = origin.to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
    assert np.allclose(ned, s.position_ned_m, atol=0.02)  # 1e-7 deg and 1 mm steps
    assert g.relative_alt == 10000 and g.hdg == 3000 and (g.vx, g.vy, g.vz) == (100, 100, -50)
    assert g.time_boot_ms == 12340
    hb = vr.heartbeat(mav, phase)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 6 << 16
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    st = roundtrip("SYS_STATUS")
    assert st.voltage_battery == 16100 and st.current_battery == 1200
    assert st.battery_remaining == 90 and st.onboard_control_sensors_health == vr.SENSORS
    att = roundtrip("ATTITUDE")
    assert att.yaw == pytest.approx(yaw, abs=1e-6) and att.roll == pytest.approx(0.0)
    hp = roundtrip("HOME_POSITION")
    assert np.allclose(origin.to_ned(hp.latitude * 1e-7, hp.longitude * 1e-7,
                                     hp.altitude * 1e-3), home, atol=0.02)
    go = roundtrip("GPS_GLOBAL_ORIGIN")
    assert go.latitude == round(origin.lat_deg * 1e7)
    assert roundtrip("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    hud = roundtrip("VFR_HUD")
    assert hud.heading == 30 and hud.throttle == 55 and hud.climb == pytest.approx(0.5)
    gps = roundtrip("GPS_RAW_INT")
    assert gps.fix_type == 3 and gps.satellites_visible == 12
    bat = roundtrip("BATTERY_STATUS")
    assert bat.voltages[0] == 16100 and bat.current_consumed == 500


def test_one_conversion_for_the_fleet_is_each_vehicle_s():
    """The physics converts every vehicle in one call and hands each its lat/lon/alt: the
    reports are the ones a conversion per vehicle gives."""
    origin = GeodeticOrigin()
    ned = np.array([[0.0, 0.0, 0.0], [100.0, -40.0, -10.0], [-250.0, 60.0, 3.0]])
    many = origin.to_geodetic_many(ned)
    for row, got in zip(ned, many, strict=True):
        assert np.allclose(got, origin.to_geodetic(row), rtol=0, atol=1e-12)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    phase = vr.VehiclePhase(True, vr.MODE_OFFBOARD, mavlink.MAV_STATE_ACTIVE,
                            mavlink.MAV_LANDED_STATE_IN_AIR)
    base = dict(time_s=3.0, position_ned_m=ned[1], velocity_ned_m_s=np.array([1.0, 0.5, 0.0]),
                quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), rate_frd_rad_s=np.zeros(3),
                battery_voltage_v=16.0, battery_current_a=10.0, battery_remaining_frac=0.9,
                battery_consumed_mah=10.0, throttle_frac=0.5)
    for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD"):
        mav.seq = 0
        own = vr.encode(mav, name, vr.VehicleSample(**base), phase, origin, np.zeros(3)).pack(mav)
        mav.seq = 0
        given = vr.encode(mav, name, vr.VehicleSample(**base, geodetic=tuple(many[1])), phase,
                          origin, np.zeros(3)).pack(mav)
        assert own == given, name
