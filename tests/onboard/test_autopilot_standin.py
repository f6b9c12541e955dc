"""Issue 17: the stand-in autopilots behave as the firmware does, each behaviour switchable
(``StandinBehaviour``), one test each on the pure object (the simulation clock stepped here;
their MAVLink is ``standin_wire``'s, exercised with the onboard's link in
test_autopilot_preflight.py)."""

from __future__ import annotations

import numpy as np
import pytest
from autopilot_loop import mavlink

from slungload.processes.autopilot_standin import (
    ARDUPILOT_GUIDED,
    ARDUPILOT_LOITER,
    PX4_MAIN_OFFBOARD,
    StandinAutopilot,
    StandinBehaviour,
    px4_custom_mode,
)

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF


def _standin(flavour="ardupilot", **kw):
    ap = StandinAutopilot(flavour, 1, behaviour=StandinBehaviour(**kw), start_altitude_m=8.0)
    return ap


def _fly(ap, t0, t1, alt=None, setpoint=None, dt=0.01):
    t = t0
    while t < t1 - 1e-9:
        if setpoint is not None:
            ap.setpoint(t, *setpoint)
        cmd = ap.step(t, dt, ap.alt_ref_m if alt is None else alt)
        t = round(t + dt, 9)
    return cmd, t


def test_standin_starts_landed_and_disarmed_and_refuses_arming_while_its_checks_fail():
    ap = _standin(prearm_fail_s=5.0)
    assert ap.landed and not ap.armed and ap.custom_mode == ARDUPILOT_LOITER
    assert ap.prearm_status(4.9) == (True, False) and ap.prearm_status(5.0) == (True, True)
    assert ap.set_mode(2.0, ARDUPILOT_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(4.0, ARM, (1.0,), 8.0) == mavlink.MAV_RESULT_FAILED
    assert ap.texts[-1][1] == "PreArm: Gyros inconsistent"
    assert ap.command(5.0, ARM, (1.0,), 8.0) == mavlink.MAV_RESULT_ACCEPTED
    px4 = _standin("px4", prearm_fail_s=5.0)
    assert px4.command(4.0, ARM, (1.0,), 8.0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert px4.texts[-1][1].startswith("Preflight Fail: ")


def test_ardupilot_standin_takeoff_cancelled_by_a_setpoint_on_the_ground_then_disarms():
    ap = _standin(prearm_fail_s=0.0, origin_after_s=0.0)
    ap.set_mode(0.0, ARDUPILOT_GUIDED)
    assert ap.command(0.0, ARM, (1.0,), 8.0) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(0.1, TAKEOFF, (0, 0, 0, 0, 0, 0, 2.0), 8.0) == mavlink.MAV_RESULT_ACCEPTED
    _fly(ap, 0.1, 0.3)
    ap.setpoint(0.3, np.zeros(2), 0.0)  # before the spool-up ended: the take-off is gone
    cmd, t = _fly(ap, 0.3, 30.0)
    disarmed = [s for s in ap.texts if s[1] == "Disarming motors"]
    print(f"take-offs cancelled {ap.counts.takeoffs_cancelled}; landed {ap.landed}; "
          f"auto-disarms {ap.counts.auto_disarms}; altitude reference {cmd.altitude_m:.2f} m")
    assert ap.landed and cmd.altitude_m == 8.0 and ap.counts.takeoffs_cancelled == 1
    assert not ap.armed and ap.counts.auto_disarms == 1 and disarmed
    # when it was disarmed: DISARM_DELAY (10 s) after it went idle on the ground (0.3 s)
    ap2 = _standin(prearm_fail_s=0.0, origin_after_s=0.0)
    ap2.set_mode(0.0, ARDUPILOT_GUIDED)
    ap2.command(0.0, ARM, (1.0,), 8.0)
    ap2.command(0.1, TAKEOFF, (0, 0, 0, 0, 0, 0, 2.0), 8.0)
    ap2.setpoint(0.3, np.zeros(2), 0.0)
    _, t_armed = _fly(ap2, 0.3, 10.25)
    assert ap2.armed
    _fly(ap2, t_armed, 10.35)
    assert not ap2.armed
    # the same setpoint after the climb began: it stops climbing in the air, not on the ground
    ap3 = _standin(prearm_fail_s=0.0, origin_after_s=0.0)
    ap3.set_mode(0.0, ARDUPILOT_GUIDED)
    ap3.command(0.0, ARM, (1.0,), 8.0)
    ap3.command(0.1, TAKEOFF, (0, 0, 0, 0, 0, 0, 2.0), 8.0)
    cmd, t = _fly(ap3, 0.1, 1.6)
    cmd, t = _fly(ap3, t, 20.0, setpoint=(np.zeros(2), 0.0))
    assert not ap3.landed and ap3.armed and 8.5 < cmd.altitude_m < 10.0


def test_px4_standin_takes_off_only_on_a_climbing_setpoint_and_disarms_without_one():
    ap = _standin("px4", prearm_fail_s=0.0, origin_after_s=0.0)
    ap.setpoint(0.0, np.zeros(2), 0.0)
    assert ap.set_mode(0.0, px4_custom_mode(PX4_MAIN_OFFBOARD)) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(0.0, ARM, (1.0,), 8.0) == mavlink.MAV_RESULT_ACCEPTED
    cmd, t = _fly(ap, 0.0, 9.9, setpoint=(np.zeros(2), 0.0))  # holding on the ground
    assert ap.landed and ap.armed
    cmd, t = _fly(ap, t, 10.1, setpoint=(np.zeros(2), 0.0))
    assert not ap.armed and ap.texts[-1][1] == "Disarmed by auto preflight disarming"
    up = _standin("px4", prearm_fail_s=0.0, origin_after_s=0.0)
    up.setpoint(0.0, np.zeros(2), 0.0)
    up.set_mode(0.0, px4_custom_mode(PX4_MAIN_OFFBOARD))
    up.command(0.0, ARM, (1.0,), 8.0)
    cmd, t = _fly(up, 0.0, 2.0, setpoint=(np.zeros(2), -1.0))
    assert not up.landed and cmd.altitude_m == pytest.approx(10.0, abs=0.02)
    cmd, t = _fly(up, t, 12.0, setpoint=(np.zeros(2), 0.0))
    assert up.armed  # in the air: no pre-flight disarm


def test_px4_standin_leaves_offboard_after_com_of_loss_t_of_silence():
    ap = _standin("px4", prearm_fail_s=0.0, origin_after_s=0.0)
    assert ap.set_mode(0.0, px4_custom_mode(PX4_MAIN_OFFBOARD)) == \
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no offboard signal yet
    ap.setpoint(0.0, np.zeros(2), 0.0)
    assert ap.set_mode(0.0, px4_custom_mode(PX4_MAIN_OFFBOARD)) == mavlink.MAV_RESULT_ACCEPTED
    ap.command(0.0, ARM, (1.0,), 8.0)
    _, t = _fly(ap, 0.0, 3.0, setpoint=(np.zeros(2), -1.0))
    last = t - 0.01
    _fly(ap, t, last + 0.99)
    assert ap.in_velocity_mode  # 0.99 s of silence: still OFFBOARD
    _fly(ap, last + 0.99, last + 1.02)
    assert ap.custom_mode == px4_custom_mode(4, 3)  # Hold (AUTO LOITER)
    assert ap.b.offboard_loss_s == 1.0  # COM_OF_LOSS_T's default


def test_old_ardupilot_drops_a_velocity_and_acceleration_setpoint():
    for old in (False, True):
        ap = _standin(prearm_fail_s=0.0, origin_after_s=0.0, start_landed=False,
                      old_mask_handling=old)
        ap.set_mode(0.0, ARDUPILOT_GUIDED)
        cmd, _ = _fly(ap, 0.0, 0.5, setpoint=(np.array([1.0, 0.0]), 0.0, np.array([0.5, 0.0])))
        print(f"old mask handling {old}: flies {cmd.velocity_ne_m_s}, ignored "
              f"{ap.counts.setpoints_ignored}")
        if old:
            assert np.array_equal(cmd.velocity_ne_m_s, [0.0, 0.0])
            assert ap.counts.setpoints_ignored == 50 and ap.counts.setpoints == 0
        else:
            assert np.array_equal(cmd.velocity_ne_m_s, [1.0, 0.0])
        cmd, _ = _fly(ap, 0.5, 0.6, setpoint=(np.array([1.0, 0.0]), 0.0))  # velocity only
        assert np.array_equal(cmd.velocity_ne_m_s, [1.0, 0.0])


def test_standin_stamps_its_own_clock():
    ap = _standin(boot_s=600.0)
    assert ap.boot_ms(1.5) == 601_500 and ap.sim_time_of(601_500) == pytest.approx(1.5)


def test_heading_ardupilot_turns_to_the_travel_unless_told_px4_keeps_its_own():
    for flavour, mode in (("ardupilot", ARDUPILOT_GUIDED), ("px4", px4_custom_mode(PX4_MAIN_OFFBOARD))):
        for yaw in (None, 0.0):
            ap = _standin(flavour, prearm_fail_s=0.0, origin_after_s=0.0, start_landed=False)
            ap.setpoint(0.0, np.zeros(2), 0.0)
            ap.set_mode(0.0, mode)
            east = (np.array([0.0, 2.0]), 0.0, None, yaw)  # 2 m/s east
            t, cmd = 0.0, None
            while t < 1.0:
                ap.setpoint(t, *east)
                cmd = ap.step(t, 0.01, 8.0, 0.3)  # its nose at 0.3 rad
                t = round(t + 0.01, 9)
            print(f"{flavour}, yaw {yaw}: heading held {cmd.yaw_rad:.3f} rad")
            if yaw is not None:
                assert cmd.yaw_rad == 0.0  # commanded: held
            elif flavour == "ardupilot":
                assert cmd.yaw_rad == pytest.approx(np.pi / 2)  # the nose to the travel (east)
            else:
                assert cmd.yaw_rad == pytest.approx(0.3)  # as it was


def test_standin_sends_its_state_at_the_asked_rate_and_again_when_the_clock_stands():
    """50 Hz asked of a 100 Hz physics: every second step; the lockstep clock standing (the
    physics re-publishes the same instant) brings the same state again: its answer may have
    been lost."""
    from common.geodetic import GeodeticOrigin
    from mavlink_fleet.contract import mavlink as ml
    from slungload.processes.standin_wire import StandinWire

    ap = _standin("px4", origin_after_s=0.0)
    wire = StandinWire(ap, ml.MAVLink(None, srcSystem=1, srcComponent=1), GeodeticOrigin())
    assert ap.rates.set_interval(ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000) == 0

    def states(t):
        return [m for m in wire.telemetry(t, t, np.zeros(3), np.zeros(3),
                                          np.array([1.0, 0, 0, 0]), np.zeros(3))
                if getattr(m, "name", None) == "LOCAL_POSITION_NED"
                or type(m).__name__ == "Outgoing" and m.layout.cls.msgname == "LOCAL_POSITION_NED"]

    sent = [len(states(round(k * 0.01, 9))) for k in range(10)]
    assert sent == [1, 0] * 5
    assert len(states(0.08)) == 1  # t = 0.08 again: the same state again
