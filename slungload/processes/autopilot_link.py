"""The onboard's link to a real autopilot (ArduPilot Copter or PX4), through pymavlink's
connection strings: ``udpout:HOST:PORT``, ``udpin:0.0.0.0:PORT``, ``/dev/ttyACM0`` (serial, with
``--baud``), ``tcp:HOST:PORT``.

The autopilot's own loops replace our inner loop: the onboard streams the MPC's velocity
reference as SET_POSITION_TARGET_LOCAL_NED (velocity type mask) on every state update it gets
(>= 10 Hz: the link asks for LOCAL_POSITION_NED and ATTITUDE_QUATERNION at ``stream_hz``), and
reads its own state from the autopilot's LOCAL_POSITION_NED.

Pre-flight, as each autopilot expects (the dialect comes from its HEARTBEAT.autopilot):
- ArduPilot: DO_SET_MODE GUIDED (custom mode 4) -> arm -> NAV_TAKEOFF to the mission altitude;
  setpoints are re-sent well within its 3 s guided velocity time-out (every update).
- PX4: stream setpoints for more than 1 s first (PX4 refuses OFFBOARD otherwise), then
  DO_SET_MODE OFFBOARD (custom main mode 6) -> arm; PX4 leaves OFFBOARD if the stream stops for
  0.5 s, so the stream never stops.
A command without its COMMAND_ACK is sent again every ``retry_s``.

One frame for the fleet: each autopilot's LOCAL_POSITION_NED is relative to its own EKF
origin (where it had its first GPS fix; real vehicles' origins differ, altitude datum
included). Before anything else the link asks for GPS_GLOBAL_ORIGIN (REQUEST_MESSAGE, every
``ORIGIN_RETRY_S``; PX4 also streams it) and waits, saying so, until it has it; then every
state is moved into the mission's frame: p_mission = p_local + offset, the offset being the EKF
origin's position in the mission's NED (``GeodeticOrigin.offset_to``, pymap3d). Velocities
and the velocity setpoints sent need no conversion: the two tangent planes are parallel to
within (distance between the origins) / (Earth radius), 5e-6 rad for 30 m.
"""

from __future__ import annotations

import time

import numpy as np

from common.geodetic import GeodeticOrigin
from mavlink_fleet import contract, vehicle_report
from mavlink_fleet.contract import mavlink

ARDUPILOT_GUIDED = 4
PX4_OFFBOARD_MAIN = 6
PX4_PRESTREAM_S = 1.2  # > 1 s
ORIGIN_RETRY_S = 1.0  # GPS_GLOBAL_ORIGIN asked again (autopilot's clock) until it comes
ORIGIN_SAY_S = 10.0  # "waiting for the EKF origin" said again


