"""Stand-in autopilots inside the physics process: each UAV flown by its own velocity and
attitude loops and answering over MAVLink like ArduPilot (Copter) or PX4 would, so that the
onboard's real-autopilot path is exercised end to end here.

What each one reproduces (the parts the onboard relies on):
- HEARTBEAT: MAV_TYPE_QUADROTOR, autopilot ARDUPILOTMEGA or PX4, base_mode with
  CUSTOM_MODE_ENABLED and SAFETY_ARMED, custom_mode in the autopilot's own encoding
  (ArduPilot Copter: GUIDED = 4, LOITER = 5; PX4: main mode << 16 | sub mode << 24, OFFBOARD
  main mode 6, POSCTL 3, AUTO 4 with sub mode LOITER 3).
- Mode changes by SET_MODE or COMMAND_LONG DO_SET_MODE; arming by COMPONENT_ARM_DISARM; take-off
  by NAV_TAKEOFF (ArduPilot, GUIDED and armed only); COMMAND_ACK for each; SET_MESSAGE_INTERVAL
  accepted.
- PX4 refuses OFFBOARD unless velocity setpoints have been streaming for more than 1 s (and
  the newest is under 0.5 s old); it leaves OFFBOARD for hold (AUTO LOITER) when the stream stops
  for more than 0.5 s.
- ArduPilot in GUIDED follows velocity setpoints and stops (zero velocity) if none arrives
  within 3 s (its guided velocity time-out).
- Its own local frame: LOCAL_POSITION_NED is relative to its EKF origin (``ekf_offset_ned_m``
  from the mission's origin: real vehicles' origins are wherever each got its first GPS fix,
  and their altitude datum may differ), north-aligned (an EKF's local frame is NED, not
  yawed with the vehicle). GPS_GLOBAL_ORIGIN says where that origin is: PX4 streams it
  (here with its heartbeat, 1 Hz); ArduPilot sends it when asked (REQUEST_MESSAGE 49).
The vehicles start hovering at the mission altitude (a slung-load formation does not take off
here): NAV_TAKEOFF to the current altitude is accepted and done at once. Times are the
simulation clock (time_boot_ms of every message).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavlink_fleet.contract import mavlink

ARDUPILOT_GUIDED, ARDUPILOT_LOITER = 4, 5
PX4_MAIN_POSCTL, PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 3, 4, 6
PX4_SUB_AUTO_LOITER = 3


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


STANDIN_FLAVOURS = ("ardupilot", "px4", "mixed")  # mixed: odd UAVs ArduPilot, even PX4


def standin_flavour(choice: str, uav_id: int) -> str:
    """UAV ``uav_id``'s (1-based) stand-in for a ``--autopilot-standin`` choice."""
    if choice == "mixed":
        return "ardupilot" if uav_id % 2 else "px4"
    return choice


def parse_ekf_offsets(text: str, n_uavs: int) -> list[tuple[float, float, float]]:
    """``--standin-ekf-origins``: "N,E,D;N,E,D;..." metres from the mission's origin, one per
    UAV (or one for all); ValueError naming what is wrong."""
    parts = [p for p in text.split(";") if p.strip()]
    if len(parts) not in (1, n_uavs):
        raise ValueError(f"--standin-ekf-origins = {text!r}: give 1 or {n_uavs} (one per UAV) "
                         "N,E,D offsets in metres, separated by ';'")
    out = []
    for k, part in enumerate(parts, 1):
        try:
            ned = tuple(float(x) for x in part.split(","))
        except ValueError:
            ned = ()
        if len(ned) != 3 or not all(abs(x) <= 10_000.0 for x in ned):
            raise ValueError(f"--standin-ekf-origins: offset {k} = {part!r} is not N,E,D "
                             "metres, each finite and within [-10000, 10000]")
        out.append(ned)
    return out * n_uavs if len(out) == 1 else out


ARDUPILOT_VELOCITY_TIMEOUT_S = 3.0
PX4_OFFBOARD_PRESTREAM_S = 1.0
PX4_OFFBOARD_LOSS_S = 0.5


@dataclass
class StandinState:
    armed: bool = False
    custom_mode: int = 0
    velocity_ne_m_s: np.ndarray | None = None
    accel_ne_m_s2: np.ndarray | None = None
    climb_m_s: float = 0.0
    last_setpoint_s: float = -1e9
    stream_since_s: float | None = None  # start of the current unbroken setpoint stream


