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
"""

from __future__ import annotations

import time

import numpy as np

from mavlink_fleet import contract
from mavlink_fleet.contract import mavlink

ARDUPILOT_GUIDED = 4
PX4_OFFBOARD_MAIN = 6
PX4_PRESTREAM_S = 1.2  # > 1 s


class AutopilotLink:
    """Pre-flight state machine and setpoint streaming for one autopilot (system_id)."""

    def __init__(self, conn, system_id: int, *, altitude_m: float, stream_hz: float = 50.0,
                 retry_s: float = 0.5) -> None:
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
                self.phase = "mode" if self.dialect == "ardupilot" else "prestream"
                self._start_phase()
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = msg.custom_mode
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

    def _advance(self) -> None:
        order = {"ardupilot": ["mode", "arm", "takeoff", "ready"],
                 "px4": ["prestream", "mode", "arm", "ready"]}[self.dialect]
        self.phase = order[order.index(self.phase) + 1]
        self._start_phase()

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
        if self.phase == "prestream":
            self._stream_from = t_s if self._stream_from is None else self._stream_from
            if t_s - self._stream_from >= PX4_PRESTREAM_S:
                self._advance()
        if self._pending and t_s - self._sent_at >= self.retry_s:
            self._sent_at = t_s
            command, params = self._pending
            self.conn.mav.command_long_send(self.system_id, contract.COMP_AUTOPILOT, command, 0,
                                            *params)
