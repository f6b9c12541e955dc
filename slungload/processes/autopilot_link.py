"""The onboard's link to a real autopilot (ArduPilot Copter or PX4), through pymavlink's
connection strings: ``udpout:HOST:PORT``, ``udpin:0.0.0.0:PORT``, ``/dev/ttyACM0`` (serial, with
``--baud``), ``tcp:HOST:PORT``. The shell around ``autopilot_session.AutopilotSession`` (the
pre-flight and the supervision, a pure state machine): it decodes the autopilot's messages
into the session's events, sends what the session decides, keeps the setpoint stream the
session asks for, and places the autopilot's local frame in the mission's.

The autopilot's own loops replace our inner loop: the onboard streams the MPC's velocity
reference as SET_POSITION_TARGET_LOCAL_NED (``setpoint``, on every state it gets: the link asks
for LOCAL_POSITION_NED at 50 Hz) and reads its own state from the autopilot's
LOCAL_POSITION_NED. The mask: the velocity alone, with the MPC's acceleration feed-forward
where the autopilot takes it (PX4; ArduCopter 4.1 on, by its AUTOPILOT_VERSION: 4.0 stops on
one), and always the mission's heading (``heading_rad``): left out, ArduPilot would turn the
nose to the direction of travel and PX4 leave it uncontrolled. Before the flight (PX4's stream before OFFBOARD, its climb) the link keeps
the stream going on its own timer too (``STREAM_TIMER_S``), whatever the telemetry does.

One clock for the fleet: each autopilot stamps its messages with its time since its own boot
(time_boot_ms: vehicles booted minutes apart). Its SYSTEM_TIME gives its GPS time beside its
time_boot_ms; the mission clock is GPS time - contract.MISSION_EPOCH_UNIX_S, so every state's
time_boot_ms is moved by the difference onto the mission clock (``mission_time_s``) before
the onboard flies on it; the setpoints echo the autopilot's own time_boot_ms of the state they
answer.

One frame for the fleet: each autopilot's LOCAL_POSITION_NED is relative to its own EKF
origin (where it had its first GPS fix; real vehicles' origins differ, altitude datum
included). The session waits for GPS_GLOBAL_ORIGIN (asked for every second; PX4 also streams
it); then every state is moved into the mission's frame: p_mission = p_local + offset, the
offset being the EKF origin's position in the mission's NED (``GeodeticOrigin.offset_to``,
pymap3d). Velocities and the velocity setpoints sent need no conversion: the two tangent
planes are parallel to within (distance between the origins) / (Earth radius), 5e-6 rad for
30 m.
"""

from __future__ import annotations

import time

import numpy as np

from common.geodetic import GeodeticOrigin
from mavlink_fleet import contract, vehicle_report
from mavlink_fleet.contract import mavlink
from onboard.autopilot_clock import BootClock
from slungload.processes.autopilot_session import (
    Altitude,
    AutopilotHeartbeat,
    AutopilotSession,
    ClockKnown,
    CommandAck,
    Dialect,
    HomeAltitude,
    LandedState,
    OriginKnown,
    Phase,
    PrearmStatus,
    SendCommand,
    SessionParams,
    StatusText,
    Stream,
    TakeBack,
    Tell,
)

STREAM_TIMER_S = 0.1  # before the flight, a setpoint at least this often (PX4 wants >= 2 Hz)
HEARTBEAT_S = 1.0  # the onboard's HEARTBEAT to its autopilot
DIALECTS = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: Dialect.ARDUPILOT,
            mavlink.MAV_AUTOPILOT_PX4: Dialect.PX4}


