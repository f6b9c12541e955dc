"""The onboard's real-autopilot link places the autopilot's local frame (its EKF origin) in the
mission's (issue 14): it asks for GPS_GLOBAL_ORIGIN and waits, saying so, until it comes; then
every LOCAL_POSITION_NED is moved by the EKF origin's position in the mission's NED. Real
MAVLink bytes both ways (what the link sends is parsed back; the autopilot's frames packed by
pymavlink)."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.geodetic import GeodeticOrigin  # noqa: E402
from mavlink_fleet import contract, vehicle_report  # noqa: E402
from slungload.processes.autopilot_link import AutopilotLink  # noqa: E402
from slungload.processes.autopilot_session import Phase, SessionParams  # noqa: E402


class _Wire:
    """What the link sends, as bytes, parsed back as an autopilot would read them."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> None:
        self.data += b

    def messages(self) -> list:
        rx = mavlink.MAVLink(None)
        out = rx.parse_buffer(bytes(self.data)) or []
        self.data.clear()
        return out


class _Conn:
    def __init__(self) -> None:
        self.wire = _Wire()
        self.mav = mavlink.MAVLink(self.wire, srcSystem=1, srcComponent=contract.COMP_ONBOARD)


def _from_autopilot(msg, component: int = contract.COMP_AUTOPILOT):
    """``msg`` as bytes from autopilot 1.1 (or another component of system 1), parsed."""
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=component)
    return mavlink.MAVLink(None).parse_buffer(msg.pack(ap))[0]


MISSION = GeodeticOrigin()  # the default mission origin
EKF_NED = np.array([30.0, -12.0, -7.0])  # the autopilot's EKF origin, in the mission's NED


def _streams_acked(link, conn, t: float) -> float:
    """Answer the link's stream requests (ACCEPTED) until it asks for no more; returns the
    clock."""
    for _ in range(100):
        link.tick()
        cmds = [m for m in conn.wire.messages() if m.get_type() == "COMMAND_LONG" and (
            m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
            or (m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                and m.param1 == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))]
        if not cmds:
            return t
        link.handle(_from_autopilot(mavlink.MAVLink_command_ack_message(
            cmds[-1].command, mavlink.MAV_RESULT_ACCEPTED)))
    raise AssertionError("the stream requests never ended")


@pytest.mark.parametrize("flavour", [mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4])
def test_the_link_waits_for_the_ekf_origin_then_flies_in_the_mission_frame(flavour):
    said: list[str] = []
    conn = _Conn()
    clock = [0.0]
    link = AutopilotLink(conn, 1, altitude_m=10.0, mission_origin=MISSION, log=said.append,
                         clock=lambda: clock[0])
    link.handle(_from_autopilot(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, flavour, 0, 0, mavlink.MAV_STATE_STANDBY, 3)))
    assert link.phase is Phase.STREAMS
    _streams_acked(link, conn, 0.0)
    assert link.phase is Phase.ORIGIN
    # without an origin: it asks again every origin_retry_s, says why it waits, never arms
    t, asks = 0.0, 0
    while t < 30.0:
        clock[0] = t
        link.tick()
        for msg in conn.wire.messages():
            if msg.get_type() == "COMMAND_LONG":  # the origin, nothing else: no mode, no arm
                assert msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE, msg
                assert msg.param1 == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
                asks += 1
            assert msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED"
        t += 0.02
    assert link.phase is Phase.ORIGIN and not link.ready
    assert asks == pytest.approx(30.0 / SessionParams(10.0).origin_retry_s, abs=1)
    assert any("waiting for the autopilot's EKF origin" in s for s in said)
    # a bad origin (latitude 95 deg) is ignored; the real one places the local frame
    bad = mavlink.MAVLink_gps_global_origin_message(950_000_000, 0, 0, 0)
    link.handle(_from_autopilot(bad))
    link.tick()
    assert link.phase is Phase.ORIGIN
    ekf = GeodeticOrigin(*MISSION.to_geodetic(EKF_NED))
    # the same origin from another component of the vehicle (a camera, a companion): not its EKF
    link.handle(_from_autopilot(vehicle_report.gps_global_origin(conn.mav, ekf, t), 100))
    link.tick()
    assert link.phase is Phase.ORIGIN
    link.handle(_from_autopilot(vehicle_report.gps_global_origin(conn.mav, ekf, t)))
    link.tick()
    assert link.phase is not Phase.ORIGIN
    # its local position -> the mission's: p + the EKF origin's place (to the 1e-7 deg steps)
    local = np.array([1.5, 2.0, -3.0])
    assert np.allclose(link.to_mission(local), local + EKF_NED, atol=0.01)
    assert any("its local frame is at N, E, D = [29.998, -12.004, -7.0]" in s for s in said), said


def test_without_a_mission_origin_the_local_frame_is_the_mission_frame():
    conn = _Conn()
    link = AutopilotLink(conn, 1, altitude_m=10.0, clock=lambda: 0.0)
    link.handle(_from_autopilot(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)))
    _streams_acked(link, conn, 0.0)
    assert link.phase is Phase.CLOCK  # its clock next (SYSTEM_TIME), no frame to wait for
    assert np.array_equal(link.to_mission(np.array([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