class AutopilotLink:
    """Pre-flight state machine and setpoint streaming for one autopilot (system_id)."""

    def __init__(self, conn, system_id: int, *, altitude_m: float, stream_hz: float = 50.0,
                 retry_s: float = 0.5, mission_origin: GeodeticOrigin | None = None,
                 log=lambda text: None) -> None:
        self.conn = conn  # a pymavlink mavfile (conn.mav.send, conn.recv_msg)
        self.system_id = system_id
        self.altitude_m = altitude_m
        self.stream_hz = stream_hz
        self.retry_s = retry_s
        self.dialect: str | None = None  # "ardupilot" | "px4"
        self.phase = "wait heartbeat"
        self.armed = False
        self.custom_mode = None
        self._pending: tuple[int, tuple] | None = None
        self._sent_at = -1e9
        self._stream_from: float | None = None
        self._last_beat = -1e9
        self.acks: list[tuple[int, int]] = []
        # the mission's frame (None: the autopilot's own local frame is used as it is)
        self.mission_origin = mission_origin
        self.ekf_origin: GeodeticOrigin | None = None
        self.offset_ned_m = np.zeros(3)  # the EKF origin in the mission frame, m
        self.log = log
        self._origin_asked = self._origin_said = -1e9

    @property
    def ready(self) -> bool:
        return self.phase == "ready"

    # -- messages in ----------------------------------------------------------------------------
    def handle(self, msg, t_s: float) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() != self.system_id:
            return
        if kind == "HEARTBEAT" and msg.get_srcComponent() == contract.COMP_AUTOPILOT:
            if self.dialect is None:
                if msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
                    self.dialect = "ardupilot"
                elif msg.autopilot == mavlink.MAV_AUTOPILOT_PX4:
                    self.dialect = "px4"
                else:
                    return
                self._request_streams()
                self.phase = self._order()[0]
                self._start_phase()
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = msg.custom_mode
        elif kind == "GPS_GLOBAL_ORIGIN" and msg.get_srcComponent() == contract.COMP_AUTOPILOT:
            self._take_origin(vehicle_report.parse_gps_global_origin(msg))
        elif kind == "COMMAND_ACK" and self._pending and msg.command == self._pending[0]:
            self.acks.append((msg.command, msg.result))
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self._pending = None
                self._advance()
            # TEMPORARILY_REJECTED: resent after retry_s

    def _request_streams(self) -> None:
        interval_us = 1e6 / self.stream_hz
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            self.conn.mav.command_long_send(self.system_id, contract.COMP_AUTOPILOT,
                                            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                            msg_id, interval_us, 0, 0, 0, 0, 0)

    def _command(self, command: int, *params: float) -> None:
        full = tuple(params) + (0.0,) * (7 - len(params))
        self._pending = (command, full)
        self._sent_at = -1e9

    def _order(self) -> list[str]:
        order = {"ardupilot": ["mode", "arm", "takeoff", "ready"],
                 "px4": ["prestream", "mode", "arm", "ready"]}[self.dialect]
        return (["origin"] if self.mission_origin is not None else []) + order

    def _advance(self) -> None:
        order = self._order()
        self.phase = order[order.index(self.phase) + 1]
        self._start_phase()

    def _take_origin(self, origin: GeodeticOrigin | None) -> None:
        """The autopilot's EKF origin: its local frame placed in the mission's."""
        if origin is None or self.mission_origin is None:
            return
        offset = self.mission_origin.offset_to(origin)
        if self.ekf_origin is None or np.linalg.norm(offset - self.offset_ned_m) > 0.01:
            self.log(f"autopilot EKF origin {origin.lat_deg:.7f}, {origin.lon_deg:.7f}, "
                     f"{origin.alt_amsl_m:.3f} m: its local frame is at N, E, D = "
                     f"{np.round(offset, 3).tolist()} m in the mission's")
        self.ekf_origin, self.offset_ned_m = origin, offset
        if self.phase == "origin":
            self._advance()

    def to_mission(self, local_ned_m: np.ndarray) -> np.ndarray:
        """A position in the autopilot's local frame -> the mission's (m, (3,))."""
        return local_ned_m + self.offset_ned_m

    def _start_phase(self) -> None:
        base = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.phase == "mode":
            if self.dialect == "ardupilot":
                self._command(mavlink.MAV_CMD_DO_SET_MODE, base, ARDUPILOT_GUIDED)
            else:
                self._command(mavlink.MAV_CMD_DO_SET_MODE, base, PX4_OFFBOARD_MAIN, 0)
        elif self.phase == "arm":
            self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        elif self.phase == "takeoff":
            self._command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"),
                          float("nan"), self.altitude_m)

    # -- out: every state update ----------------------------------------------------------------
    def update(self, t_s: float, v_ne_m_s: np.ndarray, vz_m_s: float,
               accel_ne_m_s2: np.ndarray | None = None) -> None:
        """Stream the setpoint for this state update (time t_s) and run the pre-flight.
        Retries run on the autopilot's clock (t_s), so a lockstep pre-flight is repeatable."""
        now = time.monotonic()
        if now - self._last_beat >= 1.0:
            self._last_beat = now
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                         mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)
        if self.dialect is None:
            return
        v = v_ne_m_s if self.ready else np.zeros(2)
        vz = vz_m_s if self.ready else 0.0
        acc = accel_ne_m_s2 if self.ready and accel_ne_m_s2 is not None else np.zeros(2)
        self.conn.mav.send(contract.velocity_setpoint(self.conn.mav, t_s, self.system_id,
                                                  contract.COMP_AUTOPILOT, v, vz, acc))
        if self.phase == "origin":
            if t_s - self._origin_asked >= ORIGIN_RETRY_S:
                self._origin_asked = t_s
                self.conn.mav.command_long_send(self.system_id, contract.COMP_AUTOPILOT,
                                                mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                                                0, 0, 0, 0, 0, 0)
            if t_s - self._origin_said >= ORIGIN_SAY_S:
                self._origin_said = t_s
                self.log("waiting for the autopilot's EKF origin (GPS_GLOBAL_ORIGIN): its "
                         "local positions cannot be placed in the mission's frame without it")
        if self.phase == "prestream":
            self._stream_from = t_s if self._stream_from is None else self._stream_from
            if t_s - self._stream_from >= PX4_PRESTREAM_S:
                self._advance()
        if self._pending and t_s - self._sent_at >= self.retry_s:
            self._sent_at = t_s
            command, params = self._pending
            self.conn.mav.command_long_send(self.system_id, contract.COMP_AUTOPILOT, command, 0,
                                            *params)