class StandinAutopilot:
    """One UAV's stand-in autopilot: mode logic here; the loops are the physics's."""

    def __init__(self, flavour: str, system_id: int,
                 ekf_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        if flavour not in ("ardupilot", "px4"):
            raise ValueError(f"autopilot stand-in {flavour!r} is not 'ardupilot' or 'px4'")
        self.flavour = flavour
        self.system_id = system_id
        # its EKF origin in the mission frame (m): its local positions are p - this
        self.ekf_offset_ned_m = np.asarray(ekf_offset_ned_m, dtype=float).reshape(3)
        self.streams_origin = flavour == "px4"  # PX4 streams GPS_GLOBAL_ORIGIN; ArduPilot on request
        self.s = StandinState()
        self.s.custom_mode = (ARDUPILOT_LOITER if flavour == "ardupilot"
                              else px4_custom_mode(PX4_MAIN_POSCTL))
        self.mode_changes = 0
        self.setpoints = 0
        self.origin_asked = False  # a REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN not yet answered

    @property
    def autopilot_type(self) -> int:
        return (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.flavour == "ardupilot"
                else mavlink.MAV_AUTOPILOT_PX4)

    @property
    def base_mode(self) -> int:
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.s.armed else 0
        return mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed

    @property
    def custom_mode_now(self) -> int:
        return self.s.custom_mode

    @property
    def in_velocity_mode(self) -> bool:
        if self.flavour == "ardupilot":
            return self.s.custom_mode == ARDUPILOT_GUIDED
        return self.s.custom_mode == px4_custom_mode(PX4_MAIN_OFFBOARD)

    # -- inputs -------------------------------------------------------------------------------
    def setpoint(self, t: float, v_ne_m_s: np.ndarray, vz_m_s: float,
                 accel_ne_m_s2: np.ndarray | None = None) -> None:
        s = self.s
        s.accel_ne_m_s2 = None if accel_ne_m_s2 is None else np.asarray(accel_ne_m_s2, float)
        if s.stream_since_s is None or t - s.last_setpoint_s > PX4_OFFBOARD_LOSS_S:
            s.stream_since_s = t
        s.last_setpoint_s = t
        s.velocity_ne_m_s = np.asarray(v_ne_m_s, dtype=float)
        s.climb_m_s = -float(vz_m_s)
        self.setpoints += 1

    def set_mode(self, t: float, custom_mode: int) -> int:
        """A mode change request; returns the MAV_RESULT."""
        if self.flavour == "px4" and custom_mode == px4_custom_mode(PX4_MAIN_OFFBOARD):
            s = self.s
            streaming = (s.stream_since_s is not None and t - s.last_setpoint_s
                         <= PX4_OFFBOARD_LOSS_S and t - s.stream_since_s
                         >= PX4_OFFBOARD_PRESTREAM_S)
            if not streaming:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        known = ({ARDUPILOT_GUIDED, ARDUPILOT_LOITER} if self.flavour == "ardupilot" else
                 {px4_custom_mode(PX4_MAIN_OFFBOARD), px4_custom_mode(PX4_MAIN_POSCTL),
                  px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)})
        if custom_mode not in known:
            return mavlink.MAV_RESULT_UNSUPPORTED
        self.s.custom_mode = custom_mode
        self.mode_changes += 1
        return mavlink.MAV_RESULT_ACCEPTED

    def command(self, t: float, msg) -> int:
        """A COMMAND_LONG; returns the MAV_RESULT."""
        cmd = msg.command
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.s.armed = msg.param1 > 0.5
            return mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            return self.set_mode(t, self._mode_from_params(msg))
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if self.flavour == "ardupilot" and not (self.s.armed and self.in_velocity_mode):
                return mavlink.MAV_RESULT_DENIED  # ArduPilot: GUIDED and armed first
            return mavlink.MAV_RESULT_ACCEPTED  # already at altitude: done at once
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return mavlink.MAV_RESULT_ACCEPTED
        if (cmd == mavlink.MAV_CMD_REQUEST_MESSAGE
                and msg.param1 == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN):
            self.origin_asked = True  # the caller sends it with the answer
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _mode_from_params(self, msg) -> int:
        if self.flavour == "ardupilot":
            return int(msg.param2)
        return px4_custom_mode(int(msg.param2), int(msg.param3))

    # -- what the loops fly -------------------------------------------------------------------
    def velocity_command(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(velocity NE m/s, acceleration feed-forward NE m/s^2, climb m/s) the vehicle's own
        loops should hold now."""
        s = self.s
        stale = t - s.last_setpoint_s
        if self.in_velocity_mode and self.flavour == "px4" and stale > PX4_OFFBOARD_LOSS_S:
            s.custom_mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)  # failsafe
        hold = np.zeros(2), np.zeros(2), 0.0
        if not self.in_velocity_mode or not s.armed or s.velocity_ne_m_s is None:
            return hold
        if self.flavour == "ardupilot" and stale > ARDUPILOT_VELOCITY_TIMEOUT_S:
            return hold
        acc = s.accel_ne_m_s2 if s.accel_ne_m_s2 is not None else np.zeros(2)
        return s.velocity_ne_m_s, acc, s.climb_m_s
