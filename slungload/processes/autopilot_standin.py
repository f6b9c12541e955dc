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

    def __init__(self, flavour: str, system_id: int) -> None:
        if flavour not in ("ardupilot", "px4"):
            raise ValueError(f"autopilot stand-in {flavour!r} is not 'ardupilot' or 'px4'")
        self.flavour = flavour
        self.system_id = system_id
        self.s = StandinState()
        self.s.custom_mode = (ARDUPILOT_LOITER if flavour == "ardupilot"
                              else px4_custom_mode(PX4_MAIN_POSCTL))
        self.mode_changes = 0
        self.setpoints = 0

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