class AutopilotLink:
    """The session with one autopilot (system ``system_id``, component 1) over ``conn``."""

    def __init__(self, conn, system_id: int, *, altitude_m: float, stream_hz: float = 50.0,
                 retry_s: float = 0.5, mission_origin: GeodeticOrigin | None = None,
                 log=lambda text: None, clock=time.monotonic, heading_rad: float = 0.0) -> None:
        self.conn = conn  # a pymavlink mavfile (conn.mav.send, conn.recv_msg)
        self.system_id = system_id
        self.altitude_m = altitude_m
        # its state at stream_hz, the rest as the session asks
        streams = ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, stream_hz),
                   (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, stream_hz),
                   *SessionParams(altitude_m).streams_hz[2:])
        self.session = AutopilotSession(SessionParams(
            altitude_m=altitude_m, need_origin=mission_origin is not None, streams_hz=streams,
            retry_s=retry_s))
        self.clock = clock
        self.log = log
        # the mission's frame (None: the autopilot's own local frame is used as it is)
        self.mission_origin = mission_origin
        self.ekf_origin: GeodeticOrigin | None = None
        self.offset_ned_m = np.zeros(3)  # the EKF origin in the mission frame, m
        # mission time - its time_boot_ms (s), from its SYSTEM_TIME (filtered: strays left
        # out, steps confirmed, a reboot taken at once)
        self.boot_clock = BootClock()
        self.told: list[Tell] = []  # for the ground station (the onboard sends them on)
        self.acks: list[tuple[int, int]] = []
        # the autopilot takes a velocity + acceleration setpoint: PX4 does, ArduCopter from 4.1
        # (its AUTOPILOT_VERSION says; until then, and never told, velocity only)
        self.accel_ok = False
        self.version: tuple[int, int, int] | None = None
        self.heading_rad = heading_rad  # the heading every setpoint holds (the mission's)
        self._beat_at = -1e9
        self._streamed_at = -1e9
        self._newest_boot_ms = 0  # time_boot_ms of the newest state (setpoints echo it)
        self._last_vz = 0.0
        self._phase_said = self.session.phase

    # -- what it says ---------------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.session.phase

    @property
    def dialect(self) -> Dialect | None:
        return self.session.dialect

    @property
    def ready(self) -> bool:
        return self.session.ready

    @property
    def stopped(self) -> bool:
        return self.session.stopped

    def to_mission(self, local_ned_m: np.ndarray) -> np.ndarray:
        """A position in the autopilot's local frame -> the mission's (m, (3,))."""
        return local_ned_m + self.offset_ned_m

    @property
    def boot_offset_s(self) -> float | None:
        """Mission time - its time_boot_ms (s); None until its SYSTEM_TIME came."""
        return self.boot_clock.offset_s

    @property
    def clock_known(self) -> bool:
        return self.boot_clock.known

    def mission_time_s(self, time_boot_ms: int) -> float:
        """The mission-clock time of one of the autopilot's time_boot_ms (as it is until its
        SYSTEM_TIME placed its clock)."""
        return time_boot_ms * 1e-3 + (self.boot_clock.offset_s or 0.0)

    def _take_clock(self, time_unix_usec: int, time_boot_ms: int) -> bool:
        """Its SYSTEM_TIME: its boot on the mission clock (GPS time - the mission's epoch);
        False without a GPS time."""
        if time_unix_usec <= 0:
            return False
        change = self.boot_clock.take(time_unix_usec * 1e-6, time_boot_ms * 1e-3,
                                      contract.MISSION_EPOCH_UNIX_S)
        if change is not None:
            offset = change.offset_s
            was = ("" if change.before_s is None else
                   f", was {change.before_s:.3f} s: its clock "
                   + ("restarted (a reboot)" if change.why == "reboot" else "stepped"))
            # (+ 0.0: no "-0.0" for a vehicle booted with the mission clock)
            self.log(f"autopilot clock: its time_boot_ms 0 is mission time "
                     f"{round(offset, 3) + 0.0:.3f} s (booted {round(-offset, 3) + 0.0:.1f} s "
                     f"before the mission clock's 0{was})")
        return True

    # -- messages in ----------------------------------------------------------------------------
    def handle(self, msg) -> None:
        """One message from the autopilot (not its state: ``saw_state``)."""
        if msg.get_srcSystem() != self.system_id:
            return
        kind = msg.get_type()
        autopilot = msg.get_srcComponent() == contract.COMP_AUTOPILOT
        event = None
        if kind == "HEARTBEAT" and autopilot:
            if self.session.dialect is None and DIALECTS.get(msg.autopilot) is Dialect.PX4:
                self.accel_ok = True  # PX4 takes the feed-forward in OFFBOARD, any version
            event = AutopilotHeartbeat(DIALECTS.get(msg.autopilot),
                                       bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                                       int(msg.custom_mode))
        elif kind == "COMMAND_ACK":
            self.acks.append((msg.command, msg.result))
            event = CommandAck(msg.command, msg.result)
        elif kind == "STATUSTEXT" and autopilot:
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            event = StatusText(int(msg.severity), text.rstrip("\x00"))
        elif kind == "GPS_GLOBAL_ORIGIN" and autopilot:
            if self._take_origin(vehicle_report.parse_gps_global_origin(msg)):
                event = OriginKnown()
        elif kind == "EXTENDED_SYS_STATE" and autopilot:
            event = LandedState(int(msg.landed_state))
        elif kind == "GLOBAL_POSITION_INT" and autopilot:
            event = HomeAltitude(msg.relative_alt * 1e-3)
        elif kind == "AUTOPILOT_VERSION" and autopilot:
            self._take_version(int(msg.flight_sw_version))
        elif kind == "SYSTEM_TIME" and autopilot:
            if self._take_clock(int(msg.time_unix_usec), int(msg.time_boot_ms)):
                event = ClockKnown()
        elif kind == "SYS_STATUS" and autopilot:
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            event = PrearmStatus(bool(msg.onboard_control_sensors_enabled & bit),
                                 bool(msg.onboard_control_sensors_health & bit))
        if event is not None:
            self._do(self.session.handle(event, self.clock()))

    def saw_state(self, time_boot_ms: int, position_mission_ned_m: np.ndarray) -> None:
        """The autopilot's newest state (LOCAL_POSITION_NED, moved into the mission's frame)."""
        self._newest_boot_ms = int(time_boot_ms)
        self._do(self.session.handle(Altitude(-float(position_mission_ned_m[2])), self.clock()))

    def _take_origin(self, origin: GeodeticOrigin | None) -> bool:
        """The autopilot's EKF origin: its local frame placed in the mission's."""
        if origin is None or self.mission_origin is None:
            return False
        offset = self.mission_origin.offset_to(origin)
        if self.ekf_origin is None or np.linalg.norm(offset - self.offset_ned_m) > 0.01:
            self.log(f"autopilot EKF origin {origin.lat_deg:.7f}, {origin.lon_deg:.7f}, "
                     f"{origin.alt_amsl_m:.3f} m: its local frame is at N, E, D = "
                     f"{np.round(offset, 3).tolist()} m in the mission's")
        self.ekf_origin, self.offset_ned_m = origin, offset
        return True

    def _take_version(self, flight_sw_version: int) -> None:
        """AUTOPILOT_VERSION: which setpoint masks it takes (ArduCopter 4.0 stops on a velocity
        + acceleration one: \"input is not valid\"; 4.1 on takes it)."""
        v = (flight_sw_version >> 24 & 0xFF, flight_sw_version >> 16 & 0xFF,
             flight_sw_version >> 8 & 0xFF)
        if v == self.version:
            return
        self.version = v
        if self.session.dialect is Dialect.ARDUPILOT:
            self.accel_ok = v >= (4, 1, 0)
        self.log(f"autopilot {self.session.dialect.value if self.session.dialect else '?'} "
                 f"{v[0]}.{v[1]}.{v[2]}: setpoints velocity"
                 + (" + acceleration" if self.accel_ok else " only") + ", heading held")

    def take_back(self) -> None:
        """The ground station asks: the pre-flight again after a stop (mode, arm, ...)."""
        self._do(self.session.handle(TakeBack(), self.clock()))

    # -- out ------------------------------------------------------------------------------------
    def tick(self) -> None:
        """The timers: the onboard's heartbeat, the session's retries and deadlines, and the
        setpoint stream before the flight. Called on every pass of the onboard's loop."""
        now = self.clock()
        if now - self._beat_at >= HEARTBEAT_S:
            self._beat_at = now
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                         mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)
        self._do(self.session.tick(now))
        stream = self.session.stream
        if stream in (Stream.HOLD, Stream.CLIMB) and now - self._streamed_at >= STREAM_TIMER_S:
            self._send_setpoint(np.zeros(2), self._last_vz if stream is Stream.CLIMB else 0.0,
                                None)

    def setpoint(self, v_ne_m_s: np.ndarray, vz_m_s: float,
                 accel_ne_m_s2: np.ndarray | None = None) -> None:
        """The onboard's setpoint for the newest state, sent as the session's stream says:
        nothing, a hold, only its climb, or as it is."""
        stream = self.session.stream
        if stream is Stream.NONE:
            return
        if stream is Stream.HOLD:
            self._send_setpoint(np.zeros(2), 0.0, None)
        elif stream is Stream.CLIMB:
            self._last_vz = vz_m_s
            self._send_setpoint(np.zeros(2), vz_m_s, None)
        else:
            self._send_setpoint(v_ne_m_s, vz_m_s, accel_ne_m_s2 if self.accel_ok else None)

    def _send_setpoint(self, v_ne_m_s: np.ndarray, vz_m_s: float,
                       accel_ne_m_s2: np.ndarray | None) -> None:
        self._streamed_at = self.clock()
        self.conn.mav.send(contract.velocity_setpoint(
            self.conn.mav, self._newest_boot_ms * 1e-3, self.system_id, contract.COMP_AUTOPILOT,
            v_ne_m_s, vz_m_s, accel_ne_m_s2, self.heading_rad))

    def _do(self, actions) -> None:
        if self.session.phase is not self._phase_said:
            self._phase_said = self.session.phase
            self.log(f"autopilot session ({self.session.dialect.value if self.session.dialect else '?'}"
                     f"): {self._phase_said.value}")
        for action in actions:
            if isinstance(action, SendCommand):
                self.conn.mav.command_long_send(self.system_id, contract.COMP_AUTOPILOT,
                                                action.command, 0, *action.params)
            else:
                self.log(action.text)
                self.told.append(action)
